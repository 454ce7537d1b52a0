"""From equivariant to invariant features: group pooling and the invariant projection."""
from __future__ import annotations

import numpy as np
import torch
from torch import nn

from groups import Representation, intertwiner_basis

from .checks import check_features, check_representation


class GroupPooling(nn.Module):
    """Each regular field (|G| coordinates) → one invariant scalar, by max or mean over the field.

    ρ_r(g) permutes a field's coordinates, so any symmetric reduction of them is invariant.
    """

    def __init__(self, rho: Representation, reduce: str = "max"):
        super().__init__()
        check_representation(rho)
        regular = rho.group.regular
        bad = sorted({c.name for c in rho.components if c != regular})
        if bad:
            raise ValueError(f"GroupPooling pools regular fields; {rho} also has {', '.join(bad)}")
        if reduce not in ("max", "mean"):
            raise ValueError(f"reduce must be 'max' or 'mean', got {reduce!r}")
        self.rho_in = rho
        self.rho_out = rho.group.trivial * len(rho.components)
        self.reduce = reduce

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        fields = x.unflatten(-1, (len(self.rho_in.components), self.rho_in.group.order))
        return fields.amax(-1) if self.reduce == "max" else fields.mean(-1)


class InvariantProjection(nn.Module):
    """Orthogonal projection onto the invariant subspace {x : ρ(g)x = x ∀g}, in orthonormal coordinates.

    The output has one coordinate per copy of the trivial irrep in ρ (one per regular field: its
    mean times √|G|); standard and other non-trivial fields contribute nothing.
    """

    def __init__(self, rho: Representation):
        super().__init__()
        check_representation(rho)
        basis = intertwiner_basis(rho.group.trivial, rho)[:, :, 0]  # (m, d), orthogonal rows
        if len(basis) == 0:
            raise ValueError(f"{rho} has no invariant subspace: the projection would be empty")
        basis = basis / np.linalg.norm(basis, axis=1, keepdims=True)
        self.rho_in = rho
        self.rho_out = rho.group.trivial * len(basis)
        self._basis64 = torch.as_tensor(basis)
        self._cast: dict = {}

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        key = (x.device, x.dtype)
        if key not in self._cast:
            self._cast[key] = self._basis64.to(device=x.device, dtype=x.dtype)
        return x @ self._cast[key].T
