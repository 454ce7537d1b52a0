"""What keeping the convolutions channels-last saves, measured within one run.

    python benchmarks/conv_layout.py [--rounds 5]   # writes benchmarks/results/conv_layout.md (--out)

The agents that train a CNN — the DreamerV3 baseline (encoder and decoder of 64×64 frames) and
EquiDreamer-SwAV (the frame-averaged encoder, on two views, with its momentum copy) — one
world-model update each (batch 16 × 64 of frames, default recipe, float32), their conv maps and
weights channels-last (``dreamer.networks.CONV_LAYOUT``, the default) against torch's default
contiguous layout, rounds taking every contender in turn.
"""
from __future__ import annotations

import datetime
import statistics
import sys
import time
from pathlib import Path

import torch

from dreamer import Agent, networks
from dreamer.config import TrainConfig, recipe

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer_speed import CARTPOLE, batch_for, resnet_embedding  # noqa: E402

KINDS = {"DreamerV3 (image reconstruction)": "dreamerv3", "EquiDreamer-SwAV, D_1": "equidreamer_swav"}
LAYOUTS = {"channels-last": torch.channels_last, "contiguous (NCHW)": torch.contiguous_format}


def main() -> int:
    args = arguments(__doc__, "conv_layout", rounds=5)
    cfg = recipe(TrainConfig.recipe)
    contenders = {}
    for name, kind in KINDS.items():
        for layout, fmt in LAYOUTS.items():
            networks.CONV_LAYOUT = fmt  # read as each network is built and as it runs
            torch.manual_seed(0)
            agent = Agent(kind, CARTPOLE, cfg, rho_embed=resnet_embedding(kind, CARTPOLE))
            contenders[name, layout] = (agent, batch_for(agent), fmt)
    seconds = {key: [] for key in contenders}
    for r in range(args.rounds + 1):  # the first round warms up
        for key, (agent, batch, fmt) in contenders.items():
            networks.CONV_LAYOUT = fmt
            t0 = time.perf_counter()
            agent.train_world_model(batch)
            if r:
                seconds[key].append(time.perf_counter() - t0)
    median = {key: statistics.median(s) for key, s in seconds.items()}
    lines = [
        f"# Convolutions channels-last — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} "
        f"(medians of {args.rounds} rounds after one warm-up; recipe {TrainConfig.recipe}; "
        "batch 16 × 64 frames of 64 × 64).",
        "",
        "| agent | world-model update, channels-last | contiguous (NCHW) | channels-last / contiguous |",
        "|---|---|---|---|",
        *[f"| {name} | {median[name, 'channels-last']:.3f} s | {median[name, 'contiguous (NCHW)']:.3f} s | "
          f"{median[name, 'channels-last'] / median[name, 'contiguous (NCHW)']:.2f}× |" for name in KINDS],
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
