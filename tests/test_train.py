"""``python -m dreamer.train`` end to end (issue 7): smoke runs, resume, bad input, evaluation."""
import json

import numpy as np
import pytest
import torch

from dreamer import evaluate, train

TINY = ("steps=160 prefill=64 batch=2 length=8 train_ratio=16 action_repeat=4 eval_every=100000 eval_episodes=1 "
        "checkpoint_every=80 log_every=40 threads=1 progress=false model.units=16 model.deter=8 model.stoch=4 "
        "model.horizon=3 model.reward_bins=11 model.cnn_depth=4 encoder.weights=random").split()


def _run(tmp_path, *extra):
    return train.main([*TINY, f"logdir={tmp_path / 'run'}", *extra])


@pytest.mark.parametrize("agent", ["equidreamer", "dreamer_plus", "dreamerv3"])
def test_smoke_run_end_to_end(tmp_path, agent, capsys):
    assert _run(tmp_path, "task=cartpole_swingup", f"agent={agent}") == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env_steps"] == 160 and result["agent_steps"] == 40 and result["updates"] > 0
    assert result["eval/return"] == result["eval/return"]  # evaluated at the end (not NaN)
    run = tmp_path / "run"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert any("loss/world_model" in r for r in rows) and any("eval/return" in r for r in rows)
    assert list((run / "tb").iterdir()) and (run / "checkpoint.pt").is_file()
    # the replay stores what the model trains on: cached embeddings, or frames only for DreamerV3
    chunk = next((run / "replay").glob("*.npz"))
    with np.load(chunk) as f:
        key = "image" if agent == "dreamerv3" else "embed"
        assert set(f.files) == {key, "action", "reward", "cont", "is_first"}
        assert f[key].dtype == (np.uint8 if agent == "dreamerv3" else np.float16)
    assert evaluate.main([f"logdir={run}", "episodes=1"]) == 0
    assert len(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["returns"]) == 1


def test_training_never_reruns_the_encoder(tmp_path, monkeypatch):
    """The frozen encoder runs once per collected observation, never in an update."""
    from dreamer.encoder import FrozenEncoder

    calls = {"frames": 0}
    original = FrozenEncoder.forward

    def counting(self, frames, *args, **kwargs):
        calls["frames"] += len(frames)
        return original(self, frames, *args, **kwargs)

    monkeypatch.setattr(FrozenEncoder, "forward", counting)
    assert _run(tmp_path, "task=cartpole_swingup", "eval_episodes=0") == 0
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert ckpt["counters"]["updates"] > 0
    assert calls["frames"] == ckpt["replay_total"]  # one encoder call per stored step, none for updates


def test_resume_continues_counters_and_replay(tmp_path, capsys):
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80") == 0
    first = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert first["counters"]["env_steps"] == 80
    capsys.readouterr()
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160") == 0
    captured = capsys.readouterr()
    assert "resuming" in captured.err and "at 80 env steps" in captured.err
    second = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=False)
    assert second["counters"]["env_steps"] == 160
    assert second["counters"]["updates"] > first["counters"]["updates"]
    assert second["replay_total"] > first["replay_total"]


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    for args, message in [
        (["task=nope"], "valid tasks:"),
        (["stepz=3"], "unknown key 'stepz'; valid keys: task, agent"),
        (["model.units=8", "stepz=3"], "unknown key 'stepz'; valid keys: task, agent"),
        (["model.unitz=3"], "unknown key 'unitz'; valid keys of model: units"),
        (["agent=dreamer"], "valid: equidreamer, dreamer_plus, dreamerv3"),
        (["steps=many"], "could not be converted"),
        (["encoder.weights=nope"], "valid: auto, imagenet, in_domain, random"),
        (["cartpole"], "key=value"),
    ]:
        assert train.main([*args, f"logdir={tmp_path / 'run'}"]) == 2
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not (tmp_path / "run").exists()
    assert evaluate.main([f"logdir={tmp_path / 'run'}"]) == 2
    assert "no checkpoint" in capsys.readouterr().err


def test_corrupt_or_incompatible_checkpoint(tmp_path, capsys):
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80") == 0
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160", "model.units=32") == 2
    assert "other settings (model)" in capsys.readouterr().err
    (tmp_path / "run" / "checkpoint.pt").write_bytes(b"garbage")
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160") == 2
    assert "corrupt or unreadable" in capsys.readouterr().err
