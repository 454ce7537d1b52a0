"""Cost of one EquiDreamer update on this CPU (issue 5), and the parameter counts of table 1.

    python benchmarks/dreamer_speed.py      # writes benchmarks/results/dreamer_speed.md

Batch 16 × 64 of cached embeddings (512 regular fields, as the frame-averaged ResNet-18 gives),
default sizes (table 2), one world-model update and one actor-critic update with imagination of
15 steps from all 1024 posterior states. Compared: EquiDreamer on a D_1 task (cartpole's action
representation), the C_1 model of equal width (the same dense layer sizes, no weight sharing) and
Dreamer+ (C_1 at equal parameter count, the paper's ablation).
"""
from __future__ import annotations

import datetime
import math
import statistics
import sys
import time
from pathlib import Path

import torch

from dreamer import Agent, ModelConfig
from envs.symmetry import Symmetry
from groups import C, D

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, machine, write_report  # noqa: E402

CARTPOLE = Symmetry(D(1), D(1).irrep(1, 0), {"image": D(1).trivial * 3})
REACHER = Symmetry(D(2), D(2).irrep(1, 0) * 2, {"image": D(2).trivial * 3})
MANIPULATION = Symmetry(C(4), C(4).trivial + C(4).standard + C(4).trivial * 2, {"image": C(4).trivial})
PLAIN = Symmetry(C(1), C(1).trivial, {"image": C(1).trivial * 3})


def equal_width(order: int) -> ModelConfig:
    s = math.sqrt(order)
    base = ModelConfig()
    return base.replace(units=round(base.units * s), deter=round(base.deter * s), stoch=round(base.stoch * s))


def batch_for(agent: Agent, B: int = 16, T: int = 64) -> dict:
    wm = agent.world_model
    return {
        "embed": torch.randn(B, T, wm.obs_model.rho_embed.dim).half(),  # replay stores float16
        "action": torch.rand(B, T, wm.rssm.rho_action.dim) * 2 - 1,
        "reward": torch.rand(B, T), "cont": torch.ones(B, T), "is_first": torch.zeros(B, T),
    }


def update_flops(agent: Agent) -> float:
    """Floating-point operations of one update (matrix products; torch's own counter)."""
    from torch.utils.flop_counter import FlopCounterMode

    batch = batch_for(agent)
    with FlopCounterMode(display=False) as counter:
        _, post = agent.train_world_model(batch)
        agent.train_actor_critic(post.detach())
    return counter.get_total_flops()


def gemm_rate(rounds: int = 10) -> float:
    """FLOP/s of this machine's dense product at the update's typical shape (16384 × 724 × 724)."""
    x, w = torch.randn(16384, 724), torch.randn(724, 724)
    torch.nn.functional.linear(x, w)
    t0 = time.perf_counter()
    for _ in range(rounds):
        torch.nn.functional.linear(x, w)
    return 2 * 16384 * 724 * 724 * rounds / (time.perf_counter() - t0)


def time_updates(agent: Agent, rounds: int) -> tuple[float, float]:
    batch = batch_for(agent)
    _, post = agent.train_world_model(batch)  # warm-up
    agent.train_actor_critic(post.detach())
    wm, ac = [], []
    for _ in range(rounds):
        t0 = time.perf_counter()
        _, post = agent.train_world_model(batch)
        t1 = time.perf_counter()
        agent.train_actor_critic(post.detach())
        t2 = time.perf_counter()
        wm.append(t1 - t0), ac.append(t2 - t1)
    return statistics.median(wm), statistics.median(ac)


def main() -> int:
    args = arguments(__doc__, "dreamer_speed", rounds=5)

    contenders = [
        ("EquiDreamer, D_1 (cartpole)", Agent("equidreamer", CARTPOLE)),
        ("C_1 model of equal width (D_1's dense sizes)", Agent("equidreamer", PLAIN, equal_width(2), embed_fields=1024)),
        ("Dreamer+ (C_1, equal parameters)", Agent("dreamer_plus", CARTPOLE)),
        ("EquiDreamer, D_2 (reacher)", Agent("equidreamer", REACHER)),
    ]
    times = {name: time_updates(agent, args.rounds) for name, agent in contenders}
    flops = {name: update_flops(agent) for name, agent in contenders}
    rate = gemm_rate()
    d1_wm, d1_ac = times[contenders[0][0]]
    eq_wm, eq_ac = times[contenders[1][0]]
    lines = [
        f"# EquiDreamer update cost — {datetime.date.today().isoformat()}",
        "",
        f"Machine: {machine(f'{torch.get_num_threads()} threads', f'torch {torch.__version__}')}. Command: `python benchmarks/dreamer_speed.py --rounds {args.rounds}` "
        "(medians; batch 16 × 64, imagination 15 steps from 1024 states).",
        "",
        "| model | world model | actor-critic | total | GFLOP per update | floor at the GEMM rate |",
        "|---|---|---|---|---|---|",
        *[f"| {name} | {wm:.2f} s | {ac:.2f} s | {wm + ac:.2f} s | {flops[name] / 1e9:.0f} | "
          f"{flops[name] / rate:.2f} s |" for name, (wm, ac) in times.items()],
        "",
        f"GFLOP: matrix products of one update as counted by torch.utils.flop_counter (layers out of "
        f"regular fields of D_1/D_2 that take the character basis count their block-diagonal products, "
        f"equinn.isotypic). Floor: those "
        f"FLOPs at this machine's dense-product rate, {rate / 1e9:.0f} GFLOP/s (16384 × 724 × 724 F.linear) — "
        "no implementation of the same update runs faster than that here.",
        "",
        f"EquiDreamer D_1 / C_1 of equal width: {(d1_wm + d1_ac) / (eq_wm + eq_ac):.2f}× (target ≤ 1.3×); "
        f"EquiDreamer D_1 total {d1_wm + d1_ac:.2f} s (target ≤ 1.0 s).",
        "",
        "## Parameters per module (the paper's table 1)",
        "",
        "| agent | group | model | actor | critic |",
        "|---|---|---|---|---|",
    ]
    for kind, sym in [("dreamerv3", CARTPOLE), ("dreamer_plus", CARTPOLE), ("equidreamer", CARTPOLE),
                      ("equidreamer", REACHER), ("equidreamer", MANIPULATION)]:
        agent = Agent(kind, sym)
        c = agent.parameter_counts()
        lines.append(f"| {kind} | {agent.symmetry.group} | {c['model'] / 1e6:.2f} M | {c['actor'] / 1e6:.2f} M | "
                     f"{c['critic'] / 1e6:.2f} M |")
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
