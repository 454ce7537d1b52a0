"""Sweeps: ``python -m dreamer.sweep tasks=… agents=… seeds=… out=<folder> [launcher=…] [train key=value …]``.

Every (task, agent, seed) is one ordinary ``dreamer.train`` run in ``<out>/runs/<task>-<agent>-s<seed>``
with the other ``key=value`` arguments (the same for every run: ``steps``, ``train_ratio``, …),
launched by :mod:`dreamer.launch` (``launcher=local|ray|slurm|submitit_local``, ``parallel``,
``cpus``, ``gpus``, ``address``, ``partition``, ``time_min``). Submitting the same sweep again skips
the finished runs and resumes the interrupted ones. ``<out>/sweep.json`` records the sweep (the last
submission's settings and each run's command) for ``python -m dreamer.report sweep=<out>``; a
submission of another grid to the same folder adds its runs to the record, so a figure whose tasks
have different seeds or agents is one folder of several submissions.

Examples::

    python -m dreamer.sweep tasks=cartpole_swingup,reacher_hard agents=equidreamer,dreamerv3 seeds=0,1 \\
        out=sweeps/fig4 launcher=ray cpus=2
    python -m dreamer.sweep tasks=acrobot_swingup,cup_catch agents=equidreamer seeds=0 out=sweeps/fig4
    python -m dreamer.sweep … launcher=slurm partition=gpu gpus=1 cpus=8 parallel=20
"""
from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import cli
from cli import UserError

from .config import AGENTS, SweepConfig
from .launch import listed, run_all, train_args
from .storage import atomic_write


def parse(argv: list[str]) -> tuple[SweepConfig, dict[str, list[str]]]:
    """The sweep's settings and the ``dreamer.train`` arguments of each run, by run name."""
    import envs

    cfg, forwarded = cli.parse(argv, SweepConfig, required={"out": "<folder>"}, passthrough=True)
    for key in ("task", "agent"):
        if any(a.partition("=")[0] == key for a in forwarded):
            raise UserError(f"{key} is set per run by the sweep; give {key}s=…")
    tasks = listed("tasks", cfg.tasks, sorted(envs.tasks()), "valid tasks")
    agents = listed("agents", cfg.agents, AGENTS)
    runs = {}
    for task in tasks:
        for agent in agents:
            for seed in listed("seeds", cfg.seeds):
                name = f"{task}-{agent}-s{seed}"
                runs[name] = train_args([f"task={task}", f"agent={agent}"], forwarded, cfg, seed,
                                        Path(cfg.out) / "runs" / name)
    return cfg, runs


def record(out: Path, cfg: SweepConfig, runs: dict[str, list[str]]) -> dict:
    """Write ``<out>/sweep.json``: this submission's settings and its runs' commands, beside the runs
    that earlier submissions to the folder recorded (a run submitted again gets its new command)."""
    path, earlier = out / "sweep.json", {}
    if path.is_file():
        try:
            earlier = dict(json.loads(path.read_text())["runs"])
        except (ValueError, KeyError, TypeError):
            raise UserError(f"{path} is not a sweep record; move it away or give another out=") from None
    content = {"settings": dataclasses.asdict(cfg), "runs": {**earlier, **runs}}
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda f: f.write(json.dumps(content, indent=1).encode()))
    return content


def main(argv: list[str]) -> int:
    def run() -> dict:
        cfg, runs = parse(argv)
        out = Path(cfg.out)
        record(out, cfg, runs)
        codes = run_all(runs, cfg, out, log=lambda m: print(m, file=sys.stderr))
        failed = sorted(k for k, c in codes.items() if c != 0)
        return {"runs": len(runs), "launched": len(codes), "failed": failed}

    return cli.report(run)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
