"""EquivariantLinear and EquivariantConv1x1: exact equivariance, export, caching, init, errors."""
import json
from unittest import mock

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from equinn import EquivariantConv1x1, EquivariantLinear, expand_once
from groups import C, D, transform_image
from strategies import (
    MODES, act, assert_close_equivariant, dtypes, every_element, groups_, image_groups, in_mode,
    representations,
)


def _randomise_bias(layer):
    if layer.bias_coefficients is not None:
        with torch.no_grad():
            layer.bias_coefficients.normal_()


@dtypes
@MODES
@given(G=groups_(), data=st.data())
def test_linear_equivariance(G, data, dtype, mode):
    rho_in, rho_out = data.draw(representations(G)), data.draw(representations(G))
    layer = EquivariantLinear(rho_in, rho_out).to(dtype)
    _randomise_bias(layer)
    f = in_mode(layer, mode)
    x = torch.randn(7, rho_in.dim, dtype=dtype)
    with torch.no_grad():
        fx = f(x)
        for g in every_element(G, mode, dtype):
            assert_close_equivariant(
                f(act(rho_in, g, x)), act(rho_out, g, fx), x, f"{rho_in}→{rho_out}, g={g}"
            )


@dtypes
@MODES
@given(G=image_groups(), data=st.data())
def test_conv1x1_equivariance_moves_pixels_too(G, data, dtype, mode):
    rho_in, rho_out = (
        data.draw(representations(G, max_components=3)),
        data.draw(representations(G, max_components=3)),
    )
    layer = EquivariantConv1x1(rho_in, rho_out).to(dtype)
    _randomise_bias(layer)
    f = in_mode(layer, mode)
    x = torch.randn(3, rho_in.dim, 6, 6, dtype=dtype)
    with torch.no_grad():
        fx = f(x)
        for g in every_element(G, mode, dtype):
            assert_close_equivariant(
                f(transform_image(g, x, rho_in)), transform_image(g, fx, rho_out), x, f"g={g}"
            )


@given(groups_(), st.data())
def test_export_gives_identical_outputs(G, data):
    rho_in, rho_out = data.draw(representations(G)), data.draw(representations(G))
    layer = EquivariantLinear(rho_in, rho_out)
    _randomise_bias(layer)
    x = torch.randn(5, rho_in.dim)
    exported = layer.export()
    assert isinstance(exported, torch.nn.Linear)
    assert torch.equal(exported(x), layer(x))
    conv = EquivariantConv1x1(rho_in, rho_out)
    xi = torch.randn(2, rho_in.dim, 3, 3)
    assert torch.equal(conv.export()(xi), conv(xi))


@given(groups_(), st.data())
def test_gradients_reach_every_parameter(G, data):
    rho_in = data.draw(representations(G))
    rho_out = data.draw(representations(G)) + G.regular  # a regular field: nonzero weight and bias
    layer = EquivariantLinear(rho_in, rho_out)
    (layer(torch.randn(4, rho_in.dim)) * torch.randn(4, rho_out.dim)).sum().backward()
    for name, p in layer.named_parameters():
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_bias_only_on_trivial_part():
    G = D(4)
    layer = EquivariantLinear(G.regular, G.standard * 2 + G.regular * 3 + G.trivial)
    assert layer.bias_coefficients.numel() == 3 + 1  # one per regular field, one for the trivial field
    assert EquivariantLinear(G.regular, G.standard).bias_coefficients is None
    with torch.no_grad():
        layer.bias_coefficients.normal_()
    _, bias = layer.expanded()
    assert torch.equal(bias[:4], torch.zeros(4))  # standard fields get none
    assert torch.equal(bias[4:12], bias[4].expand(8))  # tied within a regular field


@pytest.mark.parametrize("rho", ["regular", "mixed"])
def test_init_keeps_unit_scale(rho):
    torch.manual_seed(0)
    G = D(4)
    rho_in = G.regular * 16 if rho == "regular" else G.regular * 8 + G.standard * 16 + G.trivial * 8
    rho_out = G.regular * 16 if rho == "regular" else G.standard * 8 + G.regular * 8 + G.irrep(1, 0) * 4
    x = torch.randn(4096, rho_in.dim)
    ys = [EquivariantLinear(rho_in, rho_out)(x) for _ in range(8)]
    second_moment = torch.stack([y.pow(2).mean() for y in ys]).mean().item()
    assert 0.9 < second_moment < 1.1


def test_eval_caches_expansion_until_parameters_change():
    G = C(4)
    layer = EquivariantLinear(G.regular * 4, G.regular * 4).eval()
    x = torch.randn(3, 16)
    with mock.patch.object(layer, "_expand", wraps=layer._expand) as expand:
        with torch.no_grad():
            y0 = layer(x)
            layer(x)
            assert expand.call_count == 1
            layer.coefficients.add_(1.0)  # an in-place change invalidates the cache
            y1 = layer(x)
            assert expand.call_count == 2 and not torch.equal(y0, y1)
        layer.load_state_dict(
            {k: v.clone() for k, v in EquivariantLinear(G.regular * 4, G.regular * 4).state_dict().items()}
        )
        with torch.no_grad():
            layer(x)
        assert expand.call_count == 3
        layer(x).sum().backward()  # gradients wanted: expand afresh, never from the detached cache
        assert expand.call_count == 4 and layer.coefficients.grad is not None
        layer.train()
        layer(x)
        layer(x)
        assert expand.call_count == 6


def test_expand_once_shares_one_expansion_and_keeps_gradients():
    G = D(2)
    layer = EquivariantLinear(G.regular * 3, G.regular * 3).double()
    xs = torch.randn(5, 2, 12, dtype=torch.float64)

    def loop():
        h = torch.zeros(2, 12, dtype=torch.float64)
        for x in xs:
            h = torch.tanh(layer(x + h))
        return h.sum()

    loop().backward()
    reference = layer.coefficients.grad.clone()
    layer.zero_grad()
    with mock.patch.object(layer, "_expand", wraps=layer._expand) as expand:
        with expand_once(layer):
            loss = loop()
        assert expand.call_count == 1
    loss.backward()
    torch.testing.assert_close(layer.coefficients.grad, reference, rtol=1e-12, atol=1e-12)


def test_bad_construction_names_the_problem():
    with pytest.raises(ValueError, match=r"different groups \(D_2 and C_4\)"):
        EquivariantLinear(D(2).regular, C(4).regular)
    with pytest.raises(TypeError, match="groups.Representation"):
        EquivariantLinear(16, D(2).regular)
    layer = EquivariantLinear(D(2).regular * 2, D(2).regular)
    with pytest.raises(ValueError, match="expects 8 input features"):
        layer(torch.randn(3, 6))
    with pytest.raises(ValueError, match="expects 8 input features"):
        EquivariantConv1x1(D(2).regular * 2, D(2).regular)(torch.randn(1, 6, 4, 4))


def _fourier_outputs(G):
    """Outputs the Fourier-basis product serves: regular fields, trivials (a value head), and
    regular fields interleaved with every irrep of the group."""
    mixed = G.regular * 8
    for irrep in G.irreps:
        mixed = mixed + irrep * 3 + G.regular * 4
    return {"regular": G.regular * 24, "trivial": G.trivial * 48, "mixed": mixed}


@pytest.mark.parametrize("G", [C(2), C(3), C(4), C(8), D(1), D(2), D(3), D(4), D(6)])
@pytest.mark.parametrize("mode", ["train", "eval"])
@pytest.mark.parametrize("out", ["regular", "trivial", "mixed"])
def test_fourier_product_matches_dense_and_is_equivariant(G, mode, out, block_product):
    """Large batches out of regular fields can run block-diagonally in the Fourier basis
    (equinn.fourier), with blocks computed from the coefficients (no dense weight): the same map as
    the dense product, gradients included, float64 to 1e-12, for every group (sign irreps,
    absolutely irreducible and complex-type 2-D irreps)."""
    from equinn.fourier import MIN_ROWS, FourierProduct

    torch.manual_seed(0)
    block_product("always")
    layer = EquivariantLinear(G.regular * 16, _fourier_outputs(G)[out]).double()
    _randomise_bias(layer)
    layer.train(mode == "train")
    assert layer.fourier is not None
    x = torch.randn(MIN_ROWS, 16 * G.order, dtype=torch.float64, requires_grad=True)
    calls = []
    original = FourierProduct.apply
    dense_weight = AssertionError("the dense weight expanded: the blocks come from the coefficients")
    with mock.patch("torch.nn.functional.linear", side_effect=AssertionError("dense path taken")), \
            mock.patch.object(layer, "weight_expansion", mock.Mock(side_effect=dense_weight)), \
            mock.patch.object(FourierProduct, "apply", lambda *a: calls.append(1) or original(*a)):
        fast = layer(x)
    assert calls
    grads_fast = torch.autograd.grad((fast * fast.detach()).sum(), [x, *layer.parameters()])
    weight, bias = layer._expand()
    dense = torch.nn.functional.linear(x, weight, bias)
    grads_dense = torch.autograd.grad((dense * dense.detach()).sum(), [x, *layer.parameters()])
    assert (fast - dense).norm() <= 1e-12 * dense.norm()
    for a, b in zip(grads_fast, grads_dense):
        assert (a - b).norm() <= 1e-12 * b.norm()
    with torch.no_grad():
        for g in G.elements:
            assert_close_equivariant(
                layer(act(layer.rho_in, g, x)), act(layer.rho_out, g, layer(x)), x, f"g={g}"
            )
    small = x[: MIN_ROWS // 2].detach()  # below the threshold: the dense product, identical to export()
    assert torch.equal(layer(small), layer.export()(small))


def test_fourier_product_only_out_of_regular_fields_into_irreps_and_regular_fields():
    from equinn.fourier import FourierProduct

    for rho_in, rho_out in [
        (D(1).regular * 362, D(1).regular * 362),
        (C(4).regular * 64, C(4).trivial * 255),
        (C(4).regular * 8, C(4).trivial + C(4).standard + C(4).trivial * 2),  # the C_4 actor
        (D(3).regular * 8, D(3).regular * 8 + D(3).standard),  # standard = irrep(1, 1)
    ]:
        assert EquivariantLinear(rho_in, rho_out).fourier is not None, (rho_in, rho_out)
    for rho_in, rho_out in [
        (C(1).regular * 64, C(1).regular * 64),  # nothing to split
        (D(1).regular * 64 + D(1).irrep(1, 0), D(1).regular * 64),  # an irrep input
        (D(2).regular * 8, D(2).regular * 8 + D(2).standard),  # D_2's standard: two irreps
        (C(2).regular * 8, C(2).standard),
    ]:
        assert not FourierProduct.applies(rho_in, rho_out), (rho_in, rho_out)
        assert EquivariantLinear(rho_in, rho_out).fourier is None, (rho_in, rho_out)


def test_auto_takes_the_fourier_product_where_it_measured_faster(block_product, tmp_path, monkeypatch):
    """``auto`` times both products once per layer shape, rows, dtype, device, train or forward, and
    in a sequence (expand_once) or not, keeps the answer on disk for the machine, and follows it; a
    batch below MIN_ROWS never measures."""
    import equinn.fourier as fourier

    monkeypatch.setenv("EQUINN_CACHE", str(tmp_path))
    monkeypatch.setattr(fourier, "_choices", fourier._Choices())
    block_product("auto")
    layer = EquivariantLinear(D(2).regular * 8, D(2).regular * 8)
    verdicts = iter([True, False, False])
    measured = []
    original_measure = fourier._measure
    monkeypatch.setattr(fourier, "_measure", lambda *a: measured.append(a[1:]) or next(verdicts))
    calls = []
    original = fourier.FourierProduct.apply
    monkeypatch.setattr(fourier.FourierProduct, "apply", lambda *a: calls.append(1) or original(*a))
    state = torch.get_rng_state()
    layer(torch.randn(600, 32))  # 512 rows' bucket, training: measured faster → Fourier
    layer(torch.randn(700, 32))  # same bucket: no second measurement
    with torch.no_grad():
        layer(torch.randn(2048, 32))  # forward only, another bucket: measured slower → dense
    layer(torch.randn(fourier.MIN_ROWS - 1, 32))  # below MIN_ROWS
    with expand_once(layer):  # a sequence (one expansion for every step) is a shape of its own
        layer(torch.randn(600, 32)), layer(torch.randn(600, 32))
    assert measured == [
        (512, torch.float32, torch.device("cpu"), True, False),
        (2048, torch.float32, torch.device("cpu"), False, False),
        (512, torch.float32, torch.device("cpu"), True, True),
    ]
    assert len(calls) == 2
    stored = json.loads((tmp_path / "block_product.json").read_text())
    (choices,) = stored.values()
    assert sorted(choices.values()) == [False, False, True]
    assert sum(name.endswith("|train|sequence") for name in choices) == 1
    monkeypatch.setattr(fourier, "_choices", fourier._Choices())  # a new process on the same machine
    monkeypatch.setattr(fourier, "_measure", lambda *a: pytest.fail("measured again"))
    layer(torch.randn(600, 32))
    assert len(calls) == 3
    # what this process's layers took, not the whole cache it read
    (used,) = fourier.block_product_choices().items()
    assert choices[used[0]] == used[1] and len(choices) == 3
    monkeypatch.setattr(fourier, "_choices", fourier._Choices())  # a real measurement draws from a
    monkeypatch.setattr(fourier, "_measure", original_measure)     # forked generator: the same stream
    monkeypatch.setenv("EQUINN_CACHE", str(tmp_path / "fresh"))    # as a run that reads the choice
    torch.set_rng_state(state)
    a = layer(torch.randn(600, 32)) + torch.randn(1)
    torch.set_rng_state(state)
    b = layer(torch.randn(600, 32)) + torch.randn(1)
    assert torch.equal(a, b)
    with expand_once(layer):  # measured for real in a sequence: each product's expansion made once
        loss = layer(torch.randn(600, 32)).sum()
    loss.backward()
    assert any(name.endswith("|train|sequence") for name in fourier.block_product_choices())


def test_expand_once_in_eval_takes_the_eval_cache():
    """Acting runs a time loop of length 1 per step under expand_once in eval mode: the weights come
    from the eval cache, expanded once for all steps, not once per step."""
    layer = EquivariantLinear(D(2).regular * 4, D(2).regular * 4).eval()
    x = torch.randn(3, 16)
    with mock.patch.object(layer, "_expand", wraps=layer._expand) as expand, torch.no_grad():
        for _ in range(5):
            with expand_once(layer):
                layer(x), layer(x)
        assert expand.call_count == 1
        layer.coefficients.mul_(2.0)
        with expand_once(layer):
            layer(x)
        assert expand.call_count == 2


def test_fourier_blocks_are_expanded_by_the_same_rules(block_product):
    """The Fourier-basis blocks are an expansion of their own: once per training forward, once per
    block under expand_once (gradients kept), once in eval until a parameter changes."""
    from equinn.fourier import MIN_ROWS

    block_product("always")
    layer = EquivariantLinear(D(2).regular * 4, D(2).regular * 4).double()
    x = torch.randn(MIN_ROWS, 16, dtype=torch.float64)
    with mock.patch.object(layer, "_expand_form", wraps=layer._expand_form) as expand, \
            mock.patch.object(layer, "_expand", side_effect=AssertionError("dense weight expanded")):
        layer(x), layer(x)
        assert expand.call_count == 2
        with expand_once(layer):
            loss = (layer(x) + layer(torch.tanh(x))).sum()
        assert expand.call_count == 3
        loss.backward()
        assert layer.coefficients.grad.abs().sum() > 0
        layer.eval()
        with torch.no_grad():
            y0, y1 = layer(x), layer(x)
            assert expand.call_count == 4 and torch.equal(y0, y1)
            layer.coefficients.mul_(2.0)
            assert expand.call_count == 4 and not torch.equal(layer(x), y0)
            assert expand.call_count == 5


def test_edits_through_data_are_seen_after_refresh():
    """The eval cache keys on each parameter's version counter, which ``.data`` bypasses: such an
    edit is invisible until ``equinn.refresh(module)``, as the docs say."""
    from equinn import refresh

    layer = EquivariantLinear(D(2).regular * 2, D(2).regular * 2).eval()
    x = torch.randn(3, 8)
    with torch.no_grad():
        y = layer(x)
        layer.coefficients.data.mul_(2)
        assert torch.equal(layer(x), y)  # stale, as documented
        refresh(layer)
        torch.testing.assert_close(layer(x), 2 * y)


def test_the_fourier_product_must_win_twice_in_alternating_order():
    """The choice ``auto`` keeps for good: one set of timings in which the dense product happened
    to run slow does not decide, and each pair alternates which product runs first."""
    import equinn.fourier as fourier

    def timer(times, order, name):
        times = iter(times)
        return lambda: order.append(name) or next(times)

    order = []
    steady = fourier._fourier_faster(timer([2.0] * 10, order, "dense"), timer([1.0] * 10, order, "fourier"))
    assert steady and order[:4] == ["dense", "fourier", "fourier", "dense"]
    noisy_first_set = timer([2.0] * 5 + [1.0] * 5, [], "dense")
    assert not fourier._fourier_faster(noisy_first_set, timer([1.5] * 10, [], "fourier"))
    assert not fourier._fourier_faster(timer([1.0] * 10, [], "dense"), timer([0.96] * 10, [], "fourier"))


@pytest.mark.parametrize("G, passes, direct", [(D(1), 2, 2), (C(2), 2, 2), (D(2), 8, 12), (C(4), 6, 8)])
def test_the_transforms_share_a_butterflys_pair_sums(G, passes, direct):
    """The elementwise transforms' planned sums compute exactly S x and Sᵀ v (their coefficients,
    rebuilt from the plan, equal S's), in fewer passes over the data where four coordinates allow a
    butterfly's first stage: D_2 8 instead of 12, C_4 6 instead of 8."""
    from equinn.fourier import _passes, _plan

    signs = EquivariantLinear(G.regular * 2, G.regular * 2).fourier.signs
    for matrix, plan in [(signs.matrix, (signs.row_pairs, signs.rows)),
                         (signs.matrix.T, (signs.column_pairs, signs.columns))]:
        n = matrix.shape[1]
        pairs, outputs = plan
        inputs = list(np.eye(n)) + [np.eye(n)[i] + s * np.eye(n)[j] for i, j, s in pairs]
        rebuilt = np.array([sum(c * inputs[k] for c, k in terms) for terms in outputs])
        assert np.array_equal(rebuilt, matrix)
        assert _passes(plan) == passes and _passes(_plan(matrix, pairings=())) == direct
