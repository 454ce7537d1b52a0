"""Running many ``dreamer.train`` runs: on this machine, on a Ray cluster, or on SLURM via submitit.

Every run is the ordinary ``python -m dreamer.train …`` command with its own ``logdir`` (its output
goes to ``<logdir>/train.log``), so a launcher only decides where and how many run at once, and a
launch repeated after an interruption resumes each unfinished run from its checkpoint; finished runs
are skipped (:func:`finished`). Launchers:

- ``local``: subprocesses on this machine, ``parallel`` at a time, each pinned to CPUs of its own
  (``cpus`` of them) where this process may use enough of them (Linux), so that runs neither share
  a core nor migrate between them; the sittings record each run's CPUs;
- ``ray``: one Ray task per run with ``cpus`` CPUs and ``gpus`` GPUs, so the cluster packs as many as
  fit; ``ray.init()`` starts a local cluster on this machine, ``address=…`` joins an existing one;
- ``slurm``: one job of a submitit array per run (``partition``, ``time_min``, ``cpus``, ``gpus``),
  ``parallel`` of them at a time; its job files go to ``<out>/submitit``;
- ``submitit_local``: the same jobs through submitit's local executor, on this machine (how the SLURM
  path is tested without a cluster).

We use Ray and submitit rather than a scheduler of our own: both are maintained, place runs by the
resources they ask for, and reach clusters this code never has to know about.
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import torch

import cli
from cli import UserError

from .config import LaunchConfig
from .signals import StopSignals


def listed(name: str, text: str, valid=None, what: str = "valid") -> list:
    """A comma-separated setting as a list: of integers where ``valid`` is None, else of names in it."""
    items = [s for s in text.split(",") if s]
    if valid is None:
        try:
            return [int(s) for s in items]
        except ValueError:
            raise UserError(f"{name} are integers separated by commas, got {text!r}") from None
    for item in items:
        cli.one_of(name.removesuffix("s"), item, valid, what)
    return items


def train_args(overrides: list[str], forwarded: list[str], cfg: LaunchConfig, seed: int, logdir: Path,
               by: str = "the sweep") -> list[str]:
    """The ``dreamer.train`` arguments of one run, checked by the trainer's parser (a bad key fails
    here, before any run starts); each run gets ``cfg``'s CPUs as threads unless ``threads`` is given."""
    from .train import parse

    for arg in forwarded:
        if arg.partition("=")[0] in ("seed", "logdir"):
            raise UserError(f"{arg.partition('=')[0]} is set per run by {by}; give seeds=… and out=…")
    threads = [] if any(a.startswith("threads=") for a in forwarded) else [f"threads={cfg.cpus_per_run()}"]
    args = [*overrides, *forwarded, *threads, f"seed={seed}", "progress=false", f"logdir={logdir}"]
    parse(args)
    return args


def run_all(runs: dict, cfg: LaunchConfig, out: Path, log=print) -> dict:
    """Launch the runs not yet finished; the exit status of each launched run by key."""
    todo = {key: args for key, args in runs.items() if not finished(args)}
    if len(todo) < len(runs):
        log(f"{len(runs) - len(todo)} of {len(runs)} runs already finished")
    return launch(todo, cfg, out, log) if todo and cfg.run else {}


def logdir_of(args: list[str]) -> Path:
    return Path(next(a for a in reversed(args) if a.startswith("logdir=")).removeprefix("logdir="))


def finished(args: list[str]) -> bool:
    """Whether the run of these ``dreamer.train`` arguments has reached its ``steps`` (its checkpoint)."""
    from . import checkpoint
    from .train import parse

    path = logdir_of(args) / checkpoint.CHECKPOINT
    if not path.is_file():
        return False
    # mapped: only the counters are read, not the weights and optimiser states
    state = torch.load(path, map_location="cpu", weights_only=True, mmap=True)
    return state["counters"]["env_steps"] >= parse(args).steps


def train_run(args: list[str]) -> int:
    """One ``python -m dreamer.train`` run as a subprocess, its output appended to ``<logdir>/train.log``;
    returns its exit status. Module level, so Ray and submitit can ship it to their workers."""
    logdir = logdir_of(args)
    logdir.mkdir(parents=True, exist_ok=True)
    with open(logdir / "train.log", "a") as log:
        command = [sys.executable, "-m", "dreamer.train", *args]
        return subprocess.run(command, stdout=log, stderr=log).returncode


def launch(runs: dict, cfg: LaunchConfig, out: Path, log=print) -> dict:
    """Run every ``runs[key]`` (``dreamer.train`` arguments) with ``cfg``'s launcher; exit status per key."""
    log(f"launching {len(runs)} runs with launcher={cfg.launcher}, {cfg.cpus_per_run()} CPUs each")
    if cfg.launcher == "local":
        return _local(runs, cfg.parallel, log, cpu_slots(cfg.parallel, cfg.cpus_per_run()))
    if cfg.launcher == "ray":
        return _ray(runs, cfg)
    return _submitit(runs, cfg, out / "submitit")


def cpu_slots(parallel: int, cpus: int) -> list[frozenset[int]] | None:
    """``parallel`` disjoint sets of ``cpus`` CPUs among those this process may use; None where there
    are too few of them, or no CPU affinity to set (not Linux)."""
    if not hasattr(os, "sched_getaffinity"):
        return None
    mine = sorted(os.sched_getaffinity(0))
    if len(mine) < parallel * cpus:
        return None
    return [frozenset(mine[i * cpus:(i + 1) * cpus]) for i in range(parallel)]


def _local(runs: dict, parallel: int, log, slots: list[frozenset[int]] | None = None) -> dict:
    """Each run a ``dreamer.train`` process in a session of its own, so that a stop signal reaches it
    once, passed on from here: a signal to this process (Ctrl-C, ``kill``) goes to every running
    run, each stops at a checkpoint, and the runs not started yet stay so. With ``slots``, each run
    is pinned to a free one of them from before its first instruction."""
    pending, active, codes = list(runs.items()), {}, {}
    free = list(slots or [])
    with StopSignals() as stop:
        passed_on = False
        while pending or active:
            if stop.received and not passed_on:
                passed_on = True
                log(f"{stop.received.name}: passed on to the running runs ({len(active)}), "
                    f"{len(pending)} not started; rerun the same command to resume them all")
                for proc, *_ in active.values():
                    proc.send_signal(stop.received)
                pending = []
            while pending and len(active) < parallel:
                key, args = pending.pop(0)
                logdir = logdir_of(args)
                logdir.mkdir(parents=True, exist_ok=True)
                out = open(logdir / "train.log", "a")
                slot = free.pop(0) if free else None
                where = "" if slot is None else f" on CPUs {','.join(map(str, sorted(slot)))}"
                log(f"start {key}{where}: python -m dreamer.train {' '.join(args)}")
                pin = None if slot is None else lambda cpus=slot: os.sched_setaffinity(0, cpus)
                proc = subprocess.Popen([sys.executable, "-m", "dreamer.train", *args], stdout=out,
                                        stderr=out, start_new_session=True, preexec_fn=pin)
                active[key] = (proc, out, slot)
            done = [k for k, (proc, *_) in active.items() if proc.poll() is not None]
            if not done:
                time.sleep(2)
            for key in done:
                proc, out, slot = active.pop(key)
                if slot is not None:
                    free.append(slot)
                out.close()
                codes[key] = proc.returncode
                log(f"done {key}: exit {proc.returncode}")
    return codes


def _ray(runs: dict, cfg: LaunchConfig) -> dict:
    import ray

    started = not ray.is_initialized()
    if started:
        ray.init(address=cfg.address or None, include_dashboard=False, log_to_driver=False)
    try:
        task = ray.remote(num_cpus=cfg.cpus_per_run(), num_gpus=cfg.gpus)(train_run)
        refs = {key: task.remote(args) for key, args in runs.items()}
        return dict(zip(refs, ray.get(list(refs.values()))))
    finally:
        if started:
            ray.shutdown()


def _submitit(runs: dict, cfg: LaunchConfig, folder: Path) -> dict:
    import submitit

    cluster = "local" if cfg.launcher == "submitit_local" else "slurm"
    executor = submitit.AutoExecutor(folder=str(folder), cluster=cluster)
    executor.update_parameters(timeout_min=cfg.time_min, cpus_per_task=cfg.cpus_per_run(),
                               slurm_array_parallelism=cfg.parallel,
                               **({"gpus_per_node": int(cfg.gpus)} if cfg.gpus else {}),
                               **({"slurm_partition": cfg.partition} if cfg.partition else {}))
    keys = list(runs)
    jobs = executor.map_array(train_run, [runs[k] for k in keys])
    return {key: job.result() for key, job in zip(keys, jobs)}
