"""The equivariant recurrent state-space model (§4.1, fig. 3).

h_t = f(h_{t-1}, z_{t-1}, a_{t-1})   equivariant GRU (app. C)
z_t ~ q(z_t | h_t, e_t)              posterior, Gaussian with mean and std in ρ_r (eq. 6)
ẑ_t ~ p(ẑ_t | h_t)                   prior, the same form

h, z, their means and stds are regular fields; the action enters through the task's ρ_a and the
embedding e_t through ρ_e. Every map is equivariant, so with the trivial group C_1 this *is* the
plain RSSM of Dreamer+ — one code path.

Layout for speed: the parts of a layer that do not depend on the recurrence (the embedding's and
the action's contribution, the prior over all posterior states) are computed for the whole
sequence at once; inside the time loop only the GRU, the posterior's h-part and the z-input run,
with weights expanded once per sequence (``equinn.expand_once``).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from equinn import EquivariantGRUCell, EquivariantLayerNorm, EquivariantLinear, EquivariantMLP, expand_once
from groups import Representation

from .runtime import compiled


@dataclass
class State:
    """A batch of latent states: deterministic h, stochastic z and the Gaussian that z came from."""

    h: torch.Tensor
    z: torch.Tensor
    mean: torch.Tensor
    std: torch.Tensor

    @property
    def feat(self) -> torch.Tensor:
        """[h, z], in ρ_h ⊕ ρ_z: the input of every head, the actor and the critic."""
        return torch.cat([self.h, self.z], -1)

    def detach(self) -> "State":
        return State(*(t.detach() for t in (self.h, self.z, self.mean, self.std)))

    def last(self, steps: int) -> "State":
        """The last ``steps`` of time-major states (T, B, …); all of them for 0 or more than T."""
        return State(*(t[-steps:] for t in (self.h, self.z, self.mean, self.std))) if steps else self

    def flatten(self) -> "State":
        """(T, B, …) → (T·B, …): every posterior state becomes a start of imagination."""
        return State(*(t.flatten(0, 1) for t in (self.h, self.z, self.mean, self.std)))


def stack(states: list[State]) -> State:
    return State(*(torch.stack(ts) for ts in zip(*((s.h, s.z, s.mean, s.std) for s in states))))


class RSSM(nn.Module):
    def __init__(
        self,
        rho_action: Representation,
        rho_embed: Representation,
        rho_deter: Representation,
        rho_stoch: Representation,
        rho_hidden: Representation,
        min_std: float = 0.1,
        gru_norm: bool = False,
        gru_update_bias: float = 0.0,
    ):
        super().__init__()
        self.rho_action, self.rho_embed = rho_action, rho_embed
        self.rho_deter, self.rho_stoch = rho_deter, rho_stoch
        self.rho_feat = rho_deter + rho_stoch
        self.min_std = min_std
        # input of the GRU: [z_{t-1}, a_{t-1}] → hidden (two linears = one on the concatenation)
        self.gru_in_z = EquivariantLinear(rho_stoch, rho_hidden, bias=False)
        self.gru_in_a = EquivariantLinear(rho_action, rho_hidden, bias=False)
        self.gru_in_norm = EquivariantLayerNorm(rho_hidden)
        self.gru = EquivariantGRUCell(rho_hidden, rho_deter, norm=gru_norm, update_bias=gru_update_bias)
        # prior p(z_t | h_t) and posterior q(z_t | h_t, e_t): hidden layer, then mean and std fields
        self.prior_net = EquivariantMLP(rho_deter, rho_stoch * 2, hidden=rho_hidden, layers=1)
        self.posterior_h = EquivariantLinear(rho_deter, rho_hidden, bias=False)
        self.posterior_e = EquivariantLinear(rho_embed, rho_hidden, bias=False)
        self.posterior_norm = EquivariantLayerNorm(rho_hidden)
        self.posterior_out = EquivariantLinear(rho_hidden, rho_stoch * 2)

    # -- pieces --------------------------------------------------------------------------------
    def initial(self, batch: int, like: torch.Tensor) -> State:
        """The zero state: invariant, so every group element leaves it fixed."""
        h = like.new_zeros(batch, self.rho_deter.dim)
        z = like.new_zeros(batch, self.rho_stoch.dim)
        return State(h, z, z, z + 1)

    def _gaussian(self, out: torch.Tensor, noise: torch.Tensor | None):
        # softplus acts pointwise on regular fields, so the std is in ρ_r like the mean (eq. 6)
        mean, std = out.chunk(2, -1)
        std = F.softplus(std) + self.min_std  # eq. (6)
        return (mean if noise is None else mean + std * noise.to(mean.dtype)), mean, std

    def _gru_input(self, z: torch.Tensor, action_part: torch.Tensor) -> torch.Tensor:
        return F.silu(self.gru_in_norm(self.gru_in_z(z) + action_part))

    def prior(self, h: torch.Tensor, noise: torch.Tensor | None):
        """p(z_t | h_t) for any batch shape: (z, mean, std)."""
        return self._gaussian(self.prior_net(h), noise)

    def imagine_step(self, state: State, action: torch.Tensor, noise: torch.Tensor | None) -> State:
        """One step of imagination: h_{t+1} from (h_t, z_t, a_t), z_{t+1} from the prior."""
        h = self.gru(self._gru_input(state.z, self.gru_in_a(action)), state.h)
        return State(h, *self.prior(h, noise))

    def posterior_step(self, state: State, keep: torch.Tensor, action_part: torch.Tensor,
                       embed_part: torch.Tensor, noise: torch.Tensor) -> State:
        """One step of :meth:`posterior`: h_t from the previous state (zeroed where ``keep`` is 0, a new
        episode) and a_{t-1}'s part of the GRU input, then q(z_t | h_t, e_t) from e_t's part."""
        h, z = state.h * keep.to(state.h.dtype), state.z * keep.to(state.z.dtype)
        h = self.gru(self._gru_input(z, action_part), h)
        out = self.posterior_out(F.silu(self.posterior_norm(self.posterior_h(h) + embed_part)))
        return State(h, *self._gaussian(out, noise))

    def compile_posterior(self) -> None:
        """Run :meth:`posterior_step` through ``torch.compile`` (inductor, one graph; eager where
        compiling fails) in every step of a sequence but its first.

        The first step stays eager: it expands the weights (once per sequence, :func:`expand_once`)
        and makes the layers' measured choices (:mod:`equinn.fourier`), so the compiled step sees
        only the expanded tensors, not Python state that it would trace and guard, and compiles once
        per batch shape, dtype and grad mode rather than once per update. Only the posterior scan:
        its 16-row steps wait on elementwise work that compiling fuses, where the imagination step's
        256 rows wait on products, and compiled it ran no faster (docs/speed.md).
        """
        self.__dict__["_compiled_posterior_step"] = compiled(self.posterior_step, "RSSM.posterior_step")

    # -- sequences -----------------------------------------------------------------------------
    def observe(
        self,
        embed: torch.Tensor,
        action: torch.Tensor,
        is_first: torch.Tensor,
        state: State | None = None,
        noise: torch.Tensor | None = None,
    ) -> tuple[State, State]:
        """Posterior and prior states along a sequence, all tensors time-major (T, B, …): the
        :meth:`posterior` states, and the prior's statistics p(z_t | h_t) at each of them."""
        with expand_once(self):
            post = self.posterior(embed, action, is_first, state, noise)
            prior = State(post.h, *self.prior(post.h, None))  # only its statistics enter the loss (KL)
        return post, prior

    def posterior(
        self,
        embed: torch.Tensor,
        action: torch.Tensor,
        is_first: torch.Tensor,
        state: State | None = None,
        noise: torch.Tensor | None = None,
    ) -> State:
        """Posterior states q(z_t | h_t, e_t) along a sequence, time-major (T, B, …).

        ``action[t]`` is a_{t-1}, the action that led to observation t. Where ``is_first[t]`` the
        state and that action are reset to zero (a new episode). ``noise`` (T, B, ρ_z.dim), standard
        normal, drives the posterior samples (None: draw it; zeros: the means, deterministic).
        """
        T, B = embed.shape[:2]
        state = state or self.initial(B, embed)
        keep = (1.0 - is_first.to(embed.dtype))[..., None]  # (T, B, 1)
        posts = []
        with expand_once(self):
            # for the whole sequence at once, (T, B, hidden), then split into steps by one unbind,
            # whose backward stacks the steps' gradients once (indexing step t would zero-fill and
            # add a whole sequence's gradient for each t)
            embed_part = self.posterior_e(embed).unbind(0)
            action_part = self.gru_in_a(action * keep).unbind(0)
            later = self.__dict__.get("_compiled_posterior_step", self.posterior_step)  # compile_posterior
            for t in range(T):
                eps = torch.randn_like(state.z) if noise is None else noise[t]
                step = later if t else self.posterior_step
                state = step(state, keep[t], action_part[t], embed_part[t], eps)
                posts.append(state)
        return stack(posts)

    def imagine(self, start: State, policy, horizon: int, noise: torch.Tensor | None = None):
        """Roll the prior forward from ``start`` under ``policy(feat) -> action`` for ``horizon`` steps.

        Returns the states s_0 … s_H (s_0 = start) and the actions a_0 … a_{H-1} stacked time-major.
        ``noise`` (H, N, ρ_z.dim) drives the prior samples (None: draw it).
        """
        states, actions = [start], []
        with expand_once(self):
            for t in range(horizon):
                action = policy(states[-1].feat)
                eps = torch.randn_like(start.z) if noise is None else noise[t]
                states.append(self.imagine_step(states[-1], action, eps))
                actions.append(action)
        return stack(states), torch.stack(actions)
