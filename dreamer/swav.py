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

import math

import torch
import torch.nn.functional as F
from torch import nn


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
