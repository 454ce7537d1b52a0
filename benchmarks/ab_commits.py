"""One update's parts timed at two versions of the code on this machine, in alternation.

    python benchmarks/ab_commits.py --base REV [--head REV] [--models dreamer_plus:C_1,equidreamer:D_1]
        [--rounds 4] [--reps 5] [--threads 2]
        # writes benchmarks/results/ab_commits.md

The VM's speed drifts by tens of percent within an hour, so two versions timed one after the other
compare the VM's phases as much as the code. This script checks ``--base`` (and ``--head``; default:
this working tree, uncommitted changes included) out into temporary worktrees and, for each of
``--rounds`` rounds, runs one process per version — base first in odd rounds, head first in even
ones — each timing ``--reps`` repetitions, after two warm-up ones, of each model's posterior scan
(``RSSM.posterior`` over the batch's 64 steps, forward and backward), world-model update and
actor-critic update at the recipe of ``dreamer.train`` (``dreamer_speed.py``'s batch and models).
A process imports the library of its version and this version's benchmark helpers, so the two
versions must share the API the helpers use (``Agent``, ``recipe``, the train steps). The report
gives per model and part each version's median over rounds (of its processes' medians), head / base,
and the ratio of each round, whose spread is the resolution of the comparison.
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

sys.path.insert(0, str(Path(__file__).parent))

PARTS = ("posterior scan", "world model", "actor-critic")
ROOT = Path(__file__).resolve().parent.parent


def model_key(kind: str, symmetry) -> str:
    from dreamer import AGENTS

    return f"{kind}:{AGENTS[kind].symmetry(symmetry).group}"


def models(text: str) -> tuple[str, ...]:
    """``--models``: comma-separated ``kind:group`` among ``dreamer_speed.py``'s contenders."""
    from dreamer_speed import CONTENDERS

    valid = [model_key(kind, symmetry) for _, kind, symmetry in CONTENDERS]
    chosen = tuple(m for m in text.split(",") if m)
    unknown = [m for m in chosen if m not in valid]
    if unknown or not chosen:
        raise argparse.ArgumentTypeError(f"unknown model {','.join(unknown) or text!r}; "
                                         f"valid: {', '.join(valid)}")
    return chosen


def posterior_scan(agent, batch: dict) -> float:
    """Seconds of the posterior over the batch's steps, forward and backward (the world model's time loop)."""
    import torch

    rssm = agent.world_model.rssm
    B, T = batch["action"].shape[:2]
    embed = torch.randn(T, B, rssm.rho_embed.dim)
    action = batch["action"].transpose(0, 1)
    t0 = time.perf_counter()
    post = rssm.posterior(embed, action, batch["is_first"].transpose(0, 1))
    (post.h.sum() + post.z.sum()).backward()
    seconds = time.perf_counter() - t0
    agent.world_model.zero_grad(set_to_none=True)
    return seconds


def worker(keys: tuple[str, ...], reps: int) -> dict:
    """Median seconds per model and part in this process, and the commit of the library it imported
    (the one on ``PYTHONPATH``)."""
    import torch

    from dreamer import Agent
    from dreamer.config import TrainConfig, recipe
    from dreamer.provenance import code_version
    from dreamer_speed import CONTENDERS, batch_for, one_update, resnet_embedding

    out = {}
    for _, kind, symmetry in CONTENDERS:
        key = model_key(kind, symmetry)
        if key not in keys:
            continue
        torch.manual_seed(0)
        agent = Agent(kind, symmetry, recipe(TrainConfig.recipe), rho_embed=resnet_embedding(kind, symmetry))
        batch = batch_for(agent)
        times = []
        for _ in range(2 + reps):  # two warm-up repetitions: the Fourier-vs-dense measurements
            scan = posterior_scan(agent, batch)
            times.append((scan, *one_update(agent, batch)))
        out[key] = [statistics.median(t[i] for t in times[2:]) for i in range(len(PARTS))]
        del agent
    return {"code": code_version(), "times": out}


def checkout(rev: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(where), rev], check=True)
    return where


def run_side(tree: Path, keys, reps: int, threads: int) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree), "MALLOC_MMAP_MAX_": "0",
           "MALLOC_TRIM_THRESHOLD_": str(2**31 - 1)}
    command = [sys.executable, str(Path(__file__).resolve()), "--worker", "--models", ",".join(keys),
               "--reps", str(reps), "--threads", str(threads)]
    done = subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"the worker at {tree} failed:\n{done.stderr[-3000:]}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def report(args, rounds: list[dict]) -> str:
    from common import provenance, torch_details

    versions = {side: rounds[0][side]["code"] for side in ("base", "head")}
    lines = [
        f"# One update's parts at two versions of the code — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} Versions: base {versions['base']}, "
        f"head {versions['head']}. {args.rounds} rounds, one process per version a round in alternating "
        f"order, each the median of {args.reps} repetitions after two warm-up ones; batch 16 × 64, the "
        "default recipe of each version.",
        "",
        "| model | part | base | head | head / base | per round |",
        "|---|---|---|---|---|---|",
    ]
    for key in args.models:
        for i, part in enumerate(PARTS):
            base = [r["base"]["times"][key][i] for r in rounds]
            head = [r["head"]["times"][key][i] for r in rounds]
            b, h = statistics.median(base), statistics.median(head)
            per_round = ", ".join(f"{y / x:.3f}" for x, y in zip(base, head))
            lines.append(f"| {key} | {part} | {b * 1e3:.1f} ms | {h * 1e3:.1f} ms | **{h / b:.3f}×** | "
                         f"{per_round} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", help="the version to compare against (a commit)")
    parser.add_argument("--head", help="the version compared (default: this working tree)")
    parser.add_argument("--models", type=models, default=("dreamer_plus:C_1", "equidreamer:D_1"))
    parser.add_argument("--rounds", type=int, default=4)
    parser.add_argument("--reps", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "ab_commits.md")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    from dreamer.runtime import configure

    configure(args.threads)  # the workers' setting, which the report's machine line names
    if args.worker:
        print(json.dumps(worker(args.models, args.reps)))
        return 0
    if not args.base:
        parser.error("--base REV is needed: the commit to compare against")
    from common import write_report

    with tempfile.TemporaryDirectory() as tmp:
        trees = {"base": checkout(args.base, Path(tmp) / "base")}
        trees["head"] = checkout(args.head, Path(tmp) / "head") if args.head else ROOT
        try:
            rounds = []
            for r in range(args.rounds):
                order = ("base", "head") if r % 2 == 0 else ("head", "base")
                rounds.append({side: run_side(trees[side], args.models, args.reps, args.threads)
                               for side in order})
        finally:
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                                   check=False)
    write_report(report(args, rounds), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
