"""Checking equivariance, for the layers here and for your own modules (escnn's ``check_equivariance``).

>>> import torch
>>> from equinn import EquivariantMLP
>>> from equinn.testing import assert_equivariant
>>> from groups import D
>>> G = D(4)
>>> mlp = EquivariantMLP(G.standard, G.regular, hidden=G.regular * 2, layers=1).double()
>>> error = assert_equivariant(mlp, G.standard, G.regular)   # every element of D_4, float64
>>> error < 1e-12
True

The bound: ‖f(ρ_in(g) x) − ρ_out(g) f(x)‖ ≤ rtol (‖ρ_out(g) f(x)‖ + ‖x‖) + rounding, with rtol 1e-12
in float64 (exactness) and 1e-6 in float32, and — in float32 — ``rounding`` the distance of the
module's float32 outputs from a float64 copy's on the same inputs: an exactly equivariant f cannot
be further from equivariant than its own rounding, which an ill-conditioned input (a LayerNorm over
nearly equal values) lifts above rtol. The tiny absolute part rtol·‖x‖ matters only where f(x) ≈ 0.
"""
from __future__ import annotations

import copy
from collections.abc import Iterable

import torch

from groups import Representation

__all__ = ["TOLERANCE", "act", "assert_equivariant", "assert_close_equivariant", "rounding_error"]

TOLERANCE = {torch.float64: 1e-12, torch.float32: 1e-6}


def act(rho: Representation, g, x: torch.Tensor) -> torch.Tensor:
    """ρ(g) applied to the last dimension of ``x``."""
    return x @ torch.tensor(rho(g), dtype=x.dtype, device=x.device).T


def rounding_error(f, inputs: list[torch.Tensor]) -> float:
    """Σ ‖f(x) − f₆₄(x)‖ over ``inputs``, f₆₄ a float64 copy of the module ``f`` (0 for float64 f)."""
    if all(x.dtype == torch.float64 for x in inputs):
        return 0.0
    exact = copy.deepcopy(f).double()
    with torch.no_grad():
        return sum((f(x).double() - exact(x.double())).norm().item() for x in inputs)


def assert_close_equivariant(lhs: torch.Tensor, rhs: torch.Tensor, x: torch.Tensor, what: str = "",
                             rounding: float = 0.0) -> float:
    """AssertionError unless ‖lhs − rhs‖ is within the bound above for ``rhs``'s dtype; returns
    ‖lhs − rhs‖ / ‖rhs‖ (the relative error, 0 where both are 0)."""
    rtol = TOLERANCE[rhs.dtype]
    err = (lhs - rhs).norm().item()
    bound = rtol * (rhs.norm().item() + x.norm().item()) + rounding
    assert err <= bound, f"{what}: equivariance error {err:.3e} > {bound:.3e} (‖f‖ = {rhs.norm().item():.3e})"
    return err / max(rhs.norm().item(), 1e-300)


def assert_equivariant(module, rho_in: Representation, rho_out: Representation, x: torch.Tensor | None = None,
                       elements: Iterable | None = None, batch: int = 6) -> float:
    """Assert f(ρ_in(g) x) = ρ_out(g) f(x) for ``module`` f at every element g of the group (or at
    ``elements``), on ``x`` (default: ``batch`` Gaussian inputs of scale 2 in the module's dtype),
    to the bound of this module's docstring. Returns the largest relative error."""
    if rho_in.group is not rho_out.group:
        raise ValueError(f"rho_in is a representation of {rho_in.group}, rho_out of {rho_out.group}")
    if x is None:
        dtype = next((p.dtype for p in module.parameters()), torch.get_default_dtype()) \
            if isinstance(module, torch.nn.Module) else torch.get_default_dtype()
        x = torch.randn(batch, rho_in.dim, dtype=dtype) * 2
    worst = 0.0
    with torch.no_grad():
        fx = module(x)
        for g in rho_in.group.elements if elements is None else elements:
            gx = act(rho_in, g, x)
            worst = max(worst, assert_close_equivariant(module(gx), act(rho_out, g, fx), x,
                                                        f"{type(module).__name__} g={g}",
                                                        rounding_error(module, [x, gx])))
    return worst
