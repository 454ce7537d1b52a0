"""Frame averaging (eq. 5): an equivariant image encoder from any non-equivariant one."""
from __future__ import annotations

import torch
from torch import nn

from groups import Group, check_image_group, transform_image


class FrameAveraging(nn.Module):
    """Ψ(o)[f, g] = ψ(g⁻¹·o)[f]: output in the regular representation, ``fields`` × |G|.

    This is eq. 5, Ψ(o) = Σ_g ρ_r(g) ψ̃(g⁻¹·o), with ψ's F features placed at the identity
    coordinate of F regular fields (ψ̃ = ψ ⊗ e_identity), and without the constant 1/|G| so the
    embedding keeps the encoder's scale. Equivariance: Ψ(h·o)[f, g] = ψ(g⁻¹h·o)[f] = Ψ(o)[f, h⁻¹g]
    = (ρ_r(h)Ψ(o))[f, g] — exact, since the image actions are pixel permutations (n ∈ {1, 2, 4}).

    All |G| transformed copies go through ``encoder`` as one batch. Batch statistics (BatchNorm in
    train mode) stay equivariant: transforming the whole batch only permutes that stacked batch.
    Output layout: (B, fields·|G|), field-major, matching ``group.regular * fields``.
    """

    def __init__(self, encoder: nn.Module, group: Group, fields: int):
        super().__init__()
        check_image_group(group)
        self.encoder, self.group, self.fields = encoder, group, fields
        self.rho_out = group.regular * fields
        self._inverses = [g.inverse() for g in group.elements]

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        if obs.dim() != 4:
            raise ValueError(f"FrameAveraging expects images of shape (B, C, H, W), got {tuple(obs.shape)}")
        # eq. (5): g⁻¹·o, (|G|·B, C, H, W)
        views = torch.cat([transform_image(g_inv, obs) for g_inv in self._inverses])
        features = self.encoder(views)
        if features.dim() != 2 or features.shape[1] != self.fields:
            raise ValueError(
                f"the encoder must output (batch, {self.fields}) features; it gave {tuple(features.shape)}"
            )
        features = features.view(self.group.order, obs.shape[0], self.fields)
        # eq. (5): Σ_g ρ_r(g) ψ
        return features.permute(1, 2, 0).reshape(obs.shape[0], self.fields * self.group.order)
