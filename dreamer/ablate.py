"""Learning A/B runs:

    python -m dreamer.ablate arms=defaults,critic seeds=0,1 out=results/ablation [train key=value …]

Each arm is a set of ``dreamer.train`` overrides (:data:`ARMS`) of the paper's table 2
(``recipe=paper_table2``, where the A/B started, whatever the default recipe is); every (arm, seed)
is one ordinary training run in ``<out>/runs/<arm>-s<seed>``, so rerunning the same command resumes
interrupted runs (a finished one resumes at its end and stops at once). Every other ``key=value``
goes to every run unchanged (the task, ``steps``, ``train_ratio`` …) and is checked before any run starts.
``parallel`` runs that many at once, splitting the CPU threads between them. ``run=false`` only
tabulates what the runs have. ``reports=<folder>`` (what ``results/`` commits) reports every run into
``<folder>/<arm>-s<seed>`` (``python -m dreamer.report``; a report that reached further than the
run is kept) and builds the table from the reports, so runs whose directories are gone — on
another machine, in an earlier session — still count.

Writes ``<out>/ablation.md`` and ``ablation.csv``: per arm and seed the env steps reached, the
evaluation return (policy mode) at the last evaluation, the mean training-episode return over
the last 10k env steps (what DreamerV3 reports) and over every episode after the prefill (the area
under the learning curve: how fast an arm learns, less at the mercy of where one run stood at the
end), with the means over seeds; what the rule that ends the A/B (:func:`decide`) makes of them;
and ``ablation.png``, the curves. Each table names the commit, the dates and the machines of its runs.
"""
from __future__ import annotations

import csv
import datetime
import sys
from pathlib import Path

import cli
from cli import UserError

from . import report
from .config import AblateConfig
from .launch import listed, run_all, train_args
from .provenance import code_version, machine
from .runs import TRAIN_WINDOW, read_run, train_return

# The arms of the learning A/B, as changes to the paper's table 2 ("defaults": the defaults it began from).
ARMS: dict[str, list[str]] = {
    "defaults": [],
    # DreamerV3's critic: online targets, slowreg towards a 0.02-rate EMA copy, and the 2024 repval
    "critic": ["model.critic_target=online", "model.slowreg=1.0", "model.repval=0.3",
               "model.slow_critic=0.98"],
    "backprop": ["model.actor_grad=backprop"],  # the 2023 DreamerV3's and the paper code's actor gradient
    # a faster critic: in the A/B runs its values sat near 4 on states whose return-to-go was 0.5 as on
    # those where it was 27; at ratio 64 it makes 1/8 of DreamerV3's updates (ratio 512), so 8 × 3e-5
    "critic_lr": ["model.critic_lr=2.4e-4"],
    # both: with slow targets each λ-return puts weight ~0.95 on v_slow, so v_slow, moving 1 % a step
    # towards targets that move 5 % of its gap, takes ~2000 updates to close a gap — more than the
    # 1406 updates of 50k env steps at ratio 64; online targets leave only the fit, which the rate speeds
    "critic_fast": ["model.critic_target=online", "model.slowreg=1.0", "model.repval=0.3",
                    "model.slow_critic=0.98", "model.critic_lr=2.4e-4"],
    # the two leaders at 40k together: backprop's gradient runs through the critic's values, so it
    # should gain most from a critic that keeps up
    "backprop_critic_fast": ["model.actor_grad=backprop", "model.critic_target=online", "model.slowreg=1.0",
                             "model.repval=0.3", "model.slow_critic=0.98", "model.critic_lr=2.4e-4"],
    # that, with 10 × η: the pathwise gradient of E[A(μ + σε)] pulls σ down by ~σ|A''| against the
    # entropy's η/σ, so σ settles near √(η/|A''|); both of its seeds fell from σ ≈ 0.8–1.0 to the 0.1 floor
    # as its values grew, and 10 × η holds σ ≈ 0.3 at the curvature that put it there
    "backprop_critic_fast_entropy": ["model.actor_grad=backprop", "model.critic_target=online",
                                     "model.slowreg=1.0", "model.repval=0.3", "model.slow_critic=0.98",
                                     "model.critic_lr=2.4e-4", "model.entropy=3e-3"],
    "model_lr": ["model.model_lr=1e-4"],  # the paper code's world-model rate (table 2 says 1e-3)
    "gru_heads": ["model.gru_norm=true", "model.gru_update_bias=-1.0", "model.head_layers=2"],
    # the frozen encoder pretrained on scenes drawn across the state space instead of random-policy frames
    "encoder_states": ["encoder.weights=in_domain", "encoder.pretrain_source=states"],
    # the world model's replayed windows start from the state their first 8 steps build, not from
    # zero mid-episode (benchmarks/zero_state.py, 64 steps into an episode: from a zero start the
    # critic is 14 % off the carried state's value and the reward error 2.8× at k = 0, 7 % and 1.8× by
    # k = 8; table 2's GRU never quite forgets the start, ‖Δh‖/‖h‖ 0.22 at k = 63)
    "burn_in": ["model.burn_in=8"],
    "paper_code": ["recipe=paper_code"],
    "dreamerv3_2024": ["recipe=dreamerv3_2024"],
}
BASE = "paper_table2"  # the recipe every arm changes
# The rule that decides the A/B, fixed before its last arms ran (results/README.md): no seed of the
# new default may fall below FLOOR, and arms within TIE of it are indistinguishable at a few seeds.
FLOOR, TIE = 100.0, 10.0


def parse(argv: list[str]) -> tuple[AblateConfig, dict, list[str]]:
    """The ablation's own settings (:class:`AblateConfig`, also as a dict of the arms, seeds and
    folder), and the ``dreamer.train`` overrides every run gets."""
    cfg, forwarded = cli.parse(argv, AblateConfig, required={"out": "<folder>"}, passthrough=True)
    options = {"arms": listed("arms", cfg.arms, ARMS, "valid arms"), "seeds": listed("seeds", cfg.seeds),
               "out": Path(cfg.out)}
    options["source"] = Path(cfg.reports) if cfg.reports else options["out"] / "runs"
    return cfg, options, forwarded


def commands(cfg: AblateConfig, options: dict, forwarded: list[str]) -> dict[tuple[str, int], list[str]]:
    """The ``dreamer.train`` arguments of every (arm, seed)."""
    folder = options["out"] / "runs"
    return {(arm, seed): train_args([f"recipe={BASE}", *ARMS[arm]], forwarded, cfg, seed,
                                    folder / f"{arm}-s{seed}", by="the ablation")
            for arm in options["arms"] for seed in options["seeds"]}


def outcome(folder: Path) -> dict | None:
    """A run's figures, from its run directory or its report: env steps reached, last evaluation,
    training return over the last 10k steps and over every episode that ended after the prefill."""
    try:
        config, rows, sittings = read_run(folder)
    except UserError:
        return None
    reached = max((r["env_steps"] for r in rows), default=0)
    evals = [r for r in rows if "eval_return" in r]
    episodes = [(r["env_steps"], r["train_return"]) for r in rows if "train_return" in r]
    learning = [ret for steps, ret in episodes if steps > config.get("prefill", 0)]
    return {"env_steps": reached, "eval_return": evals[-1]["eval_return"] if evals else None,
            "eval_at": evals[-1]["env_steps"] if evals else None,
            "train_return_last_10k": train_return(rows, reached),
            "episodes_last_10k": sum(reached - TRAIN_WINDOW < steps <= reached for steps, _ in episodes),
            "train_return_mean": _mean(learning),
            "code": sorted({s.get("code") or "?" for s in sittings}),
            "machine": sorted({s["machine"] for s in sittings}),
            "started": sittings[0]["started"] if sittings else None, "config": config, "rows": rows}


def refresh_reports(options: dict, log) -> None:
    """Each run of ``<out>/runs`` that has metrics, reported into the reports folder — unless the
    report there reached further (a run restarted from zero must not shorten a committed report)."""
    for arm in options["arms"]:
        for seed in options["seeds"]:
            run, kept = options["out"] / "runs" / f"{arm}-s{seed}", options["source"] / f"{arm}-s{seed}"
            if (ran := outcome(run)) is None:
                continue
            if (old := outcome(kept)) is not None and old["env_steps"] > ran["env_steps"]:
                log(f"kept {kept}: it reached {old['env_steps']} env steps, the run {ran['env_steps']}")
                continue
            report.write(run, kept)


def _finished(runs: list[dict | None]) -> bool:
    return all(r is not None and r["env_steps"] >= r["config"].get("steps", float("inf")) for r in runs)


def decide(results: dict, arms: list[str], seeds: list[int]) -> dict:
    """The rule that ends the A/B. Once every (arm, seed) has reached its planned env steps, the new
    default is the arm with the highest seed-mean training return over the last 10k env steps among
    the arms with no seed below FLOOR — if it beats ``defaults`` by that measure (otherwise the
    default stays); the arms within TIE of it are named beside it. Before that, the same ranking over
    the finished arms, as the leader so far."""
    finished = {arm: runs for arm in arms if _finished(runs := [results[arm, s] for s in seeds])}
    means = {arm: _mean(r["train_return_last_10k"] for r in runs) for arm, runs in finished.items()}
    eligible = {arm: means[arm] for arm, runs in finished.items()
                if all((r["train_return_last_10k"] or 0) >= FLOOR for r in runs)}
    leader = max(eligible, key=eligible.get, default=None)
    ties = [a for a in sorted(eligible, key=eligible.get, reverse=True)
            if a != leader and eligible[leader] - eligible[a] <= TIE]
    waiting = [arm for arm in arms if arm not in finished]
    beats = leader is not None and eligible[leader] > means.get("defaults", float("-inf"))
    decided = not waiting and "defaults" in arms
    return {"decided": decided, "default": (leader if beats else "defaults") if decided else None,
            "leader": leader, "indistinguishable": ties, "waiting": waiting, "means": means,
            "below_floor": [a for a in finished if a not in eligible]}


def _rule_lines(rule: dict) -> list[str]:
    means, waiting = rule["means"], ", ".join(rule["waiting"])
    ties = ", ".join(f"`{a}` {means[a]:.1f}" for a in rule["indistinguishable"]) or "none"
    lines = ["", f"The rule that ends the A/B: once every arm has every seed at its planned env steps, the "
                 f"new default is the arm with the highest seed-mean training return over the last "
                 f"{TRAIN_WINDOW} env steps among the arms with no seed below {FLOOR:g}, if it beats "
                 f"`defaults`; arms within {TIE:g} of it are indistinguishable at these seeds.", ""]
    if rule["decided"] and rule["default"] == "defaults":
        lines.append("**Decided: `defaults`** — no eligible arm beats it; the default stays.")
    elif rule["decided"]:
        winner = rule["default"]
        lines.append(f"**Decided: `{winner}`** ({means[winner]:.1f}); within {TIE:g}: {ties}.")
    elif rule["leader"]:
        lines.append(f"Not decided yet: waiting on {waiting}. Leader among the finished "
                     f"arms: `{rule['leader']}` {means[rule['leader']]:.1f} (within {TIE:g}: {ties}).")
    else:
        lines.append(f"Not decided yet: waiting on {waiting}; no finished arm is eligible.")
    lines.append(f"Finished arms with a seed below {FLOOR:g}: {', '.join(rule['below_floor']) or 'none'}.")
    return lines


def seed_spread(results: dict, arms: list[str], seeds: list[int]) -> list[str]:
    """How large a lead the seeds resolve: the finished arms' training returns (last 10k) through
    :func:`dreamer.sweep_report.least_significant_difference`."""
    from .sweep_report import least_significant_difference

    samples = [[r["train_return_last_10k"] for r in runs if r["train_return_last_10k"] is not None]
               for arm in arms if _finished(runs := [results[arm, s] for s in seeds])]
    try:
        found = least_significant_difference(samples)
    except ImportError:
        return ["", 'Seed spread: not computed, scipy is not installed (pip install -e ".[sweep]").']
    if found is None:
        return []
    pooled, df, lsd, n = found
    return ["", f"Seed spread: the training returns (last {TRAIN_WINDOW} env steps) of an arm's seeds have a "
                f"pooled standard deviation of {pooled:.1f} over {sum(len(v) > 1 for v in samples)} "
                f"finished arm(s) (df {df}, equal spreads assumed); two arms of {n} seeds each differ at the "
                f"5 % level (two-sided t test) only by more than {lsd:.0f}, so arms further than {TIE:g} "
                f"from the leader can be within seed noise too."]


def _mean(values):
    values = [v for v in values if v is not None]
    return sum(values) / len(values) if values else None


def _fmt(x):
    return "–" if x is None else f"{x:.1f}"


def tabulate(options: dict) -> tuple[dict, dict]:
    """Writes the table, the rule's verdict and the curves; returns each run's figures and the verdict."""
    out, source = options["out"], options["source"]
    kind, missing = ("runs", "not started") if source == out / "runs" else ("reports", "no report")
    results = {(arm, seed): outcome(source / f"{arm}-s{seed}")
               for arm in options["arms"] for seed in options["seeds"]}
    done = {k: v for k, v in results.items() if v is not None}
    if not done:
        raise UserError(f"no run in {source} has metrics yet")
    any_run = next(iter(done.values()))["config"]
    lines = [
        f"# Learning A/B on {any_run['task']}: {', '.join(options['arms'])}",
        "",
        f"Written {datetime.date.today().isoformat()} by `python -m dreamer.ablate` "
        f"(commit {code_version()}) from the {kind} in `{source}`. "
        f"Settings shared by every run: train ratio "
        f"{any_run['train_ratio']:g}, "
        f"{any_run['steps']} env steps planned, precision {any_run['precision']}, action repeat "
        f"{any_run['action_repeat']}, {any_run['eval_episodes']} evaluation episodes every "
        f"{any_run['eval_every']} "
        f"env steps. Eval: the policy's mode at the last evaluation; train: the mean return of the "
        f"training episodes (exploring policy) over the last {TRAIN_WINDOW} env steps reached, as DreamerV3 "
        f"reports, and "
        f"over every episode after the prefill (the area under the learning curve, up to the steps "
        f"reached).",
        "",
        "| arm | overrides | seed | env steps | eval return | train return (last 10k) | train return "
        "(after prefill) |",
        "|---|---|---|---|---|---|---|",
    ]
    rows = []
    for arm in options["arms"]:
        per_seed = [(seed, results[arm, seed]) for seed in options["seeds"]]
        for seed, r in per_seed:
            if r is None:
                lines.append(f"| {arm} | {' '.join(ARMS[arm]) or '–'} | {seed} | {missing} | | | |")
                continue
            lines.append(f"| {arm} | {' '.join(ARMS[arm]) or '–'} | {seed} | {r['env_steps']} | "
                         f"{_fmt(r['eval_return'])} | {_fmt(r['train_return_last_10k'])} | "
                         f"{_fmt(r['train_return_mean'])} |")
            rows.append([arm, seed, r["env_steps"], r["eval_return"], r["train_return_last_10k"],
                         r["train_return_mean"]])
        got = [r for _, r in per_seed if r is not None]
        lines.append(f"| **{arm}** | mean of {len(got)} | | | "
                     f"**{_fmt(_mean(r['eval_return'] for r in got))}** | "
                     f"**{_fmt(_mean(r['train_return_last_10k'] for r in got))}** | "
                     f"**{_fmt(_mean(r['train_return_mean'] for r in got))}** |")
    rule = decide(results, options["arms"], options["seeds"])
    lines += _rule_lines(rule) + seed_spread(results, options["arms"], options["seeds"])
    # ψ's digest: an in-domain encoder pretrained on another CPU kind is another encoder (its float
    # rounding differs), and the arms compared should share one
    lines += ["", "Runs (commit, first start, machine, encoder and the digest of its weights):", ""]
    for (arm, seed), r in done.items():
        source = r["config"].get("encoder_source", "trained end to end")
        digest = r["config"].get("encoder_sha")
        lines.append(f"- {arm}-s{seed}: {', '.join(r['code'])}; {r['started']}; {'; '.join(r['machine'])}; "
                     f"encoder {source}{f', ψ {digest}' if digest else ''}")
    lines.append(f"\nTabulated on {machine()}.")
    out.mkdir(parents=True, exist_ok=True)
    (out / "ablation.md").write_text("\n".join(lines) + "\n")
    with open(out / "ablation.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["arm", "seed", "env_steps", "eval_return", "train_return_last_10k", "train_return_mean"])
        w.writerows(rows)
    _plot(options, results, out / "ablation.png")
    keys = ("env_steps", "eval_return", "train_return_last_10k", "train_return_mean")
    return {f"{arm}-s{seed}": None if r is None else {k: r[k] for k in keys}
            for (arm, seed), r in results.items()}, {k: rule[k] for k in ("decided", "default", "leader",
                                                                          "indistinguishable", "waiting")}


def _plot(options: dict, results: dict, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), dpi=110, sharex=True)
    (ev, tr), (value, std) = axes
    # what the A/B is about besides the returns: how far the critic has come, and the policy's std
    panels = {ev: "eval_return", tr: "train_return", value: "critic_value", std: "actor_std_mean"}
    for i, arm in enumerate(options["arms"]):
        for j, seed in enumerate(options["seeds"]):
            r = results[arm, seed]
            if r is None:
                continue
            for ax, key in panels.items():
                points = [(x["env_steps"], x[key]) for x in r["rows"] if key in x]
                if points:
                    ax.plot(*zip(*points), color=f"C{i}", label=arm if j == 0 else None, alpha=0.7, lw=1,
                            **({"marker": "o", "ms": 3} if ax is ev else {}))
    ev.set_title("evaluation (policy mode)")
    tr.set_title("training episodes")
    value.set_title("critic value v(s) on imagined states (mean)")
    std.set_title("policy std (mean)")
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("environment steps")
    tr.sharey(ev)
    ev.set_ylabel("episode return")
    ev.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def main(argv: list[str]) -> int:
    def run() -> dict:
        cfg, options, forwarded = parse(argv)
        todo = commands(cfg, options, forwarded)  # checked even where nothing runs: a bad key is an error
        log = lambda m: print(m, file=sys.stderr)  # noqa: E731
        codes = run_all(todo, cfg, options["out"], log=log)
        if cfg.reports:
            refresh_reports(options, log)
        runs, rule = tabulate(options)
        return {"runs": runs, "rule": rule, "failed": [f"{a}-s{s}" for (a, s), c in codes.items() if c != 0]}

    return cli.report(run)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
