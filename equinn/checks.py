"""The input checks every equivariant layer shares: a representation where one is expected, and
inputs whose feature dimension is that representation's."""
from __future__ import annotations

import torch

from groups import Representation


def check_representation(rho) -> None:
    if not isinstance(rho, Representation):
        raise TypeError(f"expected a groups.Representation, got {type(rho).__name__}")


def check_features(layer, x: torch.Tensor, rho: Representation, dim: int = -1) -> None:
    """``x.shape[dim]`` must be ``rho.dim``: one line naming the layer, both sizes and ρ."""
    n = x.shape[dim] if x.dim() >= abs(dim) else None
    if n != rho.dim:
        got = "a scalar" if n is None else f"{n}"
        raise ValueError(f"{type(layer).__name__} expects {rho.dim} input features ({rho}), got {got}")
