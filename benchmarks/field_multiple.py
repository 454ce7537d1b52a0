"""What rounding the equivariant field counts to a multiple saves, measured within one run.

    python benchmarks/field_multiple.py [--rounds 5] [--out PATH]  # default results/field_multiple.md

Two parts, float32:

- the machine's dense product at 16384 × k × k (the median of 3 × rounds) for the widths an update
  meets (k = 362 and 724: D_1's hidden fields and channels at the plain rounding; 368 and 736 at a
  multiple of 16; 512, Dreamer+'s), rounds taking every width in turn;
- the update of ``benchmarks/dreamer_speed.py`` (batch 16 × 64 of cached embeddings, default
  recipe) for EquiDreamer on D_1 — of the tasks' groups (D_1, D_2, C_4) the one whose size/√|G| is
  not a multiple of 16 — at ``model.field_multiple=1`` (the paper code's rounding) and at the
  default, beside Dreamer+'s, with their parameter counts.
"""
from __future__ import annotations

import dataclasses
import datetime
import statistics
import sys
from pathlib import Path

import torch

from dreamer import Agent
from dreamer.config import TrainConfig, recipe, regular_fields
from groups import C

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, product_rates, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer_speed import CARTPOLE, batch_for, resnet_embedding, time_updates  # noqa: E402

WIDTHS = (362, 368, 512, 724, 736)


def main() -> int:
    args = arguments(__doc__, "field_multiple", rounds=5)
    rates = product_rates(WIDTHS, torch.float32, 3 * args.rounds, statistics.median)
    base = recipe(TrainConfig.recipe)
    plain = dataclasses.replace(base, field_multiple=1)
    cases = [("Dreamer+ (C_1, equal parameters)", "dreamer_plus", CARTPOLE, base)]
    cases += [(f"EquiDreamer, D_1, field_multiple={cfg.field_multiple}", "equidreamer", CARTPOLE, cfg)
              for cfg in (plain, base)]
    contenders, rows = {}, {}
    for name, kind, symmetry, cfg in cases:
        torch.manual_seed(0)
        agent = Agent(kind, symmetry, cfg, rho_embed=resnet_embedding(kind, symmetry))
        contenders[name] = (agent, batch_for(agent))
        group = symmetry.group if kind == "equidreamer" else C(1)
        fields = [regular_fields(n, group, cfg.field_multiple) for n in (cfg.units, cfg.deter, cfg.stoch)]
        rows[name] = (fields, sum(agent.parameter_counts().values()))
    times = time_updates(contenders, args.rounds)
    plus = sum(times[cases[0][0]])
    lines = [
        f"# Field counts at a multiple of {base.field_multiple} — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} "
        f"(medians; recipe {TrainConfig.recipe}; batch 16 × 64, imagination 15 steps from 1024 "
        "states).",
        "",
        "Dense product (16384 × k) @ (k × k), float32:",
        "",
        "| k | GFLOP/s |",
        "|---|---|",
        *[f"| {k} | {r / 1e9:.0f} |" for k, r in rates.items()],
        "",
        "One update:",
        "",
        "| model | fields (hidden, deterministic, stochastic) | parameters | world model | actor-critic | "
        "total | / Dreamer+ |",
        "|---|---|---|---|---|---|---|",
        *[f"| {name} | {', '.join(map(str, rows[name][0]))} | {rows[name][1] / 1e6:.3f} M | "
          f"{times[name][0]:.3f} s | {times[name][1]:.3f} s | {sum(times[name]):.3f} s | "
          f"{sum(times[name]) / plus:.2f}× |" for name, *_ in cases],
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
