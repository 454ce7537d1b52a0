"""A cheaper product for maps out of regular fields when every irreducible is a sign (C_2, D_1, D_2).

For a group whose real irreducibles are all one-dimensional — C_2, D_1 and D_2, the reflection
groups of the DMC tasks — the character table H (|G| × |G|, entries ±1) diagonalises the regular
representation: H ρ_r(g) = diag(χ(g)) H. In that basis (u = H x per field) an equivariant map
from regular fields to regular fields and one-dimensional irreps splits into |G| independent
blocks D_χ, one per character, each reading only the χ-coordinates u_χ of the input:

    regular output field o:   y_o = Hᵀ v_o,   v_χ = u_χ D_χ,  D_χ[i, o] = (H W_oi Hᵀ)_χχ / |G|²
    output irrep c of type χ: y_c = v_χ[c],   D_χ[i, c] = W_ci · χ / |G|   (W_ci = α χᵀ, Schur)

so the product costs 1/|G| of the dense one plus a transform of the input and of the regular
outputs: butterflies of sums and differences (fast Walsh–Hadamard), memory-bound. ``pays``
weighs the two, so narrow layers (the actor's mean, the continue logit, the latent's statistics)
stay dense, and so does the world model's batch of 16 inside its time loop (``MIN_ROWS``; the
imagination's 1024 rows per step take the block form). Both paths compute the same map; in
floating point they differ by rounding (tests/test_linear.py compares them).
"""
from __future__ import annotations

import numpy as np
import torch

from groups import Representation

MIN_ROWS = 512
# The transforms are elementwise sums and differences, memory-bound: on the 2-core CPU of our
# measurements one coordinate transformed costs about what 64 multiply-adds of a GEMM do, the value
# at which the narrow layers (latent statistics, actor mean) stay dense and the wide ones do not;
# benchmarks/equinn_speed.py records the layers that take the block form.
TRANSFORM_COST = 64


class SignFourier:
    """The block-diagonal form of maps ``regular * F_in → regular * F_out ⊕ 1-D irreps`` (module docstring)."""

    def __init__(self, rho_in: Representation, rho_out: Representation):
        if not SignFourier.applies(rho_in, rho_out):
            raise ValueError(f"no character-basis form for {rho_in} → {rho_out}")
        group = rho_in.group
        n = self.n = group.order
        self.f_in = rho_in.dim // n
        # H[χ, h] = χ(h): rows are the characters of the one-dimensional irreps
        self.table = np.stack([irrep.matrices[:, 0, 0] for irrep in group.irreps])
        regular = group.regular.matrices
        for g in range(n):  # H ρ_r(g) Hᵀ = |G| diag(χ(g)), exactly (integers)
            assert np.array_equal(self.table @ regular[g] @ self.table.T, n * np.diag(self.table[:, g]))
        # The group is (Z_2)^k: with generators b_j, element walsh[i] = Π_{j ∈ bits(i)} b_j and
        # character χ at position p (bit j set where χ(b_j) = −1), H is Sylvester's Hadamard
        # matrix, so H x is k butterfly stages of sums and differences (_walsh).
        columns = [tuple(self.table[:, g]) for g in range(n)]  # an element's values under every χ
        self.walsh, generators = [columns.index((1,) * n)], []
        for g in range(n):
            if g not in self.walsh:
                generators.append(g)
                self.walsh += [columns.index(tuple(self.table[:, o] * self.table[:, g])) for o in self.walsh]
        assert sorted(self.walsh) == list(range(n))
        self.position = [sum(1 << j for j, b in enumerate(generators) if self.table[chi, b] < 0) for chi in range(n)]
        self.element_position = [self.walsh.index(g) for g in range(n)]
        # the output's coordinates: the regular fields', then each character's irreps
        fields, irreps = [], [[] for _ in range(n)]
        for c, o in zip(rho_out.components, rho_out.offsets):
            if c.dim == 1:
                irreps[_character_index(self.table, c)].append(o)
            else:
                fields.append(np.arange(o, o + n))
        self.f_out = len(fields)
        self.field_rows = np.concatenate(fields) if fields else np.zeros(0, dtype=np.int64)
        self.irrep_rows = [np.array(rows, dtype=np.int64) for rows in irreps]
        order = np.concatenate([self.field_rows, *self.irrep_rows])
        self.layout = None if np.array_equal(order, np.arange(rho_out.dim)) else np.argsort(order)
        self._cast: dict = {}

    @staticmethod
    def applies(rho_in: Representation, rho_out: Representation) -> bool:
        """Every irrep of the group is a sign, ρ_in is regular fields, ρ_out regular fields and 1-D irreps."""
        group = rho_in.group
        signs_only = all(irrep.dim == 1 for irrep in group.irreps) and len(group.irreps) == group.order
        return (group.order > 1 and signs_only
                and all(c == group.regular for c in rho_in.components)
                and all(c == group.regular or c.dim == 1 for c in rho_out.components))

    @staticmethod
    def pays(rho_in: Representation, rho_out: Representation) -> bool:
        """The block form saves (1 − 1/|G|) of the dense multiply-adds per row and transforms the
        input and the regular outputs; worth it where the first outweighs the second."""
        saved = rho_in.dim * rho_out.dim * (1 - 1 / rho_in.group.order)
        transformed = rho_in.dim + sum(c.dim for c in rho_out.components if c.dim > 1)
        return saved >= TRANSFORM_COST * transformed

    def _constants(self, like: torch.Tensor):
        key = (like.device, like.dtype)
        if key not in self._cast:
            index = lambda a: torch.as_tensor(a, device=like.device)  # noqa: E731
            self._cast[key] = (torch.tensor(self.table, dtype=like.dtype, device=like.device),
                               index(self.field_rows), [index(rows) for rows in self.irrep_rows],
                               None if self.layout is None else index(self.layout))
        return self._cast[key]

    def blocks(self, weight: torch.Tensor) -> list[torch.Tensor | None]:
        """D_χ (F_in, F_out + irreps of type χ) for each character, from the dense W (ρ_out.dim, ρ_in.dim);
        None for a character that no output reads."""
        h, field_rows, irrep_rows, _ = self._constants(weight)
        n = self.n
        per_field = weight.view(-1, self.f_in, n)
        regular = None
        if self.f_out:  # |G| a power of two: the scalings are exact
            w = per_field[field_rows].view(self.f_out, n, self.f_in, n)
            regular = torch.einsum("ca,oaib,cb->cio", h, w, h) / (n * n)
        blocks = []
        for chi, rows in enumerate(irrep_rows):
            parts = [] if regular is None else [regular[chi]]
            if len(rows):
                parts.append(torch.einsum("rib,b->ir", per_field[rows], h[chi]) / n)
            blocks.append(None if not parts else parts[0] if len(parts) == 1 else torch.cat(parts, 1))
        return blocks

    def apply(self, x: torch.Tensor, blocks: list[torch.Tensor | None], bias: torch.Tensor | None) -> torch.Tensor:
        _, _, _, layout = self._constants(x)
        fields = x.reshape(-1, self.f_in, self.n).unbind(-1)  # (unbind's backward is one stack, no zero fill)
        wanted = [chi for chi, b in enumerate(blocks) if b is not None]
        # u_χ = Σ_g χ(g) x_g per field, only for the characters some output reads
        u = _walsh([fields[g] for g in self.walsh], [self.position[chi] for chi in wanted])
        v = {chi: u_chi @ blocks[chi] for chi, u_chi in zip(wanted, u)}  # (N, F_out + irreps of χ)
        parts = []
        if self.f_out:  # y_g = Σ_χ χ(g) v_χ per field: the same butterfly
            by_position = [None] * self.n
            for chi, p in enumerate(self.position):
                by_position[p] = v[chi][:, : self.f_out]
            by_element = _walsh(by_position, self.element_position)
            parts.append(torch.stack(by_element, -1).flatten(1))
        parts += [v[chi][:, self.f_out:] for chi, rows in enumerate(self.irrep_rows) if len(rows)]
        y = parts[0] if len(parts) == 1 else torch.cat(parts, 1)
        if layout is not None:
            y = y[:, layout]
        y = y.reshape(*x.shape[:-1], y.shape[-1])
        return y if bias is None else y + bias


def _walsh(parts: list[torch.Tensor], wanted) -> list[torch.Tensor]:
    """Σ_i (−1)^popcount(i & p) parts[i] for each position p in ``wanted``: the stages of the fast
    Walsh–Hadamard transform, computing only what those positions need (elementwise, no GEMM)."""
    memo: dict = {}

    def at(stage: int, i: int) -> torch.Tensor:
        if stage == 0:
            return parts[i]
        if (stage, i) not in memo:
            bit = 1 << (stage - 1)
            low, high = at(stage - 1, i & ~bit), at(stage - 1, i | bit)
            memo[stage, i] = low - high if i & bit else low + high
        return memo[stage, i]

    stages = len(parts).bit_length() - 1
    return [at(stages, p) for p in wanted]


def _character_index(table: np.ndarray, irrep: Representation) -> int:
    (index,) = np.flatnonzero((table == irrep.matrices[:, 0, 0]).all(1))
    return int(index)
