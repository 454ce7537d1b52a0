"""Named schedules of the training loop (as in danijar/dreamerv3's ``embodied``), in env steps."""
from __future__ import annotations


class Every:
    """True once each time the step count reaches a new multiple of ``every`` (checked each agent
    step, which advances it by up to ``stride`` env steps)."""

    def __init__(self, every: int, stride: int):
        self.every, self.stride = every, stride

    def __call__(self, step: int) -> bool:
        return step % self.every < self.stride


class Ratio:
    """Updates per agent step at a train ratio (replayed steps per agent step): each call adds
    ``ratio / (batch · length)`` of credit and returns how many whole updates are due. ``credit`` is
    part of the run's state (the checkpoint's counters), so a resumed run keeps the same cadence."""

    def __init__(self, ratio: float, batch: int, length: int):
        self.per_step = ratio / (batch * length)

    def __call__(self, counters: dict) -> int:
        counters["update_credit"] += self.per_step
        due = int(counters["update_credit"])
        counters["update_credit"] -= due
        return due
