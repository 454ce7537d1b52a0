"""Equivariant nonlinearities (§2): pointwise on permutation fields, norm-gated on the rest."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from groups import Representation

from .checks import check_features, check_representation


class PointwiseNonlinearity(nn.Module):
    """fn applied to every coordinate; equivariant because ρ(g) only permutes coordinates.

    Valid for trivial and regular fields (any permutation representation). A sign or rotation
    field would break it (fn(−x) ≠ −fn(x) in general), so those are refused: use :class:`NormNonlinearity`.
    """

    def __init__(self, rho: Representation, fn: nn.Module | None = None):
        super().__init__()
        check_representation(rho)
        bad = sorted({c.name for c in rho.components if not c.is_permutation})
        if bad:
            raise ValueError(
                f"a pointwise nonlinearity is equivariant only on permutation fields (trivial, regular); "
                f"{rho} has {', '.join(bad)}: use NormNonlinearity for those"
            )
        self.rho_in = self.rho_out = rho
        self.fn = fn if fn is not None else nn.SiLU()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        return self.fn(x)

    def export(self) -> nn.Module:
        return self.fn


class NormNonlinearity(nn.Module):
    """Each field x ↦ x · σ(‖x‖ − b), one learned b per field.

    ‖ρ(g)x‖ = ‖x‖ for orthogonal ρ, so the gate is invariant and the output transforms like x, for
    any field type (standard, rotation irreps, sign irreps). Smooth, and no division by ‖x‖.
    """

    def __init__(self, rho: Representation, bias_init: float = 0.0):
        super().__init__()
        check_representation(rho)
        self.rho_in = self.rho_out = rho
        dims = np.array([c.dim for c in rho.components])
        self.field_dims = sorted(set(dims.tolist()))
        for d in self.field_dims:
            idx = np.concatenate(
                [np.arange(o, o + d) for o, c in zip(rho.offsets, rho.components) if c.dim == d]
            )
            self.register_buffer(f"index_{d}", torch.as_tensor(idx), persistent=False)
        self.bias = nn.Parameter(torch.full((len(dims),), float(bias_init)))
        # fields of each dim in the order they are gathered, for the per-field bias
        self.register_buffer(
            "field_order",
            torch.as_tensor(np.concatenate([np.flatnonzero(dims == d) for d in self.field_dims])),
            persistent=False,
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        out = torch.empty_like(x)
        start = 0
        for d in self.field_dims:
            index = getattr(self, f"index_{d}")
            fields = x.index_select(-1, index).unflatten(-1, (-1, d))
            m = fields.shape[-2]
            b = self.bias[self.field_order[start : start + m]]
            gate = torch.sigmoid(torch.linalg.vector_norm(fields, dim=-1, keepdim=True) - b[:, None])
            out.index_copy_(-1, index, (fields * gate).flatten(-2))
            start += m
        return out
