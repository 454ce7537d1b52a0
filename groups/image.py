"""How group elements act on images and feature maps of shape (…, C, H, W) (paper §2).

(g·x)(p) = ρ(g) x(g⁻¹ p): the pixels move by the standard representation (pixel coordinates
x = column − (W−1)/2 to the right, y = (H−1)/2 − row upwards) and the channels transform by ρ
(trivial for RGB or depth, so only the pixels move). With the element order of ``groups.group``:
f is the left-right flip ``x[..., ::-1]``, r^k a counter-clockwise rotation by k·2π/n.

These actions are exact permutations of pixels only when every element maps the square pixel grid
onto itself, i.e. for C_n and D_n with n ∈ {1, 2, 4}; for any other n (rotations by 60°, 45°, …)
no exact pixel action exists and :func:`transform_image` raises instead of interpolating. Rotations
(n ∈ {2, 4}) need H == W. Works on numpy arrays (returned contiguous) and torch tensors alike.
"""
from __future__ import annotations

import numpy as np

from .group import Group, GroupElement
from .representation import Representation

EXACT_IMAGE_ORDERS = (1, 2, 4)


def check_image_group(group: Group) -> None:
    """Raise unless ``group`` acts exactly on pixel grids."""
    if group.n not in EXACT_IMAGE_ORDERS:
        raise ValueError(
            f"{group} rotates by {360 / group.n:g}°, which does not map a square pixel grid onto itself; "
            f"exact image actions exist for C_n and D_n with n in {EXACT_IMAGE_ORDERS}"
        )


def transform_image(g: GroupElement, x, rho: Representation | None = None):
    """g·x for x of shape (…, C, H, W); ``rho`` (dimension C) transforms the channels, default trivial."""
    check_image_group(g.group)
    quarter_turns = g.rotation * (4 // g.group.n)
    if quarter_turns % 2 and x.shape[-1] != x.shape[-2]:
        raise ValueError(f"rotating by 90° needs square images, got H×W = {x.shape[-2]}×{x.shape[-1]}")
    is_numpy = isinstance(x, np.ndarray)
    # g = r^k f: apply f first, then the rotation (x(g⁻¹p) = x(f⁻¹ r⁻ᵏ p)).
    if g.reflection:
        x = np.flip(x, axis=-1) if is_numpy else x.flip(-1)
    if quarter_turns:
        x = np.rot90(x, quarter_turns, axes=(-2, -1)) if is_numpy else x.rot90(quarter_turns, dims=(-2, -1))
    if rho is not None:
        if rho.group is not g.group:
            raise ValueError(f"channel representation is of {rho.group}, the element of {g.group}")
        if rho.dim != x.shape[-3]:
            raise ValueError(
                f"channel representation has dimension {rho.dim}, the image {x.shape[-3]} channels"
            )
        m = rho(g)
        if not np.array_equal(m, np.eye(rho.dim)):
            if is_numpy:
                x = np.einsum("ij,...jhw->...ihw", m.astype(x.dtype), x)
            else:
                import torch

                x = torch.einsum("ij,...jhw->...ihw", torch.tensor(m, dtype=x.dtype, device=x.device), x)
    return np.ascontiguousarray(x) if is_numpy else x
