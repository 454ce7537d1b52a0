"""A cheaper product for maps between regular fields when every irreducible is a sign (C_2, D_1, D_2).

For a group whose real irreducibles are all one-dimensional — C_1, C_2, D_1 and D_2, the
reflection groups of the DMC tasks — the character table H (|G| × |G|, entries ±1) diagonalises
the regular representation: H ρ_r(g) = diag(χ(g)) H. A map W between regular fields that commutes
with ρ_r is therefore, in that basis, |G| independent blocks D_χ (F_out × F_in), one per character:

    W x = Hᵀ D (H x),    D_χ = (H W Hᵀ)_χχ / |G|²  (the χ-diagonal block; the others are 0),

with H applied per field. The product then costs 1/|G| of the dense one plus two ±1 transforms
per field (memory-bound), which pays at the batch sizes of imagination and critic training and
not for the batch of 16 inside the world model's time loop, where the dense product stays. The
threshold ``MIN_ROWS`` is where the two broke even on the 2-core CPU of our measurements (D_1
724→724, forward+backward: 1.0× at 256 rows, 1.05× at 512, 1.25× from 4096; D_2 1.6× at 512;
``benchmarks/equinn_speed.py`` records the 16384-row figures). Both paths compute the same
map; in floating point they differ by rounding (tests/test_linear.py compares them).
"""
from __future__ import annotations

import numpy as np
import torch

from groups import Representation

MIN_ROWS = 512


class SignFourier:
    """The block-diagonal form of maps ``regular * F_in → regular * F_out`` (see the module docstring)."""

    def __init__(self, rho_in: Representation, rho_out: Representation):
        group = rho_in.group
        self.order = group.order
        self.f_in, self.f_out = rho_in.dim // group.order, rho_out.dim // group.order
        # H[χ, h] = χ(h): rows are the characters of the one-dimensional irreps
        self.table = np.stack([irrep.matrices[:, 0, 0] for irrep in group.irreps])
        regular = group.regular.matrices
        for g in range(group.order):  # H ρ_r(g) Hᵀ = |G| diag(χ(g)), exactly (integers)
            assert np.array_equal(self.table @ regular[g] @ self.table.T, group.order * np.diag(self.table[:, g]))
        self._cast: dict = {}

    @staticmethod
    def applies(rho_in: Representation, rho_out: Representation) -> bool:
        group = rho_in.group
        signs_only = all(irrep.dim == 1 for irrep in group.irreps) and len(group.irreps) == group.order
        return (group.order > 1 and signs_only
                and all(c == group.regular for c in rho_in.components + rho_out.components))

    def _h(self, like: torch.Tensor) -> torch.Tensor:
        key = (like.device, like.dtype)
        if key not in self._cast:
            self._cast[key] = torch.tensor(self.table, dtype=like.dtype, device=like.device)
        return self._cast[key]

    def blocks(self, weight: torch.Tensor) -> torch.Tensor:
        """D (|G|, F_in, F_out) from the dense W (F_out·|G|, F_in·|G|), transposed for ``x @ D``."""
        h, n = self._h(weight), self.order
        w = weight.view(self.f_out, n, self.f_in, n)
        # D_χ[o, i] = Σ_{a, b} χ(a) W[(o, a), (i, b)] χ(b) / |G|²  (|G| a power of two: exact scaling)
        return torch.einsum("ca,oaib,cb->cio", h, w, h) / (n * n)

    def apply(self, x: torch.Tensor, blocks: torch.Tensor, bias: torch.Tensor | None) -> torch.Tensor:
        h, n = self._h(x), self.order
        # H per field, then character-major so that each character's GEMM reads contiguous rows
        # (a small product and one copy: measured faster here than ±1 butterflies for |G| = 4)
        u = (x.reshape(-1, self.f_in, n) @ h.T).permute(2, 0, 1).contiguous()
        v = torch.bmm(u, blocks)                                          # (χ, N, F_out)
        y = (v.permute(1, 2, 0) @ h).reshape(*x.shape[:-1], self.f_out * n)  # Hᵀ per field
        return y if bias is None else y + bias
