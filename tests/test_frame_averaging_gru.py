"""Frame averaging of arbitrary CNNs (eq. 5) and the equivariant GRU over sequences (app. C)."""
import copy

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st
from torch import nn

from equinn import EquivariantGRUCell, FrameAveraging, expand_once
from groups import C, D, transform_image
from strategies import (
    MODES, act, assert_close_equivariant, dtypes, every_element, groups_, image_groups, in_mode,
    representations,
)


def random_cnn(fields: int, channels: int = 3) -> nn.Module:
    """Deliberately non-equivariant: strided, padded, asymmetric kernels, BatchNorm, a dense head."""
    return nn.Sequential(
        nn.Conv2d(channels, 6, 3, stride=2, padding=1), nn.BatchNorm2d(6), nn.ReLU(),
        nn.Conv2d(6, 8, (3, 2)), nn.ELU(), nn.Flatten(), nn.LazyLinear(fields),
    )


@dtypes
@pytest.mark.parametrize("train", [True, False])
@given(G=image_groups(), data=st.data())
def test_frame_averaging_is_exact_for_any_cnn(G, data, dtype, train):
    fields = data.draw(st.integers(1, 5))
    fa = FrameAveraging(random_cnn(fields), G, fields)
    obs = torch.randn(4, 3, 12, 12, dtype=dtype)
    fa.encoder(obs[:1].float())  # materialise the lazy layer
    fa = fa.to(dtype).train(train)
    with torch.no_grad():
        out = fa(obs)
        assert out.shape == (4, fields * G.order)
        for g in every_element(G, "train" if train else "eval", dtype):
            assert_close_equivariant(fa(transform_image(g, obs)), act(fa.rho_out, g, out), obs, f"g={g}")


def test_frame_averaging_errors():
    with pytest.raises(ValueError, match="does not map a square pixel grid"):
        FrameAveraging(random_cnn(4), C(8), 4)
    fa = FrameAveraging(nn.Sequential(nn.Flatten(), nn.LazyLinear(5)), D(1), 4)
    with pytest.raises(ValueError, match=r"must output \(batch, 4\) features"):
        fa(torch.randn(2, 3, 8, 8))


@dtypes
@MODES
@given(G=groups_(), data=st.data())
def test_gru_equivariant_over_sequences(G, data, dtype, mode):
    rho_x = data.draw(representations(G, max_components=3))
    rho_h = data.draw(representations(G, permutation_only=True, max_components=3))
    # torch's gating, DreamerV3's normalised cell, with and without its update bias (only the
    # plain cell exports to nn.GRUCell)
    norm, update_bias = False, 0.0
    if mode != "export":
        norm, update_bias = data.draw(st.booleans()), data.draw(st.sampled_from([0.0, -1.0]))
    torch.manual_seed(data.draw(st.integers(0, 2**32 - 1)))  # a failing example replays as it failed
    cell = EquivariantGRUCell(rho_x, rho_h, norm=norm, update_bias=update_bias).to(dtype)
    with torch.no_grad():
        for p in cell.parameters():
            p.normal_()
    f = in_mode(cell, mode)
    exact = copy.deepcopy(f).double()
    T, B = 6, 3
    xs = torch.randn(T, B, rho_x.dim, dtype=dtype)
    h0 = torch.randn(B, rho_h.dim, dtype=dtype)

    def unroll(xs, h, f=f):
        out = []
        with torch.no_grad(), expand_once(f):
            for x in xs:
                h = f(x, h)
                out.append(h)
        return torch.stack(out)

    def rounding(xs, h):
        """equinn.testing's bound, for a whole sequence: the unroll's distance from a float64 copy's."""
        return 0.0 if dtype == torch.float64 else \
            (unroll(xs, h).double() - unroll(xs.double(), h.double(), exact)).norm().item()

    out, own, inputs = unroll(xs, h0), rounding(xs, h0), torch.cat([xs.flatten(), h0.flatten()])
    for g in every_element(G, mode, dtype):
        gxs, gh0 = act(rho_x, g, xs), act(rho_h, g, h0)
        assert_close_equivariant(unroll(gxs, gh0), act(rho_h, g, out), inputs, f"g={g}",
                                 own + rounding(gxs, gh0))


def test_gru_export_and_gradients():
    G = D(2)
    cell = EquivariantGRUCell(G.standard + G.trivial, G.regular * 3)
    x, h = torch.randn(4, 3), torch.randn(4, 12)
    plain = cell.export()
    assert isinstance(plain, nn.GRUCell)
    assert torch.equal(plain(x, h), cell(x, h))
    with expand_once(cell):
        for _ in range(3):
            h = cell(x, h)
    (h * torch.randn_like(h)).sum().backward()
    for name, p in cell.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("G", [D(1), D(2), C(4)])
def test_gru_large_batches_in_the_fourier_basis_match_dense(G, block_product):
    """Imagination's batches (≥ MIN_ROWS rows) can run the gates block-diagonally: the same cell
    as nn.GRUCell (float64 to 1e-12, gradients included) and still equivariant."""
    from unittest import mock

    from equinn.fourier import MIN_ROWS, FourierProduct

    torch.manual_seed(0)
    block_product("always")
    cell = EquivariantGRUCell(G.regular * 64, G.regular * 32).double()
    assert cell.input_gates.fourier is not None and cell.hidden_gates.fourier is not None
    x = torch.randn(MIN_ROWS, 64 * G.order, dtype=torch.float64, requires_grad=True)
    h = torch.randn(MIN_ROWS, 32 * G.order, dtype=torch.float64, requires_grad=True)
    calls = []
    original = FourierProduct.apply
    with mock.patch.object(FourierProduct, "apply", lambda *a: calls.append(1) or original(*a)):
        fast = cell(x, h)
    assert len(calls) == 2
    (w_ih, b_ih), (w_hh, b_hh) = cell.input_gates._expand(), cell.hidden_gates._expand()
    dense = torch.gru_cell(x, h, w_ih, w_hh, b_ih, b_hh)  # what nn.GRUCell computes, in the graph
    params = list(cell.parameters())
    grads_fast = torch.autograd.grad((fast * fast.detach()).sum(), [x, h, *params])
    grads_dense = torch.autograd.grad((dense * dense.detach()).sum(), [x, h, *params])
    assert (fast - dense).norm() <= 1e-12 * dense.norm()
    for a, b in zip(grads_fast, grads_dense):
        assert (a - b).norm() <= 1e-12 * b.norm()
    with torch.no_grad():
        for g in G.elements:
            lhs = cell(act(cell.rho_input, g, x), act(cell.rho_hidden, g, h))
            assert_close_equivariant(
                lhs, act(cell.rho_hidden, g, cell(x, h)), torch.cat([x, h], -1), f"g={g}"
            )


def test_gru_refuses_hidden_fields_without_pointwise_gates():
    with pytest.raises(ValueError, match="permutation fields.*standard"):
        EquivariantGRUCell(D(4).regular, D(4).regular + D(4).standard)
