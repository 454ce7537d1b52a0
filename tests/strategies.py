"""Hypothesis strategies: random groups, representations, elements, and the equivariance check."""
from __future__ import annotations

import torch
from hypothesis import strategies as st

from groups import C, D, direct_sum

# Relative tolerance of the equivariance checks: float64 proves exactness (1e-12), float32 must sit
# at rounding level (1e-6 ≈ √n·eps for the widths drawn here).
TOLERANCE = {torch.float64: 1e-12, torch.float32: 1e-6}
dtypes = st.sampled_from([torch.float32, torch.float64])


@st.composite
def groups_(draw, n_max: int = 8, image: bool = False):
    n = draw(st.sampled_from([1, 2, 4]) if image else st.integers(1, n_max))
    return draw(st.sampled_from([C(n), D(n)]))


def image_groups():
    return groups_(image=True)


def atomic(group, permutation_only: bool = False):
    pieces = [group.trivial, group.regular] if permutation_only else [group.trivial, group.standard, group.regular, *group.irreps]
    return st.sampled_from(pieces)


@st.composite
def representations(draw, group, permutation_only: bool = False, max_components: int = 4):
    parts = draw(st.lists(atomic(group, permutation_only), min_size=1, max_size=max_components))
    copies = draw(st.lists(st.integers(1, 2), min_size=len(parts), max_size=len(parts)))
    return direct_sum(*(p * k for p, k in zip(parts, copies)))


MODES = st.sampled_from(["train", "eval", "export"])


def in_mode(module, mode: str):
    """The module as a user runs it: training (weights expanded per call), eval (cached), or exported
    to plain torch layers."""
    module.train(mode == "train")
    return module.export() if mode == "export" else module


def elements(group):
    return st.sampled_from(group.elements)


def matrix(rho, g, like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(rho(g), dtype=like.dtype, device=like.device)


def act(rho, g, x: torch.Tensor) -> torch.Tensor:
    """ρ(g) applied to the last dimension of x."""
    return x @ matrix(rho, g, x).T


def assert_close_equivariant(lhs: torch.Tensor, rhs: torch.Tensor, x: torch.Tensor, what: str = "") -> None:
    """‖lhs − rhs‖ ≤ rtol·‖rhs‖ + atol with the tiny atol = rtol·‖x‖: rounding relative to the input's
    scale, which matters only where f(x) ≈ 0 (e.g. an invariant input mapped to a field with no
    trivial part: exactly zero in exact arithmetic, ~eps·‖x‖ in floating point)."""
    rtol = TOLERANCE[rhs.dtype]
    err = (lhs - rhs).norm().item()
    bound = rtol * (rhs.norm().item() + x.norm().item())
    assert err <= bound, f"{what}: equivariance error {err:.3e} > {bound:.3e} (‖f‖ = {rhs.norm().item():.3e})"
