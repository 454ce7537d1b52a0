"""Hypothesis strategies: random groups, representations and elements; the equivariance check itself
is the library's (:mod:`equinn.testing`), re-exported here for the tests."""
from __future__ import annotations

import collections
import os

import pytest
import torch
from hypothesis import strategies as st

from equinn.testing import TOLERANCE, act, assert_close_equivariant, assert_equivariant, rounding_error
from groups import C, D, direct_sum

__all__ = ["TOLERANCE", "act", "assert_close_equivariant", "assert_equivariant", "rounding_error"]

# The relative tolerance of equinn.testing: float64 proves exactness (1e-12), float32 must sit at
# rounding level (1e-6 ≈ √n·eps for the widths drawn here).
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
    pieces = (
        [group.trivial, group.regular]
        if permutation_only
        else [group.trivial, group.standard, group.regular, *group.irreps]
    )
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
