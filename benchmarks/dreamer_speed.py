"""Cost of one update on this machine, per group and precision, and the parameter counts of table 1.

    python benchmarks/dreamer_speed.py [--recipe NAME] [--agents KIND,...] [--imag-last K,...]
                                       [--compile] [--peer-python VENV/bin/python]
        # writes benchmarks/results/dreamer_speed.md

Batch 16 × 64 of cached embeddings (512 regular fields, as the frame-averaged ResNet-18 gives),
default sizes (table 2) and the settings of ``--recipe`` (default: the one ``dreamer.train``
starts from; ``paper_table2``'s REINFORCE actor needs no backward pass through imagination, the
backprop actor does), one world-model update and one actor-critic update with imagination of
15 steps from all 1024 posterior states, in float32 and in bfloat16 (autocast). Compared:
EquiDreamer on a D_1 task (cartpole), a D_2 task (reacher) and a C_4 task (manipulation),
Dreamer+ (C_1 at equal parameter count, the paper's ablation), the equivariant SwAV agent on D_1 and
the DreamerV3 baseline (both read a batch of 64×64 frames: they train their encoders; DreamerV3 also
reconstructs the frames), each in both precisions (``--agents`` keeps the rows of those agent
kinds, and Dreamer+'s, the base of the ratios). ``--imag-last`` adds, for each K, every model again
with ``model.imag_last=K`` (imagination from the last K steps of each window, 16·K states), timed in
the same rounds. ``--compile`` adds every model again with its posterior scan's step compiled
(``compile=true``, :meth:`dreamer.rssm.RSSM.compile_posterior`), timed in the same rounds, and reports
what compiling took (the first update of each, inductor's cache in a fresh folder: what a first run
on a machine pays). Every layer out of regular fields takes the product that ``equinn.fourier``
measured faster here.
With ``--peer-python``, SheepRL's DreamerV3 update (``benchmarks/peers.py``, run in that venv: it
cannot share ours) is timed in the same run, after ours, with the same threads and allocator setting.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from dreamer import AGENTS, Agent
from dreamer.config import RECIPES, TrainConfig, recipe
from dreamer.resnet import ResNet18
from envs.symmetry import Symmetry
from equinn.fourier import block_product_choices
from groups import C, D

sys.path.insert(0, str(Path(__file__).parent))
from common import arguments, listed, precision_lines, product_rates, provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above

CARTPOLE = Symmetry(D(1), D(1).irrep(1, 0), {"image": D(1).trivial * 3})
REACHER = Symmetry(D(2), D(2).irrep(1, 0) * 2, {"image": D(2).trivial * 3})
MANIPULATION = Symmetry(C(4), C(4).trivial + C(4).standard + C(4).trivial * 2, {"image": C(4).trivial})
CONTENDERS = [  # (name, agent kind, symmetry)
    ("Dreamer+ (C_1, equal parameters)", "dreamer_plus", CARTPOLE),
    ("EquiDreamer, D_1 (cartpole)", "equidreamer", CARTPOLE),
    ("EquiDreamer, D_2 (reacher)", "equidreamer", REACHER),
    ("EquiDreamer, C_4 (manipulation)", "equidreamer", MANIPULATION),
    ("EquiDreamer-SwAV, D_1 (cartpole)", "equidreamer_swav", CARTPOLE),
    ("DreamerV3 (C_1, image reconstruction)", "dreamerv3", CARTPOLE),
]


KINDS = tuple(dict.fromkeys(kind for _, kind, _ in CONTENDERS))


def agent_kinds(text: str) -> tuple[str, ...]:
    """``--agents``: comma-separated kinds among the contenders'."""
    return listed(text, KINDS, "agent kind")


def counts(text: str) -> tuple[int, ...]:
    """``--imag-last``: comma-separated step counts, each from 1 to the window's 64."""
    try:
        values = tuple(int(k) for k in text.split(",") if k)
    except ValueError:
        values = ()
    if not values or not all(1 <= k <= 64 for k in values):
        raise argparse.ArgumentTypeError(f"expected step counts from 1 to 64, e.g. 16,32; got {text!r}")
    return values


def imagination(cfg, B: int = 16, T: int = 64) -> str:
    """What the update's imagination is at ``cfg`` (batch B × T), for the reports' headers."""
    starts = B * (min(cfg.imag_last, T) if cfg.imag_last else T)
    return f"imagination {cfg.horizon} steps from {starts} states"


def batch_for(agent: Agent, B: int = 16, T: int = 64) -> dict:
    wm, layout = agent.world_model, agent.layout
    observation = {"embed": torch.randn(B, T, wm.obs_model.rho_embed.dim).half()}  # replay stores float16
    if AGENTS[agent.kind].observation != "embedding":  # the agents that train their encoder read frames
        observation = {"image": torch.randint(0, 256, (B, T, *layout.image_shape), dtype=torch.uint8)}
    return {
        **observation,
        "action": torch.rand(B, T, wm.rssm.rho_action.dim) * 2 - 1,
        "reward": torch.rand(B, T), "cont": torch.ones(B, T), "is_first": torch.zeros(B, T),
    }


def update_flops(agent: Agent, batch: dict) -> float:
    """Floating-point operations of one update's matrix products (torch's own counter), on the
    products the layers actually take."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        _, post = agent.train_world_model(batch)
        agent.train_actor_critic(post.detach(), batch)
    return counter.get_total_flops()


def gemm_rate(dtype: torch.dtype, rounds: int = 10) -> float:
    """FLOP/s of this machine's dense product in ``dtype`` at the update's typical shape
    (16384 × 736 × 736: D_1's hidden layer): the fastest of ``rounds`` products, since the floor is
    what the machine can do and a shared VM runs slower at times."""
    return product_rates([736], dtype, rounds, min)[736]


def one_update(agent: Agent, batch: dict) -> tuple[float, float]:
    """Seconds of one world-model update and of one actor-critic update."""
    t0 = time.perf_counter()
    _, post = agent.train_world_model(batch)
    t1 = time.perf_counter()
    agent.train_actor_critic(post.detach(), batch)
    return t1 - t0, time.perf_counter() - t1


def time_updates(contenders: dict, rounds: int) -> dict:
    """Median (world model, actor-critic) seconds per contender (name → (agent, batch)), the rounds
    taking every contender in turn, so the VM's drift (tens of percent within an hour) moves all of
    them alike and the ratios between them hold."""
    for agent, batch in contenders.values():
        for _ in range(2):  # warm-up, and the Fourier-vs-dense measurements of every layer shape
            one_update(agent, batch)
    times = {name: [] for name in contenders}
    for _ in range(rounds):
        for name, (agent, batch) in contenders.items():
            times[name].append(one_update(agent, batch))
    return {name: tuple(statistics.median(t[i] for t in ts) for i in range(2)) for name, ts in times.items()}


def resnet_embedding(kind: str, symmetry):
    """The frozen ResNet-18 encoder's output representation for ``kind`` (512 regular fields)."""
    return AGENTS[kind].symmetry(symmetry).group.regular * ResNet18.out_dim


PEER = "SheepRL DreamerV3 (S, 64² pixels; peer)"


def peer_updates(python: str, rounds: int, threads: int, precisions) -> dict:
    """SheepRL's update per precision, from ``benchmarks/peers.py`` run by ``python`` (its venv)."""
    # glibc keeps freed memory there too, as ``dreamer.runtime.configure`` makes it here
    env = {**os.environ, "MALLOC_MMAP_MAX_": "0", "MALLOC_TRIM_THRESHOLD_": str(2**31 - 1)}
    results = {}
    for dtype in precisions:
        command = [python, str(Path(__file__).parent / "peers.py"), "--precision", label(dtype),
                   "--rounds", str(rounds), "--threads", str(threads)]
        done = subprocess.run(command, capture_output=True, text=True, env=env)
        if done.returncode:
            raise SystemExit(f"the peer failed ({' '.join(command)}):\n{done.stderr[-2000:]}")
        results[dtype] = json.loads(done.stdout.strip().splitlines()[-1])
    return results


def label(dtype: torch.dtype) -> str:
    return str(dtype).removeprefix("torch.")


def main() -> int:
    def extra(parser):
        parser.add_argument("--peer-python", help="the python of a venv with sheeprl (benchmarks/peers.py)")
        parser.add_argument("--recipe", default=TrainConfig.recipe, choices=list(RECIPES))
        parser.add_argument("--agents", type=agent_kinds, default=KINDS,
                            help=f"comma-separated agent kinds to time (default: all of {','.join(KINDS)})")
        parser.add_argument("--imag-last", type=counts, default=(),
                            help="also time every model with model.imag_last=K, for each K of K,...")
        parser.add_argument("--compile", action="store_true",
                            help="also time every model with its posterior step compiled (compile=true)")

    args = arguments(__doc__, "dreamer_speed", rounds=5, extra=extra)
    cfg = recipe(args.recipe)
    chosen = [c for c in CONTENDERS if c[1] in ("dreamer_plus", *args.agents)]
    timed = [(name, kind, symmetry, cfg, False) for name, kind, symmetry in chosen]
    timed += [(f"{name}, imag_last={k}", kind, symmetry, cfg.replace(imag_last=k), False)
              for k in args.imag_last for name, kind, symmetry in chosen]
    if args.compile:
        os.environ["TORCHINDUCTOR_CACHE_DIR"] = tempfile.mkdtemp(prefix="inductor-")
        timed += [(f"{name}, compiled", *rest[:-1], True) for name, *rest in timed]
    rows, rates, compiling = {}, {}, {}
    for dtype in args.precisions:
        contenders = {}
        for name, kind, symmetry, model_cfg, compile_posterior in timed:
            torch.manual_seed(0)
            agent = Agent(kind, symmetry, model_cfg, rho_embed=resnet_embedding(kind, symmetry),
                          compute_dtype=dtype)
            contenders[name] = (agent, batch_for(agent))
            if compile_posterior:
                agent.world_model.rssm.compile_posterior()
                compiling[name, dtype] = sum(one_update(*contenders[name]))
        before = gemm_rate(dtype)
        times = time_updates(contenders, args.rounds)
        # a compiled model's products are its eager twin's (counted eagerly: dynamo would compile
        # again under the counter's dispatch mode)
        flops = {name: update_flops(*contenders[name]) for name in times if not name.endswith(", compiled")}
        for name, (wm, ac) in times.items():
            rows[name, dtype] = (wm, ac, flops[name.removesuffix(", compiled")])
        rates[dtype] = max(before, gemm_rate(dtype))  # measured on either side of the updates
        del contenders
    peer = None
    if args.peer_python:
        peer = peer_updates(args.peer_python, args.rounds, args.threads, args.precisions)

    lines = [
        f"# EquiDreamer update cost — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='per row')} "
        f"(medians of rounds that take every model in turn; recipe {args.recipe}; batch 16 × 64, "
        f"{imagination(cfg)}"
        + (" (from 16·K where a row says imag_last=K)" if args.imag_last else "") + "; "
        "glibc keeps freed memory, as in training).",
        "",
        *precision_lines(args),
        "Dense-product rate at 16384 × 736 × 736 (the fastest of 10 products before the updates and 10 "
        "after): " + ", ".join(f"{label(d)} {r / 1e9:.0f} GFLOP/s" for d, r in rates.items()) + ".",
        "",
        "| model | precision | world model | actor-critic | total | GFLOP | floor | total / floor | "
        "/ Dreamer+ |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for dtype in args.precisions:
        base = sum(rows[CONTENDERS[0][0], dtype][:2])
        for name, *_ in timed:
            wm, ac, flops = rows[name, dtype]
            floor = flops / rates[dtype]
            lines.append(f"| {name} | {label(dtype)} | {wm:.3f} s | {ac:.3f} s | {wm + ac:.3f} s | "
                         f"{flops / 1e9:.0f} | "
                         f"{floor:.3f} s | {(wm + ac) / floor:.1f}× | {(wm + ac) / base:.2f}× |")
        if peer:
            p = peer[dtype]
            floor = p["flops"] / rates[dtype]
            t = p["seconds"]
            lines.append(f"| {PEER} | {label(dtype)} | — | — | {t:.3f} s | {p['flops'] / 1e9:.0f} | "
                         f"{floor:.3f} s | {t / floor:.1f}× | {t / base:.2f}× |")
    fourier = sorted(k for k, v in block_product_choices().items() if v)
    if compiling:
        took = ", ".join(f"{name.removesuffix(', compiled')} {label(dtype)} {s:.0f} s"
                         for (name, dtype), s in compiling.items())
        lines += ["", f"Compiling (the first update of each compiled model, inductor's cache fresh): {took}."]
    lines += [
        "",
        "GFLOP: the matrix products of one update as torch.utils.flop_counter counts them, on the product "
        "each layer takes. Floor: those FLOPs at this machine's dense-product rate for that precision — no "
        "implementation of the same update runs faster than that here. / Dreamer+: total against Dreamer+'s "
        "in the same precision.",
        "",
        *(peer_note(peer[torch.float32]) if peer else []),
        f"Layers that took the Fourier-basis product (`equinn.fourier`, measured here): "
        f"{'; '.join(fourier) if fourier else 'none — the dense product measured faster for every layer'}.",
        "",
        *parameter_table(),
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


def peer_note(p: dict) -> list[str]:
    return [f"The peer: {p['version']}, {p['parameters'] / 1e6:.1f} M parameters, SheepRL's DMC pixel "
            "experiment at batch 16 × 64 (`benchmarks/peers.py`); it encodes and reconstructs 64 × 64 frames "
            "with its CNNs, where ours read cached embeddings.", ""]


def parameter_table() -> list[str]:
    """Weights per module of each agent at the default sizes, as markdown lines."""
    lines = ["## Parameters per module (the paper's table 1)", "",
             "| agent | group | model | actor | critic |", "|---|---|---|---|---|"]
    for kind, sym in [("dreamerv3", CARTPOLE), ("dreamer_plus", CARTPOLE), ("equidreamer", CARTPOLE),
                      ("equidreamer", REACHER), ("equidreamer", MANIPULATION)]:
        agent = Agent(kind, sym, rho_embed=resnet_embedding(kind, sym))
        c = agent.parameter_counts()
        lines.append(f"| {kind} | {agent.symmetry.group} | {c['model'] / 1e6:.2f} M | "
                     f"{c['actor'] / 1e6:.2f} M | {c['critic'] / 1e6:.2f} M |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
