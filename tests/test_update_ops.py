"""benchmarks/update_ops.py sorts a profile's self time into products, Fourier transforms and the rest."""
import sys
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from equinn import EquivariantLinear
from equinn.fourier import set_block_product
from groups import D

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import update_ops  # noqa: E402 - needs the sys.path entry above


def test_a_fourier_layer_splits_into_products_transforms_and_the_rest():
    """A D_2 layer forced into the Fourier basis runs its transforms and block products; a SiLU after
    it is the rest. Every self microsecond lands in exactly one kind, and the sums inside the
    transforms are not counted again among the rest's operators."""
    previous = set_block_product("always")
    try:
        rho = D(2).regular * 8
        layer = EquivariantLinear(rho, rho)
        x = torch.randn(256, rho.dim, requires_grad=True)
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            torch.nn.functional.silu(layer(x)).sum().backward()
    finally:
        set_block_product(previous)
    events = list(prof.events())
    per_kind, per_op = update_ops.kinds(events)
    assert per_kind["products"] > 0 and per_kind["Fourier transforms"] > 0 and per_kind["the rest"] > 0
    assert "aten::silu" in per_op and not set(per_op) & (update_ops.PRODUCTS | set(update_ops.TRANSFORMS))
    assert abs(sum(per_op.values()) - per_kind["the rest"]) < 1e-9
    counted = sum(e.self_cpu_time_total for e in events if not e.name.startswith("ProfilerStep")) / 1e6
    assert abs(sum(per_kind.values()) - counted) < 1e-6
