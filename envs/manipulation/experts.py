"""Scripted experts for the manipulation tasks: prefill policies and a check that the tasks are solvable.

They read the simulator's object poses (privileged state), never which POMDP block is fixed: that
expert finds out the way an agent must, by trying to push a block and remembering the result.

    expert = experts.make(env, seed)    # after env.reset(); one expert per episode
    action = expert()                   # an action in [−1, 1]^5

Success over 100 seeded episodes per task: ``python benchmarks/manipulation.py``.
"""
from __future__ import annotations

import math

import numpy as np

from .scene import MAX_OPENING, MOVE, TURN
from .tasks import BLOCK

SAFE_HEIGHT = 0.08  # m: fingertips above every block (4 cm) and the cabinet (6 cm)
PUSH_HEIGHT = 0.01  # m: fingertips while pushing a block
PUSH_OPENING = 0.03  # m: the fingers straddle the pushing line, two contacts on the block's back
# From the block's centre to the palm's axis before a push: half the block's diagonal, half a
# finger's depth (1 cm) and a margin.
STANDOFF = BLOCK * math.sqrt(2) + 0.01 + 0.012
PUSH_SPEED = 0.02  # m a step
HANDLE = 0.1  # m from the drawer's frame to the handle bar's centre along its axis, closed (drawer.urdf)
GRASP_HEIGHT = 0.015  # m: fingertips below the bar (2.4–3.6 cm above the table)
GRASP_OPENING = 0.03  # m: wide enough around the 1.2 cm bar, narrow enough to miss the drawer's front


def make(env, seed: int | None = None):
    """The expert for ``env``'s task (an env made by :func:`envs.manipulation.make`, wrapped or not);
    ``seed`` drives its own random choices (which block to push first)."""
    env = env.unwrapped
    expert = {
        "block_pulling": BlockPusher, "block_pulling_pomdp": BlockPusher, "drawer_opening": DrawerPuller
    }
    return expert[env.task_name](env, np.random.default_rng(seed))


def wrap_half_turn(angle: float) -> float:
    """The angle in [−π/2, π/2) equal to ``angle`` modulo π (the gripper looks the same after a half turn)."""
    return (angle + math.pi / 2) % math.pi - math.pi / 2


class Expert:
    def __init__(self, env, rng: np.random.Generator):
        self.env, self.scene = env, env.scene

    def gripper(self):
        x, y, height, yaw = self.scene.gripper_joints()[:4, 0]
        return np.array([x, y]), height, yaw

    def toward(self, xy, height, yaw, opening, speed=MOVE) -> np.ndarray:
        """The action that moves toward the target pose, at most ``speed`` metres a step in the plane."""
        here, z, current_yaw = self.gripper()
        d = np.asarray(xy) - here
        norm = np.linalg.norm(d)
        if norm > speed:
            d *= speed / norm
        return np.clip(np.array([
            2 * opening / MAX_OPENING - 1,
            d[0] / MOVE,
            d[1] / MOVE,
            (height - z) / MOVE,
            wrap_half_turn(yaw - current_yaw) / TURN,
        ]), -1, 1).astype(np.float32)


class BlockPusher(Expert):
    """Pushes block A into block B: lift, go behind A on the line from B through A, lower, push along it,
    re-aiming at A each step and starting over when A slips off the line. In the POMDP a block that
    has not moved after two push steps (4 cm, more than the gap to it) is the fixed one: the expert
    swaps A and B for good."""

    def __init__(self, env, rng):
        super().__init__(env, rng)
        self.order = list(rng.permutation(2))  # which block to try first
        self.pushing = False
        self.push_start = None  # block A's position when the current push began
        self.push_steps = 0
        self.known = False  # the POMDP's fixed block has been found

    def positions(self):
        a, b = (
            np.array(self.scene.sim.getBasePositionAndOrientation(self.env.task.blocks[i])[0][:2])
            for i in self.order
        )
        return a, b

    def __call__(self) -> np.ndarray:
        a, b = self.positions()
        if (
            self.pushing
            and not self.known
            and self.push_steps >= 2
            and np.linalg.norm(a - self.push_start) < 0.001
        ):
            self.order.reverse()
            self.known, self.pushing = True, False
            a, b = b, a
        here, z, _ = self.gripper()
        u = (b - a) / np.linalg.norm(b - a)
        normal = np.array([-u[1], u[0]])
        yaw = math.atan2(u[1], u[0])  # the jaw axis (the palm's y) across the pushing line
        behind = a - STANDOFF * u
        offset = here - a
        lateral, along = offset @ normal, offset @ u
        if self.pushing and (abs(lateral) > 0.012 or along > -BLOCK or z > PUSH_HEIGHT + 0.01):
            self.pushing = False  # A slipped off the line (or turned): start over
        if self.pushing:
            self.push_steps += 1
            return self.toward(
                here + PUSH_SPEED * u - lateral * normal, PUSH_HEIGHT, yaw, PUSH_OPENING, PUSH_SPEED
            )
        if np.linalg.norm(here - behind) > 0.006:
            # Lift before any long move so the fingers never sweep a block aside.
            if z < SAFE_HEIGHT - 0.005:
                return self.toward(here, SAFE_HEIGHT, yaw, PUSH_OPENING)
            return self.toward(behind, SAFE_HEIGHT, yaw, PUSH_OPENING)
        if z > PUSH_HEIGHT + 0.003:
            return self.toward(behind, PUSH_HEIGHT, yaw, PUSH_OPENING)
        self.pushing, self.push_start, self.push_steps = True, a, 1
        return self.toward(here + PUSH_SPEED * u, PUSH_HEIGHT, yaw, PUSH_OPENING, PUSH_SPEED)


class DrawerPuller(Expert):
    """Grasps the handle bar from above, fingers either side of it along the drawer's axis, and pulls."""

    def __init__(self, env, rng):
        super().__init__(env, rng)
        self.closed_steps = 0  # steps since the fingers began to close on the bar

    def __call__(self) -> np.ndarray:
        sim, drawer = self.scene.sim, self.env.task.drawer
        position, orientation = sim.getBasePositionAndOrientation(drawer)
        axis_yaw = sim.getEulerFromQuaternion(orientation)[2]
        u = np.array([math.cos(axis_yaw), math.sin(axis_yaw)])
        handle = np.array(position[:2]) + (HANDLE + self.env.task.opening(self.scene)) * u
        yaw = axis_yaw + math.pi / 2  # the jaw axis (the palm's y) along the drawer's axis
        here, z, current_yaw = self.gripper()
        if self.closed_steps:  # holding the bar: pull it along the axis
            self.closed_steps += 1
            if self.closed_steps <= 2:  # let the fingers close
                return self.toward(here, z, current_yaw, 0.0)
            return self.toward(here + PUSH_SPEED * u, z, current_yaw, 0.0, PUSH_SPEED)
        aligned = abs(wrap_half_turn(yaw - current_yaw)) < 0.03
        if np.linalg.norm(here - handle) > 0.003 or not aligned:
            return self.toward(handle, max(z, SAFE_HEIGHT), yaw, GRASP_OPENING)
        if z > GRASP_HEIGHT + 0.003:
            return self.toward(handle, GRASP_HEIGHT, yaw, GRASP_OPENING)
        self.closed_steps = 1
        return self.toward(here, z, current_yaw, 0.0)
