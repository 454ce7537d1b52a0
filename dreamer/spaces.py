"""The representations an agent is built on, made once from its symmetry and handed to every part.

ρ_a (actions), the vectors' representations, and the regular representations of the hidden
layers, the deterministic state h_t, the stochastic state z_t and the feature s_t = (h_t, z_t):
the world model, its heads and the actor-critic all read them from one :class:`Spaces`, so they
cannot disagree on a group or a width.
"""
from __future__ import annotations

from dataclasses import dataclass

from groups import Group, Representation

from .config import ModelConfig, regular_fields
from .observations import IMAGE, ObservationLayout


@dataclass(frozen=True)
class Spaces:
    group: Group
    rho_action: Representation
    vectors: dict[str, Representation]  # every observation but the image, by key
    rho_hidden: Representation          # hidden layers of every MLP
    rho_deter: Representation           # h_t
    rho_stoch: Representation           # z_t

    @property
    def rho_feat(self) -> Representation:
        """s_t = (h_t, z_t)."""
        return self.rho_deter + self.rho_stoch

    @staticmethod
    def of(symmetry, cfg: ModelConfig, layout: ObservationLayout) -> "Spaces":
        """The spaces of an agent respecting ``symmetry`` (an :class:`envs.Symmetry`, whose
        representations share its group) at ``cfg``'s sizes, for observations laid out as ``layout``."""
        group = symmetry.group
        vectors = {k: rho for k, rho in symmetry.observation.items() if k != IMAGE}
        if {k: rho.dim for k, rho in vectors.items()} != layout.vectors:
            raise ValueError(f"the symmetry declares vectors {sorted(vectors)} but the observation layout "
                             f"has {sorted(layout.vectors)} (sizes must match too)")
        units, deter, stoch = (group.regular * regular_fields(size, group, cfg.field_multiple)
                               for size in (cfg.units, cfg.deter, cfg.stoch))
        return Spaces(group, symmetry.action, vectors, units, deter, stoch)
