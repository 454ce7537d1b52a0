"""Equivariant linear maps: dense layers on vectors and 1×1 convolutions on feature maps (§4.1, app. C)."""
from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from groups import Representation

from .checks import check_features
from .expansion import BlockExpansion, Expandable, compute_dtype
from .fourier import FourierProduct, takes_fourier


class EquivariantLinear(Expandable):
    """y = W x + b with ρ_out(g) W = W ρ_in(g) for all g, and b fixed by ρ_out.

    Parameters are the coefficients of W in the intertwiner basis and of b in the basis of
    Hom_G(trivial, ρ_out) — so the bias lives only on the output's trivial part (one scalar per
    regular field, none on a standard field). Initialised so that unit-variance inputs give
    unit-variance outputs (times ``gain``); the bias starts at zero.

    From regular fields to regular fields and irreps, for batches of at least ``MIN_ROWS`` rows,
    the product can run block-diagonally in the group's Fourier basis (:mod:`equinn.fourier`,
    up to |G|× fewer multiply-adds), where that measured faster on this machine at this precision
    and batch; otherwise, and always for ``export()``, it is the dense ``F.linear``.
    """

    def __init__(self, rho_in: Representation, rho_out: Representation, bias: bool = True, gain: float = 1.0):
        super().__init__()
        self.rho_in, self.rho_out = rho_in, rho_out
        self.weight_expansion = BlockExpansion(rho_in, rho_out)
        self.coefficients = nn.Parameter(torch.empty(self.weight_expansion.n_coefficients))
        self.bias_expansion = BlockExpansion(rho_out.group.trivial, rho_out) if bias else None
        n_bias = self.bias_expansion.n_coefficients if bias else 0
        self.bias_coefficients = nn.Parameter(torch.zeros(n_bias)) if n_bias else None
        self.gain = gain
        self._fourier_applies = FourierProduct.applies(rho_in, rho_out)
        self.reset_parameters()

    @property
    def fourier(self) -> FourierProduct | None:
        """The Fourier-basis form of this layer's map, built on first use; None where there is none."""
        if self._fourier_applies and "_fourier" not in self.__dict__:
            self.__dict__["_fourier"] = FourierProduct(self.weight_expansion)
        return self.__dict__.get("_fourier")

    def reset_parameters(self) -> None:
        std = torch.as_tensor(self.weight_expansion.init_std, dtype=self.coefficients.dtype)
        with torch.no_grad():
            self.coefficients.copy_(torch.randn(len(std), dtype=std.dtype) * std * self.gain)
            if self.bias_coefficients is not None:
                self.bias_coefficients.zero_()

    def _expand(self) -> tuple[torch.Tensor, torch.Tensor | None]:
        return self.weight_expansion(self.coefficients), self._bias()

    def _expand_form(self, form) -> tuple[torch.Tensor | None, ...]:
        """("fourier", folded): the Fourier-basis blocks (:meth:`FourierProduct.blocks`) and the bias."""
        _, folded = form
        return (*self.fourier.blocks(self.coefficients, folded), self._bias())

    def _bias(self) -> torch.Tensor | None:
        return None if self.bias_coefficients is None else self.bias_expansion(self.bias_coefficients)[:, 0]

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in)
        dtype = compute_dtype(x)
        if self._fourier_applies and takes_fourier(self, x, dtype):
            # the blocks in the parameters' dtype, then cast: once per expansion (so once per
            # sequence under expand_once, and once while the eval cache holds)
            *blocks, bias = self.expanded(dtype, form=("fourier", self.fourier.elementwise(dtype)))
            return self.fourier.apply(x.to(dtype), blocks, bias)
        weight, bias = self.expanded(dtype)
        return F.linear(x, weight, bias)

    @torch.no_grad()
    def export(self) -> nn.Linear:
        """A plain ``nn.Linear`` with the current expanded weights.

        Identical outputs, no equivariance overhead.
        """
        weight, bias = self._expand()
        out = nn.Linear(
            self.rho_in.dim, self.rho_out.dim, bias=bias is not None, device=weight.device, dtype=weight.dtype
        )
        out.weight.copy_(weight)
        if bias is not None:
            out.bias.copy_(bias)
        return out

    def extra_repr(self) -> str:
        return f"{self.rho_in} → {self.rho_out}, coefficients={self.weight_expansion.n_coefficients}"


class EquivariantConv1x1(EquivariantLinear):
    """The same map applied at every pixel of a (B, C, H, W) feature map.

    Equivariant under g acting on both the channels and the pixels, (g·x)(p) = ρ(g) x(g⁻¹p)
    (:func:`groups.transform_image`): a 1×1 kernel does not mix pixels, so moving them commutes.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_in, dim=-3)
        weight, bias = self.expanded(compute_dtype(x))
        return F.conv2d(x, weight[:, :, None, None], bias)

    @torch.no_grad()
    def export(self) -> nn.Conv2d:
        weight, bias = self._expand()
        out = nn.Conv2d(self.rho_in.dim, self.rho_out.dim, 1, bias=bias is not None, device=weight.device,
                        dtype=weight.dtype)
        out.weight.copy_(weight[:, :, None, None])
        if bias is not None:
            out.bias.copy_(bias)
        return out
