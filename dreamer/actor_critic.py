"""The equivariant actor and invariant critic, trained on imagined rollouts (§4.2, §2 eqs. 1–2).

- Actor π(a | s) = N(tanh μ(s), σ(s)²): μ transforms by the task's ρ_a, σ is invariant with one
  value per action field (a standard field's two coordinates share it), so π(g·s) = g·π(s).
  tanh acts per coordinate, which commutes with ρ_a(g) only for signed permutations — the action
  representations of every task here (D_1, D_2, C_4); others are refused.
- Critic v(s): invariant, a two-hot distribution over symlog bins (DreamerV3), with a slow copy
  v_slow (Polyak averaging). ``critic_target`` says which one gives the values v̄ of the returns and
  the baseline: the slow copy (table 2) or the online critic (DreamerV3).
- Returns R_t = r_{t+1} + γ c_{t+1} ((1 − λ) v̄(s_{t+1}) + λ R_{t+1}), R_H = v̄(s_H) (eq. 1).
- Critic loss: −E[w_t log p_v(sg(R_t) | s_t)] − slowreg · E[w_t log p_v(sg(v_slow(s_t)) | s_t)]
  (DreamerV3's regulariser towards the slow copy) + repval · the same NLL on *replayed* posterior
  states, towards λ-returns of the real rewards bootstrapped by each state's imagined R_0 (2024).
- Actor loss (eq. 2, DreamerV3): −E[w_t (J_t + η H[π(s_t)])], A_t = (R_t − v̄(s_t)) / max(1, S), with
  S the EMA of the 5–95 % range of returns and w_t the cumulative predicted discount;
  J_t = log π(a_t|s_t) sg(A_t) with ``actor_grad=reinforce`` (no backward through the rollout), or
  J_t = A_t with ``actor_grad=backprop``, the gradient reaching the actor through the sampled
  actions, the dynamics, the reward and continue heads and the critic (the actor reads sg(s_t)).
  Either way only the actor's weights take the actor loss's gradient.
  The dynamics see the sample clipped to [−1, 1], as the environment executes it (and the replay
  stores it); clipping per coordinate commutes with the signed-permutation ρ_a. For the backprop
  gradient the clip passes the gradient scaled by 1 / max(1, |a|), as DreamerV3's action clip.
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
from .spaces import Spaces


class Actor(nn.Module):
    def __init__(self, rho_feat: Representation, rho_action: Representation, rho_hidden: Representation,
                 cfg: ModelConfig):
        super().__init__()
        if not rho_action.is_monomial:
            raise ValueError(
                f"the action representation {rho_action} is not a signed permutation; a per-coordinate tanh "
                "would break equivariance (use groups with n in {1, 2, 4})"
            )
        self.rho_action = rho_action
        n_fields = len(rho_action.components)
        rho_out = rho_action + rho_action.group.trivial * n_fields  # means, then one std per field
        self.net = EquivariantMLP(rho_feat, rho_out, rho_hidden, cfg.mlp_layers)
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
        rho_bins = rho_feat.group.trivial * cfg.reward_bins
        self.net = EquivariantMLP(rho_feat, rho_bins, rho_hidden, cfg.mlp_layers, out_gain=0.0)

    def forward(self, feat: torch.Tensor) -> TwoHot:
        return TwoHot(self.net(feat))


def lambda_returns(reward, cont, value, gamma: float, lam: float, restart=None) -> torch.Tensor:
    """TD(λ) returns R_0 … R_{T-2} from r, c, v over states s_0 … s_{T-1} (eq. 1); r_0, c_0 unused.

    R_t = r_{t+1} + γ c_{t+1} ((1 − λ) v_{t+1} + λ R_{t+1}), bootstrapped with R_{T-1} = v_{T-1}.
    Where ``restart[t+1]`` is set, s_{t+1} begins a new episode (a replayed sequence), no step
    leads there from s_t, and R_t = v_t."""
    # steps by one unbind each, whose backward stacks their gradients once (indexing step t would
    # zero-fill and add a whole rollout's gradient for each t)
    reward, cont, value = reward.unbind(0), cont.unbind(0), value.unbind(0)
    returns = [value[-1]]
    for t in reversed(range(len(value) - 1)):
        step = reward[t + 1] + gamma * cont[t + 1] * ((1 - lam) * value[t + 1] + lam * returns[-1])  # eq. (1)
        returns.append(step if restart is None else torch.where(restart[t + 1].bool(), value[t], step))
    return torch.stack(returns[::-1][:-1])


def actor_loss(logp, advantage, entropy, weight, eta: float, backprop: bool) -> torch.Tensor:
    """−E[w_t (J_t + η H_t)] (eq. 2): J_t = log π(a_t|s_t) sg(A_t) (REINFORCE) or A_t itself (backprop)."""
    objective = advantage if backprop else logp * advantage.detach()
    return -(weight * (objective + eta * entropy)).mean()  # eq. (2)


def return_range(returns: torch.Tensor) -> torch.Tensor:
    """The 5–95 % percentile range of the returns, whose EMA is the scale S of the advantages."""
    q = torch.tensor([0.05, 0.95], dtype=torch.float32, device=returns.device)
    low, high = torch.quantile(returns.detach().flatten().float(), q)
    return high - low


def clip_action(action: torch.Tensor) -> torch.Tensor:
    """``action`` clamped to [−1, 1] (exactly), with gradient 1 / max(1, |a|) per coordinate."""
    scale = 1 / action.detach().abs().clamp(min=1)
    return action.detach().clamp(-1, 1) + scale * (action - action.detach())


class ActorCritic(nn.Module):
    def __init__(self, spaces: Spaces, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.actor = Actor(spaces.rho_feat, spaces.rho_action, spaces.rho_hidden, cfg)
        self.critic = Critic(spaces.rho_feat, spaces.rho_hidden, cfg)
        self.slow_critic = copy.deepcopy(self.critic).requires_grad_(False)
        self.register_buffer("return_scale", torch.ones(()))  # EMA of the 5–95 % return range

    @torch.no_grad()
    def update_slow_critic(self) -> None:
        tau = self.cfg.slow_critic
        for slow, online in zip(self.slow_critic.parameters(), self.critic.parameters()):
            slow.lerp_(online, 1 - tau)

    def loss(self, world_model, start: State, noise: dict | None = None,
             replay: dict | None = None) -> tuple[torch.Tensor, torch.Tensor, dict]:
        """Actor and critic losses from imagination of ``cfg.horizon`` steps out of every state in ``start``.

        ``noise`` (optional, for exact tests) holds "latent" (H, N, ρ_z.dim) and "action" (H, N, ρ_a.dim).
        ``replay`` (needed when ``cfg.repval`` > 0) holds the replayed sequences that ``start`` is the
        flattened (T, B) posterior of: "feat" (T, B, F), "reward", "cont" and "is_first" (T, B)
        (:func:`dreamer.agent.replayed`). Updates the return-scale EMA as a side effect.
        """
        c = self.cfg
        roll = self.imagine(world_model, start, noise)
        returns, value = roll["returns"], roll["value"]
        with torch.no_grad():
            cont = roll["cont"]
            weight = torch.cumprod(torch.cat([torch.ones_like(cont[:1]), c.gamma * cont[1:-1]]), 0)
            # a non-finite batch (its update is skipped) must not poison the scale of every later one
            span = return_range(returns).to(self.return_scale)
            updated = self.return_scale.lerp(span, 1 - c.return_decay)
            self.return_scale.copy_(torch.where(torch.isfinite(span), updated, self.return_scale))
        advantage = (returns - value[:-1]) / self.return_scale.clamp(min=1.0)
        logp = gaussian_log_prob(roll["actions"], roll["mean"], roll["std"])
        entropy = gaussian_entropy(roll["std"])
        loss_actor = actor_loss(logp, advantage, entropy, weight, c.entropy, c.actor_grad == "backprop")
        critic_loss, metrics = self.critic_loss(roll["feat"].detach(), returns.detach(), weight, replay)
        with torch.no_grad():
            e, d, std = roll["eps"], advantage.detach(), roll["std"].detach()
            # the REINFORCE gradient on log σ is E[A (ε² − 1)]: its sign says whether σ grows or shrinks
            std_drive = (weight * d * (e.pow(2) - 1).mean(-1)).mean()
        metrics.update({
            "loss/actor": loss_actor.detach(), "loss/critic": critic_loss.detach(),
            "return": returns.detach().mean(), "return_scale": self.return_scale.clone(),
            "entropy": entropy.mean().detach(), "imag_reward": roll["reward"][1:].detach().mean(),
            "advantage_abs": d.abs().mean(), "logp_abs": logp.detach().abs().mean(),
            "actor/std_mean": std.mean(), "actor/std_min": std.min(), "actor/std_drive": std_drive,
            "critic/return_gap": (returns - value[:-1]).detach().mean(),
            "critic/value": value[:-1].detach().mean(),
        })
        return loss_actor, critic_loss, metrics

    def imagine(self, world_model, start: State, noise: dict | None) -> dict:
        """The imagined rollout out of ``start`` under the actor, with rewards, continue probabilities,
        target values v̄ and λ-returns (eq. 1); with a graph from the actor through the model for the
        backprop actor gradient, without one for REINFORCE."""
        c = self.cfg
        backprop = c.actor_grad == "backprop"
        means, stds, eps, samples = [], [], [], []

        def policy(feat):
            with torch.enable_grad():  # the actor keeps its graph (reused for log π)
                mean, std = self.actor(feat.detach())
            t = len(means)
            e = torch.randn_like(mean) if noise is None else noise["action"][t]
            sample = mean + std * e
            means.append(mean), stds.append(std), eps.append(e), samples.append(sample.detach())
            return clip_action(sample if backprop else sample.detach())

        target_critic = self.critic if c.critic_target == "online" else self.slow_critic
        with torch.set_grad_enabled(backprop):
            with expand_once(self.actor):
                traj, _ = world_model.rssm.imagine(start.detach(), policy, c.horizon,
                                                   None if noise is None else noise["latent"])
            feat = traj.feat  # (H+1, N, F)
            reward, cont, value = world_model.reward(feat), world_model.cont(feat), target_critic(feat).mean
            returns = lambda_returns(reward, cont, value, c.gamma, c.lam)  # (H, N)
        return {"feat": feat, "reward": reward, "cont": cont, "value": value, "returns": returns,
                "mean": torch.stack(means), "std": torch.stack(stds), "eps": torch.stack(eps),
                "actions": torch.stack(samples)}

    def critic_loss(self, feat: torch.Tensor, returns: torch.Tensor, weight: torch.Tensor,
                    replay: dict | None) -> tuple[torch.Tensor, dict]:
        """−E[w log p_v(R | s)] on the imagined states (eq. 1), with the slowreg and repval terms."""
        c = self.cfg
        critic = self.critic(feat[:-1])
        loss = -(weight * critic.log_prob(returns)).mean()  # eq. (1)
        metrics = {}
        if c.slowreg:
            with torch.no_grad():
                slow = self.slow_critic(feat[:-1]).mean
            loss = loss - c.slowreg * (weight * critic.log_prob(slow)).mean()
        if c.repval:
            if replay is None:
                raise ValueError("repval needs the replayed sequences (replay=…)")
            T, B = replay["reward"].shape
            boot = returns[0].reshape(T, B)  # the imagined λ-return out of each replayed state
            restart = replay["is_first"]
            replay_returns = lambda_returns(replay["reward"], replay["cont"], boot, c.gamma, c.lam, restart)
            real = 1.0 - restart[1:].float()  # a real step leads from s_t to s_{t+1}
            nll = -self.critic(replay["feat"][:-1].detach()).log_prob(replay_returns)
            repval = (real * nll).sum() / real.sum().clamp(min=1.0)
            loss = loss + c.repval * repval
            metrics["loss/repval"] = repval.detach()
        return loss, metrics
