"""Where one update's time goes, by kind of operation, per model: torch's profiler on the update
that ``dreamer_speed.py`` times.

    python benchmarks/update_ops.py [--recipe NAME] [--rounds 3] [--threads 2]
        # writes benchmarks/results/update_ops.md

For Dreamer+ and EquiDreamer on D_1, D_2 and C_4 (float32; bfloat16 too where the CPU multiplies
natively in it), after two warm-up updates, ``--rounds`` updates (world model, then actor-critic)
run under ``torch.profiler`` and their operators' self CPU time is summed into kinds: the matrix
products (``mm``, ``addmm``, ``bmm``, ``linear``), the Fourier-basis transforms
(``equinn.fourier``'s analysis and synthesis, each with the additions and copies it runs inside),
the rest (elementwise, norms, softmaxes, stacking, allocation), and for each model the operators
that take most of it. Its question is the speed issue's "why": an update near its products' time
can only get faster with fewer or faster products, one far from it through fusing the rest.
"""
from __future__ import annotations

import datetime
import sys
from collections import defaultdict
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from dreamer import Agent
from dreamer.config import RECIPES, TrainConfig, recipe

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, precision_lines, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer_speed import CONTENDERS, batch_for, imagination, label, one_update, resnet_embedding  # noqa: E402

PRODUCTS = {"aten::mm", "aten::addmm", "aten::bmm", "aten::linear", "aten::matmul"}
TRANSFORMS = ("_Analysis", "_Synthesis", "_AnalysisBackward", "_SynthesisBackward")
MODELS = ("dreamer_plus", "equidreamer")  # the SwAV and DreamerV3 agents train CNNs: another question
TOP = 8


def kinds(events) -> tuple[dict[str, float], dict[str, float]]:
    """Self CPU seconds per kind, and per operator of the rest. An operator inside a Fourier
    transform counts for the transform (the transforms are autograd functions: the profiler nests
    their sums in them)."""
    per_kind, per_op = defaultdict(float), defaultdict(float)

    def inside_transform(e) -> bool:
        parent = e.cpu_parent
        while parent is not None:
            if parent.name in TRANSFORMS:
                return True
            parent = parent.cpu_parent
        return False

    for e in events:
        seconds = e.self_cpu_time_total / 1e6
        if e.name.startswith("ProfilerStep") or seconds == 0:
            continue
        kind = ("products" if e.name in PRODUCTS else
                "Fourier transforms" if e.name in TRANSFORMS or inside_transform(e) else "the rest")
        per_kind[kind] += seconds
        if kind == "the rest":
            per_op[e.name] += seconds
    return dict(per_kind), dict(per_op)


def profiled(agent: Agent, batch: dict, rounds: int) -> tuple[dict, dict, float]:
    for _ in range(2):  # warm-up, and the Fourier-vs-dense measurements of every layer shape
        one_update(agent, batch)
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(rounds):
            one_update(agent, batch)
    events = list(prof.events())
    per_kind, per_op = kinds(events)
    total = sum(per_kind.values())
    return ({k: v / rounds for k, v in per_kind.items()}, {k: v / rounds for k, v in per_op.items()},
            total / rounds)


def main() -> int:
    def extra(parser):
        parser.add_argument("--recipe", default=TrainConfig.recipe, choices=list(RECIPES))

    args = arguments(__doc__, "update_ops", rounds=3, extra=extra)
    cfg = recipe(args.recipe)
    lines = [
        f"# Where an update's time goes — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='per row')} "
        "(torch.profiler, self CPU time summed per kind, mean of "
        f"{args.rounds} updates after two warm-up ones; recipe {args.recipe}; batch 16 × 64, "
        f"{imagination(cfg)}; glibc keeps freed memory, as in training).",
        "",
        *precision_lines(args),
        "| model | precision | update (profiled) | products | Fourier transforms | the rest | "
        "largest operators of the rest (share of the update) |",
        "|---|---|---|---|---|---|---|",
    ]
    for dtype in args.precisions:
        for name, kind, symmetry in CONTENDERS:
            if kind not in MODELS:
                continue
            torch.manual_seed(0)
            agent = Agent(kind, symmetry, cfg, rho_embed=resnet_embedding(kind, symmetry),
                          compute_dtype=dtype)
            per_kind, per_op, total = profiled(agent, batch_for(agent), args.rounds)
            rest = sorted(((s, op) for op, s in per_op.items()), reverse=True)[:TOP]
            share = {k: per_kind.get(k, 0.0) / total for k in ("products", "Fourier transforms", "the rest")}
            lines.append(
                f"| {name} | {label(dtype)} | {total:.3f} s | {share['products']:.0%} | "
                f"{share['Fourier transforms']:.0%} | {share['the rest']:.0%} | "
                + ", ".join(f"`{op.removeprefix('aten::')}` {s / total:.1%}" for s, op in rest) + " |")
            del agent
    lines += [
        "",
        "Products: `mm`, `addmm`, `bmm` (the layers' matrix products, forward and backward). Fourier "
        "transforms: `equinn.fourier`'s analysis and synthesis of regular fields and their backward "
        "passes, with the additions and copies they run. The rest: every other operator's self time "
        "(an operator inside a transform is counted there, not here). The profiler's own overhead "
        "makes the profiled update slower than `dreamer_speed.py`'s timing of it; the shares are what "
        "this table is for.",
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
