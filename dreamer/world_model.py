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
from groups import Group, Representation, direct_sum

from .config import ModelConfig, fields
from .distributions import TwoHot, bernoulli_log_prob, gaussian_kl, symlog, wide
from .networks import ConvDecoder, ConvEncoder
from .rssm import RSSM, State


class EmbeddingPrediction(nn.Module):
    """ê_t = f(h_t, z_t) ∈ ρ_e, loss 1 − cos(ê_t, e_t) against the cached frame-averaged embedding (eq. 7)."""

    def __init__(self, rho_feat: Representation, rho_image: Representation, vectors: dict[str, Representation],
                 rho_hidden: Representation, layers: int):
        super().__init__()
        self.vectors = dict(vectors)
        self.rho_embed = direct_sum(rho_image, *self.vectors.values())
        self.image_dim = rho_image.dim
        self.predictor = EquivariantMLP(rho_feat, self.rho_embed, hidden=rho_hidden, layers=layers)

    def embed(self, batch: dict) -> torch.Tensor:
        parts = [batch["embed"].float(), *(batch[k].float() for k in self.vectors)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, -1)

    def loss(self, feat: torch.Tensor, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        pred = wide(self.predictor(feat))
        d = self.image_dim
        loss = 1 - F.cosine_similarity(pred[..., :d], embed[..., :d], dim=-1)
        if self.vectors:
            loss = loss + (pred[..., d:] - embed[..., d:]).pow(2).sum(-1)
        return loss


class ImageReconstruction(nn.Module):
    """DreamerV3's pixel path: CNN encoder (trained with the model) and CNN decoder; vectors enter
    as symlog values and are decoded by an MLP."""

    def __init__(self, rho_feat: Representation, image_shape: tuple[int, int, int], depth: int,
                 vectors: dict[str, Representation], rho_hidden: Representation, layers: int):
        super().__init__()
        self.vectors = {k: rho.dim for k, rho in vectors.items()}
        self.encoder = ConvEncoder(image_shape, depth)
        self.decoder = ConvDecoder(rho_feat.dim, image_shape, depth)
        n_vector = sum(self.vectors.values())
        if n_vector:
            self.vector_decoder = EquivariantMLP(rho_feat, rho_feat.group.trivial * n_vector, rho_hidden, layers)
        self.rho_embed = rho_feat.group.trivial * (self.encoder.out_dim + n_vector)

    @staticmethod
    def _pixels(batch: dict) -> torch.Tensor:
        return batch["image"].float() / 255.0 - 0.5

    def _vectors(self, batch: dict) -> list[torch.Tensor]:
        return [symlog(batch[k].float()) for k in self.vectors]

    def embed(self, batch: dict) -> torch.Tensor:
        image = self._pixels(batch)
        features = self.encoder(image.flatten(0, 1)).unflatten(0, image.shape[:2])
        return torch.cat([features, *self._vectors(batch)], -1) if self.vectors else features

    def loss(self, feat: torch.Tensor, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        target = self._pixels(batch)
        recon = wide(self.decoder(feat.flatten(0, 1)).unflatten(0, feat.shape[:2]))
        loss = (recon - target).pow(2).flatten(2).sum(-1)
        if self.vectors:
            loss = loss + (wide(self.vector_decoder(feat)) - torch.cat(self._vectors(batch), -1)).pow(2).sum(-1)
        return loss


class WorldModel(nn.Module):
    def __init__(self, group: Group, rho_action: Representation, observation: str, cfg: ModelConfig,
                 rho_embed: Representation | None = None, image_shape: tuple[int, int, int] | None = None,
                 vectors: dict[str, Representation] | None = None):
        super().__init__()
        if rho_action.group is not group:
            raise ValueError(f"the action representation is of {rho_action.group}, the model's group is {group}")
        self.group, self.cfg = group, cfg
        reg = group.regular
        self.rho_hidden = reg * fields(cfg.units, group)
        rho_deter, rho_stoch = reg * fields(cfg.deter, group), reg * fields(cfg.stoch, group)
        rho_feat = rho_deter + rho_stoch
        vectors = dict(vectors or {})
        for key, rho in vectors.items():
            if rho.group is not group:
                raise ValueError(f"the representation of observation {key!r} is of {rho.group}, the model's group is {group}")
        if observation == "embedding":
            if rho_embed is None or rho_embed.group is not group:
                raise ValueError(f"embedding prediction needs rho_embed, a representation of {group}")
            self.obs_model = EmbeddingPrediction(rho_feat, rho_embed, vectors, self.rho_hidden, cfg.mlp_layers)
        elif observation == "image":
            if image_shape is None:
                raise ValueError("image reconstruction needs image_shape (C, H, W)")
            self.obs_model = ImageReconstruction(rho_feat, image_shape, cfg.cnn_depth, vectors, self.rho_hidden,
                                                 cfg.mlp_layers)
        else:
            raise ValueError(f"observation must be 'embedding' or 'image', got {observation!r}")
        self.rssm = RSSM(rho_action, self.obs_model.rho_embed, rho_deter, rho_stoch, self.rho_hidden, cfg.min_std)
        scalar = group.trivial
        self.reward_head = EquivariantMLP(rho_feat, scalar * cfg.reward_bins, self.rho_hidden, cfg.head_layers, out_gain=0.0)
        self.cont_head = EquivariantMLP(rho_feat, scalar, self.rho_hidden, cfg.head_layers)

    @property
    def rho_feat(self) -> Representation:
        return self.rssm.rho_feat

    def reward(self, feat: torch.Tensor) -> torch.Tensor:
        return TwoHot(self.reward_head(feat)).mean

    def cont(self, feat: torch.Tensor) -> torch.Tensor:
        return torch.sigmoid(wide(self.cont_head(feat)[..., 0]))

    def loss(self, batch: dict, noise: torch.Tensor | None = None) -> tuple[torch.Tensor, dict, State]:
        """The world-model loss on a batch of sequences, batch-major (B, T, …) as sampled from replay.

        Keys: "embed" (B, T, ρ_e.dim) or "image" (B, T, C, H, W) uint8; "action" (B, T, ρ_a.dim),
        a_{t-1} before observation t; "reward" (B, T), received on arriving at observation t;
        "cont" (B, T), 0 where observation t is terminal; "is_first" (B, T). ``noise`` (T, B, ρ_z.dim)
        drives the posterior samples (None: drawn). Returns the loss, metrics and the posterior states.
        """
        tm = {k: v.transpose(0, 1) for k, v in batch.items()}  # time-major for the recurrence
        embed = self.obs_model.embed(tm)
        post, prior = self.rssm.observe(embed, tm["action"].float(), tm["is_first"], noise=noise)
        feat = post.feat
        obs_loss = self.obs_model.loss(feat, tm, embed)
        reward_loss = -TwoHot(self.reward_head(feat)).log_prob(tm["reward"].float())
        cont_loss = -bernoulli_log_prob(self.cont_head(feat)[..., 0], tm["cont"].float())
        kl_dyn = gaussian_kl(post.mean.detach(), post.std.detach(), prior.mean, prior.std)
        kl_rep = gaussian_kl(post.mean, post.std, prior.mean.detach(), prior.std.detach())
        c = self.cfg
        loss = (
            c.beta_pred * (obs_loss + reward_loss + cont_loss)
            + c.beta_dyn * kl_dyn.clamp(min=c.free_nats)
            + c.beta_rep * kl_rep.clamp(min=c.free_nats)
        ).mean()
        metrics = {
            "loss/world_model": loss.detach(), "loss/obs": obs_loss.mean().detach(),
            "loss/reward": reward_loss.mean().detach(), "loss/cont": cont_loss.mean().detach(),
            "kl_dyn": kl_dyn.mean().detach(), "kl_rep": kl_rep.mean().detach(),
        }
        return loss, metrics, post
