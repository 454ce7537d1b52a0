"""The equivariant SwAV objective's pieces (dreamer.swav): Sinkhorn-Knopp balancing on hand-made
scores, and assignments that permute with the group, exactly (float64)."""
import math

import pytest
import torch

from dreamer.swav import Prototypes, fibres, sinkhorn, swapped_loss
from equinn.testing import act
from groups import C, D


def test_sinkhorn_is_doubly_stochastic_on_hand_made_scores():
    scores = torch.tensor([[1.0, 0.0], [0.9, 0.1], [0.8, 0.2], [0.0, 1.0]], dtype=torch.float64)
    q = sinkhorn(scores, eps=0.5, iterations=200)
    assert torch.allclose(q.sum(1), torch.ones(4, dtype=torch.float64), atol=1e-12)  # every sample: one unit
    assert torch.allclose(q.sum(0), torch.full((2,), 2.0, dtype=torch.float64), atol=1e-9)  # N / K each
    # the balancing moves mass to the prototype the scores neglect, keeping the order of preferences
    plain = torch.softmax(scores / 0.5, 1)
    assert q[:, 1].sum() > plain[:, 1].sum() and q[0, 0] > q[1, 0] > q[2, 0] > q[3, 0]
    few = sinkhorn(scores, eps=0.5, iterations=3)  # DreamerPro's 3 iterations: rows exact, columns close
    assert torch.allclose(few.sum(1), torch.ones(4, dtype=torch.float64), atol=1e-12)
    assert (few.sum(0) - 2.0).abs().max() < 0.05


def test_fibres_hold_one_coordinate_of_every_field():
    x = torch.arange(6.0)  # 2 regular fields of C_3: (0, 1, 2), (3, 4, 5)
    assert fibres(x, 3).tolist() == [[0.0, 3.0], [1.0, 4.0], [2.0, 5.0]]


@pytest.mark.parametrize("G", [D(1), D(2), C(4), D(4)], ids=str)
def test_assignments_permute_with_the_group_and_the_losses_are_invariant(G):
    torch.manual_seed(0)
    fields, rho = 5, G.regular * 5
    protos = Prototypes(fields, G.order, count=7).double()
    x1, x2, y = (torch.randn(6, rho.dim, dtype=torch.float64) for _ in range(3))
    w1, w2 = protos.targets(x1), protos.targets(x2)
    lp1, lp2, lpy = protos.log_probs(x1), protos.log_probs(x2), protos.log_probs(y)
    swav, temp = swapped_loss(lp1, lp2, w1, w2), swapped_loss(lpy, lpy, w1, w2)
    for g in G.elements:
        # where ρ_r(g) sends each coordinate of a field: the fibres move the same way
        perm = act(G.regular, g, torch.arange(G.order, dtype=torch.float64)).round().long()
        gx1, gx2, gy = (act(rho, g, v) for v in (x1, x2, y))
        for before, after in [(protos.log_probs(x1), protos.log_probs(gx1)), (w1, protos.targets(gx1)),
                              (w2, protos.targets(gx2))]:
            torch.testing.assert_close(after, before[..., perm, :], rtol=1e-12, atol=1e-12)
        gw1, gw2 = protos.targets(gx1), protos.targets(gx2)
        g_swav = swapped_loss(protos.log_probs(gx1), protos.log_probs(gx2), gw1, gw2)
        g_temp = swapped_loss(protos.log_probs(gy), protos.log_probs(gy), gw1, gw2)
        torch.testing.assert_close(g_swav, swav, rtol=1e-12, atol=0.0)
        torch.testing.assert_close(g_temp, temp, rtol=1e-12, atol=0.0)
    assert math.isfinite(swav.sum().item()) and (swav > 0).all()
