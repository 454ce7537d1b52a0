"""Pixel-based control tasks, each declaring its symmetry (see :mod:`envs.symmetry`).

>>> import envs
>>> env = envs.make("cartpole_swingup")          # a gymnasium.Env             # doctest: +SKIP
>>> env.unwrapped.symmetry.group                                               # doctest: +SKIP
D_1

Families register their tasks here; each family module exposes ``TASKS`` (names, importable without
the simulator) and ``make(task, symmetry_group, **options)``.
"""
from __future__ import annotations

import importlib

from groups import Group

from .symmetry import Symmetry

FAMILIES = ("envs.dmc", "envs.manipulation")
for _family in FAMILIES:  # registers the gymnasium ids EquiDreamer/<task>-v0 (no simulator is imported)
    importlib.import_module(_family)


class UserError(ValueError):
    """A mistake in what the user asked for (unknown task, bad option): command lines print it in one line."""


def key_values(argv: list[str], keys: tuple[str, ...]) -> dict[str, str]:
    """``key=value`` command-line arguments → a dict; anything else is a UserError naming ``keys``."""
    given: dict[str, str] = {}
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep:
            raise UserError(f"arguments are key=value, got {arg!r}; keys: {', '.join(keys)}")
        if key not in keys:
            raise UserError(f"unknown key {key!r}; valid keys: {', '.join(keys)}")
        if key in given:
            raise UserError(f"{key} given twice")
        given[key] = value
    return given


def tasks() -> dict[str, str]:
    """Every task name and the family module that provides it."""
    out = {}
    for family in FAMILIES:
        for name in importlib.import_module(family).TASKS:
            out[name] = family
    return out


def default_action_repeat(task: str) -> int:
    """Agent steps → env steps for ``task`` when the user does not choose (DMC 2, manipulation 1)."""
    family = tasks().get(task)
    if family is None:
        raise UserError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(tasks()))}")
    return importlib.import_module(family).ACTION_REPEAT


def make(task: str, group: str | Group | None = None, **options):
    """Build ``task`` as a gymnasium.Env. ``group`` restricts its declared symmetry to a subgroup
    (``"C_1"`` gives the non-equivariant view); default: the task's own group."""
    family = tasks().get(task)
    if family is None:
        raise UserError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(tasks()))}")
    return importlib.import_module(family).make(task, group, **options)  # a group name is parsed there


__all__ = ["make", "default_action_repeat", "key_values", "tasks", "Symmetry", "UserError", "FAMILIES"]
