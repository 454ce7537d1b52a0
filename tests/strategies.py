"""Hypothesis strategies: random groups, representations, elements, and the equivariance check."""
from __future__ import annotations

import collections
import copy
import os

import pytest
import torch
from hypothesis import strategies as st

from groups import C, D, direct_sum

# Relative tolerance of the equivariance checks: float64 proves exactness (1e-12), float32 must sit
# at rounding level (1e-6 ≈ √n·eps for the widths drawn here).
TOLERANCE = {torch.float64: 1e-12, torch.float32: 1e-6}
# every property test runs its examples in each dtype and mode (pytest parameters, not draws, so that
# none is left to chance)
DTYPES = [torch.float32, torch.float64]
dtypes = pytest.mark.parametrize("dtype", DTYPES, ids=["float32", "float64"])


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


MODES = pytest.mark.parametrize("mode", ["train", "eval", "export"])


def in_mode(module, mode: str):
    """The module as a user runs it: training (weights expanded per call), eval (cached), or exported
    to plain torch layers."""
    module.train(mode == "train")
    return module.export() if mode == "export" else module


def elements(group):
    return st.sampled_from(group.elements)


# non-identity group elements at which each property test checked its property (conftest prints it)
CHECKED: "collections.Counter[str]" = collections.Counter()


def every_element(group, *case):
    """Every element of ``group`` — a property is checked at all of them in every example, so no
    example is spent on the identity alone — counting the non-identity ones for the test running
    and its ``case`` (mode, dtype)."""
    test = os.environ.get("PYTEST_CURRENT_TEST", "?").split("[")[0].split(" ")[0]
    if case:
        test += " [" + ", ".join(str(c).removeprefix("torch.") for c in case) + "]"
    for g in group.elements:
        if g.index != 0:
            CHECKED[test] += 1
        yield g


def matrix(rho, g, like: torch.Tensor) -> torch.Tensor:
    return torch.tensor(rho(g), dtype=like.dtype, device=like.device)


def act(rho, g, x: torch.Tensor) -> torch.Tensor:
    """ρ(g) applied to the last dimension of x."""
    return x @ matrix(rho, g, x).T


def assert_close_equivariant(lhs: torch.Tensor, rhs: torch.Tensor, x: torch.Tensor, what: str = "",
                             rounding: float = 0.0) -> None:
    """‖lhs − rhs‖ ≤ rtol·‖rhs‖ + atol (+ ``rounding``) with the tiny atol = rtol·‖x‖: rounding relative
    to the input's scale, which matters only where f(x) ≈ 0 (e.g. an invariant input mapped to a field
    with no trivial part: exactly zero in exact arithmetic, ~eps·‖x‖ in floating point).

    ``rounding`` (float32 only) is ‖f₃₂(x) − f(x)‖ + ‖f₃₂(g·x) − f(g·x)‖, f evaluated in float64 with the
    same weights (:func:`rounding_error`): since f is exactly equivariant (proven in float64 to 1e-12),
    the float32 equivariance error cannot exceed it — the rounding level of this f at this x, which
    an ill-conditioned draw (a LayerNorm over nearly equal values) lifts above rtol."""
    rtol = TOLERANCE[rhs.dtype]
    err = (lhs - rhs).norm().item()
    bound = rtol * (rhs.norm().item() + x.norm().item()) + rounding
    assert err <= bound, f"{what}: equivariance error {err:.3e} > {bound:.3e} (‖f‖ = {rhs.norm().item():.3e})"


def rounding_error(f, inputs: list[torch.Tensor]) -> float:
    """Σ ‖f(x) − f₆₄(x)‖ over ``inputs``, f₆₄ a float64 copy of the module ``f`` (0 for float64 f)."""
    if all(x.dtype == torch.float64 for x in inputs):
        return 0.0
    exact = copy.deepcopy(f).double()
    with torch.no_grad():
        return sum((f(x).double() - exact(x.double())).norm().item() for x in inputs)
