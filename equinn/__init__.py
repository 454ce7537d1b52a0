"""Equivariant neural-network layers for the groups of :mod:`groups` (paper §2, §4.1, app. C).

Every layer knows its ``rho_in`` and ``rho_out`` and satisfies f(ρ_in(g) x) = ρ_out(g) f(x);
:func:`equinn.testing.assert_equivariant` checks that for any module, yours included.
"""
from .expansion import BlockExpansion, Expandable, expand_once, refresh
from .frame_averaging import FrameAveraging
from .gru import EquivariantGRUCell
from .linear import EquivariantConv1x1, EquivariantLinear
from .mlp import EquivariantMLP
from .nonlinearity import NormNonlinearity, PointwiseNonlinearity
from .norm import EquivariantLayerNorm
from .pooling import GroupPooling, InvariantProjection

__all__ = [
    "BlockExpansion",
    "Expandable",
    "expand_once",
    "refresh",
    "EquivariantLinear",
    "EquivariantConv1x1",
    "PointwiseNonlinearity",
    "NormNonlinearity",
    "EquivariantLayerNorm",
    "GroupPooling",
    "InvariantProjection",
    "EquivariantMLP",
    "FrameAveraging",
    "EquivariantGRUCell",
]
