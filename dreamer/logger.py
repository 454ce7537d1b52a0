"""What a run writes besides its checkpoint: metrics (``metrics.jsonl`` and TensorBoard ``tb/``),
its settings (``config.json``) and one line per start or resume (``sittings.jsonl``)."""
from __future__ import annotations

import dataclasses
import datetime
import json
import time
from pathlib import Path

import torch

from .provenance import code_version, machine, package_versions
from .storage import atomic_write, read_jsonl


class Logger:
    """Metrics as JSON lines (metrics.jsonl) and TensorBoard scalars (tb/). Every row carries
    ``wall_s``, the run's training time so far (summed over resumed sittings, pauses excluded).

    Starting at ``resume_step`` (a checkpoint's, or 0) drops what was logged after it (the steps a
    killed run lost and will redo), so each step appears once in both logs."""

    def __init__(self, logdir: Path, wall_s: float = 0.0, resume_step: int = 0, updates: int = 0):
        from torch.utils.tensorboard import SummaryWriter

        path = logdir / "metrics.jsonl"
        if path.exists():
            kept = "".join(json.dumps(row) + "\n" for row in read_jsonl(path)
                           if row["env_steps"] <= resume_step)
            atomic_write(path, lambda f: f.write(kept.encode()))
        self.file = open(path, "a")
        self.tb = SummaryWriter(str(logdir / "tb"), purge_step=resume_step + 1)
        self.wall_offset, self.start = wall_s, time.perf_counter()
        self.start_updates = updates  # the run's update count when this sitting began

    def wall_s(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start

    def updates_per_s(self, updates: int) -> float:
        """Updates per second in this sitting (``updates``: the run's count now)."""
        return (updates - self.start_updates) / max(time.perf_counter() - self.start, 1e-9)

    def write(self, env_steps: int, metrics: dict) -> None:
        row = {"env_steps": env_steps, "wall_s": round(self.wall_s(), 2),
               **{k: float(v) for k, v in metrics.items()}}
        self.file.write(json.dumps(row) + "\n")
        self.file.flush()
        for k, v in row.items():
            if k not in ("env_steps", "wall_s"):
                self.tb.add_scalar(k, v, env_steps)

    def close(self) -> None:
        self.file.close()
        self.tb.close()


def record_start(logdir: Path, cfg, session, env_steps: int, runtime: dict) -> None:
    """``config.json`` (the settings and the encoder's source and digest) and a ``sittings.jsonl`` line:
    when, at which env step, which code, package versions, device, precision, threads, encoder and
    machine."""
    encoder = {} if session.encoder is None else {"encoder_source": session.encoder.source,
                                                    "encoder_sha": session.encoder.fingerprint()}
    config_text = json.dumps({**dataclasses.asdict(cfg), **encoder}, indent=1)
    atomic_write(logdir / "config.json", lambda f: f.write(config_text.encode()))
    sitting = {"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
               "env_steps": env_steps, "code": code_version(), "torch": torch.__version__,
               "packages": package_versions(),
               "device": str(session.device), "precision": str(session.compute_dtype).removeprefix("torch."),
               **runtime, **encoder, "machine": machine()}
    with open(logdir / "sittings.jsonl", "a") as f:
        f.write(json.dumps(sitting) + "\n")


class Progress:
    """A tqdm bar over the run's env steps with updates, updates/s and the latest returns (nothing
    when not ``enabled``)."""

    def __init__(self, steps: int, counters: dict, logger: Logger, enabled: bool = True):
        from tqdm import tqdm

        self.logger = logger
        self.bar = tqdm(total=steps, initial=counters["env_steps"], unit="env step", dynamic_ncols=True,
                        disable=not enabled)

    def update(self, counters: dict, last: dict) -> None:
        if self.bar.disable:
            return
        self.bar.update(counters["env_steps"] - self.bar.n)
        rate = self.logger.updates_per_s(counters["updates"])
        self.bar.set_postfix(updates=counters["updates"], upd_s=f"{rate:.2f}",
                             ret=f"{last['train/return']:.0f}",
                             eval=f"{last['eval/return']:.0f}", refresh=False)

    def close(self) -> None:
        self.bar.close()
