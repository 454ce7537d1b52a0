"""Durable files: a run's checkpoint, replay chunks and rewritten logs survive a kill or a power cut
at any instant, and a full disk stops the run with one line while the previous files stay intact;
its append-only logs are read back whatever line a kill cut short.

A file is written next to its destination, flushed and fsynced, renamed over it, and the directory
is fsynced so the rename itself is on disk. A failed write (ENOSPC, EIO, …) removes the partial file
and raises :class:`StorageError`, naming the directory and, for a full disk, how much space the
write needed.
"""
from __future__ import annotations

import errno
import json
import os
import shutil
from pathlib import Path
from typing import BinaryIO, Callable


class StorageError(OSError):
    """A run's file could not be written; the message is one line for the user."""


def fsync_directory(directory: Path) -> None:
    fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def atomic_write(path: str | os.PathLike, write: Callable[[BinaryIO], None]) -> None:
    """``write(f)`` writes the new content to ``f``, a binary file beside ``path``, which then
    replaces ``path`` durably.

    On any OSError the temporary file is removed, ``path`` keeps its previous content, and a
    :class:`StorageError` says what to free."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        fsync_directory(path.parent)
    except OSError as e:
        written = tmp.stat().st_size if tmp.exists() else None
        tmp.unlink(missing_ok=True)
        if isinstance(e, StorageError):
            raise
        error = StorageError(_explain(path, e, written))
        error.errno = e.errno
        raise error from None


def _explain(path: Path, error: OSError, written: int | None) -> str:
    where = path.parent
    if error.errno == errno.ENOSPC:
        free = shutil.disk_usage(where).free if where.exists() else 0
        so_far = "" if not written else f" after {written / 2**20:.0f} MiB"
        return (
            f"no space left on the device of {where} writing {path.name}{so_far} "
            f"({free / 2**20:.0f} MiB free): "
            f"free space there (old runs, replay/ of finished runs) and rerun the same command to resume; "
            "the previous checkpoint is intact"
        )
    return f"could not write {path} ({error.strerror or type(error).__name__}); the previous file is intact"


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    """The rows of a JSON-lines log; a line cut short by a kill (only ever the last) is skipped."""
    rows = []
    for line in Path(path).read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return rows
