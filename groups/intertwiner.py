"""Bases of the equivariant linear maps Hom_G(ρ_in, ρ_out) = {W : ρ_out(g) W = W ρ_in(g) ∀g}.

Between two direct sums the space is block-structured: the block that maps input component j to
output component i lies in Hom_G(ρ_in_j, ρ_out_i) and is independent of every other block. So the
solver only ever works on pairs of atomic components (dimension ≤ |G|), cached per pair of types,
and a layer with 64 regular fields in and out solves one 8×8 problem, not a 512×512 one.

Two exact methods, chosen per pair:

- both components *monomial* (signed permutations — trivial, regular, sign irreps, and the standard
  representation for n ∈ {1, 2, 4}): G acts on the index pairs (a, b) of W with a sign; each orbit on
  which the signs agree gives one basis matrix with entries 0, ±1, exact in every float format;
- otherwise: the null space of the stacked constraints ρ_out(g) ⊗ I − I ⊗ ρ_in(g)ᵀ over the
  *generators* (enough, since they generate G), from an SVD; an orthonormal basis accurate to 1e-15.
"""
from __future__ import annotations

import functools

import numpy as np

from .representation import Representation, endomorphism_dim


def intertwiner_basis(rho_in: Representation, rho_out: Representation) -> np.ndarray:
    """A basis of Hom_G(ρ_in, ρ_out) as an array of shape (K, ρ_out.dim, ρ_in.dim).

    K equals Σ_ψ m_in(ψ)·m_out(ψ)·dim End(ψ) (see :func:`intertwiner_dim`). The result is dense;
    layers use :func:`component_basis` per component pair instead of materialising it.
    """
    check_same_group(rho_in, rho_out)
    pieces = []
    for co, oo in zip(rho_out.components, rho_out.offsets):
        for ci, oi in zip(rho_in.components, rho_in.offsets):
            block = component_basis(ci, co)
            full = np.zeros((len(block), rho_out.dim, rho_in.dim))
            full[:, oo : oo + co.dim, oi : oi + ci.dim] = block
            pieces.append(full)
    basis = np.concatenate(pieces, axis=0)
    basis.setflags(write=False)
    return basis


def intertwiner_dim(rho_in: Representation, rho_out: Representation) -> int:
    """The character formula Σ_ψ m_in(ψ)·m_out(ψ)·dim End(ψ)."""
    check_same_group(rho_in, rho_out)
    m_in, m_out = rho_in.multiplicities(), rho_out.multiplicities()
    return sum(m * m_out.get(psi, 0) * endomorphism_dim(psi) for psi, m in m_in.items())


@functools.lru_cache(maxsize=None)
def component_basis(rho_in: Representation, rho_out: Representation) -> np.ndarray:
    """Basis (K, d_out, d_in) of Hom_G between two atomic representations; cached, read-only."""
    check_same_group(rho_in, rho_out)
    if rho_in.is_monomial and rho_out.is_monomial:
        basis = _orbit_basis(rho_in, rho_out)
    else:
        basis = _nullspace_basis(rho_in, rho_out)
    basis.setflags(write=False)
    return basis


def _signed_permutation(rho: Representation) -> tuple[np.ndarray, np.ndarray]:
    """perm[g, j], sign[g, j] with ρ(g) e_j = sign · e_perm."""
    m = rho.matrices
    perm = np.argmax(np.abs(m), axis=1)  # row holding the nonzero of column j
    sign = np.take_along_axis(m, perm[:, None, :], axis=1)[:, 0, :]
    return perm, np.rint(sign)


def _orbit_basis(rho_in: Representation, rho_out: Representation) -> np.ndarray:
    # W ↦ ρ_out(g) W ρ_in(g)ᵀ sends the unit matrix E_ab to s_out·s_in·E_{π_out(a), π_in(b)};
    # the Reynolds average of E_ab is the signed indicator of its orbit, zero if signs conflict.
    p_out, s_out = _signed_permutation(rho_out)
    p_in, s_in = _signed_permutation(rho_in)
    d_out, d_in, order = rho_out.dim, rho_in.dim, rho_in.group.order
    pair = (p_out[:, :, None] * d_in + p_in[:, None, :]).reshape(order, -1)  # (|G|, d_out·d_in)
    sign = (s_out[:, :, None] * s_in[:, None, :]).reshape(order, -1)
    label = pair.min(axis=0)  # smallest index in each orbit (the orbit of the identity row is itself)
    reps = np.flatnonzero(np.bincount(label, minlength=d_out * d_in))  # np.unique, without importing numpy.ma
    rows = np.repeat(np.arange(len(reps))[None, :], order, axis=0)
    acc = np.zeros((len(reps), d_out * d_in))
    np.add.at(acc, (rows, pair[:, reps]), sign[:, reps])
    acc = acc[np.any(acc != 0, axis=1)]
    acc /= np.abs(acc).max(axis=1, keepdims=True)
    return acc.reshape(-1, d_out, d_in)


def _nullspace_basis(rho_in: Representation, rho_out: Representation) -> np.ndarray:
    d_out, d_in = rho_out.dim, rho_in.dim
    gens = rho_in.group.generators
    if not gens:  # C_1: every matrix is equivariant
        return np.eye(d_out * d_in).reshape(-1, d_out, d_in)
    # Row-major vec: vec(A W) = (A ⊗ I) vec W, vec(W B) = (I ⊗ Bᵀ) vec W.
    constraints = np.concatenate(
        [np.kron(rho_out(g), np.eye(d_in)) - np.kron(np.eye(d_out), rho_in(g).T) for g in gens]
    )
    _, s, vt = np.linalg.svd(constraints)
    s = np.concatenate([s, np.zeros(vt.shape[0] - len(s))])
    null = vt[s < 1e-9 * max(1.0, s.max(initial=0.0))]
    return null.reshape(-1, d_out, d_in)


def check_same_group(rho_in: Representation, rho_out: Representation) -> None:
    """A TypeError unless both are Representations, a ValueError unless of the same group."""
    if not isinstance(rho_in, Representation) or not isinstance(rho_out, Representation):
        raise TypeError(
            "expected two groups.Representation objects, "
            f"got {type(rho_in).__name__} and {type(rho_out).__name__}"
        )
    if rho_in.group is not rho_out.group:
        raise ValueError(
            f"rho_in and rho_out belong to different groups ({rho_in.group} and {rho_out.group}); "
            "an equivariant map needs both sides to represent the same group"
        )
