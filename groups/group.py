"""Finite planar symmetry groups: the cyclic groups C_n and the dihedral groups D_n (paper §2).

Every element is written r^k f^s with r the rotation by 2π/n and f a reflection; its index in
``group.elements`` is ``k + n·s``, so the elements come in the order

    C_n: e, r, r², …, r^(n-1)
    D_n: e, r, …, r^(n-1), f, r f, …, r^(n-1) f

``f`` is the reflection across the vertical (y) axis, (x, y) → (−x, y), which on an image is the
left-right flip. Hence D_1 = {e, f} is the mirror group of cartpole, and D_2 = {e, r, f, r f} holds
both mirrors (f: x → −x, r f: y → −y) and the rotation by π, the group of reacher.
Composition follows f r = r⁻¹ f: (r^a f^s)(r^b f^t) = r^(a + (−1)^s b) f^(s + t).
"""
from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=True)
class GroupElement:
    """The element r^rotation f^reflection of ``group``."""

    group: "Group"
    rotation: int
    reflection: int

    @property
    def index(self) -> int:
        return self.rotation + self.group.n * self.reflection

    @property
    def angle(self) -> float:
        """Rotation angle 2πk/n of the rotation part, in radians."""
        return 2 * math.pi * self.rotation / self.group.n

    def __mul__(self, other: "GroupElement") -> "GroupElement":
        if other.group is not self.group:
            raise ValueError(f"cannot compose an element of {self.group} with one of {other.group}")
        return self.group.elements[self.group.cayley[self.index, other.index]]

    def inverse(self) -> "GroupElement":
        return self.group.elements[self.group.inverses[self.index]]

    def __repr__(self) -> str:
        if self.rotation == 0 and self.reflection == 0:
            return "e"
        parts = []
        if self.rotation:
            parts.append("r" if self.rotation == 1 else f"r^{self.rotation}")
        if self.reflection:
            parts.append("f")
        return " ".join(parts)


class Group:
    """A finite group of planar isometries r^k f^s, k < n, s < (2 if dihedral else 1)."""

    def __init__(self, n: int, dihedral: bool):
        if not isinstance(n, (int, np.integer)) or isinstance(n, bool) or n < 1:
            raise ValueError(f"the order of the rotation subgroup must be an integer n >= 1, got {n!r}")
        self.n = int(n)
        self.dihedral = bool(dihedral)
        self.name = f"{'D' if dihedral else 'C'}_{self.n}"
        flips = 2 if dihedral else 1
        self.elements: tuple[GroupElement, ...] = tuple(
            GroupElement(self, k, s) for s in range(flips) for k in range(self.n)
        )
        self.order = len(self.elements)
        rot = np.array([g.rotation for g in self.elements])
        ref = np.array([g.reflection for g in self.elements])
        # (r^a f^s)(r^b f^t) = r^(a + (-1)^s b) f^(s+t): one vectorised table, built once.
        sign = 1 - 2 * ref[:, None]
        k = (rot[:, None] + sign * rot[None, :]) % self.n
        s = (ref[:, None] + ref[None, :]) % 2
        self.cayley = (k + self.n * s).astype(np.int64)
        self.cayley.setflags(write=False)
        self.inverses = np.argmax(self.cayley == 0, axis=1)
        self.inverses.setflags(write=False)

    # -- structure -----------------------------------------------------------------------------
    @property
    def identity(self) -> GroupElement:
        return self.elements[0]

    @property
    def generators(self) -> tuple[GroupElement, ...]:
        """A minimal generating set: r (when n > 1) and f (when dihedral)."""
        gens = []
        if self.n > 1:
            gens.append(self.elements[1])
        if self.dihedral:
            gens.append(self.elements[self.n])
        return tuple(gens)

    def element(self, rotation: int = 0, reflection: int = 0) -> GroupElement:
        """The element r^rotation f^reflection."""
        if reflection not in (0, 1) or (reflection and not self.dihedral):
            raise ValueError(f"{self} has no element with reflection={reflection!r}")
        return self.elements[rotation % self.n + self.n * reflection]

    def embedding(self, subgroup: "Group") -> tuple[GroupElement, ...]:
        """The image in this group of each element of ``subgroup``: r_H ↦ r^(n/m), f ↦ f.

        C_m and D_m embed this way in D_n (and C_m in C_n) when m divides n — e.g. D_1 = {e, f} and
        C_2 = {e, r} in D_2, and the trivial group C_1 in every group.
        """
        m = subgroup.n
        if self.n % m or (subgroup.dihedral and not self.dihedral):
            valid = sorted(
                {f"C_{d}" for d in range(1, self.n + 1) if self.n % d == 0}
                | ({f"D_{d}" for d in range(1, self.n + 1) if self.n % d == 0} if self.dihedral else set())
            )
            raise ValueError(
                f"{subgroup} is not a subgroup of {self}; its subgroups here are {', '.join(valid)}"
            )
        step = self.n // m
        return tuple(self.element(h.rotation * step, h.reflection) for h in subgroup.elements)

    # -- representations (defined in groups.representation, cached per group) -----------------
    @functools.cached_property
    def trivial(self):
        from .representation import trivial_representation

        return trivial_representation(self)

    @functools.cached_property
    def regular(self):
        from .representation import regular_representation

        return regular_representation(self)

    @functools.cached_property
    def standard(self):
        from .representation import standard_representation

        return standard_representation(self)

    @functools.cached_property
    def irreps(self):
        """All real irreducible representations.

        See :func:`groups.representation.irreducible_representations`.
        """
        from .representation import irreducible_representations

        return irreducible_representations(self)

    def irrep(self, *frequency: int):
        """The irrep with escnn-style label: ``irrep(k)`` for C_n, ``irrep(j, k)`` for D_n."""
        for psi in self.irreps:
            if psi.frequency == tuple(frequency):
                return psi
        raise ValueError(
            f"{self} has no irrep {tuple(frequency)}; "
            f"valid: {', '.join(str(p.frequency) for p in self.irreps)}"
        )

    def __repr__(self) -> str:
        return self.name

    def __reduce__(self):
        return (dihedral_group if self.dihedral else cyclic_group, (self.n,))


@functools.cache
def cyclic_group(n: int) -> Group:
    """C_n, the rotations by multiples of 2π/n. One instance per n."""
    return Group(n, dihedral=False)


@functools.cache
def dihedral_group(n: int) -> Group:
    """D_n, the rotations by multiples of 2π/n and n reflections. One instance per n."""
    return Group(n, dihedral=True)


C = cyclic_group
D = dihedral_group


def group_from_name(name: str) -> Group:
    """``"C_4"`` → C(4), ``"D_1"`` → D(1) (also accepts ``"C4"``, ``"d2"``)."""
    text = str(name).strip().upper().replace("_", "")
    if len(text) >= 2 and text[0] in "CD" and text[1:].isdigit() and int(text[1:]) >= 1:
        return (C if text[0] == "C" else D)(int(text[1:]))
    raise ValueError(f"unknown group {name!r}: write C_n or D_n with n >= 1, e.g. C_1, C_4, D_1, D_2")
