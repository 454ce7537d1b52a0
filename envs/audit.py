"""The symmetry audit from the command line: does each element of a task's declared group act on it?

    python -m envs.audit task=cartpole_swingup [samples=20] [seed=0] [steps=100]

Dispatches through :func:`envs.tasks` to the task family's ``audit(task, samples, seed, steps)``,
which returns one row per group element (what it measures: that family's module, e.g.
:mod:`envs.dmc.equivariance`), and prints the rows as a markdown table under a heading. A mistake in
the command line prints one line to stderr and exits with status 2.
"""
from __future__ import annotations

import importlib
import sys

from . import UserError, key_values, tasks

DEFAULTS = {"samples": 20, "seed": 0, "steps": 100}
MINIMUM = {"samples": 1, "seed": 0, "steps": 1}
KEYS = ("task", *DEFAULTS)


def parse(argv: list[str]) -> dict[str, object]:
    """``key=value`` arguments → {"task": str, "samples": int, "seed": int, "steps": int}."""
    given = key_values(argv, KEYS)
    valid = tasks()
    if given.get("task") not in valid:
        problem = f"unknown task {given['task']!r}" if "task" in given else "missing task=NAME"
        raise UserError(f"{problem}; valid tasks: {', '.join(sorted(valid))}")
    options: dict[str, object] = {"task": given["task"]}
    for key, default in DEFAULTS.items():
        text = given.get(key, str(default))
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < MINIMUM[key]:
            raise UserError(f"{key} must be an integer >= {MINIMUM[key]}, got {text!r}")
        options[key] = value
    return options


def markdown(rows: list[dict[str, object]]) -> str:
    def cell(value):
        return f"{value:.3g}" if isinstance(value, float) else str(value)

    keys = list(rows[0])
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    lines += ["| " + " | ".join(cell(row[k]) for k in keys) + " |" for row in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    try:
        options = parse(sys.argv[1:] if argv is None else argv)
        rows = importlib.import_module(tasks()[options["task"]]).audit(**options)
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"### {options['task']} (samples={options['samples']}, seed={options['seed']}, steps={options['steps']})\n")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
