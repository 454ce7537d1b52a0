"""The symmetry audit from the command line: does each element of a task's declared group act on it?

    python -m envs.audit task=cartpole_swingup [samples=20] [seed=0] [steps=100]

Dispatches through :func:`envs.family` to the task family's ``audit(task, samples, seed, steps)``,
which returns one row per group element (what it measures: that family's module, e.g.
:mod:`envs.dmc.equivariance`), and prints the rows as a markdown table under a heading. A mistake in
the command line prints one line to stderr and exits with status 2.
"""
from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass

import cli
from cli import UserError

from . import family


@dataclass
class AuditConfig:
    task: str = ""
    samples: int = 20  # random states per group element
    seed: int = 0
    steps: int = 100   # env steps of random actions from s and g·s (the dynamics error)


def parse(argv: list[str]) -> AuditConfig:
    cfg = cli.parse(argv, AuditConfig, required={"task": "<name>"})
    family(cfg.task)  # names the valid tasks
    cli.at_least(cfg, 1, ("samples", "steps"))
    cli.at_least(cfg, 0, ("seed",))
    return cfg


def markdown(rows: list[dict[str, object]]) -> str:
    def cell(value):
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(row[k]) for k in keys) + " |" for row in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    try:
        cfg = parse(sys.argv[1:] if argv is None else argv)
        rows = family(cfg.task).audit(**dataclasses.asdict(cfg))
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"### {cfg.task} (samples={cfg.samples}, seed={cfg.seed}, steps={cfg.steps})\n")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
