"""Mixed precision (dreamer.runtime, equinn.expansion): bf16 layers equivariant at bf16's rounding,
expansions cast once per sequence, float32 master weights, precision and allocator choices."""
from unittest import mock

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from dreamer import runtime
from cli import UserError
from equinn import EquivariantGRUCell, EquivariantLayerNorm, EquivariantLinear, EquivariantMLP, expand_once
from strategies import act, groups_, representations

# bfloat16's unit roundoff u = 2^-8. Under autocast a layer rounds its input and its output to bf16
# once each (products accumulate in float32), so f(g·x) and g·f(x) differ by ≤ 2u relative per
# layer, plus u·‖x‖ where ρ(g) is not a signed permutation (bf16(ρx) ≠ ρ bf16(x)). Bounds: 4u for
# one layer, 8u for an MLP with two hidden layers, relative to ‖f(x)‖ + ‖x‖.
U = 2.0**-8


def _check(lhs, rhs, x, rtol, what):
    lhs, rhs = lhs.float(), rhs.float()
    err, bound = (lhs - rhs).norm().item(), rtol * (rhs.norm().item() + x.norm().item())
    assert err <= bound, f"{what}: bf16 equivariance error {err:.3e} > {bound:.3e}"


def _bf16():
    return torch.autocast("cpu", dtype=torch.bfloat16)


@given(groups_(), st.data(), st.sampled_from(["never", "always"]))
def test_linear_and_norm_in_bfloat16_are_equivariant_to_its_rounding(G, data, product):
    import equinn.fourier

    previous = equinn.fourier.set_block_product(product)
    try:
        rho_in = (
            G.regular * data.draw(st.integers(1, 3)) if product == "always" else data.draw(representations(G))
        )
        rho_out = data.draw(representations(G))
        layer, norm = EquivariantLinear(rho_in, rho_out), EquivariantLayerNorm(rho_out)
        with torch.no_grad():
            for p in norm.parameters():
                p.add_(torch.randn_like(p))
        x = torch.randn(600, rho_in.dim)  # ≥ MIN_ROWS: the Fourier product where "always"
        for g in G.elements:
            with torch.no_grad(), _bf16():
                y, y_g = layer(x), layer(act(rho_in, g, x))
                assert y.dtype == torch.bfloat16
                _check(y_g, act(rho_out, g, y.float()), x, 4 * U, f"linear {rho_in}→{rho_out}, g={g}")
                z, z_g = norm(y), norm(act(rho_out, g, y.float()).bfloat16())
                _check(z_g, act(rho_out, g, z.float()), y.float(), 4 * U, f"norm {rho_out}, g={g}")
    finally:
        equinn.fourier.set_block_product(previous)


@given(groups_(n_max=4), st.data())
def test_mlp_and_gru_in_bfloat16_are_equivariant_to_its_rounding(G, data):
    rho_in = data.draw(representations(G))
    mlp = EquivariantMLP(rho_in, data.draw(representations(G)), hidden=G.regular * 8, layers=2)
    cell = EquivariantGRUCell(rho_in, G.regular * 4 + G.trivial)
    x, h = torch.randn(32, rho_in.dim), torch.randn(32, cell.rho_hidden.dim)
    with torch.no_grad(), _bf16():
        y, h_next = mlp(x).float(), cell(x, h).float()
        for g in G.elements:
            _check(mlp(act(rho_in, g, x)), act(mlp.rho_out, g, y), x, 8 * U, f"MLP, g={g}")
            _check(cell(act(rho_in, g, x), act(cell.rho_hidden, g, h)), act(cell.rho_hidden, g, h_next),
                   torch.cat([x, h], -1), 4 * U, f"GRU, g={g}")


def test_expansion_cast_once_per_sequence_under_autocast():
    """autocast would cast a (non-leaf) expanded weight at every call; the layers cast their
    expansion once for as long as it is current: once per expand_once block."""
    from groups import D

    cell = EquivariantGRUCell(D(1).regular * 4, D(1).regular * 4)
    seen = []
    original = torch.nn.functional.linear
    with mock.patch("torch.nn.functional.linear", lambda x, w, b=None: seen.append(w) or original(x, w, b)):
        with _bf16(), expand_once(cell):
            h = torch.zeros(3, 8)
            for _ in range(4):
                h = cell(torch.randn(3, 8), h)
    assert len(seen) == 8 and all(w.dtype == torch.bfloat16 for w in seen)
    assert len({id(w) for w in seen}) == 2  # input and hidden gates, each cast once for the four steps
    h.float().sum().backward()
    assert all(p.grad is not None and p.grad.dtype == torch.float32 for p in cell.parameters())
    # acting: in eval without gradients the expansion is cached, and its cast with it, across blocks
    cell.eval()
    seen.clear()
    with mock.patch("torch.nn.functional.linear", lambda x, w, b=None: seen.append(w) or original(x, w, b)):
        with torch.no_grad(), _bf16():
            for _ in range(3):
                with expand_once(cell):
                    cell(torch.randn(1, 8), torch.zeros(1, 8))
    assert len(seen) == 6 and len({id(w) for w in seen}) == 2


def test_auto_precision_follows_native_bfloat16():
    cpu = torch.device("cpu")
    with mock.patch.object(runtime, "_cpu_flags", return_value={"avx512f", "amx_bf16", "amx_tile"}):
        assert runtime.resolve_precision("auto", cpu) == torch.bfloat16
    with mock.patch.object(runtime, "_cpu_flags", return_value={"avx2", "avx512f"}):
        assert runtime.resolve_precision("auto", cpu) == torch.float32
        assert runtime.resolve_precision("bfloat16", cpu) == torch.bfloat16
    assert runtime.resolve_precision("float32", cpu) == torch.float32
    with pytest.raises(UserError, match="precision must be one of auto, float32, bfloat16"):
        runtime.resolve_precision("half", cpu)


def test_freed_memory_is_kept_for_reuse_on_glibc():
    import platform

    if platform.system() == "Linux" and platform.libc_ver()[0] == "glibc":
        assert runtime.keep_freed_memory()
    assert runtime.configure(torch.get_num_threads())["threads"] == torch.get_num_threads()
