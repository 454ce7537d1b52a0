"""Layer normalisation with gain and bias tied within each field.

A per-channel gain on a regular field would weight its |G| coordinates differently and break
equivariance; here every field has one gain, and the bias lives only on the
trivial part (one scalar per regular or trivial field). The mean is taken over the permutation
fields, whose coordinate sum is invariant, and subtracted only there; the scale is the RMS over all
coordinates, invariant for orthogonal ρ. For trivial and regular fields this is exactly
``nn.LayerNorm`` with tied affine parameters; for C_1 (Dreamer+) it *is* ``nn.LayerNorm``.
"""
from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from groups import Representation

from .expansion import BlockExpansion, Expandable
from .checks import check_features, check_representation


class EquivariantLayerNorm(Expandable):
    def __init__(self, rho: Representation, eps: float = 1e-5, affine: bool = True):
        super().__init__()
        check_representation(rho)
        self.rho_in = self.rho_out = rho
        self.eps = eps
        self.centered = np.concatenate([np.full(c.dim, c.is_permutation) for c in rho.components])
        self.all_permutation = bool(self.centered.all())
        self.register_buffer(
            "center_mask", torch.as_tensor(self.centered, dtype=torch.get_default_dtype()), persistent=False
        )
        # field index of every coordinate, to broadcast one gain per field
        field_of = np.repeat(np.arange(len(rho.components)), [c.dim for c in rho.components])
        self.register_buffer("field_of", torch.as_tensor(field_of), persistent=False)
        self.bias_expansion = BlockExpansion(rho.group.trivial, rho) if affine else None
        if affine:
            self.gain = nn.Parameter(torch.ones(len(rho.components)))
            self.bias_coefficients = nn.Parameter(torch.zeros(self.bias_expansion.n_coefficients))
        else:
            self.gain = self.bias_coefficients = None

    def _expand(self):
        return self.gain[self.field_of], self.bias_expansion(self.bias_coefficients)[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        weight, bias = self.expanded() if self.gain is not None else (None, None)
        d = self.rho_in.dim
        if self.all_permutation:
            return F.layer_norm(x, (d,), weight, bias, self.eps)
        dtype = x.dtype  # statistics in float32 at least, as F.layer_norm keeps them for bfloat16
        x = x.to(torch.promote_types(dtype, torch.float32))
        if self.centered.any():
            mask = self.center_mask.to(x.dtype)
            x = x - mask * ((x * mask).sum(-1, keepdim=True) / mask.sum())
        x = F.rms_norm(x, (d,), weight, self.eps)
        return (x if bias is None else x + bias).to(dtype)

    @torch.no_grad()
    def export(self) -> nn.LayerNorm:
        if not self.all_permutation:
            raise ValueError(
                f"{self.rho_in} has non-permutation fields, which this norm does not centre; "
                "nn.LayerNorm centres every coordinate, so there is no equivalent plain module"
            )
        out = nn.LayerNorm(self.rho_in.dim, eps=self.eps, elementwise_affine=self.gain is not None)
        if self.gain is not None:
            weight, bias = self._expand()
            out = out.to(device=weight.device, dtype=weight.dtype)
            out.weight.copy_(weight)
            out.bias.copy_(bias)
        return out
