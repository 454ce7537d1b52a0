"""Robot manipulation from a top-down depth camera with C_4 symmetry, built on pybullet (paper §5.2).

>>> import envs.manipulation as manipulation
>>> env = manipulation.make("block_pulling")                                    # doctest: +SKIP
>>> obs, info = env.reset(seed=0)                                               # doctest: +SKIP
>>> obs["image"].shape, obs["gripper"].shape                                    # doctest: +SKIP
((1, 64, 64), (6,))

Tasks: ``block_pulling`` (pull one block until it touches the other), ``block_pulling_pomdp`` (one
of the two blocks, drawn at random, is fixed to the table and looks like the other) and
``drawer_opening``. Spaces, units and the group actions: :mod:`envs.manipulation.tasks`; the
scene (table, gripper, camera): :mod:`envs.manipulation.scene`; scripted experts:
:mod:`envs.manipulation.experts`. The gymnasium ids ``EquiDreamer/<task>-v0`` work with ``gym.make``.
Importing this module does not import pybullet.
"""
from __future__ import annotations

import gymnasium as gym

from cli import UserError

from ..options import check_options

TASKS = ("block_pulling", "block_pulling_pomdp", "drawer_opening")
OPTIONS = ("image_size", "max_steps", "action_repeat")
ACTION_REPEAT = 1  # each action is one gripper move (BulletArm)
EXPERTS = TASKS  # every task has a scripted expert (:mod:`envs.manipulation.experts`)
MAX_RETURN = 1.0  # reward 1 on success, which ends the episode: the return is the success


def make(task: str, group=None, **options):
    """Build ``task``; ``group`` (a subgroup of C_4 or its name, default C_4) restricts the declared
    symmetry; ``options``: image_size (64), max_steps (100), action_repeat (1), positive integers."""
    from groups import group_from_name

    from .tasks import SYMMETRY, ManipulationEnv

    if task not in TASKS:
        raise UserError(f"unknown manipulation task {task!r}; valid tasks: {', '.join(TASKS)}")
    check_options(task, options, OPTIONS, integers=OPTIONS)
    symmetry = SYMMETRY
    if group is not None:
        try:
            symmetry = SYMMETRY.restrict(group_from_name(group) if isinstance(group, str) else group)
        except ValueError as e:
            raise UserError(str(e)) from None
    return ManipulationEnv(task, symmetry, **options)


def audit(task: str, samples: int, seed: int, steps: int) -> list[dict[str, object]]:
    """The symmetry audit behind ``python -m envs.audit task=…``: see
    :mod:`envs.manipulation.equivariance`."""
    from .equivariance import audit as run

    return run(task, samples, seed, steps)


def expert(env, seed: int | None = None):
    """The scripted expert of ``env``'s episode, after its reset: a callable giving the next action."""
    from . import experts

    return experts.make(env, seed)


for _task in TASKS:
    gym.register(f"EquiDreamer/{_task}-v0", entry_point="envs.manipulation:make", kwargs={"task": _task})

__all__ = ["TASKS", "EXPERTS", "OPTIONS", "make", "expert", "audit"]
