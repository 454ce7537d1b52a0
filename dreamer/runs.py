"""Reading a run directory as ``dreamer.train`` leaves it — its settings, metrics and sittings — or the
report ``python -m dreamer.report`` writes of it, the form in which runs are committed."""
from __future__ import annotations

import csv
import json
from pathlib import Path

from cli import UserError

from .storage import read_jsonl

# env steps of training episodes one return figure averages, as DreamerV3 reports its training episodes
TRAIN_WINDOW = 10_000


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


def column(key: str) -> str:
    """A metric's name as a report's CSV column: ``eval/return`` → ``eval_return``."""
    return key.replace("/", "_")


REPORT_CSVS = ("eval", "train", "updates")


def train_return(rows: list[dict], end: int, width: int = TRAIN_WINDOW) -> float | None:
    """The mean return of the training episodes that ended in (end − width, end] env steps; rows keyed
    by :func:`column` names. None where no episode ended there."""
    key = column("train/return")
    returns = [r[key] for r in rows if key in r and end - width < r["env_steps"] <= end]
    return sum(returns) / len(returns) if returns else None


def read_run(folder: Path) -> tuple[dict, list[dict], list[dict]]:
    """A run's settings, metric rows (keyed by :func:`column` names) and sittings, from its run
    directory or, where that is gone, from its report (``config.json``, ``summary.json`` and the CSVs)."""
    if (folder / "metrics.jsonl").is_file():
        config, rows = read_metrics(folder)
        return config, [{column(k): v for k, v in r.items()} for r in rows], read_sittings(folder)
    config, summary = folder / "config.json", folder / "summary.json"
    if not config.is_file() or not summary.is_file():
        raise UserError(f"{folder} is neither a run directory (metrics.jsonl, config.json) nor a run's "
                        "report (config.json, summary.json: python -m dreamer.report)")
    rows = []
    for name in REPORT_CSVS:
        if (path := folder / f"{name}.csv").is_file():
            with open(path, newline="") as f:
                rows += [{k: int(v) if k == "env_steps" else float(v) for k, v in r.items() if v != ""}
                         for r in csv.DictReader(f)]
    rows.sort(key=lambda r: r["env_steps"])  # stable: each CSV keeps its own order within a step
    try:
        return json.loads(config.read_text()), rows, json.loads(summary.read_text()).get("sittings", [])
    except json.JSONDecodeError as e:
        raise UserError(f"{folder}'s config.json or summary.json is not valid JSON ({e})") from None


def encoder_sha(logdir: Path) -> str | None:
    """The digest of the frozen encoder the run trained on (``config.json``), if it recorded one."""
    config = logdir / "config.json"
    try:
        return json.loads(config.read_text()).get("encoder_sha") if config.is_file() else None
    except json.JSONDecodeError:
        return None
