"""Training survives what users and machines do: an exact resume, a torn log line, NaN losses and a
full disk, each with nothing lost and one line to say what happened."""
import errno
import json
import os
import signal

import pytest
import torch

from dreamer import signals, train
from dreamer.storage import read_jsonl

from test_train import TINY

# one episode is 1000 env steps = 125 agent steps at action repeat 8: 1000 is an episode boundary
EXACT = [*TINY, "task=cartpole_swingup", "action_repeat=8", "checkpoint_every=1000", "log_every=200"]


def _state(run):
    return torch.load(run / "checkpoint.pt", weights_only=True)


def _rows_after(run, step):
    drop = {"wall_s", "updates_per_s"}  # wall-clock figures differ between sittings
    return [{k: v for k, v in r.items() if k not in drop} for r in read_jsonl(run / "metrics.jsonl")
            if r["env_steps"] > step]


@pytest.mark.parametrize("agent", ["equidreamer", "equidreamer_swav"])
def test_resume_at_an_episode_boundary_equals_the_uninterrupted_run(tmp_path, capsys, agent):
    """Stopped at a checkpoint between episodes and resumed, a run is the uninterrupted run of the
    same seed: the same weights (the SwAV targets' momentum copy and update count included), optimiser
    moments, random states and logged losses afterwards."""
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    settings = [*EXACT, f"agent={agent}", "model.swav_prototypes=16", "model.swav_dim=4"]
    assert train.main([*settings, "steps=1400", f"logdir={whole}"]) == 0
    assert train.main([*settings, "steps=1000", f"logdir={parts}"]) == 0
    assert train.main([*settings, "steps=1400", f"logdir={parts}"]) == 0
    a, b = _state(whole), _state(parts)
    assert a["counters"]["updates"] == b["counters"]["updates"] > 0
    for key, value in a["agent"].items():
        assert torch.equal(value, b["agent"][key]), f"parameter {key}"
    for name, opt in a["optimizers"].items():
        for slot, moments in opt["state"].items():
            for key, value in moments.items():
                assert torch.equal(value, b["optimizers"][name]["state"][slot][key]), (
                    f"{name} optimiser {slot}.{key}")
    assert torch.equal(a["rng"]["torch"], b["rng"]["torch"]) and a["rng"]["numpy"] == b["rng"]["numpy"]
    after = _rows_after(whole, 1000)
    assert any("loss/world_model" in r for r in after) and after == _rows_after(parts, 1000)


def test_sigterm_stops_at_a_checkpoint_that_resumes_as_the_uninterrupted_run(tmp_path, capsys, monkeypatch):
    """SIGTERM at the step that ends an episode (1000 env steps; no periodic checkpoint is due): the
    run finishes that step, writes its checkpoint there, exits 143 with one line, and the same command
    resumes it into the uninterrupted run, weights and logged losses alike."""
    whole, parts = tmp_path / "whole", tmp_path / "parts"
    settings = [*EXACT, "checkpoint_every=100000", "steps=1400"]
    assert train.main([*settings, f"logdir={whole}"]) == 0
    update = train.Trainer.update

    def update_then_signal(self):
        metrics = update(self)
        if self.counters["env_steps"] == 1000 and self.logdir == parts:
            os.kill(os.getpid(), signal.SIGTERM)  # handled between two bytecodes of this very step
        return metrics

    monkeypatch.setattr(train.Trainer, "update", update_then_signal)
    capsys.readouterr()
    handler = signal.getsignal(signal.SIGTERM)
    assert train.main([*settings, f"logdir={parts}"]) == 128 + signal.SIGTERM
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == (f"stopped by SIGTERM at 1000 env steps, checkpoint written to "
                       f"{parts / 'checkpoint.pt'}: rerun the same command to resume")
    assert _state(parts)["counters"]["env_steps"] == 1000
    assert signal.getsignal(signal.SIGTERM) is handler  # the process's own handler again
    monkeypatch.undo()
    assert train.main([*settings, f"logdir={parts}"]) == 0
    a, b = _state(whole), _state(parts)
    for key, value in a["agent"].items():
        assert torch.equal(value, b["agent"][key]), f"parameter {key}"
    after = _rows_after(whole, 1000)
    assert any("loss/world_model" in r for r in after) and after == _rows_after(parts, 1000)


def test_a_second_stop_signal_acts_as_without_the_handler():
    """The first signal is recorded and hands the signals back, so a second one (a user pressing
    Ctrl-C twice, a scheduler's SIGTERM after its grace period) stops the process at once."""
    before, term = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    with signals.StopSignals() as stop:
        assert signal.getsignal(signal.SIGINT) == stop._handle
        os.kill(os.getpid(), signal.SIGINT)
        assert stop.received is signal.SIGINT and signal.getsignal(signal.SIGINT) is before
    assert signal.getsignal(signal.SIGINT) is before and signal.getsignal(signal.SIGTERM) is term


def test_a_torn_last_log_line_is_dropped_on_resume(tmp_path, capsys):
    run = tmp_path / "run"
    assert train.main([*TINY, "task=cartpole_swingup", "steps=80", f"logdir={run}"]) == 0
    with open(run / "metrics.jsonl", "a") as f:
        f.write('{"env_steps": 84, "wall_s": 1.')  # a kill in the middle of a write
    assert train.main([*TINY, "task=cartpole_swingup", "steps=160", f"logdir={run}"]) == 0
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert all(json.loads(line) for line in lines) and json.loads(lines[-1])["env_steps"] == 160


def _nan_after(monkeypatch, calls_before_nan, every=1):
    from dreamer.world_model import WorldModel

    original, count = WorldModel.loss, {"n": 0}

    def loss(self, *args, **kwargs):
        value, metrics, post = original(self, *args, **kwargs)
        count["n"] += 1
        bad = count["n"] > calls_before_nan and (count["n"] - calls_before_nan) % every == 0
        return (value * float("nan") if bad else value), metrics, post

    monkeypatch.setattr(WorldModel, "loss", loss)


def test_nan_losses_are_skipped_and_counted(tmp_path, monkeypatch, capsys):
    _nan_after(monkeypatch, calls_before_nan=5, every=3)  # one update in three after the fifth
    run = tmp_path / "run"
    assert train.main([*TINY, "task=cartpole_swingup", f"logdir={run}"]) == 0
    ckpt = _state(run)
    assert ckpt["counters"]["nonfinite_updates"] > 0
    assert all(torch.isfinite(v).all() for v in ckpt["agent"].values() if v.is_floating_point())
    for opt in ckpt["optimizers"].values():
        assert all(torch.isfinite(v).all() for s in opt["state"].values() for v in s.values())
    logged = [r["nonfinite_updates"] for r in read_jsonl(run / "metrics.jsonl") if "nonfinite_updates" in r]
    assert logged[-1] > 0 and logged == sorted(logged)


def test_a_run_of_nan_losses_stops_naming_the_last_good_checkpoint(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    assert train.main([*TINY, "task=cartpole_swingup", "steps=80", f"logdir={run}"]) == 0
    good = (run / "checkpoint.pt").read_bytes()
    _nan_after(monkeypatch, calls_before_nan=0)  # every update from now on
    assert train.main([*TINY, "task=cartpole_swingup", "max_nonfinite=3", f"logdir={run}"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and err[0].startswith("resuming")  # the resume notice, then one line
    assert ("3 updates in a row had a non-finite loss" in err[1]
            and f"{run / 'checkpoint.pt'} at 80 env steps" in err[1])
    assert (run / "checkpoint.pt").read_bytes() == good


def test_a_full_disk_stops_with_one_line_and_keeps_the_previous_checkpoint(tmp_path, monkeypatch, capsys):
    run = tmp_path / "run"
    assert train.main([*TINY, "task=cartpole_swingup", "steps=80", f"logdir={run}"]) == 0
    good = (run / "checkpoint.pt").read_bytes()
    original = torch.save

    def full(obj, f, *args, **kwargs):
        if isinstance(obj, dict) and "optimizers" in obj:  # the agent's checkpoint
            f.write(b"x" * 4096)
            raise OSError(errno.ENOSPC, "No space left on device")
        return original(obj, f, *args, **kwargs)

    monkeypatch.setattr(torch, "save", full)
    capsys.readouterr()
    assert train.main([*TINY, "task=cartpole_swingup", "steps=160", f"logdir={run}"]) == 1
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert (err.startswith("error: no space left on the device of")
            and "the previous checkpoint is intact" in err)
    assert (run / "checkpoint.pt").read_bytes() == good
    assert not list(run.glob("*.tmp"))
    monkeypatch.setattr(torch, "save", original)
    # space freed: resumes
    assert train.main([*TINY, "task=cartpole_swingup", "steps=160", f"logdir={run}"]) == 0
    assert _state(run)["counters"]["env_steps"] == 160


def test_seeds_draw_different_exploration_noise(tmp_path, monkeypatch, capsys):
    """The first exploring action's noise ε (a = μ + σ ε) differs between seeds 0 and 1 and repeats
    for seed 0: each seed has its own torch noise stream through training."""
    from dreamer.actor_critic import Actor

    first, original = [], Actor.sample

    def sample(self, feat, noise=None):
        action = original(self, feat, noise)
        mean, std = self(feat)
        first.append(((action - mean) / std).detach())
        return action

    monkeypatch.setattr(Actor, "sample", sample)
    eps = []
    for i, seed in enumerate((0, 1, 0)):
        first.clear()
        assert train.main([*TINY, "task=cartpole_swingup", "steps=72", f"seed={seed}",
                           f"logdir={tmp_path / str(i)}"]) == 0
        eps.append(first[0])
    assert not torch.allclose(eps[0], eps[1]) and torch.allclose(eps[0], eps[2])


def test_a_sitting_killed_before_its_first_checkpoint_leaves_nothing_behind(tmp_path):
    """A fresh start in a logdir without a checkpoint (an earlier sitting died before writing one)
    drops that sitting's logged rows and replay chunks: every step is logged and stored once."""
    run = tmp_path / "run"
    (run / "replay").mkdir(parents=True)
    stale_row = {"env_steps": 40, "wall_s": 1.0, "train/return": 5.0}
    (run / "metrics.jsonl").write_text(json.dumps(stale_row) + "\n")
    stale = run / "replay" / f"{5000:012d}-{6024:012d}.npz"
    stale.write_bytes(b"left by the killed sitting")
    assert train.main([*TINY, "task=cartpole_swingup", "steps=80", f"logdir={run}"]) == 0
    rows = read_jsonl(run / "metrics.jsonl")
    assert not any("train/return" in r for r in rows)  # the stale row is gone (no episode ends by step 80)
    kinds = [(r["env_steps"], tuple(sorted(r))) for r in rows]
    assert len(kinds) == len(set(kinds)) and not stale.exists()
