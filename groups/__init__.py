"""Group theory for planar symmetries: C_n, D_n, their representations and equivariant maps.

>>> from groups import D
>>> G = D(4)
>>> rho = G.regular * 2 + G.standard
>>> rho.dim, len(intertwiner_basis(G.standard, rho))
(18, 5)
"""
from .group import C, D, Group, GroupElement, cyclic_group, dihedral_group, group_from_name
from .fourier import IrrepBlock, fourier_basis, irrep_type
from .image import EXACT_IMAGE_ORDERS, check_image_group, transform_image
from .intertwiner import check_same_group, component_basis, intertwiner_basis, intertwiner_dim
from .representation import Representation, character_inner, direct_sum, endomorphism_dim

__all__ = [
    "C",
    "D",
    "Group",
    "GroupElement",
    "cyclic_group",
    "dihedral_group",
    "group_from_name",
    "Representation",
    "direct_sum",
    "character_inner",
    "endomorphism_dim",
    "intertwiner_basis",
    "intertwiner_dim",
    "component_basis",
    "check_same_group",
    "fourier_basis",
    "irrep_type",
    "IrrepBlock",
    "transform_image",
    "check_image_group",
    "EXACT_IMAGE_ORDERS",
]
