"""Does bfloat16 learn what float32 learns? Both precisions continue one run on the same replayed batches.

    python benchmarks/precision_ab.py --run RUN_DIR [--updates 2000] [--seeds 0,1]
        [--precisions float32,bfloat16] [--threads 2] [--out benchmarks/results/precision_ab]

Each arm (precision, seed) starts from the run's checkpoint (weights, optimiser state) and its replay,
and makes ``--updates`` updates of algorithm 1 on the same sequence of batches (drawn with one fixed
generator, whatever the arm); the seed sets only the training noise (latent samples, imagination).
An arm's per-update losses go to ``<out>/<precision>-s<seed>.csv``; an arm whose file is complete is
not rerun, so arms can be spread over processes (each with its own ``--precisions``/``--seeds``) and a
last call with all of them writes the report, ``<out>.md``.

The comparison: per metric, the means over consecutive windows of updates; the *seed spread* is the
mean |difference| between the two float32 seeds' window means, the *precision gap* the mean
|difference| between bfloat16 and float32 at the same seed (the same noise, so only rounding
separates them at first). bfloat16 "stays within the seed spread" for a metric when gap ≤ spread.
"""
from __future__ import annotations

import argparse
import csv
import dataclasses
import datetime
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from dreamer import checkpoint
from dreamer.replay import Replay
from dreamer.runtime import configure, resolve_device
from dreamer.session import Session

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, write_report  # noqa: E402 - needs the sys.path entry above

METRICS = ("loss/world_model", "loss/reward", "loss/obs", "kl_dyn", "loss/actor", "loss/critic", "return",
           "actor/std_mean", "entropy")
BATCH_SEED = 12345  # the replayed batches: the same for every arm


def arm_path(out: Path, precision: str, seed: int) -> Path:
    return out / f"{precision}-s{seed}.csv"


def read_arm(path: Path) -> list[dict[str, float]]:
    with open(path, newline="") as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def run_parser(doc: str) -> argparse.ArgumentParser:
    """The options of a script that starts from a run's checkpoint: ``--run`` and the help text."""
    parser = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, required=True, help="a run folder with a checkpoint and replay/")
    return parser


def parsed(parser: argparse.ArgumentParser) -> argparse.Namespace:
    """The arguments, with one error line (exit 2) where ``--run`` holds no checkpoint."""
    args = parser.parse_args()
    if not (args.run / checkpoint.CHECKPOINT).is_file():
        parser.error(f"no checkpoint in {args.run}; give a run folder (--run)")
    return args


def restored(run: Path, precision: str, log=print) -> tuple[Session, Replay]:
    """A session on ``run``'s checkpoint in ``precision`` — weights, optimiser states and replay as a
    resume restores them (not its random states: the batches and the noise are the caller's) — and
    the replay, loaded from a copy of the run's chunks (restoring may rewrite them)."""
    ckpt = checkpoint.load(run / checkpoint.CHECKPOINT)
    cfg = dataclasses.replace(ckpt["config"], precision=precision)
    device = resolve_device(cfg.device)
    session = Session(cfg, device, log=log)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for chunk in (run / "replay").glob("*.npz"):
                shutil.copy(chunk, tmp)
            replay = Replay(cfg.capacity, session.replay_spec(), tmp)
            checkpoint.restore(ckpt, session.agent, np.random.default_rng(), replay, device)
    except BaseException:
        session.close()
        raise
    return session, replay


def run_arm(run: Path, precision: str, seed: int, updates: int, path: Path, log=print) -> list[dict]:
    """``updates`` updates from ``run``'s checkpoint in ``precision`` with training noise ``seed``;
    writes and returns one row of metrics per update."""
    session, replay = restored(run, precision, log)
    cfg, device = session.cfg, session.device
    try:
        agent = session.agent
        batches, rows = np.random.default_rng(BATCH_SEED), []
        torch.manual_seed(seed)
        agent.train()
        for i in range(updates):
            batch = {k: v.to(device) for k, v in replay.sample(cfg.batch, cfg.window, batches).items()}
            start = time.perf_counter()
            metrics = agent.train_step(batch)
            row = {"update": i, "seconds": time.perf_counter() - start}
            rows.append({**row, **{k: float(metrics[k]) for k in METRICS if k in metrics}})
            if (i + 1) % max(1, updates // 10) == 0:
                log(f"{precision} seed {seed}: {i + 1}/{updates} updates, {row['seconds']:.2f} s/update")
    finally:
        session.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp_path = path.with_suffix(".tmp")
    with open(tmp_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    tmp_path.replace(path)  # complete or absent: a rerun trusts a file that exists
    return rows


def window_means(rows: list[dict], key: str, window: int) -> np.ndarray:
    values = np.array([r[key] for r in rows])
    n = len(values) // window
    return values[: n * window].reshape(n, window).mean(1)


def compare(arms: dict[tuple[str, int], list[dict]], window: int) -> list[dict]:
    """Per metric: the float32 seed spread, the bfloat16 gap at equal seeds, and the last window's
    mean of every arm (module docstring)."""
    seeds = sorted({s for _, s in arms})
    table = []
    for key in METRICS:
        if not all(key in rows[0] for rows in arms.values()):
            continue
        means = {arm: window_means(rows, key, window) for arm, rows in arms.items()}
        spread = np.mean(np.abs(means["float32", seeds[0]] - means["float32", seeds[1]]))
        gap = np.mean([np.abs(means["bfloat16", s] - means["float32", s]) for s in seeds])
        table.append({"metric": key, "spread": float(spread), "gap": float(gap),
                      "last": {f"{p}-s{s}": float(m[-1]) for (p, s), m in means.items()}})
    return table


def report(args, arms: dict, table: list[dict], window: int) -> str:
    seconds = {arm: np.median([r["seconds"] for r in rows]) for arm, rows in arms.items()}
    f32 = np.mean([t for (p, _), t in seconds.items() if p == "float32"])
    b16 = np.mean([t for (p, _), t in seconds.items() if p == "bfloat16"])
    names = sorted(table[0]["last"]) if table else []
    lines = [
        f"# bfloat16 against float32 on the same replayed batches — {datetime.date.today()}", "",
        f"{provenance(f'{args.threads} threads', f'torch {torch.__version__}', precision='per arm')}.", "",
        f"From the checkpoint of `{args.run}` and its replay, {args.updates} updates per arm on the same "
        f"batches; window means over {window} updates. Median update: float32 {f32:.2f} s, bfloat16 "
        f"{b16:.2f} s ({f32 / b16:.2f}×).", "",
        "| metric | seed spread (float32) | precision gap | within | "
        + " | ".join(f"last {n}" for n in names) + " |",
        "|---|---|---|---|" + "---|" * len(names),
    ]
    for t in table:
        within = "yes" if t["gap"] <= t["spread"] else "**no**"
        last = " | ".join(f"{t['last'][n]:.4g}" for n in names)
        lines.append(f"| {t['metric']} | {t['spread']:.4g} | {t['gap']:.4g} | {within} | {last} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = run_parser(__doc__)
    parser.add_argument("--updates", type=int, default=2000)
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--precisions", default="float32,bfloat16")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "precision_ab")
    args = parsed(parser)
    configure(args.threads)
    seeds, precisions = [int(s) for s in args.seeds.split(",")], args.precisions.split(",")
    for precision in precisions:
        for seed in seeds:
            path = arm_path(args.out, precision, seed)
            if not path.exists() or len(read_arm(path)) < args.updates:
                run_arm(args.run, precision, seed, args.updates, path)
    found = {(p, s): read_arm(arm_path(args.out, p, s)) for p in ("float32", "bfloat16") for s in seeds
             if arm_path(args.out, p, s).exists()}
    if len(found) < 4 or len(seeds) < 2:
        print(f"arms done: {', '.join(f'{p}-s{s}' for p, s in found)}; the report needs both precisions at "
              "two seeds")
        return 0
    window = max(1, args.updates // 20)
    arms = {arm: rows[: args.updates] for arm, rows in found.items()}
    write_report(report(args, arms, compare(arms, window), window), args.out.with_suffix(".md"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
