"""The group-theory core: axioms, representations, characters, intertwiners, image actions."""
import itertools

import numpy as np
import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from groups import (
    C, D, Representation, character_inner, direct_sum, endomorphism_dim, intertwiner_basis, intertwiner_dim,
    transform_image,
)
from strategies import elements, groups_, image_groups, representations


@given(groups_())
def test_group_axioms(G):
    assert G.order == (2 if G.dihedral else 1) * G.n
    assert [g.index for g in G.elements] == list(range(G.order))
    e = G.identity
    for g, h, k in itertools.product(G.elements, repeat=3):
        assert (g * h) * k == g * (h * k)
    for g in G.elements:
        assert g * e == g == e * g
        assert g * g.inverse() == e == g.inverse() * g


@given(groups_())
def test_generators_generate(G):
    reached = {G.identity}
    frontier = [G.identity]
    while frontier:
        frontier = [g * s for g in frontier for s in G.generators if g * s not in reached]
        reached.update(frontier)
    assert reached == set(G.elements)


def test_documented_elements():
    assert [repr(g) for g in D(1).elements] == ["e", "f"]
    assert [repr(g) for g in D(2).elements] == ["e", "r", "f", "r f"]
    G = D(5)
    r, f = G.generators
    assert f * r == r.inverse() * f  # f r = r⁻¹ f
    assert G.element(2, 1) == r * r * f
    # D_1's reflection is x → −x; D_2 holds x → −x (f), y → −y (r f) and −I (r)
    assert np.array_equal(D(1).standard(D(1).element(0, 1)), np.diag([-1.0, 1.0]))
    assert np.array_equal(D(2).standard(D(2).element(1, 1)), np.diag([1.0, -1.0]))
    assert np.array_equal(D(2).standard(D(2).element(1, 0)), -np.eye(2))


@given(groups_(), st.data())
def test_representations_are_homomorphisms(G, data):
    rho = data.draw(representations(G))
    for g, h in itertools.product(G.elements, repeat=2):
        np.testing.assert_allclose(rho(g * h), rho(g) @ rho(h), atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("gij,gkj->gik", rho.matrices, rho.matrices),
        np.broadcast_to(np.eye(rho.dim), rho.matrices.shape),
        atol=1e-12,
    )
    assert rho.dim == sum(c.dim for c in rho.components)


@given(groups_())
def test_irreps_are_complete_and_orthogonal(G):
    irreps = G.irreps
    # real irreps: Σ dim² / dim End = |G|, and characters are orthogonal with ⟨χ, χ⟩ = dim End
    assert sum(p.dim**2 / endomorphism_dim(p) for p in irreps) == G.order
    for a, b in itertools.product(irreps, repeat=2):
        expected = endomorphism_dim(a) if a == b else 0
        assert character_inner(a, b) == pytest.approx(expected, abs=1e-12)
    for p in irreps:
        assert endomorphism_dim(p) == (2 if (p.dim == 2 and not G.dihedral) else 1)
        assert len(intertwiner_basis(p, p)) == endomorphism_dim(p)


@given(groups_(), st.data())
def test_decomposition_by_characters(G, data):
    rho = data.draw(representations(G))
    m = rho.multiplicities()
    np.testing.assert_allclose(sum(k * p.character for p, k in m.items()), rho.character, atol=1e-12)
    reg = G.regular.multiplicities()
    assert all(reg[p] == p.dim // endomorphism_dim(p) for p in G.irreps)


@given(groups_(), st.data())
def test_intertwiner_dimension_and_constraint(G, data):
    rho_in, rho_out = (
        data.draw(representations(G, max_components=3)),
        data.draw(representations(G, max_components=3)),
    )
    basis = intertwiner_basis(rho_in, rho_out)
    assert len(basis) == intertwiner_dim(rho_in, rho_out)
    if len(basis):
        flat = basis.reshape(len(basis), -1)
        assert np.linalg.matrix_rank(flat) == len(basis)
        for g in G.generators:
            err = np.abs(rho_out(g) @ basis - basis @ rho_in(g)).max()
            assert err <= 1e-12 * max(1.0, np.abs(basis).max())


def test_monomial_bases_are_exact_integers():
    G = D(4)
    basis = intertwiner_basis(G.regular, G.regular + G.standard)
    assert set(np.unique(basis)) <= {-1.0, 0.0, 1.0}
    for g in G.elements:
        assert np.array_equal((G.regular + G.standard)(g) @ basis, basis @ G.regular(g))


@given(image_groups(), st.data())
def test_image_action_moves_pixels_by_standard_rep(G, data):
    H = W = 6
    row, col = data.draw(st.integers(0, H - 1)), data.draw(st.integers(0, W - 1))
    img = np.zeros((1, H, W))
    img[0, row, col] = 1
    xy = np.array([col - (W - 1) / 2, (H - 1) / 2 - row])
    for g in G.elements:
        out = transform_image(g, img)
        new_xy = G.standard(g) @ xy
        assert out[0, round((H - 1) / 2 - new_xy[1]), round(new_xy[0] + (W - 1) / 2)] == 1
        assert out.sum() == 1


@given(image_groups(), st.data())
def test_image_action_is_a_group_action(G, data):
    rho = data.draw(representations(G, max_components=2))
    x = torch.randn(2, rho.dim, 4, 4, dtype=torch.float64)
    g, h = data.draw(elements(G)), data.draw(elements(G))
    lhs = transform_image(g * h, x, rho)
    rhs = transform_image(g, transform_image(h, x, rho), rho)
    torch.testing.assert_close(lhs, rhs, rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        transform_image(g, x.numpy(), rho), transform_image(g, x, rho).numpy(), atol=1e-12
    )


def test_errors_name_what_is_wrong():
    with pytest.raises(ValueError, match="does not map a square pixel grid"):
        transform_image(C(3).generators[0], np.zeros((1, 4, 4)))
    with pytest.raises(ValueError, match="square images"):
        transform_image(C(4).generators[0], np.zeros((1, 4, 6)))
    with pytest.raises(ValueError, match="different groups"):
        intertwiner_basis(D(2).regular, C(4).regular)
    with pytest.raises(ValueError, match="different groups"):
        direct_sum(D(2).regular, D(1).regular)
    with pytest.raises(ValueError, match=r"shape \(4, d, d\)"):
        Representation(D(2), np.zeros((3, 2, 2)), "bad")
    with pytest.raises(ValueError, match="not a homomorphism"):
        Representation(C(3), np.stack([np.eye(1), -np.eye(1), np.eye(1)]), "bad")
    with pytest.raises(ValueError, match="integer n >= 1"):
        C(0)
    with pytest.raises(ValueError, match="no irrep"):
        D(4).irrep(2, 2)


@given(groups_(), st.data())
def test_subgroup_embedding_and_restriction(G, data):
    divisors = [m for m in range(1, G.n + 1) if G.n % m == 0]
    m = data.draw(st.sampled_from(divisors))
    H = data.draw(st.sampled_from([C(m), D(m)] if G.dihedral else [C(m)]))
    emb = G.embedding(H)
    for a, b in itertools.product(H.elements, repeat=2):
        assert emb[(a * b).index] == emb[a.index] * emb[b.index]  # a homomorphism
    rho = data.draw(representations(G, max_components=2))
    res = rho.restrict(H)  # validated as a representation of H on construction
    assert res.group is H and res.dim == rho.dim
    for h in H.elements:
        np.testing.assert_array_equal(res(h), rho(emb[h.index]))


def test_bad_subgroup_names_valid_ones():
    with pytest.raises(ValueError, match="not a subgroup of D_2; its subgroups here are C_1, C_2, D_1, D_2"):
        D(2).embedding(D(4))
