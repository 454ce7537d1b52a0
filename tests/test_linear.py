"""EquivariantLinear and EquivariantConv1x1: exact equivariance, export, caching, init, errors."""
from unittest import mock

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from equinn import EquivariantConv1x1, EquivariantLinear, expand_once
from groups import C, D, transform_image
from strategies import MODES, act, assert_close_equivariant, dtypes, elements, groups_, image_groups, in_mode, representations


def _randomise_bias(layer):
    if layer.bias_coefficients is not None:
        with torch.no_grad():
            layer.bias_coefficients.normal_()


@given(groups_(), st.data(), dtypes, MODES)
def test_linear_equivariance(G, data, dtype, mode):
    rho_in, rho_out = data.draw(representations(G)), data.draw(representations(G))
    layer = EquivariantLinear(rho_in, rho_out).to(dtype)
    _randomise_bias(layer)
    f = in_mode(layer, mode)
    x = torch.randn(7, rho_in.dim, dtype=dtype)
    g = data.draw(elements(G))
    with torch.no_grad():
        assert_close_equivariant(f(act(rho_in, g, x)), act(rho_out, g, f(x)), x, f"{rho_in}→{rho_out}, g={g}")


@given(image_groups(), st.data(), dtypes, MODES)
def test_conv1x1_equivariance_moves_pixels_too(G, data, dtype, mode):
    rho_in, rho_out = data.draw(representations(G, max_components=3)), data.draw(representations(G, max_components=3))
    layer = EquivariantConv1x1(rho_in, rho_out).to(dtype)
    _randomise_bias(layer)
    f = in_mode(layer, mode)
    x = torch.randn(3, rho_in.dim, 6, 6, dtype=dtype)
    g = data.draw(elements(G))
    with torch.no_grad():
        lhs = f(transform_image(g, x, rho_in))
        rhs = transform_image(g, f(x), rho_out)
    assert_close_equivariant(lhs, rhs, x, f"g={g}")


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
        layer.load_state_dict({k: v.clone() for k, v in EquivariantLinear(G.regular * 4, G.regular * 4).state_dict().items()})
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
    with pytest.raises(ValueError, match="D_2 but rho_out of C_4"):
        EquivariantLinear(D(2).regular, C(4).regular)
    with pytest.raises(TypeError, match="groups.Representation"):
        EquivariantLinear(16, D(2).regular)
    layer = EquivariantLinear(D(2).regular * 2, D(2).regular)
    with pytest.raises(ValueError, match="expects 8 input features"):
        layer(torch.randn(3, 6))
    with pytest.raises(ValueError, match="expects 8 input features"):
        EquivariantConv1x1(D(2).regular * 2, D(2).regular)(torch.randn(1, 6, 4, 4))


def _sign_outputs(G):
    """Outputs the character-basis product serves: regular fields, trivials (a value head) and a
    mix of regular fields with every one-dimensional irrep, interleaved."""
    mixed = G.regular * 8
    for irrep in G.irreps:
        mixed = mixed + irrep * 5 + G.regular * 4
    return {"regular": G.regular * 48, "trivial": G.trivial * 48, "mixed": mixed}


@pytest.mark.parametrize("G", [C(2), D(1), D(2)])
@pytest.mark.parametrize("mode", ["train", "eval"])
@pytest.mark.parametrize("out", ["regular", "trivial", "mixed"])
def test_character_basis_product_matches_dense_and_is_equivariant(G, mode, out):
    """Large batches out of regular fields of sign-only groups take the block-diagonal path
    (equinn.isotypic): same map as the dense product, gradients included, float64 to 1e-12."""
    from equinn.isotypic import MIN_ROWS, SignFourier

    torch.manual_seed(0)
    with mock.patch.object(SignFourier, "pays", staticmethod(lambda rho_in, rho_out: True)):  # small, exact
        layer = EquivariantLinear(G.regular * 64, _sign_outputs(G)[out]).double()
    _randomise_bias(layer)
    layer.train(mode == "train")
    assert layer.sign_fourier is not None
    x = torch.randn(MIN_ROWS, 64 * G.order, dtype=torch.float64, requires_grad=True)
    with mock.patch("torch.nn.functional.linear", side_effect=AssertionError("dense path taken")):
        fast = layer(x)
    grads_fast = torch.autograd.grad((fast * fast.detach()).sum(), [x, *layer.parameters()])
    weight, bias = layer._expand()
    dense = torch.nn.functional.linear(x, weight, bias)
    grads_dense = torch.autograd.grad((dense * dense.detach()).sum(), [x, *layer.parameters()])
    assert (fast - dense).norm() <= 1e-12 * dense.norm()
    for a, b in zip(grads_fast, grads_dense):
        assert (a - b).norm() <= 1e-12 * b.norm()
    with torch.no_grad():
        for g in G.elements:
            assert_close_equivariant(layer(act(layer.rho_in, g, x)), act(layer.rho_out, g, layer(x)), x, f"g={g}")
    small = x[: MIN_ROWS // 2].detach()  # below the threshold: the dense product, identical to export()
    assert torch.equal(layer(small), layer.export()(small))


def test_character_basis_only_where_every_irrep_is_a_sign_and_it_pays():
    from equinn.isotypic import SignFourier

    # the update's wide layers at the default sizes (hidden 362 / 256 fields, deter 181)
    for rho_in, rho_out in [(D(1).regular * 362, D(1).regular * 362), (D(2).regular * 256, D(2).regular * 256),
                            (D(1).regular * 362, D(1).trivial * 255), (D(1).regular * 181, D(1).regular * 543)]:
        assert EquivariantLinear(rho_in, rho_out).sign_fourier is not None, (rho_in, rho_out)
    for rho_in, rho_out in [(C(4).regular * 64, C(4).regular * 64), (D(3).regular * 64, D(3).regular * 64),
                            (C(1).regular * 64, C(1).regular * 64),
                            (D(1).regular * 64 + D(1).irrep(1, 0), D(1).regular * 64),  # an irrep input
                            (D(2).regular * 64, D(2).regular * 64 + D(2).standard)]:
        assert not SignFourier.applies(rho_in, rho_out), (rho_in, rho_out)
        assert EquivariantLinear(rho_in, rho_out).sign_fourier is None, (rho_in, rho_out)
    # structurally possible, but the transforms would cost more than the product saves
    for rho_in, rho_out in [(D(1).regular * 362, D(1).irrep(1, 0) + D(1).trivial),  # the actor's output
                            (D(1).regular * 362, D(1).trivial), (D(1).regular * 362, D(1).regular * 46),
                            (D(2).regular * 16, D(2).regular * 16)]:
        assert SignFourier.applies(rho_in, rho_out) and not SignFourier.pays(rho_in, rho_out)
        assert EquivariantLinear(rho_in, rho_out).sign_fourier is None, (rho_in, rho_out)
