"""The manipulation toolkit: a table, a position-controlled gripper, boxes, a top-down depth camera.

Everything is centred on the workspace centre, the world origin on the table top (z = 0), so the
C_4 symmetry of the tasks is a rotation about the world z axis, the camera's optical axis (paper §5.2).

- Camera: orthographic, looking straight down, image up = world +y and image right = world +x, so a
  world rotation by +90° about z is ``np.rot90`` of the image (counter-clockwise), the action of
  :func:`groups.transform_image`. It sees the square [−0.2, 0.2]² m and samples the pixel centres,
  which lie symmetrically about the axis, so the pixel grid maps onto itself under quarter turns.
  Rendering: pybullet's TinyRenderer in DIRECT mode, boxes only (cost: benchmarks/manipulation.py).
- Gripper (``assets/gripper.urdf``): two box fingers on a Cartesian gantry whose joints x, y, z, yaw
  have no geometry, so it renders as cheaply as a free-floating gripper, and its position motors
  reach their targets within each step (a free base held by a constraint sags ~1 cm).
- State (:meth:`Scene.state`): poses and velocities of the objects and the gripper's joint positions
  and velocities; :func:`rotate_state` is the group's action on it.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils.bullet_client import BulletClient

ASSETS = Path(__file__).resolve().parent / "assets"

HALF_VIEW = 0.2  # m: the camera sees [−0.2, 0.2]², the gripper's x, y stay inside it
CAMERA_HEIGHT, NEAR, FAR = 1.0, 0.6, 1.1  # m above the table top
MAX_HEIGHT = 0.3  # m: heights are clipped to [0, MAX_HEIGHT]
FINGER_HEIGHT = (0.005, 0.2)  # m: range of the fingertips' height above the table
MAX_OPENING = 0.08  # m between the fingers
TIMESTEP, SUBSTEPS = 1 / 240, 20  # one control step is 1/12 s of simulated time
MOVE, TURN = 0.03, math.pi / 8  # m and rad per control step at |action| = 1
# Motor limits: x, y, z, yaw, fingers. Equal for x and y, so the gripper's reach and force are the
# same in every direction the C_4 symmetry maps onto each other.
FORCES = (30.0, 30.0, 30.0, 2.0, 10.0, 10.0)
# m/s, rad/s. With position gain 1 a motor runs at its top speed until the target is reached: a full
# move takes ~3/4 of a control step and the gripper is at rest, on target, when the step ends.
MAX_SPEEDS = (0.5, 0.5, 0.5, 6.0, 1.0, 1.0)


def orthographic(half: float, near: float, far: float, shift: float = 0.0) -> list[float]:
    """OpenGL's orthographic projection of [−half, half]² moved by (shift, shift), column-major for
    pybullet."""
    m = np.array([
        [1 / half, 0, 0, -shift / half],
        [0, 1 / half, 0, -shift / half],
        [0, 0, -2 / (far - near), -(far + near) / (far - near)],
        [0, 0, 0, 1],
    ])
    return m.T.reshape(-1).tolist()


def z_rotation(angle: float) -> np.ndarray:
    """The quaternion (x, y, z, w) of a rotation by ``angle`` about the world z axis."""
    return np.array([0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2)])


def quaternion_product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a ⊗ b for quaternions (x, y, z, w): rotate by b, then by a."""
    (ax, ay, az, aw), (bx, by, bz, bw) = a, b
    return np.array([
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ])


@contextlib.contextmanager
def _quiet_stdout():
    """Silence file descriptor 1 (C-level prints) for the duration of the block."""
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)


class Scene:
    """One pybullet world: table, gripper, camera, and the objects a task adds."""

    def __init__(self, image_size: int = 64):
        self.image_size = image_size
        with _quiet_stdout():  # the C library prints "argv[0]=" on every connect
            self.sim = BulletClient(pybullet.DIRECT)
        self.clear()
        self._view = self.sim.computeViewMatrix([0, 0, CAMERA_HEIGHT], [0, 0, 0], [0, 1, 0])
        # TinyRenderer samples each pixel at its corner below left, not its centre: moving the window by
        # half a pixel up and right puts the samples on the pixel centres, a grid that quarter turns
        # about the axis map onto itself (tested by rotating whole scenes).
        self._projection = orthographic(HALF_VIEW, NEAR, FAR, shift=HALF_VIEW / image_size)
        # TinyRenderer finds the true eye depth but stores it as if the projection were perspective,
        # with near/far read off the matrix's entries [10] and [14]; undo that (tested on boxes of
        # known height in tests/test_envs_manipulation.py).
        a, b = -self._projection[10], -self._projection[14]
        self._near, self._far = b / (a + 1), b / (a - 1)

    # -- objects -------------------------------------------------------------------------------------
    def add_box(
        self, half_extents, position, yaw: float = 0.0, mass: float = 0.1, friction: float = 0.5
    ) -> int:
        """A box resting on the table at ``position`` (x, y); mass 0 makes it static, fixed to the table."""
        key = tuple(half_extents)
        if key not in self._shapes:
            self._shapes[key] = (
                self.sim.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half_extents),
                self.sim.createVisualShape(pybullet.GEOM_BOX, halfExtents=half_extents),
            )
        collision, visual = self._shapes[key]
        body = self.sim.createMultiBody(
            mass, collision, visual, [*position, half_extents[2]], z_rotation(yaw)
        )
        self.sim.changeDynamics(body, -1, lateralFriction=friction)
        self.objects.append(body)
        return body

    def add_urdf(self, name: str, position, yaw: float = 0.0) -> int:
        """A fixed-base articulated object from ``assets/``, standing on the table."""
        body = self.sim.loadURDF(str(ASSETS / name), [*position, 0.0], z_rotation(yaw), useFixedBase=True)
        self.objects.append(body)
        return body

    def clear(self) -> None:
        """A fresh world holding only the table and the gripper. Starting over (rather than removing the
        last episode's objects) keeps Bullet's contact caches from carrying history, so a restored
        state replays exactly."""
        self.sim.resetSimulation()
        self.sim.setGravity(0, 0, -9.81)
        self.sim.setTimeStep(TIMESTEP)
        self.sim.setPhysicsEngineParameter(deterministicOverlappingPairs=1)
        table = self.sim.createCollisionShape(pybullet.GEOM_BOX, halfExtents=[0.5, 0.5, 0.02])
        table_look = self.sim.createVisualShape(pybullet.GEOM_BOX, halfExtents=[0.5, 0.5, 0.02])
        self.table = self.sim.createMultiBody(0, table, table_look, [0, 0, -0.02])
        self.gripper = self.sim.loadURDF(str(ASSETS / "gripper.urdf"), useFixedBase=True)
        self.joints = list(range(self.sim.getNumJoints(self.gripper)))  # x, y, z, yaw, left, right
        for link in (3, 4, 5):
            self.sim.changeDynamics(self.gripper, link, lateralFriction=1.0)
        self.objects: list[int] = []  # bodies the task added, in a fixed order (the state's order)
        self._shapes: dict[tuple, tuple[int, int]] = {}

    # -- gripper -------------------------------------------------------------------------------------
    def gripper_joints(self) -> np.ndarray:
        """(6, 2): position and velocity of the joints x, y, z (fingertip height), yaw, left, right finger."""
        return np.array([s[:2] for s in self.sim.getJointStates(self.gripper, self.joints)])

    def place_gripper(self, x: float, y: float, height: float, yaw: float, opening: float) -> None:
        q = (x, y, height, yaw, opening / 2, opening / 2)
        for joint, value in zip(self.joints, q):
            self.sim.resetJointState(self.gripper, joint, value, 0.0)
        self.command(q)

    def command(self, targets) -> None:
        """Position targets for the six gripper joints, reached at bounded speed and force."""
        for joint, target, force, speed in zip(self.joints, targets, FORCES, MAX_SPEEDS):
            self.sim.setJointMotorControl2(
                self.gripper,
                joint,
                pybullet.POSITION_CONTROL,
                targetPosition=target,
                force=force,
                maxVelocity=speed,
                positionGain=1.0,
            )

    def move(self, opening: float, dx: float, dy: float, dz: float, dyaw: float) -> None:
        """One control step: targets relative to where the gripper is (no wind-up when blocked), clipped
        to the workspace — a square centred on the axis, so the clipping commutes with quarter turns."""
        x, y, z, yaw = self.gripper_joints()[:4, 0]
        self.command((
            float(np.clip(x + dx, -HALF_VIEW, HALF_VIEW)),
            float(np.clip(y + dy, -HALF_VIEW, HALF_VIEW)),
            float(np.clip(z + dz, *FINGER_HEIGHT)),
            yaw + dyaw,
            opening / 2,
            opening / 2,
        ))
        for _ in range(SUBSTEPS):
            self.sim.stepSimulation()

    # -- observation ---------------------------------------------------------------------------------
    def height_map(self) -> np.ndarray:
        """(1, H, W) float32: height above the table top in metres, clipped to [0, MAX_HEIGHT]
        (the top-down depth image as camera height − depth)."""
        n = self.image_size
        depth = np.asarray(
            self.sim.getCameraImage(
                n, n, self._view, self._projection, renderer=pybullet.ER_TINY_RENDERER,
                flags=pybullet.ER_NO_SEGMENTATION_MASK,
            )[3],
            dtype=np.float64,
        ).reshape(1, n, n)
        distance = self._far * self._near / (self._far - (self._far - self._near) * depth)
        return np.clip(CAMERA_HEIGHT - distance, 0.0, MAX_HEIGHT).astype(np.float32)

    # -- state ---------------------------------------------------------------------------------------
    def state(self) -> dict[str, np.ndarray]:
        """objects: (n, 13) position, quaternion, linear and angular velocity of each object;
        object_joints: (m, 2) the objects' joint positions and velocities; gripper: (6, 2)."""
        poses, joints = [], []
        for body in self.objects:
            position, orientation = self.sim.getBasePositionAndOrientation(body)
            linear, angular = self.sim.getBaseVelocity(body)
            poses.append([*position, *orientation, *linear, *angular])
            joints += [self.sim.getJointState(body, j)[:2] for j in range(self.sim.getNumJoints(body))]
        return {
            "objects": np.array(poses, dtype=np.float64).reshape(-1, 13),
            "object_joints": np.array(joints, dtype=np.float64).reshape(-1, 2),
            "gripper": self.gripper_joints(),
        }

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        """Restore a :meth:`state` of the same objects; the motors hold the restored gripper pose."""
        joints = iter(state["object_joints"])
        for body, pose in zip(self.objects, state["objects"], strict=True):
            self.sim.resetBasePositionAndOrientation(body, pose[:3], pose[3:7])
            self.sim.resetBaseVelocity(body, pose[7:10], pose[10:13])
            for joint in range(self.sim.getNumJoints(body)):
                self.sim.resetJointState(body, joint, *next(joints))
        for joint, (q, qd) in zip(self.joints, state["gripper"]):
            self.sim.resetJointState(self.gripper, joint, q, qd)
        self.command(state["gripper"][:, 0])

    def close(self) -> None:
        if self.sim.isConnected():
            self.sim.disconnect()


def rotate_state(g, state: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The scene rotated by g's angle about the workspace centre: object poses and velocities, the
    gripper's x, y (and their velocities) and its yaw. Joint coordinates of objects are unchanged."""
    R = g.group.standard(g)  # exact signed permutation for quarter turns
    objects = state["objects"].copy()
    for sl in (slice(0, 2), slice(7, 9), slice(10, 12)):  # positions, linear and angular velocities
        objects[:, sl] = objects[:, sl] @ R.T
    turn = z_rotation(g.angle)
    objects[:, 3:7] = np.reshape([quaternion_product(turn, q) for q in objects[:, 3:7]], (-1, 4))
    gripper = state["gripper"].copy()
    gripper[:2] = R @ gripper[:2]  # rows x, y: positions and velocities
    gripper[3, 0] += g.angle
    return {"objects": objects, "object_joints": state["object_joints"].copy(), "gripper": gripper}
