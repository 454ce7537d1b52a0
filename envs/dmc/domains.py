"""The DMC tasks and the symmetry each domain declares (paper §5.1).

Symmetries belong to a *domain* (its bodies, joints, camera), so every task of the domain shares
them: cartpole_two_poles is mirror-symmetric like cartpole_swingup. A domain not listed in
``DOMAINS`` gets the trivial group C_1. No simulator is imported here.

Every camera 0 of these domains sits on the mirror plane, so the world mirror x → −x is the image's
left-right flip, the element f of ``groups`` (``img[..., ::-1]``). Reacher's camera 0 looks straight
down with image up = world +y: its D_2 = {e, r, f, r f} acts as r = rotation by π, f: x → −x,
r f: y → −y (``img[..., ::-1, :]``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groups import C, D, Group, GroupElement, Representation

# dm_control.suite.BENCHMARKING, plus the other tasks of the symmetric domains (cartpole's multi-pole tasks).
SUITE = {
    "acrobot": ("swingup", "swingup_sparse"),
    "ball_in_cup": ("catch",),
    "cartpole": ("balance", "balance_sparse", "swingup", "swingup_sparse", "two_poles", "three_poles"),
    "cheetah": ("run",),
    "finger": ("spin", "turn_easy", "turn_hard"),
    "fish": ("upright", "swim"),
    "hopper": ("stand", "hop"),
    "humanoid": ("stand", "walk", "run"),
    "manipulator": ("bring_ball",),
    "pendulum": ("swingup",),
    "point_mass": ("easy",),
    "reacher": ("easy", "hard"),
    "swimmer": ("swimmer6", "swimmer15"),
    "walker": ("stand", "walk", "run"),
}
ALIASES = {"ball_in_cup": "cup"}  # the name DreamerV3 and DrQ-v2 use: cup_catch
SPLIT = {f"{ALIASES.get(d, d)}_{t}": (d, t) for d, tasks in SUITE.items() for t in tasks}
TASKS = tuple(SPLIT)
PAPER_TASKS = ("cartpole_swingup", "acrobot_swingup", "cup_catch", "reacher_easy", "reacher_hard")

# Every suite task runs 1000 control steps (its time limit / control timestep); ``info["env_steps"]``
# counts these, the agent sees one step per ``action_repeat`` of them.
EPISODE_ENV_STEPS = 1000


@dataclass(frozen=True)
class StateMap:
    """One group element on the scene: qpos → sign·qpos + offset, qvel → sign·qvel (elementwise),
    target (x, y) → target_sign·(x, y). The physics state of these domains is [qpos, qvel]
    (nq = nv, no actuator activations)."""

    sign: float | tuple[float, ...] = 1.0
    offset: float | tuple[float, ...] = 0.0
    target_sign: tuple[float, float] = (1.0, 1.0)

    def __call__(self, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        physics = state["physics_state"]
        n = physics.size // 2
        sign = np.broadcast_to(np.asarray(self.sign, np.float64), (n,))
        out = {"physics_state": np.concatenate([sign * physics[:n] + self.offset, sign * physics[n:]])}
        if "target_position" in state:
            out["target_position"] = np.asarray(self.target_sign) * state["target_position"]
        return out


@dataclass(frozen=True)
class Domain:
    """What a domain declares: the group, the action representation and each element's state map
    (keyed by (rotation, reflection); the identity is implicit)."""

    group: Group
    action: Representation
    maps: dict[tuple[int, int], StateMap] = field(default_factory=dict)
    target_geom: str | None = None  # a geom whose (x, y) is scene state outside qpos (reacher's target)

    def state(self, g: GroupElement, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        mapping = self.maps.get((g.rotation, g.reflection))
        return {k: v.copy() for k, v in state.items()} if mapping is None else mapping(state)


_MIRROR = StateMap(sign=-1.0)
DOMAINS = {
    "cartpole": Domain(D(1), D(1).irrep(1, 0), {(0, 1): _MIRROR}),
    "acrobot": Domain(D(1), D(1).irrep(1, 0), {(0, 1): _MIRROR}),
    # qpos = [cup_x, cup_z, ball_x, ball_z]; the action [x, z] moves the cup: f → diag(−1, 1)
    "ball_in_cup": Domain(D(1), D(1).standard, {(0, 1): StateMap(sign=(-1.0, 1.0, -1.0, 1.0))}),
    # qpos = [shoulder, wrist]; the shoulder angle is measured from world +x, the wrist relative to the arm.
    "reacher": Domain(
        D(2),
        D(2).irrep(1, 0) * 2,  # torques flip under both mirrors, stay under the half turn
        {
            (1, 0): StateMap(sign=1.0, offset=(math.pi, 0.0), target_sign=(-1.0, -1.0)),  # r: rotation by π
            (0, 1): StateMap(sign=-1.0, offset=(math.pi, 0.0), target_sign=(-1.0, 1.0)),  # f: x → −x
            (1, 1): StateMap(sign=-1.0, target_sign=(1.0, -1.0)),  # r f: y → −y
        },
        target_geom="target",
    ),
}


def get_scene(physics, target_geom: str | None) -> dict[str, np.ndarray]:
    """The scene state the maps act on: ``physics_state`` (+ ``target_position``, the target geom's x, y)."""
    state = {"physics_state": physics.get_state()}
    if target_geom is not None:
        state["target_position"] = physics.model.geom(target_geom).pos[:2].copy()
    return state


def set_scene(physics, target_geom: str | None, state: dict[str, np.ndarray]) -> None:
    """Put the scene in ``state``; what follows depends on nothing else (the constraint solver's warm
    start, not part of the physics state, is cleared as at a reset)."""
    physics.set_state(np.asarray(state["physics_state"], np.float64))
    physics.data.qacc_warmstart[:] = 0
    if target_geom is not None:
        physics.model.geom(target_geom).pos[:2] = state["target_position"]
    physics.forward()


def domain(name: str, action_dim: int) -> Domain:
    """The declared symmetry of ``name``; C_1 (the trivial group) where none is declared."""
    return DOMAINS.get(name) or Domain(C(1), C(1).trivial * action_dim)
