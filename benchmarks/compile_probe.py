"""What ``torch.compile`` (inductor, CPU) could gain on the update's two time loops, per precision.

    python benchmarks/compile_probe.py [--rounds 5] [--threads 2]
        # writes benchmarks/results/compile_probe.md

The equivariant layers' bookkeeping (expansion caches, the measured choice of product) is Python
state that dynamo guards on and recompiles for, so this measures the ceiling instead: the D_1
(cartpole) RSSM and actor with every equivariant layer replaced by its ``export()`` — plain
``nn.Linear``/``nn.LayerNorm``/``nn.GRUCell`` computing the same map with the weights already
expanded — timed eager and with ``imagine_step``, ``posterior``'s step and the actor compiled.
Loops: the imagination rollout (15 steps from 1024 states, no graph: the REINFORCE recipe's) and
the posterior scan over a 16 × 64 batch with its backward pass (the world model's). If fusing the
elementwise work cannot shorten these, compiling the real layers cannot either. Compile time is
what a first run on a machine pays: inductor's cache goes to a fresh temporary folder.
"""
from __future__ import annotations

import copy
import datetime
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

from dreamer import Agent
from dreamer.config import recipe
from dreamer.rssm import State
from dreamer.runtime import autocast

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, precision_lines, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer_speed import CARTPOLE, batch_for, label, resnet_embedding  # noqa: E402


def plain(module: nn.Module) -> nn.Module:
    """``module`` with every equivariant part replaced by its exported plain-torch equivalent."""
    for name, child in list(module.named_children()):
        if hasattr(child, "export"):
            setattr(module, name, child.export())
        else:
            plain(child)
    return module


def median_time(fn, rounds: int) -> float:
    fn(), fn()
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def loops(agent: Agent, dtype: torch.dtype):
    rssm = plain(copy.deepcopy(agent.world_model.rssm))
    actor = plain(copy.deepcopy(agent.actor_critic.actor))
    device = torch.device("cpu")
    n = 1024
    start = State(torch.randn(n, rssm.rho_deter.dim), *(torch.randn(n, rssm.rho_stoch.dim) for _ in range(2)),
                  torch.ones(n, rssm.rho_stoch.dim))
    batch = batch_for(agent)
    embed = batch["embed"].float().transpose(0, 1)
    action, is_first = batch["action"].transpose(0, 1), batch["is_first"].transpose(0, 1)

    def policy(feat):
        mean, std = actor(feat)
        return (mean + std * torch.randn_like(mean)).clamp(-1, 1)

    def rollout():
        with torch.no_grad(), autocast(device, dtype):
            rssm.imagine(start, policy, agent.cfg.horizon)

    def scan():
        rssm.zero_grad(set_to_none=True)
        with autocast(device, dtype):
            feat = rssm.posterior(embed, action, is_first).feat
        feat.float().square().mean().backward()

    return rssm, actor, {"imagination rollout (15 × 1024, no graph)": rollout,
                         "posterior scan (64 × 16) + backward": scan}


def main() -> int:
    args = arguments(__doc__, "compile_probe", rounds=5)
    os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="inductor-")
    rows = []
    for dtype in args.precisions:
        torch.manual_seed(0)
        agent = Agent("equidreamer", CARTPOLE, recipe("paper_table2"),
                      rho_embed=resnet_embedding("equidreamer", CARTPOLE), compute_dtype=dtype)
        rssm, actor, fns = loops(agent, dtype)
        eager = {name: median_time(fn, args.rounds) for name, fn in fns.items()}
        t0 = time.perf_counter()
        rssm.imagine_step = torch.compile(rssm.imagine_step)
        rssm.posterior = torch.compile(rssm.posterior)
        actor.forward = torch.compile(actor.forward)
        for fn in fns.values():
            fn()
        compile_s = time.perf_counter() - t0
        for name, fn in fns.items():
            compiled = median_time(fn, args.rounds)
            rows.append(f"| {name} | {label(dtype)} | {eager[name]:.3f} s | {compiled:.3f} s | "
                        f"{eager[name] / compiled:.2f}× | {compile_s:.0f} s |")
    lines = [
        f"# torch.compile on the update's loops (exported layers) — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='per row')} "
        "(medians; D_1 cartpole sizes, recipe paper_table2).",
        "",
        *precision_lines(args),
        "| loop | precision | eager | compiled | speed-up | compile time (both loops) |",
        "|---|---|---|---|---|---|",
        *rows,
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
