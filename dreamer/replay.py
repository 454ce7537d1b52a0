"""Replay of fixed-length sequences, bounded in steps, persisted to disk as it fills (app. D.2).

Each step stores what the world model trains on and nothing it would have to recompute: the frozen
encoder's embedding (float16 — it ran once, when the step was collected), or the raw frame where the
agent needs pixels (the DreamerV3 baseline), the action a_{t-1} that led to the observation, the
reward received on arriving, ``cont`` (0 at a terminal observation) and ``is_first``.

Memory is a ring buffer allocated once at ``capacity`` steps, so RAM stays flat once it is full.
Sequences of ``length`` consecutive steps are sampled uniformly among those that do not straddle
the write position; they may cross episode boundaries (the RSSM resets where ``is_first``), as in
DreamerV3. With a ``directory``, every ``chunk`` new steps are appended to disk as one ``.npz``
file (durably: ``dreamer.storage``), and ``Replay.restore`` rebuilds the buffer from those files.
Around the agent's checkpoint: ``flush()`` before it is written, ``prune(total)`` after it is
durable, deleting the chunks that fell out of the capacity *of that checkpoint*. So a kill at any
moment leaves every step the last durable checkpoint needs, and the disk holds at most the capacity
plus one checkpoint interval.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path

import numpy as np
import torch

from .storage import atomic_write


class Replay:
    def __init__(self, capacity: int, spec: dict[str, tuple[tuple[int, ...], np.dtype]],
                 directory: str | os.PathLike | None = None, chunk: int = 1024):
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1 step, got {capacity}")
        self.capacity, self.spec, self.chunk = capacity, spec, chunk
        self.data = {k: np.zeros((capacity, *shape), dtype) for k, (shape, dtype) in spec.items()}
        self.total = 0  # steps ever added
        self.directory = None if directory is None else Path(directory)
        self._pending_from = 0
        if self.directory is not None:
            self.directory.mkdir(parents=True, exist_ok=True)

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def add(self, step: dict[str, np.ndarray]) -> None:
        i = self.total % self.capacity
        for key, array in self.data.items():
            array[i] = step[key]
        self.total += 1
        if self.directory is not None and self.total - self._pending_from >= self.chunk:
            self.flush()

    def flush(self) -> None:
        """Write the steps added since the last flush as one chunk file (atomically)."""
        if self.directory is None or self.total == self._pending_from:
            return
        start, end = self._pending_from, self.total
        idx = np.arange(start, end) % self.capacity
        path = self.directory / f"{start:012d}-{end:012d}.npz"
        atomic_write(path, lambda f: np.savez(f, **{k: v[idx] for k, v in self.data.items()}))
        self._pending_from = end

    def prune(self, total: int) -> None:
        """Delete the chunks that a checkpoint at ``total`` steps no longer needs (entirely older than
        its capacity). Call it only once that checkpoint is durable."""
        if self.directory is not None:
            for old in self._chunks():
                if _chunk_range(old)[1] <= total - self.capacity:
                    old.unlink()

    def _chunks(self) -> list[Path]:
        return chunk_files(self.directory)

    def restore(self, total: int | None = None) -> None:
        """Refill from the chunk files up to ``total`` steps (default: all on disk), e.g. on resume.

        Steps on disk beyond ``total`` (written after the checkpoint that is being resumed) are dropped,
        but only once every chunk has been read: an unreadable chunk raises ValueError naming it and
        leaves the files as they were."""
        self.total, rewrite_from, drop = 0, None, []
        for path in self._chunks():
            start, end = _chunk_range(path)
            if total is not None and start >= total:
                drop.append(path)
                continue
            stop = end if total is None else min(end, total)
            try:
                with np.load(path) as f:
                    arrays = {key: f[key] for key in self.data}
                for t in range(max(start, stop - self.capacity), stop):
                    for key, array in self.data.items():
                        array[t % self.capacity] = arrays[key][t - start]
            except (OSError, ValueError, KeyError, IndexError, zipfile.BadZipFile) as e:
                raise ValueError(
                    f"replay chunk {path} is unreadable ({type(e).__name__}); restore it, or delete "
                    f"the run's checkpoint and replay/ to start over"
                ) from None
            self.total = stop
            if stop < end:  # cut at the checkpoint: rewrite this chunk's kept part below
                drop.append(path)
                rewrite_from = start
        for path in drop:
            path.unlink()
        self._pending_from = self.total if rewrite_from is None else rewrite_from
        self.flush()

    def sample(self, batch: int, length: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """``batch`` sequences of ``length`` steps, batch-major tensors (B, T, …)."""
        n = len(self)
        if n < length:
            raise ValueError(f"replay holds {n} steps, fewer than one sequence of {length}")
        # valid starts: windows inside the stored range, i.e. not crossing the oldest/newest seam
        oldest = self.total - n
        starts = oldest + rng.integers(0, n - length + 1, size=batch)
        idx = (starts[:, None] + np.arange(length)[None]) % self.capacity
        return {k: torch.from_numpy(v[idx]) for k, v in self.data.items()}


def chunk_files(directory: str | os.PathLike) -> list[Path]:
    """The chunk files of a replay directory, oldest first."""
    # a name ending in .tmp.npz marks a partial write, never a chunk
    return sorted(p for p in Path(directory).glob("*-*.npz") if not p.name.endswith(".tmp.npz"))


def stored_steps(directory: str | os.PathLike, keys) -> dict[str, np.ndarray]:
    """Every step the chunks of a replay directory hold, in the order collected; reads only (a run's
    own directory may be read while nothing restores or repairs it)."""
    parts = []
    for path in chunk_files(directory):
        with np.load(path) as f:
            parts.append({k: f[k] for k in keys})
    if not parts:
        raise ValueError(f"{directory} holds no replay chunks")
    return {k: np.concatenate([p[k] for p in parts]) for k in keys}


def _chunk_range(path: Path) -> tuple[int, int]:
    a, b = path.stem.split("-")
    return int(a), int(b)
