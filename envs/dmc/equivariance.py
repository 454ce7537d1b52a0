"""The symmetry audit of a DMC task: does each declared element g really act on the task?

For sampled scenes s (a seeded reset, then random actions for a random number of env steps) and every
element g of the declared group it measures

- image error: mean |render(g·s) − g·render(s)| on the 0–255 scale, for the standard (fast) and the
  exact-symmetry rendering — the declared pixel operation against the simulator's own picture;
- dynamics error: from s and g·s, ``steps`` env steps of random actions a_t and ρ(g)a_t; the largest
  |g·s_t − s'_t| over the physics state (hinge angles compared modulo 2π) and the target;
- reward error: the largest |r_t − r'_t| along the same rollouts.
"""
from __future__ import annotations

import mujoco
import numpy as np

from .env import DMCEnv

WARMUP_ENV_STEPS = 300  # a sampled scene is up to this many random steps after a reset


def sample_states(env: DMCEnv, samples: int, seed: int) -> list[dict[str, np.ndarray]]:
    rng = np.random.default_rng(seed)
    states = []
    for i in range(samples):
        env.reset(seed=seed + i)
        actions = rng.uniform(-1, 1, (int(rng.integers(WARMUP_ENV_STEPS + 1)), *env.action_space.shape))
        env.rollout(env.get_state(), actions)
        states.append(env.get_state())
    return states


def state_error(env: DMCEnv, a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> float:
    """max |a − b| over the scene state; hinge angles (qpos of hinge joints) differ modulo 2π."""
    model = env.physics.model
    diff = a["physics_state"] - b["physics_state"]
    hinges = model.jnt_qposadr[model.jnt_type == mujoco.mjtJoint.mjJNT_HINGE]
    diff[hinges] = (diff[hinges] + np.pi) % (2 * np.pi) - np.pi
    target = a.get("target_position", np.zeros(0)) - b.get("target_position", np.zeros(0))
    return float(np.abs(np.concatenate([diff, target])).max())


def image_error(env: DMCEnv, g, state: dict[str, np.ndarray]) -> float:
    symmetry = env.symmetry
    env.set_state(state)
    expected = symmetry.transform_observation(g, env.observe())["image"]
    env.set_state(symmetry.state(g, state))
    return float(np.abs(env.observe()["image"].astype(np.float64) - expected).mean())


def dynamics_error(env: DMCEnv, g, state: dict[str, np.ndarray], actions: np.ndarray) -> tuple[float, float]:
    """(largest state error, largest reward error) between the rollout from ``state`` mapped by g
    and the rollout from g·state under the transformed actions."""
    symmetry = env.symmetry
    states, rewards = env.rollout(state, actions)
    g_states, g_rewards = env.rollout(symmetry.state(g, state), symmetry.transform_action(g, actions))
    errors = [state_error(env, symmetry.state(g, s), t) for s, t in zip(states, g_states)]
    return max(errors), float(np.abs(rewards - g_rewards).max())


def audit(task: str, samples: int, seed: int, steps: int) -> list[dict[str, object]]:
    standard, exact = DMCEnv(task), DMCEnv(task, exact_symmetry=True)
    try:
        states = sample_states(standard, samples, seed)
        rng = np.random.default_rng(seed)
        actions = [rng.uniform(-1, 1, (steps, *standard.action_space.shape)) for _ in states]
        rows = []
        for g in standard.symmetry.group.elements:
            exact_errors = [image_error(exact, g, s) for s in states]
            dynamics = [dynamics_error(standard, g, s, a) for s, a in zip(states, actions)]
            rows.append({
                "element": repr(g),
                "image MAE, standard": float(np.mean([image_error(standard, g, s) for s in states])),
                "image MAE, exact": float(np.mean(exact_errors)),
                "image MAE, exact, worst frame": float(np.max(exact_errors)),
                f"dynamics max error ({steps} steps)": max(d for d, _ in dynamics),
                "reward max error": max(r for _, r in dynamics),
            })
        return rows
    finally:
        standard.close()
        exact.close()
