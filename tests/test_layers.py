"""Nonlinearities, LayerNorm, pooling, the invariant projection and the MLP builder."""
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from equinn import (
    EquivariantLayerNorm, EquivariantMLP, GroupPooling, InvariantProjection, NormNonlinearity,
    PointwiseNonlinearity,
)
from groups import C, D
from strategies import MODES, assert_equivariant, dtypes, every_element, groups_, in_mode, representations


def _perturb(module):
    with torch.no_grad():
        for p in module.parameters():
            p.add_(torch.randn_like(p))


def _check(module, rho_in, rho_out, G, dtype, mode="train", batch=6):
    """f(ρ_in(g) x) = ρ_out(g) f(x) at every element g of G (``equinn.testing.assert_equivariant``)."""
    x = torch.randn(batch, rho_in.dim, dtype=dtype) * 2
    assert_equivariant(module, rho_in, rho_out, x, elements=every_element(G, mode, dtype))


@dtypes
@given(G=groups_(), data=st.data())
def test_pointwise_nonlinearity(G, data, dtype):
    rho = data.draw(representations(G, permutation_only=True))
    _check(PointwiseNonlinearity(rho, torch.nn.ELU()), rho, rho, G, dtype)


@dtypes
@given(G=groups_(), data=st.data())
def test_norm_nonlinearity(G, data, dtype):
    rho = data.draw(representations(G))
    module = NormNonlinearity(rho).to(dtype)
    _perturb(module)
    _check(module, rho, rho, G, dtype)


@dtypes
@MODES
@given(G=groups_(), data=st.data())
def test_layer_norm(G, data, dtype, mode):
    rho = data.draw(representations(G, permutation_only=(mode == "export")))
    module = EquivariantLayerNorm(rho).to(dtype)
    _perturb(module)
    f = in_mode(module, mode)
    _check(f, rho, rho, G, dtype, mode)


def test_layer_norm_ties_gain_and_equals_layernorm_on_permutation_fields():
    G = D(4)
    rho = G.regular * 3 + G.trivial * 2
    norm = EquivariantLayerNorm(rho)
    assert norm.gain.numel() == 5 and norm.bias_coefficients.numel() == 5
    _perturb(norm)
    x = torch.randn(4, rho.dim)
    plain = norm.export()
    assert isinstance(plain, torch.nn.LayerNorm)
    assert torch.equal(plain(x), norm(x))
    with pytest.raises(ValueError, match="non-permutation fields"):
        EquivariantLayerNorm(G.standard + G.regular).export()


@dtypes
@given(G=groups_(), data=st.data())
def test_group_pooling_is_invariant(G, data, dtype):
    rho = G.regular * data.draw(st.integers(1, 4))
    reduce = data.draw(st.sampled_from(["max", "mean"]))
    _check(GroupPooling(rho, reduce), rho, G.trivial * len(rho.components), G, dtype)


@dtypes
@given(G=groups_(), data=st.data())
def test_invariant_projection(G, data, dtype):
    rho = data.draw(representations(G)) + G.trivial
    proj = InvariantProjection(rho)
    assert proj.rho_out.dim == rho.multiplicities()[G.trivial]
    _check(proj, rho, proj.rho_out, G, dtype)


@dtypes
@MODES
@given(G=groups_(), data=st.data())
def test_mlp(G, data, dtype, mode):
    rho_in, rho_out = data.draw(representations(G)), data.draw(representations(G))
    mlp = EquivariantMLP(rho_in, rho_out, hidden=G.regular * 3, layers=data.draw(st.integers(0, 2))).to(dtype)
    _perturb(mlp)
    f = in_mode(mlp, mode)
    _check(f, rho_in, rho_out, G, dtype, mode)


def test_mlp_export_identical_and_gradients_reach_every_parameter():
    G = D(2)
    mlp = EquivariantMLP(
        G.standard + G.trivial, G.regular * 2 + G.irrep(1, 0), hidden=G.regular * 4, layers=2
    )
    x = torch.randn(5, 3)
    assert torch.equal(mlp.export()(x), mlp(x))
    norm_nl = NormNonlinearity(G.regular * 2 + G.irrep(1, 0))
    (norm_nl(mlp(x)) * torch.randn(5, 9)).sum().backward()
    for name, p in [*mlp.named_parameters(), *norm_nl.named_parameters()]:
        assert p.grad is not None and torch.isfinite(p.grad).all() and p.grad.abs().sum() > 0, name


def test_bad_construction_names_the_problem():
    with pytest.raises(ValueError, match="permutation fields.*standard"):
        PointwiseNonlinearity(D(4).standard + D(4).regular)
    with pytest.raises(ValueError, match="permutation fields"):
        EquivariantMLP(D(4).regular, D(4).regular, hidden=D(4).standard * 4)
    with pytest.raises(ValueError, match="pools regular fields"):
        GroupPooling(C(4).regular + C(4).trivial)
    with pytest.raises(ValueError, match="no invariant subspace"):
        InvariantProjection(C(4).standard)
    with pytest.raises(TypeError, match="groups.Representation"):
        EquivariantLayerNorm(32)


def _layers_of(G):
    from equinn import (
        EquivariantConv1x1, EquivariantGRUCell, EquivariantLayerNorm, EquivariantLinear, EquivariantMLP,
        GroupPooling, InvariantProjection, NormNonlinearity, PointwiseNonlinearity,
    )

    rho = G.regular * 2 + G.trivial
    return {
        "EquivariantLinear": (EquivariantLinear(rho, rho), (-1,)),
        "EquivariantConv1x1": (EquivariantConv1x1(rho, rho), (-3,)),
        "EquivariantLayerNorm": (EquivariantLayerNorm(rho), (-1,)),
        "PointwiseNonlinearity": (PointwiseNonlinearity(rho), (-1,)),
        "NormNonlinearity": (NormNonlinearity(rho + G.standard), (-1,)),
        "GroupPooling": (GroupPooling(G.regular * 2), (-1,)),
        "InvariantProjection": (InvariantProjection(rho), (-1,)),
        "EquivariantMLP": (EquivariantMLP(rho, rho, G.regular * 2), (-1,)),
        "EquivariantGRUCell": (EquivariantGRUCell(rho, rho), (-1,)),
    }


@pytest.mark.parametrize("name", list(_layers_of(D(3))))
@pytest.mark.parametrize("delta", [-1, 2])
def test_every_layer_refuses_a_wrong_width_naming_both(name, delta):
    """A last (or channel) dimension other than the representation's is refused with one line
    naming the expected and the given size — never uninitialised or silently broadcast output."""
    layer, (dim,) = _layers_of(D(3))[name]
    rho = layer.rho_input if name == "EquivariantGRUCell" else layer.rho_in
    shape = [2, rho.dim + delta] if dim == -1 else [2, rho.dim + delta, 3, 3]
    x = torch.randn(*shape)
    args = (x, torch.randn(2, layer.rho_hidden.dim)) if name == "EquivariantGRUCell" else (x,)
    with pytest.raises(ValueError, match=rf"expects {rho.dim} input features .*got {rho.dim + delta}$"):
        layer(*args)


def test_norm_nonlinearity_with_extra_columns_is_refused():
    """A 3-dimensional representation given 5 columns is refused, not answered with uninitialised
    columns 3–4."""
    from equinn import NormNonlinearity

    with pytest.raises(ValueError, match="expects 3 input features"):
        NormNonlinearity(D(3).standard + D(3).trivial)(torch.randn(2, 5))
