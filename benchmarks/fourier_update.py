"""What the Fourier-basis product saves in one whole update, measured within one run.

    python benchmarks/fourier_update.py [--rounds 4]   # writes benchmarks/results/fourier_update.md

The update of ``benchmarks/dreamer_speed.py`` (batch 16 × 64 of cached embeddings, default recipe,
float32) for EquiDreamer on D_1, D_2 and C_4, with every layer out of regular fields taking the
product ``auto`` measured faster here against all of them dense (``never``), rounds alternating the
order of the two, beside Dreamer+'s update in each round. Absolute times drift on a shared VM by
tens of percent between runs; the ratios within a round do not.
"""
from __future__ import annotations

import datetime
import statistics
import sys
from pathlib import Path


import equinn.fourier as fourier
from dreamer import Agent
from dreamer.config import TrainConfig, recipe

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer_speed import CONTENDERS, batch_for, one_update, resnet_embedding  # noqa: E402

MODES = ("auto", "never")


def update(agent: Agent, batch: dict) -> float:
    return sum(one_update(agent, batch))


def main() -> int:
    args = arguments(__doc__, "fourier_update", rounds=4)
    cfg = recipe(TrainConfig.recipe)
    agents = {name: Agent(kind, symmetry, cfg, rho_embed=resnet_embedding(kind, symmetry))
              for name, kind, symmetry in CONTENDERS if kind in ("dreamer_plus", "equidreamer")}
    batches = {name: batch_for(agent) for name, agent in agents.items()}
    (plus, *groups) = agents
    for name in groups:  # warm-up, and auto's measurements of every layer shape
        for mode in MODES:
            fourier.set_block_product(mode)
            update(agents[name], batches[name])
    update(agents[plus], batches[plus])
    times = {(name, mode): [] for name in groups for mode in MODES} | {(plus, "never"): []}
    for r in range(args.rounds):
        times[plus, "never"].append(update(agents[plus], batches[plus]))
        for name in groups:
            for mode in MODES if r % 2 == 0 else MODES[::-1]:
                fourier.set_block_product(mode)
                times[name, mode].append(update(agents[name], batches[name]))
    fourier.set_block_product("auto")
    median = {key: statistics.median(v) for key, v in times.items()}
    lines = [
        f"# The Fourier-basis product in one update — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} "
        f"(medians of {args.rounds} rounds; recipe {TrainConfig.recipe}; batch 16 × 64).",
        "",
        "| model | auto (Fourier where measured faster) | all dense | auto / dense | auto / Dreamer+ |",
        "|---|---|---|---|---|",
        *[f"| {name} | {median[name, 'auto']:.3f} s | {median[name, 'never']:.3f} s | "
          f"{median[name, 'auto'] / median[name, 'never']:.2f}× | "
          f"{median[name, 'auto'] / median[plus, 'never']:.2f}× |" for name in groups],
        f"| {plus} | | {median[plus, 'never']:.3f} s | | 1.00× |",
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
