"""The equivariant SwAV objective (app. B, eqs. 10–12): DreamerPro's prototypes, clustered per fibre.

A feature x ∈ ρ_r^F (F regular fields of a group G, laid out field by field) has |G| *fibres*: the
vectors x_{·,j} = (x_{1,j}, …, x_{F,j}) ∈ R^F, one per coordinate j of the regular representation.
ρ_r(g) permutes the coordinates of every field in the same way, so it permutes the fibres. Scoring
every fibre against the same K prototypes c_k ∈ R^F (eq. 10) therefore permutes the fibres'
assignments with g, the Sinkhorn-Knopp targets too (they treat the batch's fibres symmetrically), and
a loss summed over the fibres is invariant — no invariant pooling is needed.

From DreamerPro (Deng et al. 2022; its public code, ``fdeng18/dreamer-pro``): prototypes and every
fibre L2-normalised before scoring, softmax temperature τ = 0.1, Sinkhorn-Knopp in the log domain
with ε = 0.0125 (its DMC setting) and 3 iterations, targets from a momentum copy of the encoder and
projection (the caller's), both losses as cross-entropies (eqs. 11 and 12 as printed omit the minus
sign of a loss to minimise).
"""
from __future__ import annotations

import copy
import math

import torch
import torch.nn.functional as F
from torch import nn

from .world_model import ObservationModel


def fibres(x: torch.Tensor, order: int) -> torch.Tensor:
    """(..., F·|G|) in ρ_r^F → (..., |G|, F): fibre j holds coordinate j of every field."""
    return x.unflatten(-1, (-1, order)).transpose(-1, -2)


def sinkhorn(scores: torch.Tensor, eps: float, iterations: int) -> torch.Tensor:
    """Balanced soft assignments of N samples to K prototypes from ``scores`` (N, K) (SwAV's
    Sinkhorn-Knopp, in the log domain): each row sums to 1, each column tends to N / K."""
    n, k = scores.shape
    log_q = torch.log_softmax((scores / eps).flatten(), 0).view(n, k)
    for _ in range(iterations):
        log_q = log_q - torch.logsumexp(log_q, 0, keepdim=True) - math.log(k)  # prototypes: mass 1/K each
        log_q = log_q - torch.logsumexp(log_q, 1, keepdim=True) - math.log(n)  # samples: mass 1/N each
    return torch.exp(log_q + math.log(n))


class Prototypes(nn.Module):
    """K learnable prototypes in R^F that score every fibre of a feature in ρ_r^F (eq. 10)."""

    def __init__(self, fields: int, order: int, count: int, temperature: float = 0.1):
        super().__init__()
        self.order, self.temperature = order, temperature
        self.weight = nn.Parameter(F.normalize(torch.randn(count, fields), dim=-1))

    def scores(self, x: torch.Tensor) -> torch.Tensor:
        """Cosines between every fibre of ``x`` (..., F·|G|) and every prototype: (..., |G|, K)."""
        return F.normalize(fibres(x, self.order), dim=-1) @ F.normalize(self.weight, dim=-1).T

    def log_probs(self, x: torch.Tensor) -> torch.Tensor:
        """log softmax_k (x_f · c_k / τ) per fibre (eq. 10): (..., |G|, K)."""
        return torch.log_softmax(self.scores(x) / self.temperature, -1)  # eq. (10)

    @torch.no_grad()
    def targets(self, x: torch.Tensor, eps: float = 0.0125, iterations: int = 3) -> torch.Tensor:
        """Sinkhorn-Knopp assignments w of every fibre of the batch ``x`` (..., F·|G|), balanced over
        all of them together: (..., |G|, K)."""
        s = self.scores(x)
        return sinkhorn(s.flatten(0, -2), eps, iterations).view(s.shape)


def swapped_loss(log_p1: torch.Tensor, log_p2: torch.Tensor, w1: torch.Tensor,
                 w2: torch.Tensor) -> torch.Tensor:
    """½ Σ_f Σ_k −(w¹ log v² + w² log v¹) per sample (eqs. 11 and 12): each view's assignments predicted
    from the other's scores (L_swav: two views of the image; L_temp: the latent against the image).
    Inputs (..., |G|, K); returns (...)."""
    return -0.5 * ((w1 * log_p2).sum((-1, -2)) + (w2 * log_p1).sum((-1, -2)))  # eqs. (11), (12)


def shift(images: torch.Tensor, offsets: torch.Tensor, pad: int) -> torch.Tensor:
    """Each sequence of ``images`` (T, B, C, H, W) moved by its integer ``offsets`` (B, 2) = (dx, dy)
    in [−pad, pad], the border replicated (DrQ's and DreamerPro's random shift, the same along time)."""
    T, B, C, H, W = images.shape
    padded = F.pad(images.flatten(0, 1), (pad,) * 4, mode="replicate").unflatten(0, (T, B))
    out = torch.empty_like(images)
    for b in range(B):
        dx, dy = (int(v) for v in offsets[b])
        out[:, b] = padded[:, b, :, pad - dy:pad - dy + H, pad - dx:pad - dx + W]
    return out


class SwAVPrediction(ObservationModel):
    """The equivariant SwAV observation model (app. B, fig. 10), DreamerPro's made equivariant.

    A CNN trained with the model, frame averaged over the group (:class:`equinn.FrameAveraging`),
    embeds each image into x ∈ ρ_r^{F_x}; that embedding (and any vectors) is what the posterior
    reads. The loss takes two views of each sequence, shifted by random offsets, projects their x
    and the latent feature s_t to ρ_r^P and scores them against the prototypes per fibre: L_swav
    predicts each view's Sinkhorn-Knopp assignments from the other's scores, L_temp both from the
    latent's (eqs. 11–12); DreamerPro's norm term (``swav_norm``, off by default as in its DMC runs)
    keeps every fibre of the projections near unit length. The targets come from a momentum copy
    of the encoder and its projection (updated by :meth:`after_update`), and the prototypes learn
    only after ``swav_freeze`` updates (both as DreamerPro). Vectors are predicted with a squared
    error, as in :class:`EmbeddingPrediction`.
    """

    def __init__(self, spaces, image_shape: tuple[int, int, int], cfg):
        from equinn import EquivariantLinear, EquivariantMLP, FrameAveraging
        from groups import direct_sum

        from .config import regular_fields
        from .networks import ConvEncoder

        super().__init__()
        G, self.cfg = spaces.group, cfg
        self.order, self.vectors = G.order, dict(spaces.vectors)
        fields = regular_fields(cfg.units, G, cfg.field_multiple)
        conv = ConvEncoder(image_shape, cfg.cnn_depth)
        self.encoder = FrameAveraging(nn.Sequential(conv, nn.Linear(conv.out_dim, fields)), G, fields)
        rho_x, rho_p = self.encoder.rho_out, G.regular * cfg.swav_dim
        self.image_dim = rho_x.dim
        self.rho_embed = direct_sum(rho_x, *self.vectors.values())
        self.obs_proj = EquivariantLinear(rho_x, rho_p)
        self.feat_proj = EquivariantLinear(spaces.rho_feat, rho_p)
        self.prototypes = Prototypes(cfg.swav_dim, G.order, cfg.swav_prototypes, cfg.swav_temperature)
        self.momentum = nn.ModuleDict({"encoder": copy.deepcopy(self.encoder),
                                       "obs_proj": copy.deepcopy(self.obs_proj)}).requires_grad_(False)
        if self.vectors:
            rho_vectors = direct_sum(*self.vectors.values())
            self.vector_head = EquivariantMLP(spaces.rho_feat, rho_vectors, spaces.rho_hidden, cfg.mlp_layers)
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        self.prototypes.weight.register_hook(lambda grad: grad * (self.updates >= cfg.swav_freeze))

    @staticmethod
    def _pixels(images: torch.Tensor) -> torch.Tensor:
        return images.float() / 255.0 - 0.5

    def _x(self, encoder, pixels: torch.Tensor) -> torch.Tensor:
        return encoder(pixels.flatten(0, 1)).unflatten(0, pixels.shape[:2])

    def prepare(self, tm: dict) -> dict:
        """The batch (time-major) with its two views, ``view1`` and ``view2``: each sequence shifted by
        offsets drawn uniformly in [−swav_shift, swav_shift]² (with ``swav_shift=0`` both views are the
        images, and the loss is a function of the batch alone — how its invariance is tested: a drawn
        shift is equivariant only in distribution)."""
        pixels, pad = self._pixels(tm["image"]), self.cfg.swav_shift
        if not pad:
            return {**tm, "view1": pixels, "view2": pixels}
        offsets = torch.randint(-pad, pad + 1, (2, pixels.shape[1], 2))
        return {**tm, "view1": shift(pixels, offsets[0], pad), "view2": shift(pixels, offsets[1], pad)}

    def embed(self, batch: dict) -> torch.Tensor:
        """x of the first view while training (:meth:`prepare`), of the image itself when acting."""
        pixels = batch["view1"] if "view1" in batch else self._pixels(batch["image"])
        parts = [self._x(self.encoder, pixels), *(batch[k].float() for k in self.vectors)]
        return parts[0] if len(parts) == 1 else torch.cat(parts, -1)

    def loss(self, feat: torch.Tensor, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            m = self.momentum
            w1 = self.prototypes.targets(m["obs_proj"](self._x(m["encoder"], batch["view1"])),
                                         self.cfg.swav_eps, self.cfg.swav_iterations)
            w2 = self.prototypes.targets(m["obs_proj"](self._x(m["encoder"], batch["view2"])),
                                         self.cfg.swav_eps, self.cfg.swav_iterations)
        x1, x2 = embed[..., :self.image_dim], self._x(self.encoder, batch["view2"])
        p1, p2, py = self.obs_proj(x1), self.obs_proj(x2), self.feat_proj(feat)
        lp1, lp2, lpy = (self.prototypes.log_probs(p) for p in (p1, p2, py))
        loss = swapped_loss(lp1, lp2, w1, w2) + swapped_loss(lpy, lpy, w1, w2)  # L_swav + L_temp
        if self.cfg.swav_norm:
            norms = [fibres(p, self.order).norm(dim=-1) for p in (p1, p2, py)]
            loss = loss + self.cfg.swav_norm * sum((n - 1).pow(2).mean(-1) for n in norms)
        if self.vectors:
            target = embed[..., self.image_dim:].float()
            loss = loss + (self.vector_head(feat).float() - target).pow(2).sum(-1)
        return loss

    def baseline(self, batch: dict, embed: torch.Tensor) -> torch.Tensor:
        """L_swav + L_temp of predictions that ignore the input (uniform over the K prototypes): each
        fibre's targets sum to 1, so each swapped loss is |G| log K, whatever the targets — no need
        to run the momentum encoder again for it."""
        value = 2 * self.order * math.log(self.cfg.swav_prototypes)
        return torch.full(embed.shape[:-1], value, device=embed.device)

    @torch.no_grad()
    def after_update(self) -> None:
        """The momentum copy moves ``swav_momentum`` of the way to the trained encoder and projection."""
        self.updates += 1
        for name, online in (("encoder", self.encoder), ("obs_proj", self.obs_proj)):
            for slow, fast in zip(self.momentum[name].parameters(), online.parameters()):
                slow.lerp_(fast, self.cfg.swav_momentum)
