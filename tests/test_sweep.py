"""``python -m dreamer.sweep``: tasks × agents × seeds as ordinary training runs, through a local Ray
cluster and through submitit's local executor (the SLURM path without a cluster); resubmitting skips
finished runs and resumes interrupted ones. The launchers run as a user runs them, in their own
process (Ray's workers and log handlers then never meet pytest's captured streams)."""
import json
import signal
import subprocess
import sys
import time

import pytest
import torch

from cli import UserError
from dreamer import launch, sweep
from dreamer.storage import read_jsonl

from test_train import TINY

# Without ``threads``, so that the launcher sets it from ``cpus``: one, this xdist worker's share of the
# cores (two runs of two OpenMP threads each on two cores slow each other tens of times).
SMALL_RUNS = [*(a for a in TINY if not a.startswith(("threads=", "steps="))), "eval_every=40", "cpus=1"]


def _steps(run):
    return torch.load(run / "checkpoint.pt", weights_only=True)["counters"]["env_steps"]


def _sweep(args):
    done = subprocess.run([sys.executable, "-m", "dreamer.sweep", *args], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("launcher", ["ray", "submitit_local"])
def test_two_runs_through_a_launcher_then_nothing_to_do(tmp_path, launcher):
    out = tmp_path / "sweep"
    args = ["tasks=cartpole_swingup", "agents=equidreamer,dreamer_plus", "seeds=0", f"out={out}",
            f"launcher={launcher}", "parallel=2", "time_min=10", *SMALL_RUNS, "steps=80"]
    assert _sweep(args) == {"runs": 2, "launched": 2, "failed": []}
    runs = sorted((out / "runs").iterdir())
    assert [r.name for r in runs] == ["cartpole_swingup-dreamer_plus-s0", "cartpole_swingup-equidreamer-s0"]
    assert all(_steps(r) == 80 for r in runs)
    config = json.loads((runs[1] / "config.json").read_text())
    assert config["agent"] == "equidreamer" and config["threads"] == 1 and config["seed"] == 0
    recorded = json.loads((out / "sweep.json").read_text())
    assert recorded["settings"]["launcher"] == launcher and len(recorded["runs"]) == 2
    if launcher == "submitit_local":
        assert any((out / "submitit").iterdir())  # submitit's job files
    assert _sweep(args)["launched"] == 0  # resubmitted: both finished, nothing launched


def test_cpu_slots_are_disjoint_sets_of_the_cpus_this_process_may_use(monkeypatch):
    monkeypatch.setattr(launch.os, "sched_getaffinity", lambda pid: {2, 3, 5, 7, 11})
    assert launch.cpu_slots(2, 2) == [{2, 3}, {5, 7}]
    assert launch.cpu_slots(5, 1) == [{2}, {3}, {5}, {7}, {11}]
    assert launch.cpu_slots(3, 2) is None  # too few: the runs are not pinned


@pytest.mark.skipif(launch.cpu_slots(2, 1) is None, reason="pinning two runs needs two CPUs")
def test_a_local_sweep_runs_each_run_on_cpus_of_its_own(tmp_path):
    out = tmp_path / "sweep"
    args = ["tasks=cartpole_swingup", "agents=equidreamer,dreamer_plus", "seeds=0", f"out={out}",
            "parallel=2", *SMALL_RUNS, "steps=40"]
    assert sweep.main(args) == 0
    cpus = [read_jsonl(run / "sittings.jsonl")[-1]["cpus"] for run in sorted((out / "runs").iterdir())]
    assert len(cpus) == 2 and all(len(c) == 1 for c in cpus) and cpus[0] != cpus[1]


def test_an_interrupted_run_resumes_and_bad_sweeps_exit_2(tmp_path, capsys):
    out = tmp_path / "sweep"
    base = ["tasks=cartpole_swingup", "agents=equidreamer", "seeds=3", f"out={out}", *SMALL_RUNS]
    assert sweep.main([*base, "steps=40"]) == 0
    assert sweep.main([*base, "steps=80"]) == 0  # the same sweep with a longer budget continues it
    run = out / "runs" / "cartpole_swingup-equidreamer-s3"
    sittings = [json.loads(line) for line in (run / "sittings.jsonl").read_text().splitlines()]
    assert [s["env_steps"] for s in sittings] == [0, 40] and _steps(run) == 80
    capsys.readouterr()
    for bad, message in [(["tasks=cartpole"], "valid tasks:"), (["agents=dreamer"], "valid: equidreamer"),
                         (["task=cartpole_swingup"], "task is set per run by the sweep"),
                         (["seeds=a"], "seeds are integers"), (["launcher=mpi"], "valid: local, ray, slurm"),
                         (["model.unitz=3"], "unknown key 'unitz'")]:
        assert sweep.main([f"out={tmp_path / 'bad'}", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "bad").exists()


def test_a_second_grid_submitted_to_the_folder_adds_its_runs_to_the_record(tmp_path):
    out = tmp_path / "fig"
    first = ["tasks=cartpole_swingup", "agents=equidreamer,dreamerv3", "seeds=0,1", f"out={out}"]
    second = ["tasks=cartpole_swingup,reacher_hard", "agents=equidreamer", "seeds=0", f"out={out}",
              "steps=500"]
    for args in (first, second):
        cfg, runs = sweep.parse(args)
        sweep.record(out, cfg, runs)
    recorded = json.loads((out / "sweep.json").read_text())
    assert sorted(recorded["runs"]) == ["cartpole_swingup-dreamerv3-s0", "cartpole_swingup-dreamerv3-s1",
                                        "cartpole_swingup-equidreamer-s0", "cartpole_swingup-equidreamer-s1",
                                        "reacher_hard-equidreamer-s0"]
    assert "steps=500" in recorded["runs"]["cartpole_swingup-equidreamer-s0"]  # resubmitted: its new command
    assert "steps=500" not in recorded["runs"]["cartpole_swingup-equidreamer-s1"]
    assert recorded["settings"]["tasks"] == "cartpole_swingup,reacher_hard"  # the last submission's
    (out / "sweep.json").write_text("[1, 2]")
    with pytest.raises(UserError, match="is not a sweep record"):
        sweep.record(out, cfg, runs)


def test_a_stop_signal_to_a_local_sweep_stops_its_runs_at_checkpoints(tmp_path):
    """SIGTERM to ``dreamer.sweep`` (launcher=local, one run at a time): the running run gets it once,
    stops at a checkpoint of the step it was in (none periodic is due) and exits 143; the second run
    is not started; the sweep reports both as not finished."""
    out = tmp_path / "sweep"
    args = ["tasks=cartpole_swingup", "agents=equidreamer", "seeds=0,1", f"out={out}", "launcher=local",
            "parallel=1", *SMALL_RUNS, "steps=100000", "checkpoint_every=100000"]
    proc = subprocess.Popen([sys.executable, "-m", "dreamer.sweep", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    first = out / "runs" / "cartpole_swingup-equidreamer-s0"
    deadline = time.monotonic() + 120
    while not ((first / "metrics.jsonl").exists()
               and any(r["env_steps"] >= 120 for r in read_jsonl(first / "metrics.jsonl"))):
        assert proc.poll() is None and time.monotonic() < deadline, "the first run never trained"
        time.sleep(0.5)
    proc.send_signal(signal.SIGTERM)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 1, stderr[-3000:]  # runs that did not finish
    assert json.loads(stdout.strip().splitlines()[-1]) == {
        "runs": 2, "launched": 1, "failed": ["cartpole_swingup-equidreamer-s0"]}
    assert "SIGTERM: passed on to the running runs (1), 1 not started" in stderr
    assert "exit 143" in stderr and not (out / "runs" / "cartpole_swingup-equidreamer-s1").exists()
    log = (first / "train.log").read_text().strip().splitlines()
    reached = _steps(first)
    assert log[-1].startswith(f"stopped by SIGTERM at {reached} env steps") and 120 <= reached < 100000
