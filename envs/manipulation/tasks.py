"""The three manipulation tasks (BulletArm-style, paper §5.2) as gymnasium environments with C_4 symmetry.

Observation, a dict (a ``gymnasium.spaces.Dict``):

- ``image``: (1, 64, 64) float32, the top-down depth image as a height map — metres above the table
  top (camera height − depth), clipped to [0, 0.3]. Image up is world +y, right is world +x. C_4 acts
  by ``np.rot90`` (``groups.transform_image``); the channel is trivial.
- ``gripper``: float32 [opening, height, x, y, cos 2θ, sin 2θ] — finger opening (m), fingertip height
  above the table (m), planar position relative to the workspace centre (m), and the yaw θ as
  (cos 2θ, sin 2θ): the gripper looks the same after a half turn, and a quarter turn of the scene
  (θ → θ + π/2) negates both. Representation: trivial + trivial + standard + irrep(2) + irrep(2),
  irrep(2) being C_4's sign representation r → −1.

Action (p, dx, dy, dz, dθ) ∈ [−1, 1]^5: finger opening target (−1 closed … 1 fully open, 0.08 m), and
moves relative to the gripper's current pose of up to 3 cm in x, y, z and π/8 in yaw per step; the
targets stay in the square |x|, |y| ≤ 0.2 m and fingertip heights 0.005–0.2 m.
Representation trivial + standard + trivial + trivial (a rotation of the scene rotates (dx, dy) and keeps
angle changes). One step is one control step of 1/12 s (action repeat 1 by default); episodes last at
most 100 steps; the reward is 1 on success, which ends the episode (``terminated``).
"""
from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pybullet

from groups import C

from ..symmetry import Symmetry
from . import ACTION_REPEAT
from .scene import FINGER_HEIGHT, HALF_VIEW, MAX_HEIGHT, MAX_OPENING, MOVE, TURN, Scene, rotate_state

BLOCK = 0.02  # half the side of the blocks, m
TOUCH = 0.002  # m: blocks closer than this touch
DRAWER_OPEN = 0.05  # m the drawer must be pulled out
START_HEIGHT = 0.15  # m: fingertips' height at the start, above every object

G = C(4)
SYMMETRY = Symmetry(
    G,
    action=G.trivial + G.standard + G.trivial + G.trivial,
    observation={"image": G.trivial, "gripper": G.trivial + G.trivial + G.standard + G.irrep(2) + G.irrep(2)},
    state=rotate_state,
)


class BlockPulling:
    """Two blocks at random poses; success when one is pulled (or pushed) until they touch."""

    fixed_block = False

    def spawn(self, scene: Scene, rng: np.random.Generator) -> None:
        # Uniform in a square centred on the axis with a minimum distance: a C_4-invariant distribution.
        while True:
            a, b = rng.uniform(-0.12, 0.12, size=(2, 2))
            if np.linalg.norm(a - b) > 0.1:
                break
        fixed = rng.integers(2) if self.fixed_block else -1
        self.blocks = [
            scene.add_box([BLOCK] * 3, xy, rng.uniform(0, math.pi / 2), mass=0.0 if i == fixed else 0.1)
            for i, xy in enumerate((a, b))
        ]
        self.fixed = fixed

    def success(self, scene: Scene) -> bool:
        return bool(scene.sim.getClosestPoints(*self.blocks, TOUCH))


class BlockPullingPOMDP(BlockPulling):
    """As :class:`BlockPulling`, but one block, drawn at random, is fixed to the table (a static body).
    The two look the same: only trying to move one tells them apart, and the agent must remember."""

    fixed_block = True


class DrawerOpening:
    """A drawer (``assets/drawer.urdf``) at a random pose; success when pulled out by 5 cm."""

    def spawn(self, scene: Scene, rng: np.random.Generator) -> None:
        self.drawer = scene.add_urdf(
            "drawer.urdf", rng.uniform(-0.04, 0.04, size=2), rng.uniform(0, 2 * math.pi)
        )
        # Sliding friction of the drawer: a velocity motor holding zero speed with a bounded force.
        scene.sim.setJointMotorControl2(
            self.drawer, 0, pybullet.VELOCITY_CONTROL, targetVelocity=0, force=1.0
        )

    def opening(self, scene: Scene) -> float:
        return scene.sim.getJointState(self.drawer, 0)[0]

    def success(self, scene: Scene) -> bool:
        return self.opening(scene) >= DRAWER_OPEN


TASK_CLASSES = {
    "block_pulling": BlockPulling, "block_pulling_pomdp": BlockPullingPOMDP, "drawer_opening": DrawerOpening
}


class ManipulationEnv(gym.Env):
    """A task on a :class:`~envs.manipulation.scene.Scene`; see the module docstring for the spaces."""

    metadata = {"render_modes": []}

    def __init__(self, task: str, symmetry: Symmetry = SYMMETRY, image_size: int = 64, max_steps: int = 100,
                 action_repeat: int = ACTION_REPEAT):
        self.task_name, self.task = task, TASK_CLASSES[task]()
        self.symmetry = symmetry
        self.max_steps, self.action_repeat = max_steps, action_repeat
        self.scene = Scene(image_size)
        n = image_size
        self.observation_space = gym.spaces.Dict({
            "image": gym.spaces.Box(0.0, MAX_HEIGHT, (1, n, n), np.float32),
            "gripper": gym.spaces.Box(
                np.array([0, 0, -HALF_VIEW, -HALF_VIEW, -1, -1], np.float32),
                np.array([MAX_OPENING, FINGER_HEIGHT[1], HALF_VIEW, HALF_VIEW, 1, 1], np.float32),
            ),
        })
        self.action_space = gym.spaces.Box(-1.0, 1.0, (5,), np.float32)
        self.steps = 0

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.scene.clear()
        self.task.spawn(self.scene, self.np_random)
        # Uniform yaw over the half turn that tells gripper poses apart: C_4-invariant like the objects.
        self.scene.place_gripper(0.0, 0.0, START_HEIGHT, self.np_random.uniform(0, math.pi), MAX_OPENING)
        self.steps = 0
        return self.observation(), {"success": False}

    def step(self, action):
        p, dx, dy, dz, dyaw = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        for _ in range(self.action_repeat):
            self.scene.move((p + 1) / 2 * MAX_OPENING, dx * MOVE, dy * MOVE, dz * MOVE, dyaw * TURN)
            success = self.task.success(self.scene)
            if success:
                break
        self.steps += 1
        return self.observation(), float(success), success, self.steps >= self.max_steps, {"success": success}

    def observation(self) -> dict[str, np.ndarray]:
        x, y, height, yaw, left, right = self.scene.gripper_joints()[:, 0]
        space = self.observation_space["gripper"]
        gripper = np.array([left + right, height, x, y, math.cos(2 * yaw), math.sin(2 * yaw)], np.float32)
        # The joints overshoot their limits by fractions of a millimetre under contact.
        return {"image": self.scene.height_map(), "gripper": np.clip(gripper, space.low, space.high)}

    def get_state(self) -> dict[str, np.ndarray]:
        """The physics state (objects and gripper), for the symmetry audit."""
        return self.scene.state()

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a state of the objects made by the last reset (e.g. one rotated by the symmetry)."""
        self.scene.set_state(state)

    def close(self):
        self.scene.close()
