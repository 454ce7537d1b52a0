"""Speed of the equivariant layers against plain torch on the same dimensions, against their targets.

    python benchmarks/equinn_speed.py            # prints the table, writes benchmarks/results/equinn_speed.md

Measurements alternate between the two contenders round by round (so drift in the machine's speed
hits both alike) and report medians; ratios are equivariant / plain.
"""
from __future__ import annotations

import datetime
import statistics
import subprocess
import sys
import time
from pathlib import Path

import torch

from equinn import EquivariantGRUCell, EquivariantLinear, expand_once
from groups import C, D

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, precision_lines, provenance, torch_details, write_report  # noqa: E402


def paired(a, b, rounds: int, warmup: int = 3):
    for _ in range(warmup):
        a(), b()
    ta, tb = [], []
    for _ in range(rounds):
        for f, ts in ((a, ta), (b, tb)):
            t = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t)
    return statistics.median(ta), statistics.median(tb)


def bench_linear(rounds: int):
    G = D(4)
    rho = G.regular * 64  # 512 → 512
    equi, plain = EquivariantLinear(rho, rho), torch.nn.Linear(512, 512)
    x = torch.randn(1024, 512, requires_grad=True)

    def step(layer):
        def f():
            layer(x).sum().backward()
        return f

    train = paired(step(equi), step(plain), rounds)
    equi.eval(), plain.eval()
    with torch.no_grad():
        evaluation = paired(lambda: equi(x), lambda: plain(x), rounds)
    return train, evaluation


def bench_fourier(rounds: int, dtype: torch.dtype):
    """Layers out of regular fields at the update's shapes (the default sizes' hidden and GRU
    fields of D_1, D_2, C_4), forward+backward: the dense product (what nn.Linear of that size
    costs) against the Fourier-basis product (equinn.fourier), each forced, in ``dtype``."""
    import equinn.fourier as fourier
    from dreamer.config import ModelConfig, regular_fields

    cfg = ModelConfig()

    def hidden(G):
        return G.regular * regular_fields(cfg.units, G, cfg.field_multiple)

    def gates(G):
        return G.regular * (3 * regular_fields(cfg.deter, G, cfg.field_multiple))

    shapes = [
        ("hidden → hidden", hidden(D(1)), hidden(D(1)), 16384),
        ("hidden → hidden", hidden(D(2)), hidden(D(2)), 16384),
        ("hidden → hidden", hidden(C(4)), hidden(C(4)), 16384),
        ("hidden → 255 value bins", hidden(D(1)), D(1).trivial * 255, 16384),
        ("hidden → 255 value bins", hidden(C(4)), C(4).trivial * 255, 16384),
        ("GRU input gates, per imagination step", hidden(D(1)), gates(D(1)), 1024),
        ("GRU input gates, per imagination step", hidden(C(4)), gates(C(4)), 1024),
    ]
    out = []
    for name, rho_in, rho_out, rows in shapes:
        layer = EquivariantLinear(rho_in, rho_out)
        x = torch.randn(rows, rho_in.dim, requires_grad=True)

        def step(mode, layer=layer, x=x, rows=rows):
            def f():
                previous = fourier.set_block_product(mode)
                for _ in range(max(1, 16384 // rows)):  # the small batches over as many rows as the large
                    with torch.autocast("cpu", dtype=dtype, enabled=dtype != torch.float32):
                        y = layer(x)
                    y.float().sum().backward()
                fourier.set_block_product(previous)
            return f
        label = f"{name}: {rho_in.group}, {rho_in.dim}→{rho_out.dim}, batch {rows}" + (
            f" × {16384 // rows}" if rows < 16384 else "")
        out.append((label, *paired(step("always"), step("never"), rounds, warmup=1)))
    return out


def bench_gru(rounds: int):
    G = D(4)
    rho = G.regular * 32  # 256-dim input and hidden state
    equi, plain = EquivariantGRUCell(rho, rho), torch.nn.GRUCell(256, 256)
    xs, h0 = torch.randn(64, 16, 256), torch.randn(16, 256)

    def unroll(cell):
        def f():
            h = h0
            with expand_once(cell):  # a no-op for nn.GRUCell
                for x in xs:
                    h = cell(x, h)
            h.sum().backward()
        return f

    return paired(unroll(equi), unroll(plain), rounds)


def bench_construction(rounds: int):
    rho = D(4).regular * 64
    EquivariantLinear(rho, rho)  # warm the per-process basis cache
    times = []
    for _ in range(rounds):
        t = time.perf_counter()
        EquivariantLinear(rho, rho)
        times.append(time.perf_counter() - t)
    cold = subprocess.run(
        [sys.executable, "-c", "import time, torch, numpy, equinn, groups; rho = groups.D(4).regular * 64; "
         "t = time.perf_counter(); equinn.EquivariantLinear(rho, rho); print(time.perf_counter() - t)"],
        capture_output=True, text=True, check=True,
    )
    return statistics.median(times), float(cold.stdout.strip())


def main():
    args = arguments(__doc__, "equinn_speed", rounds=60)

    (lin_e, lin_p), (ev_e, ev_p) = bench_linear(args.rounds)
    gru_e, gru_p = bench_gru(max(10, args.rounds // 3))
    warm, cold = bench_construction(args.rounds)
    fourier = {
        dtype: bench_fourier(max(3, args.rounds // 12), dtype) for dtype in args.precisions
    }
    rows = [
        ("EquivariantLinear D_4, 64 regular fields (512→512), batch 1024, forward+backward",
         f"{lin_e * 1e3:.2f} ms", f"{lin_p * 1e3:.2f} ms (nn.Linear)", lin_e / lin_p, "≤ 1.10×"),
        ("same layer, eval forward (expanded weight cached)",
         f"{ev_e * 1e3:.2f} ms", f"{ev_p * 1e3:.2f} ms (nn.Linear)", ev_e / ev_p, "≤ 1.02×"),
        ("EquivariantGRUCell D_4, 32 regular fields (256), T=64, batch 16, forward+backward",
         f"{gru_e * 1e3:.1f} ms", f"{gru_p * 1e3:.1f} ms (nn.GRUCell loop)", gru_e / gru_p, "≤ 1.15×"),
    ]
    ok = [lin_e / lin_p <= 1.10, ev_e / ev_p <= 1.02, gru_e / gru_p <= 1.15, warm <= 5e-3]
    lines = [
        f"# equinn speed — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32, the Fourier-basis table per row')}.",
        "",
        "| layer | equivariant | plain torch | ratio | target |",
        "|---|---|---|---|---|",
        *[f"| {name} | {e} | {p} | {r:.3f}× | {t} |" for name, e, p, r, t in rows],
        f"| construction of that linear layer (basis cache warm / first in a fresh process) | "
        f"{warm * 1e3:.2f} ms / {cold * 1e3:.1f} ms | | | ≤ 5 ms |",
        "",
        "Layers out of regular fields at the shapes of one update, forward+backward, the Fourier-basis "
        "product (`equinn.fourier`) against the dense one of the same layer, both forced (`auto` takes "
        "the Fourier one only where its own timing finds it ≥ 5 % faster):",
        "",
        *precision_lines(args),
        "| layer | precision | Fourier basis | dense | ratio |",
        "|---|---|---|---|---|",
        *[
            f"| {label} | {str(dtype).removeprefix('torch.')} | {e * 1e3:.1f} ms | {p * 1e3:.1f} ms "
            f"| {e / p:.2f}× |"
            for dtype, rows in fourier.items()
            for label, e, p in rows
        ],
        "",
        "All targets met." if all(ok) else "Targets missed: " + ", ".join(
            name
            for name, good in zip(["linear train", "linear eval", "GRU", "construction"], ok)
            if not good
        ),
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
