"""The world model: RSSM, observation model, reward and continue heads, and its loss (§2, §4.1.3).

L = β_pred (L_obs + L_reward + L_cont) + β_dyn max(free, KL[sg(q) ‖ p]) + β_rep max(free, KL[q ‖ sg(p)])

The observation model is the one difference between the agents:
- :class:`EmbeddingPrediction` (EquiDreamer, Dreamer+): the frozen, frame-averaged encoder's
  embedding e_t comes precomputed with the batch; the model predicts ê_t = f(h_t, z_t) in ρ_e and
  L_obs = 1 − cos(ê_t, e_t) (eq. 7), invariant since ρ_e is orthogonal.
- :class:`ImageReconstruction` (DreamerV3): a CNN encoder trained end-to-end gives e_t from pixels,
  a CNN decoder reconstructs them, L_obs = squared error summed over pixels.
Vector observations (the gripper pose of the manipulation tasks) join the embedding as fields of
their declared representation, and are predicted back with a squared error — in their own
coordinates for the equivariant model (orthogonal ρ: the error is invariant), of symlog values for
DreamerV3 (its vector decoder).
Reward (two-hot over symlog bins) and continue (Bernoulli) heads are invariant MLPs.
"""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from equinn import EquivariantMLP
from groups import Representation, direct_sum

from .config import ModelConfig
from .distributions import TwoHot, bernoulli_log_prob, gaussian_kl, symlog, wide
from .networks import ConvDecoder, ConvEncoder
from .rssm import RSSM, State
from .spaces import Spaces


class ObservationModel(nn.Module):
    """What every observation model gives the world model: ``embed(batch)`` (the posterior's input e_t),
    ``loss(feat, batch, embed)`` and ``baseline(batch, embed)`` per step; :meth:`prepare` and
    :meth:`after_update` are for the models that need them (the SwAV model's views and momentum copy)."""

    def prepare(self, tm: dict) -> dict:
        """The time-major batch as this model reads it."""
        return tm

    def after_update(self) -> None:
        """Called after each optimiser step of the world model."""


class EmbeddingPrediction(ObservationModel):
    """ê_t = f(h_t, z_t) ∈ ρ_e, loss 1 − cos(ê_t, e_t) against the cached frame-averaged embedding (eq. 7)."""

    def __init__(self, spaces: Spaces, rho_image: Representation, layers: int):
        """``rho_image``: the representation of the encoder's embedding (its ``rho_out``)."""
        super().__init__()
        if rho_image.group is not spaces.group:
            raise ValueError(f"the embedding is a representation of {rho_image.group}, the agent's group is "
                             f"{spaces.group}")
        self.vectors = dict(spaces.vectors)
        self.rho_embed = direct_sum(rho_image, *self.vectors.values())
        self.image_dim = rho_image.dim
        self.predictor = EquivariantMLP(spaces.rho_feat, self.rho_embed, hidden=spaces.rho_hidden,
                                        layers=layers)

    def embed(self, batch: dict) -> torch.Tensor:
        parts = [wide(batch["embed"]), *(wide(batch[k]) for k in self.vectors)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, -1)

    def loss(self, feat: torch.Tensor, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        return self._error(wide(self.predictor(feat)), embed)

    def baseline(self, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        """The loss of predicting every step's target by the batch's mean target."""
        return self._error(embed.mean((0, 1)).expand_as(embed), embed)

    def _error(self, pred: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
        d = self.image_dim
        loss = 1 - F.cosine_similarity(pred[..., :d], embed[..., :d], dim=-1)  # eq. (7)
        if self.vectors:
            loss = loss + (pred[..., d:] - embed[..., d:]).pow(2).sum(-1)
        return loss


class ImageReconstruction(ObservationModel):
    """DreamerV3's pixel path: CNN encoder (trained with the model) and CNN decoder; vectors enter
    as symlog values and are decoded by an MLP."""

    def __init__(self, spaces: Spaces, image_shape: tuple[int, int, int], depth: int, layers: int):
        super().__init__()
        rho_feat, rho_hidden = spaces.rho_feat, spaces.rho_hidden
        self.vectors = {k: rho.dim for k, rho in spaces.vectors.items()}
        self.encoder = ConvEncoder(image_shape, depth)
        self.decoder = ConvDecoder(rho_feat.dim, image_shape, depth)
        n_vector = sum(self.vectors.values())
        if n_vector:
            rho_vectors = rho_feat.group.trivial * n_vector
            self.vector_decoder = EquivariantMLP(rho_feat, rho_vectors, rho_hidden, layers)
        self.rho_embed = rho_feat.group.trivial * (self.encoder.out_dim + n_vector)

    @staticmethod
    def _pixels(batch: dict) -> torch.Tensor:
        return batch["image"].float() / 255.0 - 0.5

    def _vectors(self, batch: dict) -> list[torch.Tensor]:
        return [symlog(wide(batch[k])) for k in self.vectors]

    def embed(self, batch: dict) -> torch.Tensor:
        image = self._pixels(batch)
        features = self.encoder(image.flatten(0, 1)).unflatten(0, image.shape[:2])
        return torch.cat([features, *self._vectors(batch)], -1) if self.vectors else features

    def loss(self, feat: torch.Tensor, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        recon = wide(self.decoder(feat.flatten(0, 1)).unflatten(0, feat.shape[:2]))
        recon_vectors = wide(self.vector_decoder(feat)) if self.vectors else None
        return self._error(recon, recon_vectors, *self._targets(batch))

    def baseline(self, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        """The loss of predicting every step's pixels (and vectors) by the batch's mean."""
        pixels, vectors = self._targets(batch)
        mean = lambda x: None if x is None else x.mean((0, 1)).expand_as(x)  # noqa: E731
        return self._error(mean(pixels), mean(vectors), pixels, vectors)

    def _targets(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor | None]:
        return self._pixels(batch), torch.cat(self._vectors(batch), -1) if self.vectors else None

    @staticmethod
    def _error(recon, recon_vectors, pixels, vectors) -> torch.Tensor:
        loss = (recon - pixels).pow(2).flatten(2).sum(-1)
        if vectors is not None:
            loss = loss + (recon_vectors - vectors).pow(2).sum(-1)
        return loss


class WorldModel(nn.Module):
    """The RSSM over ``spaces`` with ``obs_model`` (an :class:`EmbeddingPrediction` or an
    :class:`ImageReconstruction` over the same spaces) and the reward and continue heads."""

    def __init__(self, spaces: Spaces, obs_model: nn.Module, cfg: ModelConfig):
        super().__init__()
        self.spaces, self.cfg, self.obs_model = spaces, cfg, obs_model
        self.rssm = RSSM(spaces.rho_action, obs_model.rho_embed, spaces.rho_deter, spaces.rho_stoch,
                         spaces.rho_hidden, cfg.min_std, cfg.gru_norm, cfg.gru_update_bias)
        rho_feat, scalar = spaces.rho_feat, spaces.group.trivial
        self.reward_head = EquivariantMLP(rho_feat, scalar * cfg.reward_bins, spaces.rho_hidden,
                                          cfg.head_layers, out_gain=0.0)
        self.cont_head = EquivariantMLP(rho_feat, scalar, spaces.rho_hidden, cfg.head_layers)

    @property
    def rho_feat(self) -> Representation:
        return self.rssm.rho_feat

    def reward(self, feat: torch.Tensor) -> torch.Tensor:
        return TwoHot(self.reward_head(feat)).mean

    def cont(self, feat: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(wide(self.cont_head(feat)[..., 0]))

    def terms(self, batch: dict, noise: torch.Tensor | None = None) -> tuple[dict, State]:
        """The weighted terms of the world-model loss, per step (T, B), and the posterior states.

        Keys of ``batch``: "embed" (B, T, ρ_e.dim) or "image" (B, T, C, H, W) uint8; "action" (B, T, ρ_a.dim),
        a_{t-1} before observation t; "reward" (B, T), received on arriving at observation t;
        "cont" (B, T), 0 where observation t is terminal; "is_first" (B, T). ``noise`` (T, B, ρ_z.dim)
        drives the posterior samples (None: drawn). With ``burn_in`` K the first K steps only give
        the state the others start from: the terms and states are those of steps K … T − 1."""
        # time-major for the recurrence
        tm = self.obs_model.prepare({k: v.transpose(0, 1) for k, v in batch.items()})
        start, k = None, self.cfg.burn_in
        if k:
            context, tm = ({key: v[:k] for key, v in tm.items()}, {key: v[k:] for key, v in tm.items()})
            start = self.burn_in(context, None if noise is None else noise[:k])
            noise = None if noise is None else noise[k:]
        embed = self.obs_model.embed(tm)
        post, prior = self.rssm.observe(embed, wide(tm["action"]), tm["is_first"], start, noise)
        feat = post.feat
        c = self.cfg
        kl_dyn = gaussian_kl(post.mean.detach(), post.std.detach(), prior.mean, prior.std)
        kl_rep = gaussian_kl(post.mean, post.std, prior.mean.detach(), prior.std.detach())
        terms = {
            "obs": c.beta_pred * self.obs_model.loss(feat, tm, embed),
            "reward": c.beta_pred * -TwoHot(self.reward_head(feat)).log_prob(wide(tm["reward"])),  # eq. (7)
            "cont": c.beta_pred * -bernoulli_log_prob(self.cont_head(feat)[..., 0], wide(tm["cont"])),
            "dyn": c.beta_dyn * kl_dyn.clamp(min=c.free_nats),
            "rep": c.beta_rep * kl_rep.clamp(min=c.free_nats),
        }
        terms["_kl_dyn"], terms["_kl_rep"] = kl_dyn.detach(), kl_rep.detach()  # "_": metrics, not terms
        with torch.no_grad():
            terms["_obs_baseline"] = c.beta_pred * self.obs_model.baseline(tm, embed)
        return terms, post

    @torch.no_grad()
    def burn_in(self, context: dict, noise: torch.Tensor | None) -> State:
        """The posterior state after the time-major ``context`` steps, without a graph (its own
        expansion of the weights: one made here without grad must not serve the trained steps)."""
        embed, action = self.obs_model.embed(context), wide(context["action"])
        post = self.rssm.posterior(embed, action, context["is_first"], noise=noise)
        return State(post.h[-1], post.z[-1], post.mean[-1], post.std[-1])

    def loss(self, batch: dict, noise: torch.Tensor | None = None) -> tuple[torch.Tensor, dict, State]:
        """The world-model loss on a batch of sequences (keys as :meth:`terms`), its metrics and the
        posterior states."""
        terms, post = self.terms(batch, noise)
        loss = sum(v for k, v in terms.items() if not k.startswith("_")).mean()
        beta = self.cfg.beta_pred
        metrics = {
            "loss/world_model": loss.detach(), "loss/obs": terms["obs"].mean().detach() / beta,
            "loss/reward": terms["reward"].mean().detach() / beta,
            "loss/cont": terms["cont"].mean().detach() / beta,
            "kl_dyn": terms["_kl_dyn"].mean(), "kl_rep": terms["_kl_rep"].mean(),
            # what L_obs would be if the model predicted the batch's mean target: the bar it must beat
            "loss/obs_baseline": terms["_obs_baseline"].mean() / beta,
        }
        return loss, metrics, post

    def term_gradient_norms(self, batch: dict) -> dict:
        """‖∂ term / ∂ θ_RSSM‖ for each weighted term of the loss."""
        terms, _ = self.terms(batch)
        params = [p for p in self.rssm.parameters() if p.requires_grad]
        out = {}
        for name, term in terms.items():
            if name.startswith("_"):
                continue
            grads = torch.autograd.grad(term.mean(), params, retain_graph=True, allow_unused=True)
            out[f"grad_rssm/{name}"] = torch.linalg.vector_norm(
                torch.stack([torch.linalg.vector_norm(g.float()) for g in grads if g is not None]))
        return out
