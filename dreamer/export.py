"""A run's trained agent, small enough to commit beside its results:

    python -m dreamer.export logdir=runs/cartpole_swingup-equidreamer-0 out=results/cartpole_swingup

writes ``<out>/weights.pt``: the settings, the counters and the agent's weights (world model, actor,
critic and its slow copy) from the run's checkpoint, without the optimiser states, random states and
replay a resume needs, so about a third of the checkpoint. ``python -m dreamer.evaluate logdir=<out>``
evaluates it as it would the run.

The frozen encoder is not in it (a ResNet-18, 45 MB): evaluation builds it from the settings, as the
run did, and compares its digest with the run's (``encoder_sha``, kept in the file). An in-domain
encoder pretrained again on another machine can differ in the last bits; the report then says the
encoder does not match, and its returns are those of the agent on a slightly different encoder.
"""
from __future__ import annotations

import contextlib
import dataclasses
import sys
from pathlib import Path

import torch

import cli
from cli import UserError

from . import checkpoint
from .config import ExportConfig
from .runs import encoder_sha
from .storage import StorageError, atomic_write


def export(logdir: str, out: str) -> dict:
    """Write ``<out>/weights.pt`` from ``<logdir>/checkpoint.pt``; returns what was written."""
    run = Path(logdir)
    source = run / checkpoint.CHECKPOINT
    if not source.is_file():
        raise UserError(f"no checkpoint in {logdir} (expected {source}); "
                        "train first with python -m dreamer.train")
    ckpt = checkpoint.load(source)
    sha = encoder_sha(run)
    state = {"format": checkpoint.FORMAT, "config": dataclasses.asdict(ckpt["config"]),
             "counters": dict(ckpt["counters"]), "agent": ckpt["agent"], "encoder_sha": sha}
    target = Path(out) / checkpoint.WEIGHTS
    created = [d for d in (target.parent, *target.parent.parents) if not d.exists()]
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(target, lambda f: torch.save(state, f))
    except OSError as e:  # StorageError included
        for d in created:  # deepest first: a failed export leaves no folders it made
            with contextlib.suppress(OSError):  # the write's error is the one to report
                d.rmdir()
        if isinstance(e, StorageError):
            raise
        raise StorageError(f"cannot create {target.parent} ({e.strerror})") from None
    return {"weights": str(target), "bytes": target.stat().st_size,
            "env_steps": ckpt["counters"]["env_steps"], "encoder_sha": sha}


def main(argv: list[str]) -> int:
    def run() -> dict:
        cfg = cli.parse(argv, ExportConfig, required={"logdir": "<run directory>", "out": "<folder>"})
        return export(cfg.logdir, cfg.out)

    return cli.report(run, errors=(StorageError,))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
