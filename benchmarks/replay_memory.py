"""Resident memory of a training run past its replay capacity: flat once the replay is full?

    # writes benchmarks/results/replay_memory.md
    python benchmarks/replay_memory.py [--capacity 1500] [--steps 6000]

Runs ``python -m dreamer.train`` (EquiDreamer on cartpole_swingup at its full model size; a low
train ratio, since the updates are not what is measured) with a replay capacity of ``--capacity``
agent steps for ``--steps`` env steps (twice the capacity or more), and samples the process's RSS
(``/proc/<pid>/status``) every second against the env steps its log has reached. The replay is a
ring allocated at its full size when the run starts, so its pages are touched as it fills and RSS
should rise until the replay is full and stay flat afterwards.
"""
from __future__ import annotations

import argparse
import datetime
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer.config import TrainConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def rss_mib(pid: int) -> float | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        return None
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--capacity", type=int, default=1500, help="replay capacity, agent steps")
    parser.add_argument("--steps", type=int, default=6000, help="env steps (action repeat 2)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "replay_memory.md")
    args = parser.parse_args()
    from dreamer.storage import read_jsonl

    settings = [f"steps={args.steps}", f"capacity={args.capacity}", "task=cartpole_swingup",
                "prefill=1000", "train_ratio=8", "eval_episodes=0", "log_every=200", "checkpoint_every=2000",
                "threads=1", "progress=false"]
    samples = []
    with tempfile.TemporaryDirectory() as tmp:
        logdir = Path(tmp) / "run"
        proc = subprocess.Popen([sys.executable, "-m", "dreamer.train", *settings, f"logdir={logdir}"],
                                cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})
        start = time.monotonic()
        while proc.poll() is None:
            rss = rss_mib(proc.pid)
            metrics = logdir / "metrics.jsonl"
            step = max((r["env_steps"] for r in read_jsonl(metrics)), default=0) if metrics.exists() else 0
            if rss is not None:
                samples.append((round(time.monotonic() - start, 1), step, rss))
            time.sleep(1.0)
        if proc.returncode != 0:
            raise SystemExit(f"the training run failed (exit {proc.returncode})")
    full_at = 2 * args.capacity  # env steps (repeat 2) at which the replay holds `capacity` steps
    by_step = {}
    for _, step, rss in samples:  # the largest RSS seen while the log stood at each step
        by_step[step] = max(rss, by_step.get(step, 0.0))
    after = [rss for t, step, rss in samples if step >= full_at]
    at_full = [rss for t, step, rss in samples if full_at <= step < full_at + 400]
    growth = (max(after) - min(at_full)) if after and at_full else None
    lines = [f"# Replay memory — {datetime.date.today().isoformat()}", "",
             f"{provenance(precision=TrainConfig().precision)}.",
             f"Run: `python -m dreamer.train {' '.join(settings)}`; "
             f"the replay is full at {full_at} env steps.", "",
             "| env steps logged | replay steps | RSS (MiB, max while at that step) |", "|---|---|---|"]
    for step in sorted(by_step):
        lines.append(f"| {step} | {min(step // 2, args.capacity)} | {by_step[step]:.0f} |")
    lines += ["", f"Samples: {len(samples)} (one per second). "
              + (f"**RSS after the replay is full: {min(after):.0f}–{max(after):.0f} MiB; "
                 "growth from the first 400 "
                 f"env steps at capacity to the end: {growth:+.0f} MiB.**" if growth is not None else
                 "The run did not pass its capacity: raise --steps.")]
    write_report("\n".join(lines) + "\n", args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
