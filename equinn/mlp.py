"""EquivariantMLP: the building block of the prior, posterior, heads, actor and critic (§4)."""
from __future__ import annotations

from typing import Callable

from torch import nn

from groups import Representation

from .linear import EquivariantLinear
from .nonlinearity import PointwiseNonlinearity
from .norm import EquivariantLayerNorm


class EquivariantMLP(nn.Sequential):
    """ρ_in → [Linear → LayerNorm → act] × layers (width ``hidden``) → Linear → ρ_out.

    ``hidden`` must consist of permutation fields (regular, trivial) for the pointwise activation;
    ``G.regular * k`` is the usual choice. As in DreamerV3, hidden linears have no bias when a norm
    follows (the norm's bias replaces it). With the trivial group C_1 this is a plain MLP.
    """

    def __init__(
        self,
        rho_in: Representation,
        rho_out: Representation,
        hidden: Representation,
        layers: int = 2,
        act: Callable[[], nn.Module] = nn.SiLU,
        norm: bool = True,
        out_gain: float = 1.0,
    ):
        if layers < 0:
            raise ValueError(f"layers must be >= 0, got {layers}")
        modules, rho = [], rho_in
        for _ in range(layers):
            modules.append(EquivariantLinear(rho, hidden, bias=not norm))
            if norm:
                modules.append(EquivariantLayerNorm(hidden))
            modules.append(PointwiseNonlinearity(hidden, act()))
            rho = hidden
        modules.append(EquivariantLinear(rho, rho_out, gain=out_gain))
        super().__init__(*modules)
        self.rho_in, self.rho_out = rho_in, rho_out

    def export(self) -> nn.Sequential:
        """The same network of plain torch modules (nn.Linear, nn.LayerNorm, activations)."""
        return nn.Sequential(*(m.export() for m in self))
