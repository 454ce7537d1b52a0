"""Reading a run directory as ``dreamer.train`` leaves it: its settings, metrics and sittings."""
from __future__ import annotations

import json
from pathlib import Path

from cli import UserError

from .storage import read_jsonl


def read_metrics(logdir: Path) -> tuple[dict, list[dict]]:
    path, config = logdir / "metrics.jsonl", logdir / "config.json"
    if not path.is_file() or not config.is_file():
        raise UserError(f"{logdir} is not a run directory (no metrics.jsonl and config.json); "
                        "train first with python -m dreamer.train")
    try:
        return json.loads(config.read_text()), read_jsonl(path)
    except json.JSONDecodeError:
        raise UserError(f"{config} is not valid JSON; it is rewritten at every start of the run") from None


def read_sittings(logdir: Path) -> list[dict]:
    """The starts and resumes of a run (``sittings.jsonl``: time, env steps, code commit, machine)."""
    path = logdir / "sittings.jsonl"
    return read_jsonl(path) if path.is_file() else []


def encoder_sha(logdir: Path) -> str | None:
    """The digest of the frozen encoder the run trained on (``config.json``), if it recorded one."""
    config = logdir / "config.json"
    try:
        return json.loads(config.read_text()).get("encoder_sha") if config.is_file() else None
    except json.JSONDecodeError:
        return None
