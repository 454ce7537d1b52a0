"""The real Fourier transform of C_n and D_n: the orthogonal change of basis that splits the regular
representation into its irreducibles.

ρ_r contains every real irrep ψ of dimension d with multiplicity m = d / dim End(ψ) (Schur): D_n's
irreps and C_n's one-dimensional ones are absolutely irreducible (End = ℝ, m = d); C_n's
two-dimensional ones are of complex type (End = ℂ, m = 1). An orthogonal Q (|G| × |G|) whose rows
are m orthonormal intertwiners ρ_r → ψ per irrep satisfies

    Q ρ_r(g) Qᵀ = ⊕_ψ (ψ(g) ⊗ I_m)      (rows of each ψ ordered (k, c): dimension k, copy c),

so an equivariant map between regular fields becomes, in these coordinates, one small matrix per
irrep (``equinn.fourier``): the dense product's |G|² multiply-adds per field pair shrink to
Σ_ψ d·m² (absolutely irreducible) or 4 (complex type) — for D_2 4 instead of 16, for D_4 12
instead of 64, for C_4 6 instead of 16.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .group import Group
from .intertwiner import component_basis
from .representation import Representation, endomorphism_dim


@dataclass(frozen=True)
class IrrepBlock:
    """Where one irrep ψ sits in the Fourier coordinates: rows ``start … start + dim·copies`` of Q,
    ordered (k, c); ``complex_type`` when End(ψ) = ℂ (then copies = 1)."""

    irrep: Representation
    start: int
    dim: int
    copies: int
    complex_type: bool

    @property
    def stop(self) -> int:
        return self.start + self.dim * self.copies


@functools.cache
def fourier_basis(group: Group) -> tuple[np.ndarray, tuple[IrrepBlock, ...]]:
    """Q (|G| × |G|, orthogonal, float64) and the block of each irrep, in ``group.irreps`` order."""
    rows, blocks, start = [], [], 0
    for psi in group.irreps:
        basis = component_basis(group.regular, psi)  # (dim Hom = m·e, d, |G|)
        e = endomorphism_dim(psi)
        copies = psi.dim // e
        chosen: list[np.ndarray] = []
        for a in basis:  # Gram–Schmidt in ⟨A, B⟩ = tr(A Bᵀ): orthogonal intertwiners have orthogonal rows
            for b in chosen:
                a = a - np.sum(a * b) * b
            if len(chosen) < copies and np.sum(a * a) > 1e-9:
                chosen.append(a / np.sqrt(np.sum(a * a) / psi.dim))  # A Aᵀ = I
        assert len(chosen) == copies, (group, psi)
        rows += [chosen[c][k] for k in range(psi.dim) for c in range(copies)]
        blocks.append(IrrepBlock(psi, start, psi.dim, copies, e == 2))
        start += psi.dim * copies
    q = np.array(rows)
    assert q.shape == (group.order, group.order)
    assert np.allclose(q @ q.T, np.eye(group.order), atol=1e-12)
    for g in range(group.order):
        expected = np.zeros((group.order, group.order))
        for b in blocks:
            expected[b.start:b.stop, b.start:b.stop] = np.kron(b.irrep.matrices[g], np.eye(b.copies))
        assert np.allclose(q @ group.regular.matrices[g] @ q.T, expected, atol=1e-12), (group, g)
    q.setflags(write=False)
    return q, tuple(blocks)


def irrep_type(rho: Representation) -> Representation | None:
    """The irrep of ``rho.group`` whose matrices ``rho`` has exactly (an atomic ρ in the irrep's own
    basis, e.g. ``G.standard`` is D_n's ``irrep(1, 1)``), or None."""
    if len(rho.components) != 1:
        return None
    for psi in rho.group.irreps:
        if psi.dim == rho.dim and np.array_equal(psi.matrices, rho.matrices):
            return psi
    return None
