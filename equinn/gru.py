"""The equivariant GRU cell of appendix C."""
from __future__ import annotations

import torch
from torch import nn

from groups import Representation

from .checks import check_features
from .linear import EquivariantLinear
from .norm import EquivariantLayerNorm


class EquivariantGRUCell(nn.Module):
    """h' = GRU(x, h) with every gate an equivariant linear map (app. C, eq. 13; Cho et al. gating).

    r = σ(W_ir x + W_hr h + b_r), z = σ(W_iz x + W_hz h + b_z),
    n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn)), h' = (1 − z) ⊙ n + z ⊙ h.

    The gating is PyTorch's (so ``export()`` gives an ``nn.GRUCell`` and Dreamer+ with C_1 runs a
    standard GRU); eq. 13's variant differs only in where r enters. The elementwise products and
    activations are equivariant because ``rho_hidden`` must consist of permutation fields (regular,
    trivial); ``rho_input`` may be any representation (an action's standard field, say).

    ``norm=True`` gives DreamerV3's cell instead: the gates' pre-activations are layer-normalised
    together (gains tied per field, :class:`EquivariantLayerNorm`, whose bias replaces the
    linears'), and the reset gate scales the whole normalised candidate pre-activation, n = tanh(r ⊙ c).
    ``update_bias`` is added to the pre-activation of the update gate u = 1 − z, the weight of the
    candidate (DreamerV3: −1, so that h' keeps most of h at initialisation); a constant is invariant,
    so equivariance is untouched.

    Each call expands the gate weights once. In a time loop, wrap the loop in
    ``with equinn.expand_once(cell):`` so they are expanded once per sequence, not per step.
    """

    def __init__(self, rho_input: Representation, rho_hidden: Representation, bias: bool = True,
                 norm: bool = False, update_bias: float = 0.0):
        super().__init__()
        bad = sorted({c.name for c in rho_hidden.components if not c.is_permutation})
        if bad:
            raise ValueError(
                "the GRU's gates act elementwise, which is equivariant only on permutation fields "
                f"(trivial, regular); rho_hidden {rho_hidden} has {', '.join(bad)}"
            )
        self.rho_input, self.rho_hidden = rho_input, rho_hidden
        gates = rho_hidden * 3  # [r; z; n], PyTorch's layout
        self.input_gates = EquivariantLinear(rho_input, gates, bias=bias and not norm)
        self.hidden_gates = EquivariantLinear(rho_hidden, gates, bias=bias and not norm)
        self.norm = EquivariantLayerNorm(gates) if norm else None
        self.update_bias = update_bias

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        check_features(self, x, self.rho_input)
        check_features(self, h, self.rho_hidden)
        # The gates go through the layers' own forward, so that large batches of regular fields
        # take the Fourier-basis product. The gating is ATen's gru_cell op for op — in place on
        # unsafe chunks, which keep separate version counters — so the dense path gives the
        # floats of nn.GRUCell.
        if self.norm is not None:
            # unsafe chunks, as below: layer_norm's backward does not use its output
            r, z, n = self.norm(self.input_gates(x) + self.hidden_gates(h)).unsafe_chunk(3, -1)
            n = n.mul(r.sigmoid_()).tanh_()
        else:
            i_r, i_z, i_n = self.input_gates(x).unsafe_chunk(3, -1)
            h_r, h_z, h_n = self.hidden_gates(h).unsafe_chunk(3, -1)
            r = h_r.add_(i_r).sigmoid_()
            z = h_z.add_(i_z)
            n = i_n.add(h_n.mul_(r)).tanh_()
        # z is the weight of h (PyTorch's gate), so u = 1 − z = σ(−z_pre) gets the bias with a minus
        z = (z.sub_(self.update_bias) if self.update_bias else z).sigmoid_()
        # eq. (13); the state stays in the gates' dtype under autocast
        return (h.to(n.dtype) - n).mul_(z).add_(n)

    @torch.no_grad()
    def export(self) -> nn.GRUCell:
        if self.norm is not None or self.update_bias:
            raise ValueError("only the plain cell (norm=False, update_bias=0) has an nn.GRUCell equivalent")
        w_ih, b_ih = self.input_gates._expand()
        w_hh, b_hh = self.hidden_gates._expand()
        out = nn.GRUCell(self.rho_input.dim, self.rho_hidden.dim, bias=b_ih is not None, device=w_ih.device,
                         dtype=w_ih.dtype)
        out.weight_ih.copy_(w_ih)
        out.weight_hh.copy_(w_hh)
        if b_ih is not None:
            out.bias_ih.copy_(b_ih)
            out.bias_hh.copy_(b_hh)
        return out
