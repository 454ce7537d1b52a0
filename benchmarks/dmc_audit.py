"""The DMC tasks' symmetry audit: does each element of a task's declared group act on it?

    python benchmarks/dmc_audit.py      # prints the tables, writes benchmarks/results/dmc_audit.md

One table a task, the rows of ``python -m envs.audit task=NAME`` (what they measure:
:mod:`envs.dmc.equivariance`), for the paper's five tasks unless ``--tasks`` names others.
"""
from __future__ import annotations

import argparse
import datetime
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import envs.dmc as dmc  # noqa: E402
from envs.audit import markdown  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from common import ENVS_ONLY, listed, provenance, write_report  # noqa: E402


def report(tasks: tuple[str, ...], samples: int, seed: int, steps: int) -> str:
    gl = f"MUJOCO_GL={os.environ['MUJOCO_GL']}"
    lines = [
        f"# DMC symmetry audit — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(gl, precision=ENVS_ONLY)}.",
        "",
        f"Image errors: mean |render(g·s) − g·render(s)| on the 0–255 scale over {samples} scenes sampled "
        f"with seed {seed}, for the default rendering (fast, the benchmark's look) and the "
        f"`exact_symmetry=True` one. Dynamics and reward errors: the largest over {steps}-env-step "
        "rollouts of random actions from each scene and from its image under g with the transformed "
        "actions (hinge angles compared modulo 2π). What they measure: `envs/dmc/equivariance.py`.",
    ]
    for task in tasks:
        lines += ["", f"### {task}", "", markdown(dmc.audit(task, samples, seed, steps))]
        print(lines[-1], flush=True)
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--tasks", type=lambda s: listed(s, dmc.TASKS, "task"), default=dmc.PAPER_TASKS,
                        help="comma-separated DMC tasks (default: the paper's five)")
    parser.add_argument("--samples", type=int, default=20, help="sampled scenes per group element")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=100, help="env steps of each rollout (dynamics error)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "dmc_audit.md")
    args = parser.parse_args(argv)
    write_report(report(args.tasks, args.samples, args.seed, args.steps), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
