"""A DeepMind Control task from pixels as a ``gymnasium.Env`` (paper §5.1).

- Observation: ``{"image": uint8 (3, S, S)}``, channels-first RGB from camera 0, row 0 at the top,
  S = ``image_size`` (64). Space: ``gymnasium.spaces.Dict``.
- Action: float32 in [−1, 1]^d (the suite's own bounds), held for ``action_repeat`` (2) control steps.
- Steps: one ``step()`` is one *agent* step = ``action_repeat`` *env* steps (control steps of the
  suite, the unit of the DMC benchmarks' "100k steps"). ``info["env_steps"]`` and
  ``info["agent_steps"]`` count both since the reset; an episode is 1000 env steps, i.e. 500 agent
  steps at repeat 2, and ends ``truncated`` (the suite's tasks never terminate).
- Reward: the sum over the repeated env steps.
- ``info["physics_state"]``: ``physics.get_state()`` ([qpos, qvel, act]) after the step, and for
  reacher ``info["target_position"]`` (x, y of the target, which is not in qpos).
- Seeding: ``reset(seed=s)`` reseeds the task's initial-state sampler; same seed and actions → same
  frames and rewards.

Only what the agent sees is computed: one frame per agent step (none inside the repeat) and no
dm_control observation dict. Frames come from ``env.render()`` / the observation; do not call
dm_control's ``physics.render`` in the same thread (see :func:`envs.dmc.render.standard_frames`).
"""
from __future__ import annotations

import gymnasium as gym
import numpy as np
from dm_control import suite

from ..symmetry import Symmetry
from . import ACTION_REPEAT
from .domains import EPISODE_ENV_STEPS, SPLIT, domain, get_scene, set_scene
from .render import PixelRenderer

SLIDE, HINGE = 2, 3  # MuJoCo's joint types (mjtJoint)


class DMCEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, task: str, group=None, action_repeat: int = ACTION_REPEAT, image_size: int = 64,
                 exact_symmetry: bool = False, render_mode: str | None = None):
        domain_name, task_name = SPLIT[task]
        self.task_name = task
        self.action_repeat = action_repeat
        self.render_mode = render_mode
        dm_env = suite.load(domain_name, task_name)
        self.physics, self._task = dm_env.physics, dm_env.task
        self._sub_steps = round(dm_env.control_timestep() / self.physics.timestep())
        self.metadata = {**self.metadata, "render_fps": 1 / (dm_env.control_timestep() * action_repeat)}

        spec = dm_env.action_spec()
        if not (np.all(spec.minimum == -1) and np.all(spec.maximum == 1)):
            raise NotImplementedError(
                f"{task}: actions bounded by {spec.minimum}..{spec.maximum}, not [-1, 1]"
            )
        self._domain = domain(domain_name, spec.shape[0])
        G = self._domain.group
        symmetry = Symmetry(G, self._domain.action, {"image": G.trivial * 3}, state=self._domain.state)
        self.symmetry = symmetry if group is None else symmetry.restrict(group)

        self.action_space = gym.spaces.Box(-1.0, 1.0, spec.shape, np.float32)
        self.observation_space = gym.spaces.Dict(
            {"image": gym.spaces.Box(0, 255, (3, image_size, image_size), np.uint8)}
        )
        self.exact_symmetry = exact_symmetry  # whether the frames are rendered exactly symmetric
        self._render = PixelRenderer(self.physics, image_size, exact_symmetry)
        self.env_steps = self.agent_steps = 0

    # -- gymnasium API -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options=None):
        super().reset(seed=seed)
        if seed is not None:
            self._task.random.seed(seed)
        with self.physics.reset_context():
            self._task.initialize_episode(self.physics)
        self.env_steps = self.agent_steps = 0
        return self.observe(), self._info()

    def step(self, action):
        action = np.asarray(action, np.float64)
        reward, discount = 0.0, None
        for _ in range(self.action_repeat):
            reward += self._advance(action)
            self.env_steps += 1
            discount = self._task.get_termination(self.physics)
            if discount is not None or self.env_steps >= EPISODE_ENV_STEPS:
                break
        self.agent_steps += 1
        terminated = bool(discount == 0.0)
        truncated = not terminated and (discount is not None or self.env_steps >= EPISODE_ENV_STEPS)
        return self.observe(), reward, terminated, truncated, self._info()

    def render(self):
        """The current camera-0 frame, (S, S, 3) uint8 (channels last, as gymnasium expects)."""
        return self._render()

    def close(self):
        self._render.close()

    # -- the scene, for the symmetry audit and tests ---------------------------------------------------
    def observe(self) -> dict[str, np.ndarray]:
        """The observation of the current scene: renders one frame."""
        return {"image": np.ascontiguousarray(self._render().transpose(2, 0, 1))}

    def get_state(self) -> dict[str, np.ndarray]:
        """The scene state that ``symmetry.state`` maps: ``physics_state`` (+ ``target_position``)."""
        return get_scene(self.physics, self._domain.target_geom)

    def set_state(self, state: dict[str, np.ndarray]) -> None:
        set_scene(self.physics, self._domain.target_geom, state)

    def sample_state(self, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """A scene drawn across the state space, at rest: a reset (which draws any target), then every
        hinge and slide joint uniform over its range — a full turn for an unlimited hinge; unlimited
        slides and free joints keep the reset's value. Sets it and returns it."""
        with self.physics.reset_context():
            self._task.initialize_episode(self.physics)
        model, qpos = self.physics.model, self.physics.data.qpos
        for j in range(model.njnt):
            kind, address = int(model.jnt_type[j]), int(model.jnt_qposadr[j])
            if model.jnt_limited[j] and kind in (HINGE, SLIDE):
                qpos[address] = rng.uniform(*model.jnt_range[j])
            elif kind == HINGE:
                qpos[address] = rng.uniform(-np.pi, np.pi)
        self.physics.data.qvel[:] = 0
        self.physics.forward()
        return self.get_state()

    def _joints(self, states: list[np.ndarray]):
        """Per hinge and slide joint of an episode's ``info["physics_state"]``s: its index, name,
        whether a hinge, and its positions and velocities over the steps."""
        model = self.physics.model
        states = np.asarray(states, np.float64)
        qpos, qvel = states[:, :model.nq], states[:, model.nq:model.nq + model.nv]
        for j in range(model.njnt):
            kind = int(model.jnt_type[j])
            if kind in (HINGE, SLIDE):
                yield (j, model.joint(j).name or f"joint{j}", kind == HINGE,
                       qpos[:, model.jnt_qposadr[j]], qvel[:, model.jnt_dofadr[j]])

    def motion(self, states: list[np.ndarray], limit_margin: float = 0.02) -> dict[str, dict]:
        """How the joints moved over one episode's ``info["physics_state"]``s, per hinge and slide
        joint: its position range, the share of steps at a limit (within ``limit_margin`` of the range
        from it, or past it: MuJoCo's limits are soft), its mean |velocity| and, for a hinge, its net
        and total turns. What a return alone cannot say, e.g. a cartpole policy that spins the pole
        with the cart pushed against an end of the rail."""
        model = self.physics.model
        joints = {}
        for j, name, hinge, q, v in self._joints(states):
            stats = {"type": "hinge" if hinge else "slide", "min": float(q.min()),
                     "max": float(q.max()), "mean_abs_velocity": float(np.abs(v).mean())}
            if model.jnt_limited[j]:
                low, high = model.jnt_range[j]
                margin = limit_margin * (high - low)
                stats["at_limit"] = float(((q <= low + margin) | (q >= high - margin)).mean())
            if hinge:  # MuJoCo does not wrap hinge angles, so turns are differences of qpos
                stats["turns"] = float((q[-1] - q[0]) / (2 * np.pi))
                stats["turns_total"] = float(np.abs(np.diff(q)).sum() / (2 * np.pi))
            joints[name] = stats
        return joints

    def scene_variables(self, scenes: list[dict]) -> dict[str, np.ndarray]:
        """An episode's scene states (``get_state()``'s, or the steps' infos) as smooth physical
        variables, per hinge (cos and sin of its angle, its angular velocity) and slide (position,
        velocity), and the target's x and y where the task has one (reacher): what a probe of the
        agent's state regresses on, where a raw hinge angle would jump at every turn."""
        variables = {}
        for _, name, hinge, q, v in self._joints([scene["physics_state"] for scene in scenes]):
            if hinge:
                variables[f"{name} cos"], variables[f"{name} sin"] = np.cos(q), np.sin(q)
            else:
                variables[f"{name} position"] = q
            variables[f"{name} velocity"] = v
        if "target_position" in scenes[0]:
            target = np.array([scene["target_position"] for scene in scenes], np.float64)
            variables["target x"], variables["target y"] = target[:, 0], target[:, 1]
        return variables

    def rollout(self, state: dict[str, np.ndarray], actions: np.ndarray) -> tuple[list[dict], np.ndarray]:
        """From ``state``, one action per *env* step (no repeat, no rendering): the states after each
        step and the rewards. Leaves the scene at the last state; the step counters are untouched."""
        self.set_state(state)
        states, rewards = [], []
        for action in np.asarray(actions, np.float64):
            rewards.append(self._advance(action))
            states.append(self.get_state())
        return states, np.array(rewards)

    def _advance(self, action: np.ndarray) -> float:
        # dm_control's Environment.step without its observation dict, which the agent never sees.
        self._task.before_step(action, self.physics)
        self.physics.step(self._sub_steps)
        self._task.after_step(self.physics)
        return float(self._task.get_reward(self.physics))

    def _info(self) -> dict:
        return {"env_steps": self.env_steps, "agent_steps": self.agent_steps, **self.get_state()}
