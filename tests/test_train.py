"""``python -m dreamer.train`` end to end: smoke runs, resume, bad input, evaluation."""
import errno
import importlib.metadata
import json
import re
import warnings
from pathlib import Path

import numpy as np
import pytest
import torch

import dreamer.rssm
import envs
from dreamer import evaluate, provenance, train
from test_compile import needs_compiler

# The smallest run that exercises every part of the pipeline. ψ reads 32² frames (a quarter of the
# convolutions at 64², which dominate evaluation episodes); tests/test_encoder.py checks ψ at 64².
TINY = ("steps=160 prefill=64 batch=2 length=8 train_ratio=16 action_repeat=4 eval_every=100000 "
        "eval_episodes=1 checkpoint_every=80 log_every=40 threads=1 progress=false precision=float32 "
        "model.units=16 model.deter=8 model.stoch=4 model.horizon=3 model.reward_bins=11 model.cnn_depth=4 "
        "encoder.weights=random encoder.resolution=32").split()


def _run(tmp_path, *extra):
    return train.main([*TINY, f"logdir={tmp_path / 'run'}", *extra])


@pytest.mark.parametrize("agent, precision", [("equidreamer", "float32"), ("dreamer_plus", "float32"),
                                              ("dreamerv3", "float32"), ("equidreamer_swav", "float32"),
                                              ("equidreamer", "bfloat16"), ("dreamerv3", "bfloat16")])
def test_smoke_run_end_to_end(tmp_path, agent, precision, capsys):
    assert _run(tmp_path, "task=cartpole_swingup", f"agent={agent}", f"precision={precision}") == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env_steps"] == 160 and result["agent_steps"] == 40 and result["updates"] > 0
    assert result["eval/return"] == result["eval/return"]  # evaluated at the end (not NaN)
    run = tmp_path / "run"
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    assert any("loss/world_model" in r for r in rows) and any("eval/return" in r for r in rows)
    assert list((run / "tb").iterdir()) and (run / "checkpoint.pt").is_file()
    sitting = json.loads((run / "sittings.jsonl").read_text().splitlines()[-1])
    assert sitting["precision"] == precision and sitting["keep_freed_memory"] in (True, False)
    assert sitting["packages"]["torch"] == torch.__version__
    assert sitting["packages"]["mujoco"] == importlib.metadata.version("mujoco")
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    # master weights
    assert all(v.dtype == torch.float32 for v in ckpt["agent"].values() if v.is_floating_point())
    # the replay stores what the model trains on: the frozen encoder's embeddings, or the frames for the
    # agents that train their encoder (DreamerV3, SwAV)
    chunk = next((run / "replay").glob("*.npz"))
    with np.load(chunk) as f:
        key = "embed" if agent in ("equidreamer", "dreamer_plus") else "image"
        assert set(f.files) == {key, "action", "reward", "cont", "is_first"}
        assert f[key].dtype == (np.uint8 if key == "image" else np.float16)
    assert evaluate.main([f"logdir={run}", "episodes=1"]) == 0
    assert len(json.loads(capsys.readouterr().out.strip().splitlines()[-1])["returns"]) == 1


@pytest.mark.parametrize("agent", ["equidreamer", "dreamerv3"])
def test_manipulation_task_trains_on_depth_and_gripper_pose(tmp_path, agent, capsys):
    """The height map is stored as uint8 (or its embedding), the gripper pose as a float32 vector;
    the manipulation family's own action repeat (1) applies."""
    assert _run(tmp_path, "task=block_pulling", f"agent={agent}", "steps=60", "prefill=24",
                "action_repeat=null", "checkpoint_every=30", "log_every=20") == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env_steps"] == result["agent_steps"] == 60 and result["updates"] > 0
    with np.load(next((tmp_path / "run" / "replay").glob("*.npz"))) as f:
        key = "image" if agent == "dreamerv3" else "embed"
        assert set(f.files) == {key, "gripper", "action", "reward", "cont", "is_first"}
        assert f["gripper"].dtype == np.float32 and f["gripper"].shape[1:] == (6,)
        if agent == "dreamerv3":
            assert (f["image"].dtype == np.uint8 and f["image"].shape[1:] == (1, 64, 64)
                    and f["image"].max() > 0)
    # motion=true describes MuJoCo joints: refused in one line before anything is built
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "motion=true"]) == 2
    assert "motion=true describes the joints of a DMC task (acrobot_swingup" in capsys.readouterr().err
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "probe=true"]) == 2
    assert "probe=true describes the joints of a DMC task (acrobot_swingup" in capsys.readouterr().err


def test_prefill_episodes_acted_by_the_scripted_expert(tmp_path):
    """prefill_expert=1: every prefill episode is acted by the task's scripted expert, seeded as the
    episode, so the replay holds exactly the actions that expert gives on an env reset with that seed."""
    import envs

    assert _run(tmp_path, "task=block_pulling", "steps=24", "prefill=24", "action_repeat=null",
                "prefill_expert=1.0", "checkpoint_every=30", "log_every=20") == 0
    with np.load(next((tmp_path / "run" / "replay").glob("*.npz"))) as f:
        stored, first = f["action"][:11], f["is_first"][:11]
    assert first[0] and not first[1:].any() and not stored[0].any()  # row t holds a_{t−1}
    env = envs.make("block_pulling")
    env.reset(seed=0)  # episode 0 of seed 0
    expert, expected = envs.expert("block_pulling", env, 0), []
    for _ in range(10):
        expected.append(np.asarray(expert(), np.float32))
        env.step(expected[-1])
    env.close()
    assert np.abs(np.stack(expected)).max() > 0.1  # the expert moves: not the zero action
    np.testing.assert_array_equal(stored[1:], np.stack(expected))


def test_exact_symmetry_frames_from_the_command_line(tmp_path, capsys):
    """exact_symmetry=true trains on the task's exactly symmetric frames (the env option), and a
    checkpoint made with the benchmark's look does not resume with the other."""
    import envs
    from dreamer.session import Session

    cfg = train.parse([*TINY, "task=cartpole_swingup", "exact_symmetry=true"])
    session = Session(cfg, torch.device("cpu"))
    reference = envs.make("cartpole_swingup", action_repeat=4, exact_symmetry=True)
    try:
        got, want = session.env.reset(seed=3)[0]["image"], reference.reset(seed=3)[0]["image"]
        assert session.env.unwrapped.exact_symmetry and np.array_equal(got, want)
        plain = envs.make("cartpole_swingup", action_repeat=4).reset(seed=3)[0]["image"]
        assert not np.array_equal(got, plain)
    finally:
        session.close()
        reference.close()
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80") == 0
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160", "exact_symmetry=true") == 2
    assert "other settings (exact_symmetry)" in capsys.readouterr().err


def test_eval_videos_and_report(tmp_path, capsys):
    import csv

    from PIL import Image

    from dreamer import report

    # γ = 0.9 keeps the value check's cut (29 steps) inside a 250-step episode
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80", "eval_video=true", "eval_every=40",
                "model.gamma=0.9") == 0
    videos = sorted((tmp_path / "run" / "videos").glob("*.gif"))
    assert [v.name for v in videos] == ["eval_0000040.gif", "eval_0000080.gif"]
    def duration_ms(path):  # GIF merges identical consecutive frames, so count time, not frames
        with Image.open(path) as gif:
            assert gif.size == (256, 256)  # 64×64 observations enlarged 4×
            total = 0
            for i in range(gif.n_frames):
                gif.seek(i)
                total += gif.info["duration"]
            return total

    # a DMC episode is 1000 env steps = 250 agent steps at repeat 4 (25 frames/s), plus the last frame
    assert duration_ms(videos[-1]) == 251 * 40
    out = tmp_path / "eval.gif"
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=1", f"video={out}"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["video"] == str(out)
    assert duration_ms(out) == 251 * 40

    # the critic and reward head against the episode (values=true): 250 agent steps, the last 29 cut
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=1", "values=true"]) == 0
    checked = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert checked["value"]["gamma"] == 0.9 and checked["value"]["min_steps_after"] == 29
    assert checked["value"]["steps"] == 250 - 29 and checked["reward"]["steps"] == 249
    assert checked["value"]["actual_mean"] > 0  # cartpole's swing-up reward is positive everywhere
    # the same steps with sampled latents: the observed returns are the same, the predictions not
    sampled = checked["sampled"]
    assert sampled["value"]["steps"] == checked["value"]["steps"]
    assert sampled["value"]["actual_mean"] == checked["value"]["actual_mean"]
    assert sampled["value"]["predicted_mean"] != checked["value"]["predicted_mean"]
    # imagination of H = 3 steps out of every state with 3 steps left: the predicted reward sums against
    # the received ones (r_{t+1} + r_{t+2} + r_{t+3}, positive on cartpole)
    imagined = checked["imagination"]
    assert imagined["horizon"] == 3 and imagined["steps"] == 250 - 3 + 1
    assert imagined["actual_mean"] == pytest.approx(3 * checked["reward"]["actual_mean"], rel=0.05)
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "values=maybe"]) == 2
    assert "values must be true or false" in capsys.readouterr().err

    # how the joints moved (motion=true): the env's own account of the episode's physics states
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=2", "motion=true"]) == 0
    moved = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["motion"]
    assert len(moved) == 2 and all(set(m) == {"slider", "hinge_1"} for m in moved)
    for m in moved:
        assert 0 <= m["slider"]["at_limit"] <= 1 and m["slider"]["min"] <= m["slider"]["max"]
        assert m["hinge_1"]["turns_total"] >= abs(m["hinge_1"]["turns"])

    # what the world model's state knows of the physics (probe=true): fitted on episode 0, scored on 1,
    # each without its first state (the reset's scene is not recorded)
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=2", "probe=true"]) == 0
    probed = json.loads(capsys.readouterr().out.strip().splitlines()[-1])["probe"]
    assert set(probed) == {"posterior", "embedding"}  # EquiDreamer's posterior and its frozen encoder's e_t
    for features in probed.values():
        assert features["fit_steps"] == features["test_steps"] == 250 - 1
        assert set(features["r2"]) == set(features["rmse"]) == {
            "slider position", "slider velocity", "hinge_1 cos", "hinge_1 sin", "hinge_1 velocity"}
        assert all(v <= 1 for v in features["r2"].values()) and all(v >= 0 for v in features["rmse"].values())
    assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=1", "probe=true"]) == 2
    assert "probe=true fits on some episodes and scores on others: episodes must be 2" in \
        capsys.readouterr().err

    # the sampling policy (explore=true) is another policy than the mode, and seeded: a rerun repeats it
    def returns(*extra):
        assert evaluate.main([f"logdir={tmp_path / 'run'}", "episodes=1", *extra]) == 0
        out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
        return out["policy"], out["returns"]

    mode, sampled = returns(), returns("explore=true")
    assert mode[0] == "mode" and sampled[0] == "sampled" and sampled[1] != mode[1]
    assert returns("explore=true") == sampled and returns("explore=true", "seed=1") != sampled

    # the learning curve as committed files: CSVs from metrics.jsonl, a summary, a plot
    assert report.main([f"logdir={tmp_path / 'run'}", f"out={tmp_path / 'curve'}"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    logged = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    with open(tmp_path / "curve" / "eval.csv") as f:
        rows = list(csv.DictReader(f))
    evals = [r for r in logged if "eval/return" in r]
    assert [(int(r["env_steps"]), float(r["eval_return"])) for r in rows] == \
        [(r["env_steps"], float(f"{r['eval/return']:.6g}")) for r in evals]  # six significant digits
    with open(tmp_path / "curve" / "updates.csv") as f:
        update_rows = list(csv.DictReader(f))
    logged_updates = [r for r in logged if "updates" in r]
    assert len(update_rows) == len(logged_updates) > 0
    assert [float(r["entropy"]) for r in update_rows] == \
        [float(f"{r['entropy']:.6g}") for r in logged_updates]
    assert {"loss_world_model", "kl_dyn", "kl_rep", "return_scale", "updates"} <= set(update_rows[0])
    assert summary["env_steps_reached"] == 80 and summary["train_ratio"] == 16
    assert summary["eval_return"] == {str(r["env_steps"]): round(r["eval/return"], 1) for r in evals}
    assert list(summary["training_s_per_10k_env_steps"]) == ["40-80"]
    assert summary["training_s_per_10k_env_steps"]["40-80"] > 0
    assert json.loads((tmp_path / "curve" / "summary.json").read_text())["task"] == "cartpole_swingup"
    assert json.loads((tmp_path / "curve" / "config.json").read_text()) == \
        json.loads((tmp_path / "run" / "config.json").read_text())  # the report alone can be tabulated
    assert [s["env_steps"] for s in summary["sittings"]] == [0]
    assert ((tmp_path / "curve" / "curve.png").is_file()
            == (summary["plot"] == str(tmp_path / "curve" / "curve.png")))
    assert report.main([f"logdir={tmp_path / 'nothing'}", "out=x"]) == 2
    assert "not a run directory" in capsys.readouterr().err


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
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["counters"]["updates"] > 0
    assert calls["frames"] == ckpt["replay_total"]  # one encoder call per stored step, none for updates


def test_updates_replay_windows_of_the_burn_in_and_the_trained_length(tmp_path, monkeypatch):
    """With model.burn_in K every update replays K + length steps and trains on the last ``length``
    (the train ratio counts those)."""
    from dreamer import Agent

    shapes = []
    original = Agent.train_step
    monkeypatch.setattr(Agent, "train_step", lambda self, batch: shapes.append(batch["reward"].shape)
                        or original(self, batch))
    assert _run(tmp_path, "task=cartpole_swingup", "eval_episodes=0", "model.burn_in=3") == 0
    assert shapes and set(shapes) == {(2, 3 + 8)}
    updates = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["counters"]["updates"]
    assert updates == len(shapes)
    assert _run(tmp_path / "plain", "task=cartpole_swingup", "eval_episodes=0") == 0
    assert set(shapes[updates:]) == {(2, 8)}
    assert len(shapes) == 2 * updates  # the same updates as without the burn-in


def test_resume_continues_counters_and_replay(tmp_path, capsys):
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80") == 0
    first = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert first["counters"]["env_steps"] == 80
    capsys.readouterr()
    metrics = tmp_path / "run" / "metrics.jsonl"
    with metrics.open("a") as f:  # what a run killed after its checkpoint had logged for steps it loses
        f.write(json.dumps({"env_steps": 120, "wall_s": 1.0, "train/return": -1.0}) + "\n")
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160") == 0
    captured = capsys.readouterr()
    assert "resuming" in captured.err and "at 80 env steps" in captured.err
    second = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert second["counters"]["env_steps"] == 160
    assert second["counters"]["updates"] > first["counters"]["updates"]
    assert second["replay_total"] > first["replay_total"]
    rows = [json.loads(line) for line in metrics.read_text().splitlines()]
    # the lost step is logged once, anew
    assert {"env_steps": 120, "wall_s": 1.0, "train/return": -1.0} not in rows
    assert [r["env_steps"] for r in rows] == sorted(r["env_steps"] for r in rows)
    # training time adds up across sittings: the second one's rows start where the first one stopped
    assert first["counters"]["wall_s"] < rows[-1]["wall_s"] <= second["counters"]["wall_s"]
    assert min(r["wall_s"] for r in rows if r["env_steps"] > 80) >= first["counters"]["wall_s"]
    # each sitting says when it started, from which step, with which code and where
    sittings = [json.loads(line) for line in (tmp_path / "run" / "sittings.jsonl").read_text().splitlines()]
    assert [s["env_steps"] for s in sittings] == [0, 80]
    for s in sittings:
        assert s["code"] == provenance.code_version() and s["torch"] == torch.__version__ and s["machine"]
        assert s["started"].endswith("+00:00") and s["device"] == "cpu"


@needs_compiler
def test_compile_true_takes_the_posterior_step_through_torch_compile_and_may_be_dropped_on_resume(tmp_path,
                                                                                                 monkeypatch):
    # compiled for real (its floats are tests/test_compile.py's), with a log step's gradient diagnostics,
    # which keep the graph for a backward per loss term; a spy around it shows what takes it
    calls, real = [], dreamer.rssm.compiled

    def spy(fn, name):
        step = real(fn, name)
        return lambda *args: calls.append(name) or step(*args)

    monkeypatch.setattr(dreamer.rssm, "compiled", spy)
    with warnings.catch_warnings():
        warnings.filterwarnings("error", message="torch.compile of")  # it compiled, as one graph
        assert _run(tmp_path, "task=cartpole_swingup", "steps=80", "compile=true") == 0
    assert set(calls) == {"RSSM.posterior_step"}
    calls.clear()
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160") == 0  # a process setting, not the run's
    assert calls == []
    sittings = [json.loads(line) for line in (tmp_path / "run" / "sittings.jsonl").read_text().splitlines()]
    assert [s["env_steps"] for s in sittings] == [0, 80]


def test_code_version_names_this_checkout():
    import subprocess

    try:
        head = subprocess.run(["git", "-C", str(Path(provenance.__file__).parent), "rev-parse", "--short=12",
                               "HEAD"], capture_output=True, text=True, timeout=10)
    except OSError:  # no git on this machine: nothing to name
        assert provenance.code_version() is None
        return
    version = provenance.code_version()
    if head.returncode != 0:  # not a checkout (an installed copy)
        assert version is None
    else:
        assert re.fullmatch(r"[0-9a-f]{12}(\+modified)?", version) and version.startswith(head.stdout.strip())


def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    for args, message in [
        (["task=nope"], "valid tasks:"),
        (["stepz=3"], "unknown key 'stepz'; valid keys: task, agent"),
        (["model.units=8", "stepz=3"], "unknown key 'stepz'; valid keys: task, agent"),
        (["model.unitz=3"], "unknown key 'unitz'; valid keys of model: units"),
        (["agent=dreamer"], "valid: equidreamer, dreamer_plus, dreamerv3"),
        (["steps=many"], "steps must be int, got 'many'"),
        (["encoder.weights=nope"], "valid: auto, imagenet, in_domain, random"),
        (["cartpole"], "key=value"),
        (["precision=fp8"], "precision must be one of auto, float32, bfloat16"),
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


def test_value_calibration_against_known_returns():
    """G_t by hand for constant rewards; a critic that predicts G exactly scores zero error, the cut
    drops the steps whose return the time limit truncates, and r̂(s_t) is paired with r_t."""
    gamma, L = 0.5, 12
    rewards = np.ones(L)
    G = evaluate.returns_to_go(rewards, gamma)
    np.testing.assert_allclose(G, (1 - gamma ** (L - np.arange(L))) / (1 - gamma), rtol=1e-15)
    cut = 5  # ceil(log 0.05 / log 0.5): γ^5 = 0.03 ≤ 5 %
    reward_trace = np.arange(L, dtype=float)  # r_{t+1} = t
    r_hat = np.concatenate([[7.0], reward_trace[:-1]])  # a perfect reward head: r̂(s_t) = r_t = t − 1
    out = evaluate.calibration([G, G], [r_hat, r_hat], [rewards, rewards], gamma)["value"]
    assert out["min_steps_after"] == cut and out["steps"] == 2 * (L - cut)
    assert out["mean_abs_error"] == 0.0 and out["actual_mean"] == pytest.approx(G[:L - cut].mean())
    shifted = evaluate.calibration([G + 1.0], [r_hat], [rewards], gamma)["value"]
    assert shifted["mean_abs_error"] == pytest.approx(1.0) and shifted["correlation"] == pytest.approx(1.0)
    rewards_out = evaluate.calibration([G], [r_hat], [reward_trace], gamma)["reward"]
    assert rewards_out["steps"] == L - 1 and rewards_out["mean_abs_error"] == 0.0


def test_ridge_probe_on_known_relations(monkeypatch):
    """An exact linear relation scores R² = 1 and no error; a target that the features do not
    predict scores R² ≈ 0 with its own spread as the error, however far from 0 its mean, even at
    the largest λ: the intercept is fitted, not shrunk with the weights."""
    from dreamer import probe

    rng = np.random.default_rng(0)
    x = rng.normal(size=(600, 20))
    y = x @ rng.normal(size=20)
    r2, rmse = probe.ridge_r2(x[:400], y[:400, None], x[400:], y[400:, None])
    assert r2[0] == pytest.approx(1.0, abs=1e-5) and rmse[0] < 1e-2 * y.std()
    monkeypatch.setattr(probe, "PENALTIES", (1e4,))
    noise = rng.normal(size=600)
    r2, rmse = probe.ridge_r2(x[:400], 100.0 + noise[:400, None], x[400:], 100.0 + noise[400:, None])
    assert -0.05 < r2[0] < 0.01 and rmse[0] == pytest.approx(noise[400:].std(), rel=0.05)


def test_latent_probe_pairs_each_state_with_its_own_observation():
    """s_t is the posterior after observation t, whose scene is the info of step t − 1: states that
    hold exactly their observation's (i.i.d. random) scene variables are probed to R² = 1, which a
    pairing one step off would bring to ≈ 0; fitted on episode 0 and 2, scored on 1."""
    import envs
    from dreamer.rssm import State

    env = envs.make("cartpole_swingup").unwrapped
    rng = np.random.default_rng(0)
    steps, feats, scenes = 300, [], []
    for _ in range(3):
        observed = [{"physics_state": rng.normal(size=4)} for _ in range(steps + 1)]  # observation 0…T
        variables = env.scene_variables(observed)
        exact = torch.tensor(np.stack(list(variables.values()), -1))
        feats.append([State(exact[t:t + 1], torch.zeros(1, 2), torch.zeros(1, 2), torch.ones(1, 2))
                      for t in range(steps)])
        scenes.append(observed[1:])  # step t's info: the scene of observation t + 1
    out = evaluate.latent_probe(env, feats, scenes)
    env.close()
    assert set(out) == {"posterior"}  # no embeddings given
    out = out["posterior"]
    assert set(out["r2"]) == {"slider position", "slider velocity", "hinge_1 cos", "hinge_1 sin",
                              "hinge_1 velocity"}
    assert out["fit_steps"] == 2 * (steps - 1) and out["test_steps"] == steps - 1
    assert min(out["r2"].values()) > 1 - 1e-6


def test_one_environment_per_run(tmp_path, monkeypatch):
    """Symmetry, observation layout, in-domain pretraining, training and evaluation all use the one
    environment the run builds."""
    import envs
    from dreamer import session

    built = []
    original = envs.make

    def counting(*args, **kwargs):
        built.append(args)
        return original(*args, **kwargs)

    monkeypatch.setattr(envs, "make", counting)
    assert session.envs is envs
    cache = tmp_path / "cache"
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80", "eval_every=40", "encoder.weights=in_domain",
                f"encoder.cache_dir={cache}", "encoder.pretrain_frames=8", "encoder.pretrain_steps=1",
                "encoder.pretrain_batch=2") == 0
    assert len(list(cache.glob("*.pt"))) == 1  # the encoder was pretrained in this run
    assert len(built) == 1, built


def test_an_evaluation_due_mid_episode_ends_that_training_episode(tmp_path):
    """Evaluation shares the run's environment: the training episode cut at step 40 is stored as
    truncated (continue 1, its last observation kept) and the next one starts fresh."""
    assert _run(tmp_path, "task=cartpole_swingup", "steps=80", "eval_every=40") == 0
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    with np.load(next((tmp_path / "run" / "replay").glob("*.npz"))) as f:
        is_first, cont = f["is_first"], f["cont"]
    # agent steps of 4 env steps: observations 0…10 of the first episode, then the second's from index 11
    assert list(np.flatnonzero(is_first)) == [0, 11] and cont.min() == 1.0
    assert ckpt["counters"]["episodes"] == 2  # both cut by an evaluation (at 40 and at the end)
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows if "eval/return" in r] == [40, 80]
    assert not any("train/return" in r for r in rows)  # a cut episode is not a training return


def test_each_training_episode_logs_its_joints_motion(tmp_path):
    """A DMC training episode's row carries each limited joint's share of steps at a limit and each
    hinge's total turns: those of the episode replayed from its stored actions; the report's train.csv
    has them as columns."""
    import csv

    from dreamer import report
    from dreamer.replay import chunk_files

    assert _run(tmp_path, "task=cartpole_swingup", "steps=1000", "prefill=1000", "eval_episodes=0") == 0
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    (episode,) = [r for r in rows if "train/return" in r]
    stored = [np.load(chunk) for chunk in chunk_files(tmp_path / "run" / "replay")]
    actions, is_first = (np.concatenate([f[key] for f in stored]) for key in ("action", "is_first"))
    assert list(np.flatnonzero(is_first)) == [0] and len(actions) == 251  # a_0 is the reset's zero
    env = envs.make("cartpole_swingup", action_repeat=4)
    env.reset(seed=0)
    scenes = [env.step(a)[4]["physics_state"] for a in actions[1:]]
    moved = env.motion(scenes)
    env.close()
    assert episode["train/at_limit/slider"] == moved["slider"]["at_limit"]
    assert episode["train/turns/hinge_1"] == moved["hinge_1"]["turns_total"] > 0
    report.write(tmp_path / "run", tmp_path / "report")
    with open(tmp_path / "report" / "train.csv") as f:
        (row,) = list(csv.DictReader(f))
    assert float(row["train_turns_hinge_1"]) == pytest.approx(moved["hinge_1"]["turns_total"], rel=1e-5)
    assert set(row) == {"env_steps", "wall_s", "train_return", "train_at_limit_slider", "train_turns_hinge_1"}


def test_checkpoints_of_the_previous_format_load_and_newer_ones_are_refused(tmp_path, capsys):
    from dreamer import checkpoint

    assert _run(tmp_path, "task=cartpole_swingup", "steps=80") == 0
    path = tmp_path / "run" / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    assert state["format"] == checkpoint.FORMAT
    del state["format"]  # as written before the field existed: format 1, with its RSSM weight names
    old_names = {new: old for old, new in checkpoint.RENAMED.items()}
    state["agent"] = {next((k.replace(n, o) for n, o in old_names.items() if n in k), k): v
                      for k, v in state["agent"].items()}
    keys = list(state["agent"])
    assert any(".rssm.img_in_" in k for k in keys) and any(".rssm.post_" in k for k in keys)
    torch.save(state, path)
    assert _run(tmp_path, "task=cartpole_swingup", "steps=120") == 0
    assert "resuming" in capsys.readouterr().err
    state = torch.load(path, weights_only=True)
    torch.save({**state, "format": checkpoint.FORMAT + 1}, path)
    assert _run(tmp_path, "task=cartpole_swingup", "steps=160") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"has format {checkpoint.FORMAT + 1}, newer than this code reads" in err[0]


def test_checkpoints_from_before_field_multiple_load_with_the_plain_rounding(tmp_path, capsys):
    """A format-2 checkpoint has no ``model.field_multiple``: its weights have the plainly rounded
    field counts (D_1: 128/√2 → 91 fields, where the default multiple of 16 gives 96), so it loads
    with field_multiple=1, resumes under that setting and names the setting that differs otherwise."""
    from dreamer import checkpoint

    sizes = ("task=cartpole_swingup", "model.units=128")
    assert _run(tmp_path, *sizes, "model.field_multiple=1", "steps=80") == 0
    path = tmp_path / "run" / "checkpoint.pt"
    state = torch.load(path, weights_only=True)
    assert state["config"]["model"]["field_multiple"] == 1
    del state["config"]["model"]["field_multiple"]
    torch.save({**state, "format": 2}, path)
    assert checkpoint.load(path)["config"].model.field_multiple == 1
    capsys.readouterr()
    assert _run(tmp_path, *sizes, "steps=120") == 2  # the default multiple would build other shapes
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was made with other settings (model)" in err[0]
    assert _run(tmp_path, *sizes, "model.field_multiple=1", "steps=120") == 0
    assert "resuming" in capsys.readouterr().err


def test_an_exported_agent_evaluates_as_its_run(tmp_path, capsys, monkeypatch):
    """``dreamer.export`` keeps the agent and drops what only a resume needs; the export evaluates to
    the run's returns, and the report says whether the encoder built for it is the run's."""
    from dreamer import export

    run, out = tmp_path / "run", tmp_path / "export"
    assert export.main([f"logdir={run}", f"out={out}"]) == 2 and not out.exists()  # nothing to export yet
    assert _run(tmp_path, "task=cartpole_swingup") == 0
    assert export.main([f"logdir={run}", f"out={out}"]) == 0
    weights = torch.load(out / "weights.pt", weights_only=True)
    assert set(weights) == {"format", "config", "counters", "agent", "encoder_sha"}
    assert (out / "weights.pt").stat().st_size < (run / "checkpoint.pt").stat().st_size / 2
    capsys.readouterr()
    reports = []
    for where in (run, out):
        assert evaluate.main([f"logdir={where}", "episodes=2", "seed=3"]) == 0
        reports.append(json.loads(capsys.readouterr().out.strip().splitlines()[-1]))
    assert reports[0] == reports[1] and reports[1]["encoder"]["matches_run"]
    torch.save({**weights, "encoder_sha": "0" * 12}, out / "weights.pt")  # as if built elsewhere
    assert evaluate.main([f"logdir={out}", "episodes=1"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out.strip().splitlines()[-1])["encoder"]["matches_run"] is False
    assert "is not the run's" in captured.err
    threads = []  # the run's own setting (threads=1), unless evaluate is told otherwise
    monkeypatch.setattr(evaluate, "configure", lambda n: threads.append(n))
    for extra in ([], ["threads=3"]):
        assert evaluate.main([f"logdir={out}", "episodes=1", *extra]) == 0
    assert threads == [1, 3]

    def full_disk(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    assert export.main([f"logdir={run}", f"out={tmp_path / 'new' / 'deeper'}"]) == 2
    assert "no space" in capsys.readouterr().err.lower() and not (tmp_path / "new").exists()

    def busy(self):
        raise OSError(errno.ENOTEMPTY, "Directory not empty")

    monkeypatch.setattr(Path, "rmdir", busy)  # a folder it cannot remove: the write's error is still the line
    assert export.main([f"logdir={run}", f"out={tmp_path / 'other'}"]) == 2
    assert "no space" in capsys.readouterr().err.lower()
