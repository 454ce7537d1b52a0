"""Real orthogonal representations of C_n and D_n (paper §2, fig. 2).

A :class:`Representation` holds ρ(g) for every element as a precomputed float64 array
``matrices[g.index]``. Direct sums keep their *components* (the atomic pieces, in order), which is
what the intertwiner solver and the equivariant layers work with: a map between two direct sums is
a block matrix whose (out-component, in-component) blocks are solved once per pair of component
types and shared by every copy.

Constructors (also available as ``G.trivial``, ``G.standard``, ``G.regular``, ``G.irreps``):

- trivial ρ_t: the 1-D identity.
- standard ρ_s: 2-D, r^k → rotation by 2πk/n, f → diag(−1, 1) (reflection across the y-axis).
- regular ρ_r: |G|-D permutation, ρ_r(g) e_h = e_{gh} (coordinates indexed by ``group.elements``).
- irreps (real form, escnn's labels): C_n: ``(k,)`` for 0 ≤ k ≤ n/2 — 1-D for k = 0 and k = n/2
  (r → −1), else the 2-D rotation by 2πk/n. D_n: ``(0, 0)`` trivial, ``(1, 0)`` r → 1, f → −1,
  ``(1, k)`` for 0 < k < n/2 the 2-D r → rotation by 2πk/n, f → diag(−1, 1), and for even n
  ``(0, n/2)`` r → −1, f → 1 and ``(1, n/2)`` r → −1, f → −1.
"""
from __future__ import annotations

import functools
import math
from typing import Sequence

import numpy as np

from .group import Group, GroupElement

_ATOL = 1e-9


class Representation:
    """ρ: G → O(d), with ``matrices[g.index] = ρ(g)`` for every element g."""

    def __init__(
        self,
        group: Group,
        matrices: np.ndarray | None,
        name: str,
        components: Sequence["Representation"] | None = None,
        frequency: tuple[int, ...] | None = None,
    ):
        self.group = group
        self.name = name
        self.frequency = frequency
        if components is None:  # atomic: validate and store ρ(g)
            matrices = np.array(matrices, dtype=np.float64)
            if (
                matrices.ndim != 3
                or matrices.shape[0] != group.order
                or matrices.shape[1] != matrices.shape[2]
            ):
                raise ValueError(
                    f"representation {name!r} of {group} needs one square matrix per element, "
                    f"an array of shape ({group.order}, d, d); got shape {matrices.shape}"
                )
            _check_homomorphism(group, matrices, name)
            matrices.setflags(write=False)
            self.__dict__["matrices"] = matrices
            self.components: tuple[Representation, ...] = (self,)
            self.dim = matrices.shape[1]
            self._key = (group, name, matrices.tobytes())
        else:  # a direct sum: ρ(g) is block-diagonal, assembled only when asked for
            self.components = tuple(components)
            self.dim = sum(c.dim for c in self.components)
            self._key = (group, self.components)
        self._hash = hash(self._key)

    @functools.cached_property
    def matrices(self) -> np.ndarray:
        """ρ(g) for every element, shape (|G|, dim, dim), read-only."""
        mats = np.zeros((self.group.order, self.dim, self.dim))
        for c, o in zip(self.components, self.offsets):
            mats[:, o : o + c.dim, o : o + c.dim] = c.matrices
        mats.setflags(write=False)
        return mats

    # -- basic properties ----------------------------------------------------------------------
    def __call__(self, g: GroupElement | int) -> np.ndarray:
        if isinstance(g, GroupElement):
            if g.group is not self.group:
                raise ValueError(f"{self} is a representation of {self.group}, not of {g.group}")
            g = g.index
        return self.matrices[g]

    @functools.cached_property
    def character(self) -> np.ndarray:
        """χ(g) = tr ρ(g), indexed like ``group.elements``."""
        if len(self.components) > 1:
            return sum(c.character for c in self.components)
        return np.trace(self.matrices, axis1=1, axis2=2)

    @functools.cached_property
    def is_permutation(self) -> bool:
        """Every ρ(g) is a 0/1 permutation matrix: pointwise nonlinearities commute with it."""
        if len(self.components) > 1:
            return all(c.is_permutation for c in self.components)
        return self.is_monomial and bool(np.all(self.matrices >= -_ATOL))

    @functools.cached_property
    def is_monomial(self) -> bool:
        """Every ρ(g) is a signed permutation matrix (entries 0, ±1, one per row)."""
        if len(self.components) > 1:
            return all(c.is_monomial for c in self.components)
        m = self.matrices
        ok_entries = np.all(np.isclose(m, 0) | np.isclose(np.abs(m), 1))
        return bool(ok_entries and np.all(np.count_nonzero(np.abs(m) > 0.5, axis=2) == 1)
                    and np.all(np.count_nonzero(np.abs(m) > 0.5, axis=1) == 1))

    @functools.cached_property
    def offsets(self) -> np.ndarray:
        """Start index of each component inside the vector."""
        return np.cumsum([0] + [c.dim for c in self.components[:-1]])

    # -- building bigger representations -----------------------------------------------------------
    def __add__(self, other: "Representation") -> "Representation":
        return direct_sum(self, other)

    def __mul__(self, copies: int) -> "Representation":
        if not isinstance(copies, (int, np.integer)) or isinstance(copies, bool) or copies < 1:
            raise ValueError(f"number of copies must be an integer >= 1, got {copies!r}")
        return direct_sum(*([self] * int(copies)))

    __rmul__ = __mul__

    def restrict(self, subgroup: Group) -> "Representation":
        """The same matrices on the elements of ``subgroup`` (see :meth:`Group.embedding`)."""
        if subgroup is self.group:
            return self
        index = [g.index for g in self.group.embedding(subgroup)]
        if len(self.components) > 1:
            return direct_sum(*(c.restrict(subgroup) for c in self.components))
        return Representation(subgroup, self.matrices[index], f"{self.name}|{subgroup}")

    # -- irreducible content ---------------------------------------------------------------------
    def multiplicities(self) -> dict["Representation", int]:
        """Multiplicity of each irrep by characters, m(ψ) = ⟨χ_ρ, χ_ψ⟩ / ⟨χ_ψ, χ_ψ⟩."""
        out = {}
        for psi in self.group.irreps:
            m = character_inner(self, psi) / character_inner(psi, psi)
            if abs(m - round(m)) > 1e-6:
                raise ArithmeticError(f"non-integer multiplicity {m} of {psi} in {self}")
            if round(m):
                out[psi] = int(round(m))
        if sum(m * psi.dim for psi, m in out.items()) != self.dim:
            raise ArithmeticError(f"irreps of {self} do not add up to its dimension")
        return out

    # -- identity -------------------------------------------------------------------------------
    def __eq__(self, other) -> bool:
        return isinstance(other, Representation) and self._hash == other._hash and self._key == other._key

    def __hash__(self) -> int:
        return self._hash

    def __repr__(self) -> str:
        if len(self.components) == 1:
            return f"{self.group}.{self.name}"
        parts, run = [], 1
        comps = self.components
        for i, c in enumerate(comps):
            if i + 1 < len(comps) and comps[i + 1] == c:
                run += 1
                continue
            parts.append(f"{c.name}" + (f"×{run}" if run > 1 else ""))
            run = 1
        return f"{self.group}[{' ⊕ '.join(parts)}]"


def _check_homomorphism(group: Group, matrices: np.ndarray, name: str) -> None:
    if not np.allclose(matrices[0], np.eye(matrices.shape[1]), atol=_ATOL):
        raise ValueError(f"representation {name!r}: ρ(e) must be the identity matrix")
    products = np.einsum("aij,bjk->abik", matrices, matrices)
    if not np.allclose(products, matrices[group.cayley], atol=_ATOL):
        raise ValueError(f"representation {name!r} is not a homomorphism of {group}: ρ(gh) ≠ ρ(g)ρ(h)")
    if not np.allclose(np.einsum("aij,akj->aik", matrices, matrices), np.eye(matrices.shape[1]), atol=_ATOL):
        raise ValueError(f"representation {name!r} must be orthogonal (ρ(g)ρ(g)ᵀ = I); change basis first")


def character_inner(a: Representation, b: Representation) -> float:
    """⟨χ_a, χ_b⟩ = (1/|G|) Σ_g χ_a(g) χ_b(g) (characters are real, so no conjugation)."""
    if a.group is not b.group:
        raise ValueError(f"representations of different groups: {a.group} and {b.group}")
    return float(np.dot(a.character, b.character) / a.group.order)


def direct_sum(*reps: Representation) -> Representation:
    """ρ_1 ⊕ ρ_2 ⊕ …: block-diagonal matrices, components flattened in order."""
    if not reps:
        raise ValueError("direct_sum needs at least one representation")
    group = reps[0].group
    for r in reps:
        if not isinstance(r, Representation):
            raise TypeError(f"direct_sum takes Representations, got {type(r).__name__}")
        if r.group is not group:
            raise ValueError(f"cannot sum representations of different groups: {group} and {r.group}")
    components = tuple(c for r in reps for c in r.components)
    if len(components) == 1:
        return components[0]
    return Representation(group, None, " ⊕ ".join(c.name for c in components), components=components)


def _rotation(theta: np.ndarray) -> np.ndarray:
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _planar(group: Group, k: int) -> np.ndarray:
    """r^j f^s → R(2πkj/n) F^s with F = diag(−1, 1): the frequency-k planar action."""
    rot = np.array([g.rotation for g in group.elements])
    ref = np.array([g.reflection for g in group.elements])
    mats = _rotation(2 * math.pi * k * rot / group.n)
    flip = np.where(ref[:, None, None] == 1, np.diag([-1.0, 1.0]), np.eye(2))
    mats = mats @ flip
    # Exact 0 and ±1 where they belong (cos(π/2) is 6e-17 in floating point): keeps the planar
    # representations of n ∈ {1, 2, 4} exact signed permutations.
    snapped = np.round(mats)
    return np.where(np.abs(mats - snapped) < 1e-12, snapped, mats)


def _one_dim(group: Group, rot_sign: int, ref_sign: int) -> np.ndarray:
    rot = np.array([g.rotation for g in group.elements])
    ref = np.array([g.reflection for g in group.elements])
    return (float(rot_sign) ** rot * float(ref_sign) ** ref)[:, None, None]


def trivial_representation(group: Group) -> Representation:
    return Representation(
        group, np.ones((group.order, 1, 1)), "trivial", frequency=(0, 0) if group.dihedral else (0,)
    )


def standard_representation(group: Group) -> Representation:
    """The action on planar vectors (x, y), consistent with the image action of groups.image."""
    return Representation(group, _planar(group, 1), "standard")


def regular_representation(group: Group) -> Representation:
    mats = np.zeros((group.order, group.order, group.order))
    g_idx = np.arange(group.order)[:, None]
    h_idx = np.arange(group.order)[None, :]
    mats[g_idx, group.cayley, h_idx] = 1.0  # ρ(g) e_h = e_{gh}
    return Representation(group, mats, "regular")


def irreducible_representations(group: Group) -> tuple[Representation, ...]:
    n = group.n
    irreps = [group.trivial]
    if group.dihedral:
        irreps.append(Representation(group, _one_dim(group, 1, -1), "irrep(1,0)", frequency=(1, 0)))
        irreps += [
            Representation(group, _planar(group, k), f"irrep(1,{k})", frequency=(1, k))
            for k in range(1, (n + 1) // 2)
        ]
        if n % 2 == 0:
            irreps.append(
                Representation(group, _one_dim(group, -1, 1), f"irrep(0,{n // 2})", frequency=(0, n // 2))
            )
            irreps.append(
                Representation(group, _one_dim(group, -1, -1), f"irrep(1,{n // 2})", frequency=(1, n // 2))
            )
    else:
        irreps += [
            Representation(group, _planar(group, k), f"irrep({k})", frequency=(k,))
            for k in range(1, (n + 1) // 2)
        ]
        if n % 2 == 0:
            irreps.append(
                Representation(group, _one_dim(group, -1, 1), f"irrep({n // 2})", frequency=(n // 2,))
            )
    return tuple(irreps)


def endomorphism_dim(psi: Representation) -> int:
    """dim End_G(ψ) = ⟨χ_ψ, χ_ψ⟩: 1 for absolutely irreducible ψ, 2 for C_n's 2-D rotation irreps."""
    return int(round(character_inner(psi, psi)))

