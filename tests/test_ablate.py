"""``python -m dreamer.ablate``: arms × seeds as ordinary training runs, resumable, and their table."""
import dataclasses
import json

import pytest

from dreamer import ModelConfig, ablate, report
from dreamer.config import RECIPES

from test_train import TINY


def test_two_arms_train_resume_and_tabulate(tmp_path, capsys):
    out = tmp_path / "ab"
    args = ["arms=defaults,paper_code", "seeds=0", f"out={out}", "parallel=2", "task=cartpole_swingup",
            *[a for a in TINY if not a.startswith("threads=")], "eval_every=80"]
    assert ablate.main(args) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["failed"] == [] and set(result["runs"]) == {"defaults-s0", "paper_code-s0"}
    assert all(r["env_steps"] == 160 and r["eval_return"] is not None for r in result["runs"].values())
    config = json.loads((out / "runs" / "paper_code-s0" / "config.json").read_text())
    assert config["recipe"] == "paper_code" and config["model"]["actor_grad"] == "backprop"
    base = json.loads((out / "runs" / "defaults-s0" / "config.json").read_text())  # the paper's table 2
    table2 = dataclasses.asdict(ModelConfig())
    assert base["recipe"] == "paper_table2"
    assert all(base["model"][k] == table2[k] for k in RECIPES["dreamerv3_2024"])
    assert config["threads"] == 1 and config["encoder_source"].startswith("random")
    table = (out / "ablation.md").read_text()
    assert "| **paper_code** | mean of 1 |" in table and (out / "ablation.csv").is_file()
    assert f"ψ {config['encoder_sha']}" in table  # which encoder each run's arms shared
    # the same command again: every run is finished, none is started again
    assert ablate.main(args) == 0
    assert "2 of 2 runs already finished" in capsys.readouterr().err
    logs = (out / "runs" / "defaults-s0" / "sittings.jsonl").read_text().splitlines()
    assert len(logs) == 1 and json.loads(logs[-1])["env_steps"] == 0

    # reports= reports every run (as results/ commits them) and tabulates the reports: the same
    # figures, at the reports' six significant digits, and on a machine that has none of the runs
    reports = tmp_path / "reports"
    assert ablate.main([*args[:3], f"reports={reports}", "run=false"]) == 0
    assert json.loads((reports / "paper_code-s0" / "config.json").read_text()) == config
    capsys.readouterr()
    again = tmp_path / "again"
    assert ablate.main(["arms=defaults,paper_code,critic", "seeds=0", f"out={again}", f"reports={reports}",
                        "run=false"]) == 0
    rebuilt = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert rebuilt["runs"]["critic-s0"] is None and not (again / "runs").exists()
    for run, figures in result["runs"].items():
        for key, value in figures.items():  # None (no training episode ended in so short a run) stays None
            got = rebuilt["runs"][run][key]
            close = got is None if value is None else got == pytest.approx(value, rel=1e-5, abs=1e-5)
            assert close, (run, key, got, value)
    table = (again / "ablation.md").read_text()
    assert f"the reports in `{reports}`" in table
    assert "| critic | " in table and "| 0 | no report |" in table
    assert f"ψ {config['encoder_sha']}" in table
    # a run restarted elsewhere, shorter than its report, leaves the report as it is
    short = tmp_path / "short" / "runs" / "defaults-s0"
    short.mkdir(parents=True)
    (short / "config.json").write_text((out / "runs" / "defaults-s0" / "config.json").read_text())
    rows = (out / "runs" / "defaults-s0" / "metrics.jsonl").read_text().splitlines()
    (short / "metrics.jsonl").write_text("".join(r + "\n" for r in rows if json.loads(r)["env_steps"] <= 80))
    assert ablate.main(["arms=defaults", "seeds=0", f"out={tmp_path / 'short'}", f"reports={reports}",
                        "run=false"]) == 0
    assert f"kept {reports / 'defaults-s0'}: it reached 160 env steps, the run 80" in capsys.readouterr().err
    assert json.loads((reports / "defaults-s0" / "summary.json").read_text())["env_steps_reached"] == 160


def test_bad_arms_or_keys_exit_2_before_any_run(tmp_path, capsys):
    for bad, message in [(["arms=defaults,magic"], "unknown arm 'magic'; valid arms: defaults, critic"),
                         (["model.unitz=3"], "unknown key 'unitz'"),
                         (["seed=3"], "seed is set per run by the ablation"),
                         (["seeds=a"], "seeds are integers")]:
        assert ablate.main([f"out={tmp_path / 'ab'}", *bad]) == 2
        assert message in capsys.readouterr().err
    assert not (tmp_path / "ab").exists()


def test_every_arm_is_a_training_command_whose_overrides_take_effect():
    from dreamer import train

    for arm, overrides in ablate.ARMS.items():
        cfg = train.parse([f"recipe={ablate.BASE}", *overrides, "task=cartpole_swingup"])
        for override in overrides:
            key, _, value = override.partition("=")
            *sections, name = key.split(".")
            node = cfg
            for section in sections:
                node = getattr(node, section)
            got = getattr(node, name)
            expected = value == "true" if isinstance(got, bool) else type(got)(value)
            assert got == expected, (arm, override, got)


def test_dreamer_trains_at_the_arm_the_ab_chose():
    """The A/B's rule chose ``backprop`` (results/ablation-cartpole_swingup/ablation.md), the pair
    after it imagination from the last 16 steps (results/imag_last-cartpole_swingup) and the recipe-parts
    pair after those ``backprop_critic_fast`` (results/critic_only-cartpole_swingup): the settings of
    ``dreamer.train`` at its defaults are those of that arm, table 2 with its overrides, and the 16 steps."""
    from dreamer import train

    chosen = train.parse([f"recipe={ablate.BASE}", *ablate.ARMS["backprop_critic_fast"],
                          "model.imag_last=16", "task=cartpole_swingup"])
    default = train.parse(["task=cartpole_swingup"])
    assert default.model == chosen.model and default.encoder == chosen.encoder
    assert default.recipe != ablate.BASE


def test_a_runs_figures_on_hand_made_metrics(tmp_path):
    """The last-10k window and the after-prefill mean of the training returns, by hand: episodes end
    at 2k (prefill), 6k, 12k, 16k and 20k env steps with returns 5, 10, 20, 30 and 40."""
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"prefill": 5000}))
    rows = [{"env_steps": s, "train/return": r} for s, r in [(2000, 5), (6000, 10), (12000, 20),
                                                               (16000, 30), (20000, 40)]]
    rows.insert(3, {"env_steps": 15000, "eval/return": 7.0})
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    got = ablate.outcome(run)
    assert got["env_steps"] == 20000 and got["eval_return"] == 7.0 and got["eval_at"] == 15000
    assert got["train_return_last_10k"] == (20 + 30 + 40) / 3 and got["episodes_last_10k"] == 3
    assert got["train_return_mean"] == (10 + 20 + 30 + 40) / 4
    # the run's report gives the same returns per 10k env steps, each window (a, b] its own
    summary = report.summarise({"task": "cartpole_swingup", "agent": "equidreamer", "seed": 0,
                                "train_ratio": 64, "action_repeat": 2, "steps": 20000}, rows)
    assert summary["train_return_per_10k_env_steps"] == {"0-10000": (5 + 10) / 2, "10000-20000": 30.0}


def _runs(returns: dict, steps=None) -> dict:
    """Hand-made run figures: {arm: (seed 0's return, seed 1's)}; ``steps`` {(arm, seed): reached}
    for the runs that have not reached the planned 50k."""
    steps = steps or {}
    return {(arm, seed): {"env_steps": steps.get((arm, seed), 50_000), "train_return_last_10k": ret,
                          "config": {"steps": 50_000}}
            for arm, rets in returns.items() for seed, ret in enumerate(rets)}


def test_the_rule_that_ends_the_ab_by_hand():
    """Means: defaults 88, a 180 (seeds 175, 185), b 175 (a seed at 99: below the floor), c 172,
    d 169.5: a wins, c is within 10 of it, d (10.5 away) is not, b is out."""
    returns = {"defaults": (175, 1), "a": (175, 185), "b": (251, 99), "c": (170, 174), "d": (169, 170)}
    arms, seeds = list(returns), [0, 1]
    rule = ablate.decide(_runs(returns), arms, seeds)
    assert rule["decided"] and rule["default"] == "a" and rule["leader"] == "a"
    assert rule["indistinguishable"] == ["c"] and rule["below_floor"] == ["defaults", "b"]
    assert rule["means"]["d"] == 169.5 and rule["waiting"] == []
    # a seed short of its planned steps: the rule waits, and ranks the finished arms meanwhile
    rule = ablate.decide(_runs(returns, steps={("a", 1): 48_000}), arms, seeds)
    assert not rule["decided"] and rule["default"] is None and rule["waiting"] == ["a"]
    assert rule["leader"] == "c" and rule["indistinguishable"] == ["d"]
    assert ablate.decide({**_runs(returns), ("a", 1): None}, arms, seeds)["waiting"] == ["a"]
    # no eligible arm above the defaults' mean: the default stays, even where the defaults are ineligible
    rule = ablate.decide(_runs({"defaults": (175, 1), "e": (100, 60), "f": (80, 120)}),
                         ["defaults", "e", "f"], seeds)
    assert rule["decided"] and rule["default"] == "defaults" and rule["leader"] is None
    rule = ablate.decide(_runs({"defaults": (120, 130), "g": (110, 120)}), ["defaults", "g"], seeds)
    assert rule["default"] == rule["leader"] == "defaults" and rule["indistinguishable"] == ["g"]


def test_the_seed_spread_of_the_finished_arms_by_hand():
    """a: 100, 140 (variance 800); b: 200, 230 (450); c has a seed short of its steps and is left out.
    Pooled s = √((800 + 450) / 2) = 25 with df 2; t₀.₉₇₅(2) = 4.3027, so the least significant
    difference is 4.3027 · 25 · √(1/2 + 1/2) = 107.6."""
    runs = _runs({"a": (100, 140), "b": (200, 230), "c": (0, 300)}, steps={("c", 1): 48_000})
    line = ablate.seed_spread(runs, ["a", "b", "c"], [0, 1])[-1]
    assert "pooled standard deviation of 25.0 over 2 finished arm(s) (df 2" in line
    assert "only by more than 108," in line
    assert ablate.seed_spread(_runs({"a": (100, 140)}, steps={("a", 1): 48_000}), ["a"], [0, 1]) == []
