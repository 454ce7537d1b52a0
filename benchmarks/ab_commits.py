"""One update's parts timed at two versions of the code on this machine, repetition by repetition.

    python benchmarks/ab_commits.py --base REV [--head REV] [--models dreamer_plus:C_1,equidreamer:D_1]
        [--rounds 20] [--threads 2]
        # writes benchmarks/results/ab_commits.md

The VM's speed drifts by tens of percent within minutes, so two versions timed one after the other
— or in processes that take turns round by round — compare the VM's phases as much as the code.
This script checks ``--base`` (and ``--head``; default: this working tree, uncommitted changes
included) out into temporary worktrees and starts one worker process per version, each importing
its own version of the library and building every model once (``dreamer_speed.py``'s batch and
models, the recipe of ``dreamer.train``, two warm-up repetitions). The workers then take turns, one
repetition at a time while the other waits: in each of ``--rounds`` rounds every model runs once in
each version, the version that goes first alternating. A repetition times the posterior scan
(``RSSM.posterior`` over the batch's 64 steps, forward and backward), the world-model update and
the actor-critic update. Both versions must share the API that this version's helpers use
(``Agent``, ``recipe``, the train steps).

The report gives per model and part each version's median, and the median and quartiles of the
pairs' ratios head / base (a pair: one repetition of each, back to back).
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
    from common import listed
    from dreamer_speed import CONTENDERS

    return listed(text, [model_key(kind, symmetry) for _, kind, symmetry in CONTENDERS], "model")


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


def worker(keys: tuple[str, ...]) -> None:
    """Build the models, say which commit the library on ``PYTHONPATH`` is, then time one repetition
    of the model each stdin line names, answering each with a JSON line of seconds per part."""
    import torch

    from dreamer import Agent
    from dreamer.config import TrainConfig, recipe
    from dreamer.provenance import code_version
    from dreamer_speed import CONTENDERS, batch_for, one_update, resnet_embedding

    def repetition(agent, batch) -> list[float]:
        return [posterior_scan(agent, batch), *one_update(agent, batch)]

    built = {}
    for _, kind, symmetry in CONTENDERS:
        key = model_key(kind, symmetry)
        if key in keys:
            torch.manual_seed(0)
            agent = Agent(kind, symmetry, recipe(TrainConfig.recipe),
                          rho_embed=resnet_embedding(kind, symmetry))
            built[key] = agent, batch_for(agent)
            for _ in range(2):  # warm-up, and the Fourier-vs-dense measurements of every layer shape
                repetition(*built[key])
    answers = sys.stdout
    sys.stdout = sys.stderr  # the library's prints must not mix with the answers
    print(json.dumps({"code": code_version()}), file=answers, flush=True)
    for line in sys.stdin:
        print(json.dumps(repetition(*built[line.strip()])), file=answers, flush=True)


def checkout(rev: str, where: Path) -> Path:
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(where), rev], check=True)
    return where


class Worker:
    """A worker process of one version (its checkout first on ``PYTHONPATH``)."""

    def __init__(self, tree: Path, keys, threads: int):
        env = {**os.environ, "PYTHONPATH": str(tree), "MALLOC_MMAP_MAX_": "0",
               "MALLOC_TRIM_THRESHOLD_": str(2**31 - 1)}
        command = [sys.executable, str(Path(__file__).resolve()), "--worker", "--models", ",".join(keys),
                   "--threads", str(threads)]
        self.tree = tree
        self.log = tempfile.TemporaryFile(mode="w+")  # a file, not a pipe: a full pipe would stall it
        self.process = subprocess.Popen(command, cwd=tree, env=env, stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=self.log, text=True)
        self.code = self._answer()["code"]

    def _answer(self):
        line = self.process.stdout.readline()
        if not line:
            self.log.seek(0)
            raise SystemExit(f"the worker at {self.tree} failed:\n{self.log.read()[-3000:]}")
        return json.loads(line)

    def time(self, key: str) -> list[float]:
        self.process.stdin.write(key + "\n")
        self.process.stdin.flush()
        return self._answer()

    def close(self) -> None:
        self.process.stdin.close()
        self.process.wait()
        self.log.close()


def quartiles(values: list[float]) -> tuple[float, float, float]:
    q1, q2, q3 = statistics.quantiles(values, n=4, method="inclusive")
    return q1, q2, q3


def report(args, codes: dict, pairs: dict) -> str:
    """``pairs[key]``: a list of (base seconds per part, head seconds per part), one per round."""
    from common import provenance, torch_details

    lines = [
        f"# One update's parts at two versions of the code — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(*torch_details(), precision='float32')} Versions: base {codes['base']}, "
        f"head {codes['head']}. {args.rounds} rounds; in each, every model runs one repetition in each "
        "version, back to back (a pair), the version that goes first alternating; batch 16 × 64, the "
        "default recipe of each version.",
        "",
        "| model | part | base | head | head / base (median pair) | quartiles of the pairs |",
        "|---|---|---|---|---|---|",
    ]
    for key in args.models:
        for i, part in enumerate(PARTS):
            base = [b[i] for b, _ in pairs[key]]
            head = [h[i] for _, h in pairs[key]]
            q1, q2, q3 = quartiles([h / b for b, h in zip(base, head)])
            lines.append(f"| {key} | {part} | {statistics.median(base) * 1e3:.1f} ms | "
                         f"{statistics.median(head) * 1e3:.1f} ms | **{q2:.3f}×** | {q1:.3f}–{q3:.3f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", help="the version to compare against (a commit)")
    parser.add_argument("--head", help="the version compared (default: this working tree)")
    parser.add_argument("--models", type=models, default=("dreamer_plus:C_1", "equidreamer:D_1"))
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "ab_commits.md")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    from dreamer.runtime import configure

    configure(args.threads)  # the workers' setting, which the report's machine line names
    if args.worker:
        worker(args.models)
        return 0
    if not args.base:
        parser.error("--base REV is needed: the commit to compare against")
    if args.rounds < 2:
        parser.error(f"--rounds must be at least 2 (quartiles of the pairs), got {args.rounds}")
    from common import write_report

    with tempfile.TemporaryDirectory() as tmp:
        trees = {"base": checkout(args.base, Path(tmp) / "base")}
        trees["head"] = checkout(args.head, Path(tmp) / "head") if args.head else ROOT
        workers = {}
        try:
            for side, tree in trees.items():  # one at a time: building and warming up are timed work too
                workers[side] = Worker(tree, args.models, args.threads)
            pairs = {key: [] for key in args.models}
            for r in range(args.rounds):
                for m, key in enumerate(args.models):
                    order = ("base", "head") if (r + m) % 2 == 0 else ("head", "base")
                    times = {side: workers[side].time(key) for side in order}
                    pairs[key].append((times["base"], times["head"]))
        finally:
            for w in workers.values():
                w.close()
            for tree in trees.values():
                if tree != ROOT:
                    subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(tree)],
                                   check=False)
    write_report(report(args, {side: w.code for side, w in workers.items()}, pairs), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
