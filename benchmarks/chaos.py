"""Kill test: a small training run SIGKILLed again and again, resumed each time with the same command.

    python benchmarks/chaos.py [--kills 20] [--seed 0]     # writes benchmarks/results/chaos.md

Half of the kills land at a random moment, half inside a write, of a checkpoint and of a replay chunk
in turn (the process is stopped as soon as that temporary file appears and killed while the file is
still there). After every kill:
- the checkpoint loads, and the step counter of the resumed run starts from it;
- ``metrics.jsonl`` up to the checkpoint holds every logged step once and in order (a resume drops
  what was logged after its checkpoint, so the steps the kill lost are logged once, anew);
- every replay chunk loads, and a replay restored at the checkpoint holds exactly the steps its
  counters say (the newest ``min(total, capacity)``, contiguous);
- at most one checkpoint interval of env steps was lost (the furthest step logged before the kill
  minus the checkpoint's step).
The replay capacity is small, so chunks fall out of it and are pruned while the kills go on.
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, write_report  # noqa: E402 - needs the sys.path entry above
from dreamer.config import TrainConfig  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STEPS, INTERVAL, CAPACITY = 16000, 160, 300
WRITES = ("checkpoint", "replay chunk")  # the writes the write-time kills land in, in turn
SETTINGS = ("task=cartpole_swingup prefill=64 batch=2 length=8 train_ratio=16 action_repeat=4 "
            f"eval_every=100000 eval_episodes=0 checkpoint_every={INTERVAL} log_every=40 capacity={CAPACITY} "
            "threads=1 "
            "progress=false model.units=16 model.deter=8 model.stoch=4 model.horizon=3 model.reward_bins=11 "
            "encoder.weights=random").split()


def _start(logdir: Path, log, steps: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "dreamer.train", *SETTINGS, f"steps={steps}", f"logdir={logdir}"], cwd=ROOT,
        stdout=log, stderr=log, env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")})


def _writing(logdir: Path, since: float) -> set[str]:
    """What this sitting is writing, by its temporary files: "checkpoint", "replay chunk" or the file's
    name (a log rewrite); an earlier kill's leftover, older than ``since``, does not count."""
    kinds = set()
    for tmp in [*logdir.glob("*.tmp"), *(logdir / "replay").glob("*.tmp")]:
        try:
            if tmp.stat().st_mtime >= since:
                name = tmp.name.removesuffix(".tmp")
                kinds.add("checkpoint" if name == "checkpoint.pt" else
                          "replay chunk" if tmp.parent.name == "replay" else name)
        except FileNotFoundError:  # renamed into place meanwhile
            pass
    return kinds


def check(logdir: Path, furthest: int) -> dict:
    """The invariants after a kill (see the module docstring); returns the figures of this kill."""
    import torch

    from dreamer.replay import Replay
    from dreamer.storage import read_jsonl

    ckpt = torch.load(logdir / "checkpoint.pt", map_location="cpu", weights_only=True)
    at, total = ckpt["counters"]["env_steps"], ckpt["replay_total"]
    rows = [r for r in read_jsonl(logdir / "metrics.jsonl") if r["env_steps"] <= at]
    kinds = [(r["env_steps"], tuple(sorted(r))) for r in rows]
    assert len(kinds) == len(set(kinds)), "a step logged twice"
    assert [r["env_steps"] for r in rows] == sorted(r["env_steps"] for r in rows), "log out of order"
    chunks = sorted((logdir / "replay").glob("*-*.npz"))
    spec = {}
    for path in chunks:  # every chunk loads
        with np.load(path) as f:
            spec = {k: (f[k].shape[1:], f[k].dtype) for k in f.files}
    with tempfile.TemporaryDirectory() as tmp:  # restore a copy: restoring drops the steps after `at`
        shutil.copytree(logdir / "replay", Path(tmp) / "replay")
        replay = Replay(CAPACITY, spec, Path(tmp) / "replay")
        replay.restore(total=total)
    assert replay.total == total and len(replay) == min(total, CAPACITY), "replay does not match the counters"
    ranges = sorted(tuple(int(x) for x in c.stem.split("-")) for c in chunks)
    covered, need = total, total - min(total, CAPACITY)
    for start, end in reversed([r for r in ranges if r[0] < total]):  # the chunks reach back without a gap
        if covered <= need:
            break
        assert end >= covered > start, f"replay steps [{end}, {covered}) missing on disk"
        covered = start
    assert covered <= need, f"replay steps [{need}, {covered}) missing on disk"
    lost = furthest - at
    assert lost <= INTERVAL, f"lost {lost} env steps, more than one checkpoint interval ({INTERVAL})"
    return {"checkpoint_step": at, "replay_total": total, "chunks": len(chunks), "lost": lost}


def run(workdir: Path, kills: int, seed: int, log=print, steps: int = STEPS,
        window=(6.0, 20.0)) -> list[dict]:
    """``kills`` kills of a run of ``steps`` env steps, the random ones ``window`` seconds after a start."""
    from dreamer.storage import read_jsonl

    rng = np.random.default_rng(seed)
    logdir = workdir / "run"
    out = open(workdir / "train.log", "a")
    results = []
    for i in range(kills):
        target = WRITES[i // 2 % len(WRITES)] if i % 2 == 1 else None
        since = time.time()
        proc = _start(logdir, out, steps)
        started, deadline = (time.monotonic(),
                             time.monotonic() + (60 if target else rng.uniform(*window)))
        caught = False
        while not caught and time.monotonic() < deadline and proc.poll() is None:
            if target in _writing(logdir, since):
                # Frozen, the process cannot finish the write between this look and the kill: a
                # temporary file seen now is one the kill interrupts.
                proc.send_signal(signal.SIGSTOP)
                caught = target in _writing(logdir, since)
                if not caught:
                    proc.send_signal(signal.SIGCONT)
                continue
            time.sleep(0.002 if target else 0.05)
        if proc.poll() is not None:
            raise RuntimeError(f"the run ended before kill {i + 1} (exit {proc.returncode}); "
                               f"see {workdir / 'train.log'}")
        proc.send_signal(signal.SIGSTOP)
        writing = ", ".join(sorted(_writing(logdir, since)))
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        metrics = logdir / "metrics.jsonl"
        furthest = max((r["env_steps"] for r in read_jsonl(metrics)), default=0) if metrics.exists() else 0
        row = {"kill": i + 1, "when": f"during a write ({writing})" if writing else "random",
               "alive_s": round(time.monotonic() - started, 1), "furthest": furthest}
        if not (logdir / "checkpoint.pt").exists():  # killed before the first checkpoint: nothing to keep
            row.update(checkpoint_step=None, lost=furthest, ok=furthest <= INTERVAL)
        else:
            try:
                row.update(check(logdir, furthest), ok=True)
            except AssertionError as e:
                row.update(lost=None, ok=False, problem=str(e))
        results.append(row)
        log(json.dumps(row))
    proc = _start(logdir, out, steps)  # and finally to the end
    assert proc.wait() == 0, f"the final resume failed; see {workdir / 'train.log'}"
    final = check(logdir, steps)
    assert final["checkpoint_step"] == steps
    rows = read_jsonl(logdir / "metrics.jsonl")
    assert [r["env_steps"] for r in rows] == sorted(r["env_steps"] for r in rows)
    out.close()
    return results


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--kills", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "chaos.md")
    args = parser.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        results = run(Path(tmp), args.kills, args.seed)
    ok = sum(r["ok"] for r in results)
    lines = [f"# Kill test — {datetime.date.today().isoformat()}", "",
             f"{provenance(precision=TrainConfig().precision)}.",
             f"Run: `python -m dreamer.train {' '.join(SETTINGS)} steps={STEPS}` "
             f"(checkpoint every {INTERVAL} env steps, replay "
             f"capacity {CAPACITY} agent steps), SIGKILLed {args.kills} times "
             "and resumed with the same command, "
             f"then run to its end ({STEPS} env steps). "
             "Invariants checked after every kill: see the script's docstring.",
             "", "| kill | when | alive (s) | furthest logged step | checkpoint step | replay steps | "
             "chunks on disk | env steps lost | invariants |", "|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        lines.append(f"| {r['kill']} | {r['when']} | {r['alive_s']} | {r['furthest']} | "
                     f"{r.get('checkpoint_step')} | "
                     f"{r.get('replay_total', '–')} | {r.get('chunks', '–')} | {r['lost']} | "
                     f"{'ok' if r['ok'] else 'FAILED: ' + r['problem']} |")
    lines += ["", f"**{ok}/{len(results)} resumes kept every invariant**, "
                  f"and the run finished at {STEPS} env steps."]
    write_report("\n".join(lines) + "\n", args.out)
    return 0 if ok == len(results) else 1


if __name__ == "__main__":
    sys.exit(main())
