"""Pixel-based control tasks, each declaring its symmetry (see :mod:`envs.symmetry`).

>>> import envs
>>> env = envs.make("cartpole_swingup")          # a gymnasium.Env             # doctest: +SKIP
>>> env.unwrapped.symmetry.group                                               # doctest: +SKIP
D_1

Each task family (:mod:`envs.dmc`, :mod:`envs.manipulation`) exposes ``TASKS`` (names, importable
without the simulator), ``ACTION_REPEAT``, ``MAX_RETURN`` (scores are returns divided by it),
``make(task, symmetry_group, **options)``,
``audit(task, samples, seed, steps)``, ``EXPERTS`` (the tasks with a scripted expert) and, where
there are any, ``expert(env, seed)``; importing a family registers its gymnasium ids
``EquiDreamer/<task>-v0`` and imports no simulator.
"""
from __future__ import annotations

from types import ModuleType

from cli import UserError
from groups import Group

from . import dmc, manipulation
from .symmetry import Symmetry

FAMILIES: tuple[ModuleType, ...] = (dmc, manipulation)


def tasks() -> dict[str, ModuleType]:
    """Every task name and the family module that provides it."""
    return {name: family for family in FAMILIES for name in family.TASKS}


def family(task: str) -> ModuleType:
    """The family module of ``task``; a UserError naming the valid tasks otherwise."""
    found = tasks().get(task)
    if found is None:
        raise UserError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(tasks()))}")
    return found


def default_action_repeat(task: str) -> int:
    """Agent steps → env steps for ``task`` when the user does not choose (DMC 2, manipulation 1)."""
    return family(task).ACTION_REPEAT


def expert_tasks() -> list[str]:
    """The tasks with a scripted expert, which :func:`expert` drives."""
    return sorted(task for family in FAMILIES for task in family.EXPERTS)


def expert(task: str, env, seed: int | None = None):
    """The scripted expert of ``env`` (a ``task`` env, just reset) for its episode: a callable giving
    the next action; ``seed`` drives the expert's own random choices."""
    if task not in expert_tasks():
        raise UserError(f"task {task!r} has no scripted expert; tasks with one: {', '.join(expert_tasks())}")
    return family(task).expert(env, seed)


def make(task: str, group: str | Group | None = None, **options):
    """Build ``task`` as a gymnasium.Env. ``group`` restricts its declared symmetry to a subgroup
    (``"C_1"`` gives the non-equivariant view); default: the task's own group."""
    return family(task).make(task, group, **options)  # a group name is parsed there


__all__ = ["make", "default_action_repeat", "family", "tasks", "expert", "expert_tasks", "Symmetry",
           "UserError", "FAMILIES"]
