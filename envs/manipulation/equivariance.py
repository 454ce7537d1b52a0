"""The symmetry audit of the manipulation tasks (``python -m envs.audit task=block_pulling``).

For each sample: reset with seed + i, run the scripted expert a random number of steps (so blocks
touch, drawers are half open), take the physics state s. Then for every g ∈ C_4 build the rotated
scene g·s (:func:`envs.manipulation.scene.rotate_state`: object poses and the gripper pose rotated
about the workspace centre) and compare

- its observation with g acting on the observation of s (the depth image's ``np.rot90``), and
- a rollout of ``steps`` steps from g·s under the rotated actions g·a_t with the rollout from s under
  a_t (the expert's actions with noise): object and gripper positions, images, rewards.

Position errors are the largest absolute difference over object positions, object joints and
gripper joints after one step and after ``steps`` steps (median and max over samples); pixel
mismatches are the mean fraction of pixels whose heights differ by more than 1 mm. Row e compares
two rollouts from s itself: restoring a state is deterministic. Quarter turns are not exact in the
dynamics: Bullet's friction directions and contact order depend on world axes, and contact
rollouts amplify the difference (the table from the command above shows how far).
"""
from __future__ import annotations

import numpy as np

from cli import UserError
from . import experts, make


def positions(state) -> np.ndarray:
    """Object positions (x, y, z), object joint positions and gripper joint positions, one vector
    (m, rad)."""
    return np.concatenate(
        [state["objects"][:, :3].ravel(), state["object_joints"][:, 0], state["gripper"][:, 0]]
    )


def rollout(env, seed: int, state, actions):
    """Observations, rewards and states from ``state`` under ``actions`` (env reset with ``seed`` first,
    so it holds the same objects)."""
    env.reset(seed=seed)
    env.set_state(state)
    observations, rewards, states = [env.observation()], [], []
    for action in actions:
        obs, reward, *_ = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        states.append(env.get_state())
    return observations, rewards, states


def audit(task: str, samples: int, seed: int, steps: int) -> list[dict[str, object]]:
    if samples < 1 or steps < 1:
        raise UserError(f"samples and steps must be at least 1, got samples={samples}, steps={steps}")
    source, env = make(task), make(task)
    symmetry = env.symmetry
    rng = np.random.default_rng(seed)
    keys = (
        "image_t0", "image_t0_max", "gripper_t0_max", "image_end", "position_t1", "position_end", "rewards"
    )
    rows = {g: {k: [] for k in keys} for g in symmetry.group.elements}
    for i in range(samples):
        source.reset(seed=seed + i)
        expert = experts.make(source, seed + i)
        for _ in range(rng.integers(0, 12)):
            if source.step(expert())[2]:
                break
        s = source.get_state()
        actions = []
        for _ in range(steps):  # the expert's actions from where it is, with noise (it stays in contact)
            actions.append(np.clip(expert() + rng.normal(0, 0.3, 5), -1, 1).astype(np.float32))
            source.step(actions[-1])
        reference = rollout(env, seed + i, s, actions)
        for g, row in rows.items():
            observations, rewards, states = rollout(
                env, seed + i, symmetry.state(g, s), [symmetry.transform_action(g, a) for a in actions]
            )
            start = symmetry.transform_observation(g, reference[0][0])
            end = symmetry.transform_observation(g, reference[0][-1])
            image_error = np.abs(observations[0]["image"] - start["image"])
            row["image_t0"].append(np.mean(image_error > 1e-3))
            row["image_t0_max"].append(image_error.max())
            row["gripper_t0_max"].append(np.abs(observations[0]["gripper"] - start["gripper"]).max())
            row["image_end"].append(np.mean(np.abs(observations[-1]["image"] - end["image"]) > 1e-3))
            for key, t in (("position_t1", 0), ("position_end", -1)):
                rotated = symmetry.state(g, reference[2][t])
                row[key].append(np.abs(positions(states[t]) - positions(rotated)).max())
            row["rewards"].append(float(rewards == reference[1]))
    source.close(), env.close()
    return [
        {
            "element": repr(g),
            "image t0: pixels off by > 1 mm": float(np.mean(row["image_t0"])),
            "image t0: max error (m)": float(np.max(row["image_t0_max"])),
            "gripper t0: max error": float(np.max(row["gripper_t0_max"])),
            "positions t1: max error (m, rad)": float(np.max(row["position_t1"])),
            f"positions t{steps}: median error": float(np.median(row["position_end"])),
            f"positions t{steps}: max error": float(np.max(row["position_end"])),
            f"image t{steps}: pixels off by > 1 mm": float(np.mean(row["image_end"])),
            "rewards equal (fraction of samples)": float(np.mean(row["rewards"])),
        }
        for g, row in rows.items()
    ]
