"""Where a real ``dreamer.train`` run spends its wall clock, at train ratio 512.

    python benchmarks/train_profile.py [--task cartpole_swingup] [--steps 1000]
        # writes benchmarks/results/train_profile.md

Runs ``dreamer.train`` in this process with its defaults (the task's encoder, its default recipe,
batch 16 × 64) at DreamerV3's ratio 512 for a short prefill and ``--steps``
environment steps after it, one evaluation of 5 episodes at the end, and attributes the time of each
call to the innermost of: updates (``Agent.train_step``), acting (the policy's posterior and
action), encoding observations (the frozen frame-averaged encoder), environment steps and resets
(physics and rendering), replay (add, sample, chunk writes), logging, checkpoints and the
evaluation; what no wrapper covers is "loop". Building the run (encoder, agent) comes before the
loop and is reported apart.

The shares for a full run follow from the per-step costs measured here with the default schedule
(evaluation of 5 episodes every 10k env steps, a checkpoint every 10k, logs every 1k).
"""
from __future__ import annotations

import contextlib
import datetime
import json
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import torch

from dreamer import agent as agent_module
from dreamer import logger as logger_module
from dreamer import replay as replay_module
from dreamer import session as session_module
from dreamer import train
from dreamer.provenance import code_version

sys.path.insert(0, str(Path(__file__).parent))
from common import machine, write_report  # noqa: E402 - needs the sys.path entry above

PREFILL = 500  # env steps of random actions before the first update (the default is 5000)
RATIO = 512  # DreamerV3's DMC train ratio, where the speed targets are set


class Attribution:
    """Exclusive time per category: a call's time minus that of the wrapped calls inside it; a
    ``whole`` category (the evaluation) takes all of its time, the wrapped calls inside included."""

    def __init__(self):
        self.time, self.calls, self.stack = defaultdict(float), defaultdict(int), []

    def wrap(self, owner, name: str, category: str, whole: bool = False):
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            before = (dict(self.time), dict(self.calls)) if whole else None
            start = time.perf_counter()
            self.stack.append(0.0)
            try:
                return original(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - start
                inner = self.stack.pop()
                if whole:
                    self.time.clear(), self.calls.clear()
                    self.time.update(before[0]), self.calls.update(before[1])
                    inner = 0.0
                self.time[category] += elapsed - inner
                self.calls[category] += 1
                if self.stack:
                    self.stack[-1] += elapsed

        setattr(owner, name, timed)
        return original


def arguments():
    import argparse

    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="cartpole_swingup")
    parser.add_argument("--steps", type=int, default=1000, help="env steps after the prefill")
    parser.add_argument("--precision", default=None, help="train's precision (default: train's default)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "train_profile.md")
    return parser.parse_args()


def instrument(prof: Attribution) -> list:
    """Wrap the calls whose time is attributed; returns what to put back. The run's environment is
    wrapped once the session is built (the encoder's pretraining, inside "build", steps it too)."""
    original_init = session_module.Session.__init__

    def init(self, *a, **k):
        original_init(self, *a, **k)
        prof.wrap(self.env, "step", "env"), prof.wrap(self.env, "reset", "env")

    session_module.Session.__init__ = init
    restore = [(session_module.Session, "__init__", original_init)]
    for owner, name, category in [
        (agent_module.Agent, "train_step", "update"), (session_module.Policy, "__call__", "act"),
        (session_module.Session, "observe", "encode"), (session_module.Session, "__init__", "build"),
        (replay_module.Replay, "add", "replay"), (replay_module.Replay, "sample", "replay"),
        (replay_module.Replay, "prune", "checkpoint"), (logger_module.Logger, "write", "log"),
        (torch, "save", "checkpoint"),
    ]:
        original = prof.wrap(owner, name, category)
        if (owner, name) != (session_module.Session, "__init__"):
            restore.append((owner, name, original))
    restore.append((session_module.Session, "evaluate",
                    prof.wrap(session_module.Session, "evaluate", "evaluation", whole=True)))
    return restore


def main() -> int:
    args = arguments()
    prof = Attribution()
    restore = instrument(prof)
    try:
        with tempfile.TemporaryDirectory() as logdir, contextlib.redirect_stdout(sys.stderr):
            start = time.perf_counter()
            cfg = train.parse([
                f"task={args.task}", f"steps={PREFILL + args.steps}", f"prefill={PREFILL}",
                f"train_ratio={RATIO}", "eval_every=100000000", "checkpoint_every=100000000",
                "log_every=1000", "progress=false",
                f"logdir={logdir}/run", *([f"precision={args.precision}"] if args.precision else [])])
            result = train.Trainer(cfg).run()
            wall = time.perf_counter() - start
            sitting = json.loads(Path(logdir, "run", "sittings.jsonl").read_text().splitlines()[-1])
    finally:
        for owner, name, original in restore:
            setattr(owner, name, original)
    write_report(report(args, prof, result, wall, sitting, cfg.recipe), args.out)
    return 0


def report(args, prof: Attribution, result: dict, wall: float, sitting: dict, recipe: str) -> str:
    """The measured attribution and its projection onto a full run at the defaults, as markdown."""
    loop = wall - prof.time["build"]
    prof.time["loop"] = loop - sum(v for k, v in prof.time.items() if k not in ("build", "loop"))
    updates, agent_steps = result["updates"], result["agent_steps"]
    # a full 100k-env-step run at the defaults: per-step costs scaled to the default schedule
    env_steps = 100_000
    repeat = result["env_steps"] / max(agent_steps, 1)
    per_update = prof.time["update"] / max(updates, 1)
    full = {
        "update": per_update * (env_steps - 5000) / repeat * RATIO / (16 * 64),
        "act": prof.time["act"] / max(prof.calls["act"], 1) * (env_steps - 5000) / repeat,
        "encode (training steps)": prof.time["encode"] / agent_steps * env_steps / repeat,
        "env (training steps)": prof.time["env"] / agent_steps * env_steps / repeat,
        "replay": prof.time["replay"] / agent_steps * env_steps / repeat,
        "log": prof.time["log"] / max(prof.calls["log"], 1) * env_steps / 1000,
        "evaluation (10 × 5 episodes)": prof.time["evaluation"] * 10,
        "checkpoint (10)": prof.time["checkpoint"] / max(prof.calls["checkpoint"] // 2, 1) * 10,
        "loop": prof.time["loop"] / agent_steps * env_steps / repeat,
    }
    total = sum(full.values())
    lines = [
        f"# Where a training run's wall clock goes — {datetime.date.today().isoformat()}",
        "",
        f"Machine: {machine(f'{torch.get_num_threads()} threads', f'torch {torch.__version__}')}; precision "
        f"{sitting['precision']}; recipe {recipe}; code {code_version()}. "
        f"Command: `python benchmarks/train_profile.py --task {args.task} "
        f"--steps {args.steps}{f' --precision {args.precision}' if args.precision else ''}` "
        f"({PREFILL} env steps of prefill, then {args.steps} at train ratio {RATIO}: "
        f"{updates} updates, {agent_steps} agent steps, one evaluation of 5 episodes).",
        "",
        "| measured in this run | seconds | calls | per call |",
        "|---|---|---|---|",
        *[(f"| {k} | {v:.1f} | {prof.calls[k] or ''} | {v / prof.calls[k] * 1e3:.1f} ms |"
           if prof.calls[k] else f"| {k} | {v:.1f} | | |")
          for k, v in sorted(prof.time.items())],
        "",
        f"Projected onto a full run (100k env steps, 5k prefill, ratio {RATIO}: "
        f"{(env_steps - 5000) / repeat * RATIO / 1024:.0f} updates):",
        "",
        "| part | hours | share |",
        "|---|---|---|",
        *[f"| {k} | {v / 3600:.2f} | {v / total:.1%} |" for k, v in full.items()],
        f"| **total** | **{total / 3600:.2f}** | |",
        "",
        f"Non-update share: **{1 - full['update'] / total:.1%}** (target ≤ 10 %).",
    ]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    sys.exit(main())
