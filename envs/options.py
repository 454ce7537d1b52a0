"""The checks every task family's ``make`` runs on its ``**options``, so that a wrong one is one
clear line naming the valid choices."""
from __future__ import annotations

from cli import UserError


def check_options(task: str, options: dict, valid: tuple[str, ...], integers: tuple[str, ...]) -> None:
    """A UserError unless every key of ``options`` is in ``valid`` and those in ``integers`` are
    integers ≥ 1."""
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise UserError(f"unknown option(s) {', '.join(unknown)} for {task}; "
                        f"valid options: {', '.join(valid)}")
    for name in integers:
        value = options.get(name, 1)
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise UserError(f"{name} must be an integer >= 1, got {value!r}")
