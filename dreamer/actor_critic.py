"""The equivariant actor and invariant critic, trained on imagined rollouts (§4.2, §2 eqs. 1–2).

- Actor π(a | s) = N(tanh μ(s), σ(s)²): μ transforms by the task's ρ_a, σ is invariant with one
  value per action field (a standard field's two coordinates share it), so π(g·s) = g·π(s).
  tanh acts per coordinate, which commutes with ρ_a(g) only for signed permutations — the action
  representations of every task here (D_1, D_2, C_4); others are refused.
- Critic v(s): invariant, a two-hot distribution over symlog bins (DreamerV3); a slow copy
  (Polyak averaging, table 2) provides the values inside the TD(λ) returns.
- Returns R_t = r_{t+1} + γ c_{t+1} ((1 − λ) v_slow(s_{t+1}) + λ R_{t+1}), R_H = v_slow(s_H) (eq. 1).
- Actor loss (eq. 2, DreamerV3): −E[w_t (log π(a_t|s_t) sg((R_t − v_slow(s_t)) / max(1, S)) + η H[π(s_t)])]
  with S the EMA of the 5–95 % range of returns and w_t the cumulative predicted discount.
  Gradients reach the actor through log π (REINFORCE), so the rollout itself needs no backward.
  The dynamics see the sample clipped to [−1, 1], as the environment executes it (and the replay
  stores it); clipping per coordinate commutes with the signed-permutation ρ_a.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from equinn import EquivariantMLP, expand_once
from groups import Representation

from .config import ModelConfig
from .distributions import TwoHot, gaussian_entropy, gaussian_log_prob, wide
from .rssm import State


class Actor(nn.Module):
    def __init__(self, rho_feat: Representation, rho_action: Representation, rho_hidden: Representation, cfg: ModelConfig):
        super().__init__()
        if not rho_action.is_monomial:
            raise ValueError(
                f"the action representation {rho_action} is not a signed permutation; a per-coordinate tanh "
                "would break equivariance (use groups with n in {1, 2, 4})"
            )
        self.rho_action = rho_action
        n_fields = len(rho_action.components)
        self.net = EquivariantMLP(rho_feat, rho_action + rho_action.group.trivial * n_fields, rho_hidden, cfg.mlp_layers)
        field_of = np.repeat(np.arange(n_fields), [c.dim for c in rho_action.components])
        self.register_buffer("field_of", torch.as_tensor(field_of), persistent=False)
        self.min_std, self.max_std = cfg.action_min_std, cfg.action_max_std

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mean, std) of π(· | s), in float32; std is invariant and shared within each action field."""
        out = wide(self.net(feat))
        a = self.rho_action.dim
        mean = torch.tanh(out[..., :a])
        std = (self.max_std - self.min_std) * torch.sigmoid(out[..., a:] + 2.0) + self.min_std
        return mean, std[..., self.field_of]

    def sample(self, feat: torch.Tensor, noise: torch.Tensor | None = None) -> torch.Tensor:
        mean, std = self(feat)
        return mean + std * (torch.randn_like(mean) if noise is None else noise)

    def mode(self, feat: torch.Tensor) -> torch.Tensor:
        return self(feat)[0]


class Critic(nn.Module):
    def __init__(self, rho_feat: Representation, rho_hidden: Representation, cfg: ModelConfig):
        super().__init__()
        self.net = EquivariantMLP(rho_feat, rho_feat.group.trivial * cfg.reward_bins, rho_hidden, cfg.mlp_layers, out_gain=0.0)

    def forward(self, feat: torch.Tensor) -> TwoHot:
        return TwoHot(self.net(feat))


def lambda_returns(reward, cont, value, gamma: float, lam: float) -> torch.Tensor:
    """TD(λ) returns R_0 … R_{H-1} from r, c, v over states s_0 … s_H (eq. 1); r_0, c_0 unused."""
    returns = [value[-1]]
    for t in reversed(range(len(value) - 1)):
        returns.append(reward[t + 1] + gamma * cont[t + 1] * ((1 - lam) * value[t + 1] + lam * returns[-1]))
    return torch.stack(returns[::-1][:-1])


class ActorCritic(nn.Module):
    def __init__(self, rho_feat: Representation, rho_action: Representation, rho_hidden: Representation, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.actor = Actor(rho_feat, rho_action, rho_hidden, cfg)
        self.critic = Critic(rho_feat, rho_hidden, cfg)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.register_buffer("return_scale", torch.ones(()))  # EMA of the 5–95 % return range

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        tau = self.cfg.slow_critic
        for slow, online in zip(self.slow_critic.parameters(), self.critic.parameters()):
            slow.lerp_(online, 1 - tau)

    def loss(self, world_model, start: State, noise: dict | None = None) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """Actor and critic losses from imagination of ``cfg.horizon`` steps out of every state in ``start``.

        ``noise`` (optional, for exact tests) holds "latent" (H, N, ρ_z.dim) and "action" (H, N, ρ_a.dim).
        Updates the return-scale EMA as a side effect.
        """
        c = self.cfg
        means, stds, samples = [], [], []

        def policy(feat):
            with torch.enable_grad():  # the actor keeps its graph (reused for log π), the dynamics do not
                mean, std = self.actor(feat)
            means.append(mean), stds.append(std)
            t = len(means) - 1
            eps = torch.randn_like(mean) if noise is None else noise["action"][t]
            samples.append((mean + std * eps).detach())
            # The dynamics get the action the environment would execute: the replay only holds actions
            # in [−1, 1], so an unclipped sample would be an extrapolation the actor could exploit.
            return samples[-1].clamp(-1, 1)

        with torch.no_grad(), expand_once(self.actor):
            traj, _ = world_model.rssm.imagine(start.detach(), policy, c.horizon,
                                               None if noise is None else noise["latent"])
        feat = traj.feat.detach()  # (H+1, N, F)
        with torch.no_grad():
            reward = world_model.reward(feat)
            cont = world_model.cont(feat)
            value = self.slow_critic(feat).mean
            returns = lambda_returns(reward, cont, value, c.gamma, c.lam)  # (H, N)
            weight = torch.cumprod(torch.cat([torch.ones_like(cont[:1]), c.gamma * cont[1:-1]]), 0)
            low, high = torch.quantile(returns.flatten().float(), torch.tensor([0.05, 0.95], dtype=torch.float32,
                                                                                device=returns.device))
            self.return_scale.lerp_((high - low).to(self.return_scale), 1 - c.return_decay)
            advantage = (returns - value[:-1]) / self.return_scale.clamp(min=1.0)
        mean, std, actions = torch.stack(means), torch.stack(stds), torch.stack(samples)
        logp = gaussian_log_prob(actions, mean, std)
        entropy = gaussian_entropy(std)
        actor_loss = -(weight * (logp * advantage + c.entropy * entropy)).mean()
        critic_loss = -(weight * self.critic(feat[:-1]).log_prob(returns)).mean()
        metrics = {
            "loss/actor": actor_loss.detach(), "loss/critic": critic_loss.detach(),
            "return": returns.mean(), "return_scale": self.return_scale.clone(), "entropy": entropy.mean().detach(),
            "imag_reward": reward[1:].mean(), "advantage_abs": advantage.abs().mean(),
            "logp_abs": logp.detach().abs().mean(),
        }
        return actor_loss, critic_loss, metrics
