"""The distributions and transforms of DreamerV3 (Hafner et al., 2025) used by the world model and
actor-critic: symlog, two-hot categorical regression, diagonal Gaussians and their KL.

Every function computes in float32 at least: under bfloat16 autocast the networks' outputs arrive
in bf16 (8 bits of mantissa), which would be too coarse for log-probabilities and KLs."""
from __future__ import annotations

import math

import torch
import torch.nn.functional as F


def wide(x: torch.Tensor) -> torch.Tensor:
    """``x`` in float32, or as it is when already float32 or float64."""
    return x if x.dtype in (torch.float32, torch.float64) else x.float()


def symlog(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.log1p(x.abs())


def symexp(x: torch.Tensor) -> torch.Tensor:
    return torch.sign(x) * torch.expm1(x.abs())


class TwoHot:
    """A categorical over fixed bins in symlog space; the target y is spread over its two nearest bins."""

    def __init__(self, logits: torch.Tensor, low: float = -20.0, high: float = 20.0):
        self.logits = logits = wide(logits)
        self.bins = torch.linspace(low, high, logits.shape[-1], device=logits.device, dtype=logits.dtype)

    @property
    def mean(self) -> torch.Tensor:
        return symexp((self.logits.softmax(-1) * self.bins).sum(-1))

    def log_prob(self, target: torch.Tensor) -> torch.Tensor:
        y = symlog(target).clamp(self.bins[0], self.bins[-1])
        step = self.bins[1] - self.bins[0]
        pos = ((y - self.bins[0]) / step).clamp(0, len(self.bins) - 1)
        below = pos.floor().long().clamp(max=len(self.bins) - 2)
        frac = pos - below
        logp = self.logits.log_softmax(-1)
        lo = logp.gather(-1, below[..., None])[..., 0]
        hi = logp.gather(-1, (below + 1)[..., None])[..., 0]
        return (1 - frac) * lo + frac * hi


def gaussian_kl(mean_q, std_q, mean_p, std_p) -> torch.Tensor:
    """KL(N(mean_q, std_q²) ‖ N(mean_p, std_p²)) summed over the last dimension."""
    mean_q, std_q, mean_p, std_p = map(wide, (mean_q, std_q, mean_p, std_p))
    var_ratio = (std_q / std_p) ** 2
    return 0.5 * (var_ratio + ((mean_q - mean_p) / std_p) ** 2 - 1 - torch.log(var_ratio)).sum(-1)


def gaussian_log_prob(x, mean, std) -> torch.Tensor:
    x, mean, std = map(wide, (x, mean, std))
    return (-0.5 * ((x - mean) / std) ** 2 - torch.log(std) - 0.5 * math.log(2 * math.pi)).sum(-1)


def gaussian_entropy(std) -> torch.Tensor:
    return (torch.log(wide(std)) + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)


def bernoulli_log_prob(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    return -F.binary_cross_entropy_with_logits(wide(logits), wide(target), reduction="none")
