"""DeepMind Control Suite tasks from pixels, each with its domain's symmetry (paper §5.1).

>>> import envs.dmc as dmc
>>> env = dmc.make("cartpole_swingup")                                          # doctest: +SKIP
>>> obs, info = env.reset(seed=0)                                               # doctest: +SKIP
>>> obs["image"].shape, env.unwrapped.symmetry.group                            # doctest: +SKIP
((3, 64, 64), D_1)

Tasks ``<domain>_<task>`` (``cup_catch`` for ball_in_cup): :mod:`envs.dmc.domains`, which also holds
the declared groups, action representations and state maps; the environment (spaces, step counts,
seeding): :mod:`envs.dmc.env`; rendering: :mod:`envs.dmc.render`; the audit behind
``python -m envs.audit task=…``: :mod:`envs.dmc.equivariance`. The gymnasium ids
``EquiDreamer/<task>-v0`` work with ``gym.make``. Importing this module does not import MuJoCo.
"""
from __future__ import annotations

import os

import gymnasium as gym

from cli import UserError
from groups import C, Group, group_from_name

from ..options import check_options
from .domains import DOMAINS, PAPER_TASKS, SPLIT, TASKS

# Headless rendering unless the user chose a backend; set here, before any submodule imports MuJoCo.
os.environ.setdefault("MUJOCO_GL", "egl")

OPTIONS = ("action_repeat", "image_size", "exact_symmetry", "render_mode")
ACTION_REPEAT = 2  # control steps per agent step, as DreamerV3 and DrQ-v2 on these tasks
EXPERTS: tuple[str, ...] = ()  # no scripted experts for the control tasks
MAX_RETURN = 1000.0  # rewards in [0, 1] for 1000 control steps: scores are return / MAX_RETURN


def make(task: str, group: Group | str | None = None, **options):
    """Build ``task``; ``group`` (a subgroup of the declared one, default that group) restricts its symmetry.

    Options: ``action_repeat`` (2), ``image_size`` (64), ``exact_symmetry`` (False: the benchmark's
    look; True: frames exactly symmetric, see :mod:`envs.dmc.render`), ``render_mode`` (None or "rgb_array").
    """
    if task not in SPLIT:
        raise UserError(f"unknown DMC task {task!r}; valid tasks: {', '.join(TASKS)}")
    check_options(task, options, OPTIONS, integers=("action_repeat", "image_size"))
    if not isinstance(options.get("exact_symmetry", False), bool):
        raise UserError(f"exact_symmetry must be True or False, got {options['exact_symmetry']!r}")
    if options.get("render_mode") not in (None, "rgb_array"):
        raise UserError(f"render_mode must be None or 'rgb_array', got {options['render_mode']!r}")
    if isinstance(group, str):
        try:
            group = group_from_name(group)
        except ValueError as e:
            raise UserError(str(e)) from None
    if group is not None:
        declared = DOMAINS[SPLIT[task][0]].group if SPLIT[task][0] in DOMAINS else C(1)
        try:
            declared.embedding(group)
        except ValueError as e:
            raise UserError(f"{group} is not a symmetry of {task} (its group is {declared}): {e}") from None
    from .env import DMCEnv

    return DMCEnv(task, group, **options)


def audit(task: str, samples: int, seed: int, steps: int) -> list[dict[str, object]]:
    """The symmetry audit behind ``python -m envs.audit task=…``: see :mod:`envs.dmc.equivariance`."""
    from .equivariance import audit as run

    return run(task, samples, seed, steps)


for _task in TASKS:
    gym.register(f"EquiDreamer/{_task}-v0", entry_point="envs.dmc:make", kwargs={"task": _task})

__all__ = ["TASKS", "PAPER_TASKS", "OPTIONS", "make", "audit"]
