"""The agents from one switch (§5, app. B): EquiDreamer, Dreamer+, DreamerV3 and the SwAV pair.

| agent            | group             | observation model                                        |
|------------------|-------------------|----------------------------------------------------------|
| equidreamer      | the task's group  | predict the frozen encoder's frame-averaged embedding    |
| dreamer_plus     | C_1 (none)        | the same, without equivariance (the paper's ablation)    |
| dreamerv3        | C_1 (none)        | CNN encoder trained end-to-end, image reconstruction     |
| equidreamer_swav | the task's group  | equivariant SwAV: prototypes per fibre (app. B)          |
| dreamer_pro      | C_1 (none)        | the same, without equivariance (DreamerPro's objective)  |

All are the same classes; the group and the observation model are the only differences.
``compute_dtype`` is the precision of their products and activations (``dreamer.runtime``): with
bfloat16 every update and every action runs under autocast, over float32 master weights.
Latents are Gaussian for all three (the paper's choice, app. D.1), so the DreamerV3 baseline
differs from EquiDreamer only in what the paper changes: pixels and image reconstruction.
"""
from __future__ import annotations

import torch
from torch import nn

from envs.symmetry import Symmetry
from groups import Representation

from .actor_critic import ActorCritic
from .config import AGENTS, ModelConfig
from .observations import DMC_PIXELS, ObservationLayout
from .rssm import State
from .runtime import autocast
from .spaces import Spaces
from .swav import SwAVPrediction
from .world_model import EmbeddingPrediction, ImageReconstruction, WorldModel


class Agent(nn.Module):
    """The ``kind`` of agent (a key of :data:`dreamer.config.AGENTS`) for a task with ``symmetry``.

    The embedding agents predict the frozen encoder's embedding, whose representation ``rho_embed``
    (the encoder's ``rho_out``, over the agent's group) they need; DreamerV3 reads the image."""

    def __init__(self, kind: str, symmetry: Symmetry, cfg: ModelConfig | None = None,
                 layout: ObservationLayout = DMC_PIXELS, rho_embed: Representation | None = None,
                 compute_dtype: torch.dtype = torch.float32):
        super().__init__()
        if kind not in AGENTS:
            raise ValueError(f"unknown agent {kind!r}; valid: {', '.join(AGENTS)}")
        cfg = ModelConfig() if cfg is None else cfg
        spec = AGENTS[kind]
        self.kind, self.cfg, self.layout, self.compute_dtype = kind, cfg, layout, compute_dtype
        self.symmetry = spec.symmetry(symmetry)
        spaces = Spaces.of(self.symmetry, cfg, layout)
        if spec.observation == "embedding":
            if rho_embed is None:
                raise ValueError(f"the {kind} agent predicts an embedding: give its representation rho_embed")
            obs_model = EmbeddingPrediction(spaces, rho_embed, cfg.mlp_layers)
        elif spec.observation == "swav":
            obs_model = SwAVPrediction(spaces, layout.image_shape, cfg)
        else:
            obs_model = ImageReconstruction(spaces, layout.image_shape, cfg.cnn_depth, cfg.mlp_layers)
        self.world_model = WorldModel(spaces, obs_model, cfg)
        self.actor_critic = ActorCritic(spaces, cfg)
        self.model_opt = torch.optim.Adam(self.world_model.parameters(), lr=cfg.model_lr, eps=cfg.model_eps)
        ac = self.actor_critic
        self.actor_opt = torch.optim.Adam(ac.actor.parameters(), lr=cfg.actor_lr, eps=cfg.ac_eps)
        self.critic_opt = torch.optim.Adam(ac.critic.parameters(), lr=cfg.critic_lr, eps=cfg.ac_eps)

    def optimizers(self) -> dict[str, torch.optim.Optimizer]:
        return {"model": self.model_opt, "actor": self.actor_opt, "critic": self.critic_opt}

    def autocast(self):
        """The precision context of every forward pass of the agent (a no-op for float32)."""
        return autocast(next(self.parameters()).device, self.compute_dtype)

    @torch.no_grad()
    def act(self, obs: dict, prev_action: torch.Tensor, is_first: torch.Tensor, state: State | None,
            explore: bool) -> tuple[torch.Tensor, State]:
        """One step of acting for a batch of envs: the posterior from (state, a_{t-1}, observation),
        then an action — sampled (``explore``) or the policy's mode. ``obs`` holds "embed" (B, ρ_e.dim)
        or "image" (B, C, H, W) uint8, and any vectors (B, n); returns the action in [−1, 1] and the new
        state."""
        step = {k: v[None] for k, v in obs.items()}  # a sequence of length 1
        with self.autocast():
            embed = self.world_model.obs_model.embed(step)
            rssm = self.world_model.rssm
            noise = None if explore else torch.zeros(1, *prev_action.shape[:1], rssm.rho_stoch.dim,
                                                      device=prev_action.device)
            post = rssm.posterior(embed, prev_action[None], is_first[None], state, noise=noise)
            state = State(post.h[-1], post.z[-1], post.mean[-1], post.std[-1])
            actor = self.actor_critic.actor
            action = actor.sample(state.feat) if explore else actor.mode(state.feat)
        return action.clamp(-1, 1), state

    def parameter_counts(self) -> dict[str, int]:
        """Weights per module, as in the paper's table 1."""
        count = lambda m: sum(p.numel() for p in m.parameters())  # noqa: E731
        return {"model": count(self.world_model), "actor": count(self.actor_critic.actor),  # table 1
                "critic": count(self.actor_critic.critic)}

    @staticmethod
    def _step(opt: torch.optim.Optimizer, params, loss: torch.Tensor,
              clip: float) -> tuple[torch.Tensor, bool]:
        """Clip and apply the gradients in ``params`` unless the loss or the gradient is NaN or infinite:
        then the step is skipped and nothing changes (one bad batch must not reach the weights or Adam's
        moments; the next update zeroes the gradients first)."""
        norm = nn.utils.clip_grad_norm_(params, clip)
        finite = bool(torch.isfinite(loss) & torch.isfinite(norm))
        if finite:
            opt.step()
        return norm, finite

    def train_world_model(self, batch: dict) -> tuple[dict, State]:
        with self.autocast():
            loss, metrics, post = self.world_model.loss(batch)
        self.model_opt.zero_grad(set_to_none=True)
        loss.backward()
        metrics["grad_norm/world_model"], metrics["finite/world_model"] = self._step(
            self.model_opt, self.world_model.parameters(), loss, self.cfg.model_clip)
        if metrics["finite/world_model"]:
            self.world_model.obs_model.after_update()
        return metrics, post

    def diagnose(self, batch: dict) -> dict:
        """Costly diagnostics for a logging step: the gradient norm of each world-model loss term on
        the RSSM's weights (which term drives the latent state). Changes no weight."""
        with self.autocast():
            return self.world_model.term_gradient_norms(batch)

    def actor_critic_loss(self, post: State, batch: dict, noise: dict | None = None):
        """Actor and critic losses from imagination out of the posterior states (T, B) of ``batch``:
        every one, or the last ``imag_last`` steps of each window (``noise`` as
        :meth:`ActorCritic.loss`'s, for exact tests)."""
        starts = post.last(self.cfg.imag_last)
        with self.autocast():
            return self.actor_critic.loss(self.world_model, starts.flatten(), noise=noise,
                                          replay=replayed(starts, batch))

    def train_actor_critic(self, post: State, batch: dict) -> dict:
        """One update of the actor and the critic (:meth:`actor_critic_loss`)."""
        actor_loss, critic_loss, metrics = self.actor_critic_loss(post, batch)
        self.actor_opt.zero_grad(set_to_none=True)
        self.critic_opt.zero_grad(set_to_none=True)
        ac = self.actor_critic
        # each loss reaches only its own module (the backprop actor's graph runs through the world
        # model and the critic, whose weights must not take its gradient)
        actor_loss.backward(inputs=list(ac.actor.parameters()))
        critic_loss.backward(inputs=list(ac.critic.parameters()))
        metrics["grad_norm/actor"], metrics["finite/actor"] = self._step(
            self.actor_opt, ac.actor.parameters(), actor_loss, self.cfg.ac_clip)
        metrics["grad_norm/critic"], metrics["finite/critic"] = self._step(
            self.critic_opt, ac.critic.parameters(), critic_loss, self.cfg.ac_clip)
        if metrics["finite/critic"]:
            ac.update_slow_critic()
        return metrics

    def train_step(self, batch: dict) -> dict:
        """Algorithm 1's update: fit the world model, then the actor and critic on its rollouts."""
        metrics, post = self.train_world_model(batch)  # alg. 1
        metrics.update(self.train_actor_critic(post.detach(), batch))
        finite = [metrics.pop(f"finite/{part}") for part in ("world_model", "actor", "critic")]
        metrics["skipped"] = 3 - sum(finite)  # optimiser steps dropped for a non-finite loss or gradient
        return metrics


def replayed(post: State, batch: dict) -> dict:
    """The replayed sequences that the actor-critic's repval term reads: the posterior features
    (T, B, F) and the rewards, continue flags and episode starts of the last T steps of ``batch``
    (the states' own: those after its burn-in, or the ``imag_last`` of them), time-major."""
    dtype = torch.promote_types(post.feat.dtype, torch.float32)
    T = post.feat.shape[0]
    keys = ("reward", "cont", "is_first")
    return {"feat": post.feat, **{k: batch[k][:, -T:].transpose(0, 1).to(dtype) for k in keys}}
