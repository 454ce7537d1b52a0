"""``python -m dreamer.report sweep=…``: the statistics of a sweep on runs whose returns are known."""
import csv
import dataclasses
import json

import numpy as np
import pytest

from dreamer import report, sweep_report
from dreamer.config import ModelConfig, TrainConfig, recipe
from dreamer.train import parse


def _run(root, task, agent, seed, evals, train, reached, **settings):
    """A run folder as dreamer.train leaves it: config, sittings and metrics rows."""
    name = f"{task}-{agent}-s{seed}"
    logdir = root / "runs" / name
    logdir.mkdir(parents=True)
    config = {**dataclasses.asdict(parse([f"task={task}", f"agent={agent}", f"seed={seed}"]).resolved()),
              "train_ratio": 64.0, "encoder_source": "random (seed 0)", **settings}
    (logdir / "config.json").write_text(json.dumps(config))
    sitting = {"started": "2026-12-16T10:00:00+00:00", "env_steps": 0, "code": "abc",
               "machine": "test machine", "precision": "float32"}
    (logdir / "sittings.jsonl").write_text(json.dumps(sitting) + "\n")
    rows = [{"env_steps": s, "wall_s": s / 100, "eval/return": v} for s, v in evals]
    rows += [{"env_steps": s, "wall_s": s / 100, "train/return": v} for s, v in train]
    rows.append({"env_steps": reached, "wall_s": reached / 100, "updates": 1.0, "loss/world_model": 1.0})
    rows.sort(key=lambda r: r["env_steps"])
    (logdir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return name


@pytest.fixture
def sweep(tmp_path):
    root = tmp_path / "sweep"
    steps = list(range(10_000, 100_001, 10_000))
    names = []
    for seed, offset in [(0, 0.0), (1, 100.0)]:
        evals = [(s, s / 100 + offset) for s in steps]
        train = [(95_000, 500.0 + offset), (45_000, 300.0 + offset)]
        names.append(_run(root, "cartpole_swingup", "equidreamer", seed, evals, train, 100_000))
        names.append(_run(root, "cartpole_swingup", "dreamerv3", seed, [(s, s / 200) for s in steps], [],
                          100_000))
    (root / "sweep.json").write_text(json.dumps({"settings": {}, "runs": {n: [] for n in names}}))
    return root


def test_rolling_mean_and_bootstrap_interval():
    assert np.allclose(sweep_report.rolling(np.array([1.0, 2, 3, 4]), 2), [1, 1.5, 2.5, 3.5])
    rng = np.random.default_rng(0)
    low, high = sweep_report.bootstrap_ci(np.array([1.0, 2.0, 3.0, 4.0]), rng)
    assert 1.0 <= low < 2.5 < high <= 4.0
    assert np.isnan(sweep_report.bootstrap_ci(np.array([1.0]), rng)[0])  # one seed: no interval


def test_sweep_report_curves_table_aggregates_and_provenance(sweep, tmp_path, capsys):
    out = tmp_path / "out"
    assert report.main([f"sweep={sweep}", f"out={out}"]) == 0
    with open(out / "curves.csv") as f:
        curves = list(csv.DictReader(f))
    hero = [r for r in curves if r["agent"] == "equidreamer"]
    # at 30k: per seed the mean of evaluations 100, 200, 300 (+100 for seed 1), then the mean over seeds
    at_30k = next(r for r in hero if r["env_steps"] == "30000")
    assert float(at_30k["mean"]) == pytest.approx(250.0) and at_30k["seeds"] == "2"
    assert float(at_30k["low"]) <= 250.0 <= float(at_30k["high"])
    table = (out / "table.md").read_text()
    # eval at 100k: 1000 and 1100; training episodes in (90k, 100k]: 500 and 600
    assert "| cartpole_swingup | 100k | **equidreamer** | 2 | 1050 ± 71 | 550 ± 71 |" in table
    assert "| cartpole_swingup | 50k | **equidreamer** | 2 | 550 ± 71 | 350 ± 71 |" in table
    assert "dreamerv3_2024 (reference) | 10 | – | 597 ± 155 |" in table  # the references beside ours
    assert "drqv2 (reference) | 10 | 626 ± 268 | – |" in table
    aggregates = (out / "aggregates.md").read_text()
    assert "P(equidreamer > dreamerv3) | 1.000" in aggregates  # every seed of ours scores higher
    with open(out / "aggregates.csv") as f:
        rows = {(r["agent"], r["metric"]): float(r["estimate"]) for r in csv.DictReader(f)}
    assert rows["dreamerv3", "IQM"] == pytest.approx(0.5)  # 500 / 1000 for both seeds
    assert rows["equidreamer", "mean"] == pytest.approx(1.05)
    summary = json.loads((out / "summary.json").read_text())
    run = next(r for r in summary["runs"] if r["agent"] == "equidreamer" and r["seed"] == 1)
    assert run["code"] == ["abc"] and run["machines"] == ["test machine"] and run["precision"] == ["float32"]
    assert run["changed_settings"] == {"train_ratio": 64.0} and run["encoder_source"] == "random (seed 0)"
    assert (out / "curves.png").is_file()


def _folder(root, runs):
    names = [_run(root, *run, **settings) for run, settings in runs]
    (root / "sweep.json").write_text(json.dumps({"settings": {}, "runs": {n: [] for n in names}}))
    return root


def test_folders_pool_their_runs_and_settings_that_differ_name_the_arms(tmp_path, capsys):
    steps = list(range(10_000, 100_001, 10_000))
    flat = [(s, 100.0) for s in steps]
    # fig. 4's part: EquiDreamer on two tasks (one seed only on reacher_hard, which stopped at 60k),
    # DreamerV3 on cartpole only; the exact-symmetry arm in a folder of its own
    fig4 = _folder(tmp_path / "fig4", [
        (("cartpole_swingup", "equidreamer", 0, [(s, 400.0) for s in steps], [], 100_000), {}),
        (("cartpole_swingup", "equidreamer", 1, [(s, 600.0) for s in steps], [], 100_000), {}),
        (("cartpole_swingup", "dreamerv3", 0, flat, [], 100_000), {}),
        (("reacher_hard", "equidreamer", 0, flat[:6], [], 60_000), {"steps": 60_000})])
    exact = _folder(tmp_path / "exact", [
        (("cartpole_swingup", "equidreamer", 0, [(s, 800.0) for s in steps], [], 100_000),
         {"exact_symmetry": True})])
    out = tmp_path / "out"
    assert report.main([f"sweep={fig4},{exact}", f"out={out}"]) == 0
    table = (out / "table.md").read_text()
    # a budget that only some runs reached is in the table, each cell with the seeds that reached it
    assert "| cartpole_swingup | 100k | **equidreamer** | 2 | 500 ± 141 | – |" in table
    assert "| cartpole_swingup | 100k | **equidreamer exact_symmetry=true** | 1 | 800 | – |" in table
    assert "| reacher_hard | 100k | **equidreamer** | 0 | – | – |" in table
    assert "| reacher_hard | 60k | **equidreamer** | 1 | 100 | – |" in table
    # rliable on the one task every agent ran, at the end of its shortest run
    aggregates = (out / "aggregates.md").read_text()
    assert "at 100k env steps on 1 task(s) (cartpole_swingup), 1 run(s) per task and agent" in aggregates
    assert "Left out, not run by every agent: reacher_hard." in aggregates
    assert "P(equidreamer > equidreamer exact_symmetry=true) | 0.000" in aggregates
    summary = json.loads((out / "summary.json").read_text())
    assert summary["sweeps"] == [str(fig4), str(exact)] and len(summary["runs"]) == 5
    arms = {(r["task"], r["agent"], r["seed"], r["arm"]) for r in summary["runs"]}
    assert ("cartpole_swingup", "equidreamer", 0, "equidreamer exact_symmetry=true") in arms
    assert ("reacher_hard", "equidreamer", 0, "equidreamer") in arms  # a shorter budget is no arm
    with open(out / "curves.csv") as f:
        assert {r["agent"] for r in csv.DictReader(f)} == {
            "equidreamer", "dreamerv3", "equidreamer exact_symmetry=true"}
    # the exact-symmetry comparison: EquiDreamer's runs of cartpole_swingup only
    chosen = tmp_path / "chosen"
    assert report.main([f"sweep={fig4},{exact}", "tasks=cartpole_swingup", "agents=equidreamer",
                        f"out={chosen}"]) == 0
    with open(chosen / "table.csv") as f:
        assert {r["agent"] for r in csv.DictReader(f) if "reference" not in r["agent"]} == {
            "equidreamer", "equidreamer exact_symmetry=true"}
    assert "Left out" not in (chosen / "aggregates.md").read_text()


def test_the_seed_spread_pools_the_agents_of_two_or_more_seeds(tmp_path, capsys):
    steps = list(range(10_000, 100_001, 10_000))
    flat = [(s, 100.0) for s in steps]
    runs = [(("cartpole_swingup", "equidreamer", seed, flat, [(95_000, r)], 100_000), {})
            for seed, r in enumerate([200.0, 240.0])]
    runs += [(("cartpole_swingup", "dreamerv3", 0, flat, [(95_000, 500.0)], 100_000), {})]  # 1 seed
    exact = [(("cartpole_swingup", "equidreamer", seed, flat, [(95_000, r)], 100_000),
              {"exact_symmetry": True}) for seed, r in enumerate([100.0, 130.0, 160.0])]
    sweeps = f"{_folder(tmp_path / 'sweep', runs)},{_folder(tmp_path / 'exact', exact)}"
    out = tmp_path / "out"
    assert report.main([f"sweep={sweeps}", f"out={out}"]) == 0
    table = (out / "table.md").read_text()
    # variances 800 (df 1) and 900 (df 2): pooled (800 + 1800) / 3, s = 29.44; t₀.₉₇₅(3) = 3.1824,
    # so 3.1824 · 29.44 · √(1/2 + 1/2) = 93.7
    assert "- cartpole_swingup, 100k: pooled seed std 29.4 over 2 agent(s) (df 3); two agents of 2 seeds " \
           "each differ at the 5 % level only by more than 94" in table
    assert "cartpole_swingup, 50k" not in table  # no training episode ended before 50k


def test_the_least_difference_is_for_agents_of_the_seeds_they_have():
    from scipy import stats

    from dreamer.sweep_report import least_significant_difference

    # two agents of 3 seeds, variances 100 and 400: pooled s = √250 over df 4, LSD t · s · √(2/3)
    pooled, df, lsd, n = least_significant_difference([[10.0, 20.0, 30.0], [0.0, 20.0, 40.0]])
    assert (df, n) == (4, 3) and pooled == pytest.approx(250 ** 0.5)
    assert lsd == pytest.approx(stats.t.ppf(0.975, 4) * 250 ** 0.5 * (2 / 3) ** 0.5)
    assert least_significant_difference([[1.0], [2.0]]) is None


def test_a_run_is_at_the_recipe_its_model_settings_match_whatever_recipe_it_named(tmp_path, capsys):
    """A run that set today's default recipe's values one by one on an older recipe ran the default;
    a run of another recipe is named by it, with only what it changed beyond it; a setting added
    after a run (absent from its config) ran at its field default, not at today's recipe's value."""
    curve = [(s, 100.0) for s in range(10_000, 100_001, 10_000)]
    by_hand = dataclasses.asdict(recipe(TrainConfig.recipe))
    table2 = dict(dataclasses.asdict(recipe("paper_table2")), horizon=10)
    before_imag_last = {k: v for k, v in by_hand.items() if k != "imag_last"}
    assert by_hand["imag_last"] != ModelConfig.imag_last  # the recipe changed the setting's default
    root = _folder(tmp_path / "sweep", [
        (("cartpole_swingup", "equidreamer", 0, curve, [], 100_000), {"recipe": "table2_backprop",
                                                                     "model": by_hand}),
        (("cartpole_swingup", "equidreamer", 1, curve, [], 100_000), {}),
        (("cartpole_swingup", "equidreamer", 2, curve, [], 100_000), {"recipe": "paper_table2",
                                                                     "model": table2}),
        (("cartpole_swingup", "equidreamer", 3, curve, [], 100_000), {"recipe": "renamed_since",
                                                                     "model": table2}),
        (("cartpole_swingup", "equidreamer", 4, curve, [], 100_000), {"model": before_imag_last})])
    out = tmp_path / "out"
    assert report.main([f"sweep={root}", f"out={out}"]) == 0
    runs = {r["seed"]: r for r in json.loads((out / "summary.json").read_text())["runs"]}
    assert runs[0]["changed_settings"] == runs[1]["changed_settings"] == {"train_ratio": 64.0}
    assert runs[2]["changed_settings"] == {"recipe": "paper_table2", "train_ratio": 64.0, "model.horizon": 10}
    assert runs[3]["changed_settings"]["recipe"] == "renamed_since"  # unknown here: against the default
    assert runs[3]["changed_settings"]["model.horizon"] == 10
    assert "model.critic_lr" in runs[3]["changed_settings"]
    assert [runs[s]["arm"] for s in range(3)] == ["equidreamer"] * 2 + ["equidreamer model.horizon=10 "
                                                                       "recipe=paper_table2"]
    assert runs[4]["changed_settings"] == {"train_ratio": 64.0, "model.imag_last": ModelConfig.imag_last}
    assert runs[4]["arm"] == f"equidreamer model.imag_last={ModelConfig.imag_last}"


def test_the_runs_reports_pool_as_their_runs_do_and_a_run_named_twice_counts_once(sweep, tmp_path, capsys):
    """Where the runs are gone and only their reports were committed (``results/``), a folder of
    reports gives the sweep's own curves and table; named beside the runs, each run counts once."""
    reports = tmp_path / "reports"
    for logdir in sorted((sweep / "runs").iterdir()):
        assert report.main([f"logdir={logdir}", f"out={reports / logdir.name}"]) == 0
    outputs = {}
    for name, folders in [("runs", f"{sweep}"), ("reports", f"{reports}"), ("both", f"{sweep},{reports}")]:
        out = tmp_path / name
        assert report.main([f"sweep={folders}", f"out={out}"]) == 0
        outputs[name] = {f: (out / f).read_text() for f in ("curves.csv", "table.md", "aggregates.md")}
        assert len(json.loads((out / "summary.json").read_text())["runs"]) == 4
    assert outputs["reports"] == outputs["runs"] == outputs["both"]
    table = outputs["reports"]["table.md"]
    assert "| cartpole_swingup | 100k | **equidreamer** | 2 | 1050 ± 71 | 550 ± 71 |" in table


def test_a_run_extended_after_its_report_counts_once_as_far_as_it_got(tmp_path, capsys):
    """A run whose budget was raised and that trained on after its report was committed is the same
    run: named beside its report, it counts once, with its new steps."""
    root = tmp_path / "sweep"
    name = _run(root, "cartpole_swingup", "equidreamer", 0, [(10_000, 5.0)], [], 10_000, steps=10_000)
    (root / "sweep.json").write_text(json.dumps({"settings": {}, "runs": {name: []}}))
    logdir = root / "runs" / name
    assert report.main([f"logdir={logdir}", f"out={tmp_path / 'reports' / name}"]) == 0
    config = json.loads((logdir / "config.json").read_text())
    (logdir / "config.json").write_text(json.dumps({**config, "steps": 20_000}))
    with (logdir / "metrics.jsonl").open("a") as f:
        f.write(json.dumps({"env_steps": 20_000, "wall_s": 200.0, "eval/return": 9.0}) + "\n")
    out = tmp_path / "pooled"
    assert report.main([f"sweep={root},{tmp_path / 'reports'}", f"out={out}"]) == 0
    runs = json.loads((out / "summary.json").read_text())["runs"]
    assert [r["env_steps_reached"] for r in runs] == [20_000]
