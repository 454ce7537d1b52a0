"""What one run acts with: the environment (built once), the frozen encoder, the agent, the policy
that keeps the posterior state while acting, and evaluation episodes.

Built in the order the parts depend on each other: the environment gives the task's symmetry and
observation layout; the agent's spec (:data:`dreamer.config.AGENTS`) picks the group; the encoder
(frame averaged over that group, pretrained on this environment's frames if it must be) gives the
embedding's representation; the agent is built on it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

import envs

from .agent import Agent
from .config import AGENTS, TrainConfig
from .encoder import build_encoder
from .observations import ObservationLayout
from .runtime import resolve_precision
from .video import write_gif


class Session:
    def __init__(self, cfg: TrainConfig, device: torch.device, log=print):
        cfg = cfg.resolved()
        self.cfg, self.device = cfg, device
        self.compute_dtype = resolve_precision(cfg.precision, device)
        self.env = envs.make(cfg.task, **cfg.env_options())
        try:
            declared = self.env.unwrapped.symmetry
            self.layout = ObservationLayout.of(self.env.observation_space)
            spec = AGENTS[cfg.agent]
            self.encoder = None
            if spec.observation == "embedding":  # embeddings of the frozen encoder, one per observation
                group = spec.symmetry(declared).group
                self.encoder = build_encoder(cfg.encoder, group, cfg.task, env=self.env, log=log).to(device)
            self.agent = Agent(cfg.agent, declared, cfg.model, self.layout,
                               rho_embed=None if self.encoder is None else self.encoder.rho_out,
                               compute_dtype=self.compute_dtype).to(device)
            if cfg.compile:
                self.agent.world_model.rssm.compile_posterior()
        except BaseException:
            self.env.close()
            raise
        self.action_dim = self.agent.symmetry.action.dim
        image = {"embed": ((self.encoder.rho_out.dim,), np.float16)} if self.encoder is not None else \
            {"image": (self.layout.image_shape, np.uint8)}
        self.obs_spec = {**image, **self.layout.vector_spec()}

    def replay_spec(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """Shape and dtype of each key of a replayed step: the observation as stored, a_{t-1}, r_t,
        c_t and is_first."""
        return {**self.obs_spec, "action": ((self.action_dim,), np.float32), "reward": ((), np.float32),
                "cont": ((), np.float32), "is_first": ((), bool)}

    def close(self) -> None:
        self.env.close()

    def encoder_digest(self, run_sha: str | None) -> tuple[str, bool] | None:
        """The frozen encoder's digest and whether it is ``run_sha``, the one the run trained on (a
        fresh machine pretrains its own, whose digest may differ); None for agents without one, or
        when the run recorded none."""
        if self.encoder is None or run_sha is None:
            return None
        sha = self.encoder.fingerprint()
        return sha, sha == run_sha

    def observe(self, obs: dict) -> dict[str, np.ndarray]:
        """What the replay and the policy get for one observation: the image's embedding (or the
        uint8 frame, for DreamerV3) and the vectors."""
        pixels = self.layout.pixels(obs["image"])
        if self.encoder is None:
            image = {"image": pixels}
        else:
            with self.agent.autocast():
                embed = self.encoder(torch.from_numpy(pixels[None]))[0]
            image = {"embed": embed.half().cpu().numpy()}
        return {**image, **{k: np.asarray(obs[k], np.float32) for k in self.layout.vectors}}

    def obs_batch(self, x: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(np.asarray(v)[None]).to(self.device) for k, v in x.items()}

    def evaluate(self, episodes: int, seed: int, video: Path | None = None, on_step=None,
                 explore: bool = False) -> list[float]:
        """Returns of ``episodes`` episodes with the policy's mode (no exploration noise; ``explore``:
        sampled actions, as in training), episode e from ``seed + e``; with ``video``, the first
        episode's observations are written there as a GIF. ``on_step(episode, x, state, reward,
        info)``, if given, sees what the policy saw of each observation t (:meth:`observe`), the
        posterior state s_t, the reward r_{t+1} its action earned and the step's info. The
        environment is left mid-episode: reset it after."""
        self.agent.eval()
        actor, returns, frames = Policy(self), [], []
        for episode in range(episodes):
            obs, _ = self.env.reset(seed=seed + episode)
            actor.reset()
            total, first, done = 0.0, True, False
            while not done:
                if video is not None and episode == 0:
                    frames.append(self.layout.pixels(obs["image"]))
                x = self.observe(obs)
                action = actor(x, first, explore=explore)
                obs, reward, terminated, truncated, info = self.env.step(action)
                if on_step is not None:
                    on_step(episode, x, actor.state, float(reward), info)
                total, first, done = total + reward, False, terminated or truncated
            returns.append(total)
        if video is not None:
            frames.append(self.layout.pixels(obs["image"]))
            write_gif(frames, video, fps=self.env.metadata.get("render_fps") or 10)
        return returns


class Policy:
    """The acting side of the agent: keeps the posterior state and the previous action of one env."""

    def __init__(self, session: Session):
        self.session, self.state = session, None
        self.prev_action = np.zeros(session.action_dim, np.float32)

    def reset(self) -> None:
        self.state, self.prev_action = None, np.zeros_like(self.prev_action)

    def __call__(self, x: dict[str, np.ndarray], is_first: bool, explore: bool) -> np.ndarray:
        agent, device = self.session.agent, self.session.device
        prev = torch.from_numpy(self.prev_action[None]).to(device)
        first = torch.tensor([float(is_first)], device=device)
        action, self.state = agent.act(self.session.obs_batch(x), prev, first, self.state, explore)
        self.prev_action = action[0].cpu().numpy()
        return self.prev_action
