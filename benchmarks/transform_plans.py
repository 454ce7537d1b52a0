"""The Fourier transforms' planned sums against direct ones, on the same layer in one process.

    python benchmarks/transform_plans.py [--rounds 15] [--threads 2]
        # writes benchmarks/results/transform_plans.md

For D_2 and C_4 (the order-4 groups, where ``equinn.fourier`` shares a butterfly's pair sums), one
hidden layer of an update (256 regular fields in and out, 16384 rows, forward and backward, the
Fourier-basis product forced) runs with its planned sums and with a copy of it whose transforms sum
every output directly from the coordinates, in alternating order; medians of ``--rounds``.
"""
from __future__ import annotations

import datetime
import statistics
import sys
import time
from pathlib import Path

import torch

from equinn import EquivariantLinear
from equinn.fourier import _passes, _SignSums, set_block_product
from groups import C, D

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above

ROWS, FIELDS = 16384, 256


def step(layer, x) -> None:
    y = layer(x)
    y.backward(torch.ones_like(y))


def main() -> int:
    args = arguments(__doc__, "transform_plans", rounds=15)
    set_block_product("always")
    lines = [
        f"# Fourier transforms: shared pair sums against direct sums — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} "
        f"({FIELDS} regular fields in and out, {ROWS} rows, "
        f"forward and backward, the Fourier-basis product forced; medians of {args.rounds} rounds in "
        "alternating order).",
        "",
        "| group | passes per transform (planned / direct) | planned | direct | planned / direct |",
        "|---|---|---|---|---|",
    ]
    for G in (D(2), C(4)):
        layers = {}
        for plan in ("planned", "direct"):
            torch.manual_seed(0)
            layers[plan] = EquivariantLinear(G.regular * FIELDS, G.regular * FIELDS)
        x = torch.randn(ROWS, G.order * FIELDS, requires_grad=True)
        for layer in layers.values():
            layer(x)  # builds the layer's product
        plain = layers["direct"].fourier
        planned_passes = _passes((plain.signs.row_pairs, plain.signs.rows))
        direct = [_SignSums(sums.matrix, pairings=()) for sums in (plain.signs, plain.signs_in)]
        plain.signs, plain.signs_in = direct
        direct_passes = _passes((plain.signs.row_pairs, plain.signs.rows))
        torch.testing.assert_close(layers["planned"](x), layers["direct"](x))  # the same map

        for layer in layers.values():
            for _ in range(3):
                step(layer, x)
        times = {plan: [] for plan in layers}
        for _ in range(args.rounds):
            for plan, layer in layers.items():
                start = time.perf_counter()
                step(layer, x)
                times[plan].append(time.perf_counter() - start)
        planned, plain_time = (statistics.median(times[p]) for p in ("planned", "direct"))
        lines.append(f"| {G} | {planned_passes} / {direct_passes} | {planned * 1e3:.1f} ms | "
                     f"{plain_time * 1e3:.1f} ms | {planned / plain_time:.2f}× |")
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
