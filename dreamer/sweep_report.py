"""The statistics of a sweep (``python -m dreamer.report sweep=<folder>[,<folder>…] out=<folder>``), as in
the paper's figures 4 and 8 but with the statistics of Agarwal et al. (2021, rliable).

The runs of every folder named are pooled (``tasks=``, ``agents=``: only those). An *agent* below is a
run's agent followed by the settings that tell its runs apart from the others' (``equidreamer
exact_symmetry=true`` beside ``equidreamer`` when one folder holds the exact-symmetry arm); budgets,
seeds and other bookkeeping never make one.

Writes under ``out``:
- ``curves.png`` / ``curves.csv``: per task, each agent's evaluation return against env steps — per
  seed the rolling mean over a window of 10 evaluations (fig. 4), then the mean over seeds and a 95 %
  percentile-bootstrap interval over seeds (none with one seed);
- ``table.md`` / ``table.csv``: per task at 50k and 100k env steps (those some run reached, and where
  the shortest run ends), each agent's evaluation return (the evaluation at that step) and
  training-episode return (episodes in the 10k env steps before it, as DreamerV3 reports), mean ± std
  over the seeds that reached it and their number (a cell of fewer seeds says so), with
  the references beside them (``results/reference_scores.csv``: both DreamerV3 releases, training
  episodes; DrQ-v2, evaluation), and below it the seed spread: per task and budget the pooled
  standard deviation of the training-episode returns within agents and the least difference two
  agents of 2 seeds need to differ at the 5 % level (:func:`seed_spread`);
- ``aggregates.md`` / ``aggregates.csv``: rliable's IQM, mean and optimality gap of the normalised
  evaluation scores (return / the family's ``MAX_RETURN``) at the last budget every compared run
  reached, with 95 % stratified-bootstrap intervals, and the probability that EquiDreamer improves on
  each other agent; rliable needs as many runs per task for each agent on the same tasks, so it
  compares the tasks every agent ran and the first that many seeds of each (it says which and how
  many);
- ``summary.json``: per run its commit(s), dates and machines (from its sittings), precision, train
  ratio, wall clock, encoder source and every setting that differs from the defaults.
"""
from __future__ import annotations

import csv
import dataclasses
import json
from pathlib import Path

import numpy as np

import envs
from cli import UserError

from .config import AGENTS, RECIPES, TrainConfig, matching_recipe, run_model
from .launch import listed
from .runs import column, read_run, train_return

BUDGETS = (50_000, 100_000)
WINDOW = 10           # evaluations in the rolling mean of a curve (fig. 4)
REFERENCES = Path(__file__).resolve().parents[1] / "results" / "reference_scores.csv"
HERO = "equidreamer"
# settings that decide how long, where and how visibly a run goes, not what it learns
BOOKKEEPING = {"steps", "eval_every", "eval_episodes", "eval_video", "checkpoint_every", "log_every",
               "device", "diagnose", "max_nonfinite"}


RUN_PLACE = {"logdir", "progress", "threads"}  # where and how a run printed, never what it is


def run_folders(folder: Path) -> list[Path]:
    """The runs a folder holds: a sweep folder's runs that have metrics, or — where the runs are gone
    and their reports were kept, as in ``results/`` — the run reports in its subfolders
    (``python -m dreamer.report logdir=… out=<folder>/<name>``)."""
    if (folder / "sweep.json").is_file():
        names = json.loads((folder / "sweep.json").read_text())["runs"]
        return [folder / "runs" / n for n in names if (folder / "runs" / n / "metrics.jsonl").is_file()]
    reports = sorted(d.parent for d in folder.glob("*/summary.json") if (d.parent / "config.json").is_file())
    if not reports:
        raise UserError(f"{folder} is neither a sweep folder (sweep.json: python -m dreamer.sweep) "
                        "nor a folder of run reports (python -m dreamer.report)")
    return reports


def load(sweeps: list[Path], tasks: list[str] | None = None, agents: list[str] | None = None) -> list[dict]:
    """Every run of the folders (:func:`run_folders`; of ``tasks`` and ``agents`` only, where given):
    its task, agent, seed, config, rows, sittings, and the label of its arm: the agent and the settings
    that tell it apart from the other runs. A run named twice (its folder and its report) counts once,
    as far as it got."""
    found: dict[str, dict] = {}
    for sweep in sweeps:
        for folder in run_folders(sweep):
            config, rows, sittings = read_run(folder)
            if (tasks and config["task"] not in tasks) or (agents and config["agent"] not in agents):
                continue
            run = {"name": folder.name, "logdir": str(folder), "task": config["task"],
                   "agent": config["agent"], "seed": config["seed"], "config": config, "rows": rows,
                   "sittings": sittings}
            # a run extended after its report (steps raised, say) is still the same run
            key = json.dumps({k: v for k, v in config.items() if k not in RUN_PLACE | BOOKKEEPING},
                             sort_keys=True)
            if key not in found or _reached(run) > _reached(found[key]):
                found[key] = run
    runs = list(found.values())
    if not runs:
        raise UserError(f"no run of {', '.join(map(str, sweeps))} has metrics yet"
                        + (" (of the tasks and agents chosen)" if tasks or agents else ""))
    for run in runs:
        run["changed"] = changed_settings(run)
    arms = [{k: v for k, v in run["changed"].items() if k not in BOOKKEEPING} for run in runs]
    differing = {k for arm in arms for k in arm if any(other.get(k, _DEFAULT) != arm[k] for other in arms)}
    for run, arm in zip(runs, arms):
        named = sorted(differing & arm.keys())
        run["label"] = " ".join([run["agent"], *(f"{k}={_cli(arm[k])}" for k in named)])
    return runs


_DEFAULT = object()  # a setting a run left at its default
EVAL = column("eval/return")  # the rows' key (dreamer.runs.read_run)


def _reached(run: dict) -> int:
    return max((r["env_steps"] for r in run["rows"]), default=0)


def _cli(value) -> str:
    """A setting's value as it is written on the command line."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return str(value)


def evaluations(run: dict) -> tuple[np.ndarray, np.ndarray]:
    rows = [r for r in run["rows"] if EVAL in r]
    return np.array([r["env_steps"] for r in rows]), np.array([r[EVAL] for r in rows])


def rolling(values: np.ndarray, window: int = WINDOW) -> np.ndarray:
    """The mean of the last ``window`` values at each point (fewer at the start)."""
    sums = np.cumsum(np.insert(values.astype(float), 0, 0.0))
    idx = np.arange(1, len(values) + 1)
    return (sums[idx] - sums[np.maximum(idx - window, 0)]) / np.minimum(idx, window)


def bootstrap_ci(samples: np.ndarray, rng: np.random.Generator, reps: int = 2000) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean of ``samples`` (NaN, NaN for fewer than 2)."""
    if len(samples) < 2:
        return float("nan"), float("nan")
    means = rng.choice(samples, (reps, len(samples))).mean(1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def curves(runs: list[dict]) -> list[dict]:
    """Rows (task, agent, env_steps, mean, low, high, seeds) of the smoothed evaluation curves, over
    the evaluation steps every seed of that task and agent reached."""
    rng, out = np.random.default_rng(0), []
    for (task, agent), group in _groups(runs).items():
        per_seed = []
        for run in group:
            steps, values = evaluations(run)
            per_seed.append(dict(zip(steps.tolist(), rolling(values))))
        common = sorted(set.intersection(*(set(c) for c in per_seed)))
        for step in common:
            values = np.array([c[step] for c in per_seed])
            low, high = bootstrap_ci(values, rng)
            out.append({"task": task, "agent": agent, "env_steps": int(step), "mean": float(values.mean()),
                        "low": low, "high": high, "seeds": len(values)})
    return out


def _groups(runs: list[dict]) -> dict[tuple[str, str], list[dict]]:
    groups: dict[tuple[str, str], list[dict]] = {}
    for run in sorted(runs, key=lambda r: (r["task"], r["label"], r["seed"])):
        groups.setdefault((run["task"], run["label"]), []).append(run)
    return groups


def at_budget(run: dict, budget: int) -> tuple[float | None, float | None]:
    """(evaluation return at ``budget``, mean training-episode return over the 10k env steps before it);
    None where the run has not reached the budget."""
    steps, values = evaluations(run)
    reached = _reached(run)
    if reached < budget:
        return None, None
    at = values[steps <= budget]
    return (float(at[-1]) if len(at) else None), train_return(run["rows"], budget)


def references() -> dict[tuple[str, int], list[dict]]:
    with open(REFERENCES) as f:
        rows = list(csv.DictReader(f))
    out: dict[tuple[str, int], list[dict]] = {}
    for row in rows:
        out.setdefault((row["task"], int(row["env_steps"])), []).append(row)
    return out


def _budgets(runs: list[dict]) -> list[int]:
    """The budgets of the table: those of BUDGETS some run reached, and where the shortest run ends."""
    reached = [_reached(run) for run in runs]
    return sorted({*(b for b in BUDGETS if b <= max(reached)), min(reached)})


def table(runs: list[dict]) -> tuple[list[str], list[list]]:
    """Markdown lines and CSV rows of the per-task table (see the module docstring)."""
    budgets = _budgets(runs)
    refs, lines, rows = references(), [], []
    lines += ["| task | env steps | agent | seeds | eval return | train return (last 10k) |",
              "|---|---|---|---|---|---|"]
    for (task, agent), group in _groups(runs).items():
        for budget in budgets:
            evals, trains = zip(*(at_budget(r, budget) for r in group))
            cells = [_mean_std([v for v in vs if v is not None]) for vs in (evals, trains)]
            n = sum(v is not None for v in evals)
            lines.append(f"| {task} | {budget // 1000}k | **{agent}** | {n} | {cells[0]} | {cells[1]} |")
            rows.append([task, budget, agent, n, cells[0], cells[1]])
    for (task, budget), found in sorted(refs.items()):
        if task in {r["task"] for r in runs} and budget in budgets:
            for ref in found:
                kind = "train" if ref["returns"] == "training episodes" else "eval"
                cell = f"{float(ref['mean']):.0f} ± {float(ref['std']):.0f}"
                lines.append(f"| {task} | {budget // 1000}k | {ref['method']} (reference) | {ref['seeds']} | "
                             f"{cell if kind == 'eval' else '–'} | {cell if kind == 'train' else '–'} |")
                rows.append([task, budget, f"{ref['method']} (reference)", ref["seeds"],
                             cell if kind == "eval" else "", cell if kind == "train" else ""])
    return lines, rows


def least_significant_difference(samples: list[list[float]]) -> tuple[float, int, float, int] | None:
    """(s, df, LSD, n) of per-agent samples: the standard deviation s pooled within the agents of ≥ 2
    values (equal spreads assumed), its degrees of freedom, and the least significant difference
    t₀.₉₇₅(df) · s · √(2/n) of a two-sided 5 % t test between two agents of n seeds each (Fisher's
    LSD), n the fewest seeds of those agents; None where no agent has two values."""
    from scipy import stats

    spreads = [(len(v) - 1, np.var(v, ddof=1)) for v in samples if len(v) > 1]
    if not spreads:
        return None
    df = sum(d for d, _ in spreads)
    n = min(d for d, _ in spreads) + 1
    pooled = float(np.sqrt(sum(d * var for d, var in spreads) / df))
    return pooled, df, float(stats.t.ppf(0.975, df) * pooled * np.sqrt(2 / n)), n


def seed_spread(runs: list[dict]) -> list[str]:
    """Per task and budget, how large a difference of training-episode returns the seeds resolve
    (:func:`least_significant_difference` over the agents' seeds there)."""
    budgets = _budgets(runs)
    groups, lines = _groups(runs), []
    for task in sorted({r["task"] for r in runs}):
        for budget in budgets:
            samples = [[v for v in (at_budget(r, budget)[1] for r in group) if v is not None]
                       for (t, _), group in groups.items() if t == task]
            if (found := least_significant_difference(samples)) is None:
                continue
            pooled, df, lsd, n = found
            agents = sum(len(v) > 1 for v in samples)
            lines.append(f"- {task}, {budget // 1000}k: pooled seed std {pooled:.1f} over {agents} "
                         f"agent(s) (df {df}); two agents of {n} seeds each differ at the 5 % level only "
                         f"by more than {lsd:.0f}")
    if not lines:
        return []
    return ["", "Seed spread of the training-episode returns (last 10k), within agents, equal spreads "
            "assumed; a smaller difference between two agents is within seed noise:", "", *lines]


def _mean_std(values: list[float]) -> str:
    if not values:
        return "–"
    return f"{np.mean(values):.0f}" + (f" ± {np.std(values, ddof=1):.0f}" if len(values) > 1 else "")


def aggregates(runs: list[dict], reps: int = 2000) -> tuple[list[str], list[list]]:
    """rliable's aggregate scores with stratified-bootstrap intervals, and probabilities of improvement."""
    from rliable import library, metrics

    groups, agents = _groups(runs), sorted({r["label"] for r in runs})
    # rliable compares agents on the same tasks: those every agent ran
    tasks = sorted(t for t in {r["task"] for r in runs} if all((t, a) in groups for a in agents))
    if not tasks:
        return [f"No aggregate: no task has a run of every agent ({', '.join(agents)})."], []
    seeds = min(len(groups[t, a]) for t in tasks for a in agents)
    others = sorted({r["task"] for r in runs} - set(tasks))
    left_out = f" Left out, not run by every agent: {', '.join(others)}." if others else ""
    used = [run for t in tasks for a in agents for run in groups[t, a][:seeds]]
    budget = min(_reached(run) for run in used)
    scores = {a: np.array([[_score(groups[t, a][i], budget) for t in tasks] for i in range(seeds)])
              for a in agents}
    functions = {"IQM": metrics.aggregate_iqm, "mean": metrics.aggregate_mean,
                 "optimality gap": metrics.aggregate_optimality_gap}
    point, interval = library.get_interval_estimates(
        scores, lambda x: np.array([f(x) for f in functions.values()]), reps=reps)
    lines = [f"Normalised evaluation scores at {budget // 1000}k env steps on {len(tasks)} task(s) "
             f"({', '.join(tasks)}), {seeds} run(s) per task and agent; 95 % stratified-bootstrap intervals "
             f"({reps} resamples).{left_out}", "", "| agent | " + " | ".join(functions) + " |",
             "|---|" + "---|" * len(functions)]
    rows = []
    for agent in agents:
        cells = [f"{p:.3f} [{lo:.3f}, {hi:.3f}]" for p, lo, hi in zip(point[agent], *interval[agent])]
        lines.append(f"| {agent} | " + " | ".join(cells) + " |")
        rows += [[agent, name, p, lo, hi]
                 for name, p, lo, hi in zip(functions, point[agent], *interval[agent])]
    others = [a for a in agents if a != HERO]
    if HERO in agents and others:
        pairs = {f"{HERO} > {a}": (scores[HERO], scores[a]) for a in others}
        p_point, p_interval = library.get_interval_estimates(pairs, metrics.probability_of_improvement,
                                                             reps=reps)
        lines += ["", "| probability of improvement | estimate [95 % interval] |", "|---|---|"]
        for pair in pairs:
            lo, hi = np.ravel(p_interval[pair])
            lines.append(f"| P({pair}) | {float(np.ravel(p_point[pair])[0]):.3f} [{lo:.3f}, {hi:.3f}] |")
            rows.append([pair, "probability of improvement", float(np.ravel(p_point[pair])[0]), lo, hi])
    return lines, rows


def _score(run: dict, budget: int) -> float:
    evaluation, _ = at_budget(run, budget)
    return float("nan") if evaluation is None else evaluation / envs.family(run["task"]).MAX_RETURN


def provenance(run: dict) -> dict:
    """What a result needs to be trusted and rerun: code, dates, machines, precision, ratio, wall clock,
    encoder, and the settings that differ from the defaults."""
    config, sittings = run["config"], run["sittings"]
    wall = [r["wall_s"] for r in run["rows"] if "wall_s" in r]
    return {"task": config["task"], "agent": config["agent"], "seed": config["seed"], "arm": run["label"],
            "logdir": run["logdir"], "code": sorted({s.get("code", "?") for s in sittings}),
            "started": sittings[0]["started"] if sittings else None,
            "last_sitting": sittings[-1]["started"] if sittings else None,
            "machines": sorted({s["machine"] for s in sittings}),
            "precision": sorted({s.get("precision", config["precision"]) for s in sittings}),
            "train_ratio": config["train_ratio"], "wall_clock_s": round(max(wall), 1) if wall else None,
            "env_steps_reached": _reached(run),
            "encoder_source": config.get("encoder_source", "trained end to end"),
            "changed_settings": run["changed"]}


def changed_settings(run: dict) -> dict:
    """The run's settings that differ from ``dreamer.train``'s defaults for its task and agent (flat
    dotted keys). Its model settings (:func:`~dreamer.config.run_model`) count against the recipe they
    match (``recipe`` is named where that is not the default one), or, matching none, against its own
    recipe's."""
    from .train import parse  # the defaults the training command gives, recipe and all

    config = run["config"]
    name = matching_recipe(config["model"]) or config["recipe"]
    base = name if name in RECIPES else TrainConfig.recipe  # renamed since: counted against the default
    defaults = parse([f"task={config['task']}", f"agent={config['agent']}", f"recipe={base}"]).resolved()
    defaults = _flat(dataclasses.asdict(defaults))
    settings = _flat({k: v for k, v in config.items() if not k.startswith("encoder_")}
                     | {"model": run_model(config["model"])})
    changed = {k: v for k, v in settings.items()
               if k not in RUN_PLACE | {"seed", "recipe"} and defaults.get(k) != v}
    return ({"recipe": name} if name != TrainConfig.recipe else {}) | changed


def _flat(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
    return out


def write(sweeps: str, out: str | Path, tasks: str = "", agents: str = "") -> dict:
    """All the files of the module docstring for the comma-separated sweep folders (their runs of the
    comma-separated ``tasks`` and ``agents``, where given); returns the summary."""
    folders, out = [Path(s) for s in sweeps.split(",") if s], Path(out)
    runs = load(folders, listed("tasks", tasks, sorted(envs.tasks()), "valid tasks"),
                listed("agents", agents, AGENTS))
    out.mkdir(parents=True, exist_ok=True)
    curve_rows = curves(runs)
    _csv(out / "curves.csv", ["task", "agent", "env_steps", "mean", "low", "high", "seeds"],
         [[r[k] for k in ("task", "agent", "env_steps", "mean", "low", "high", "seeds")] for r in curve_rows])
    lines, rows = table(runs)
    (out / "table.md").write_text("\n".join(lines + seed_spread(runs)) + "\n")
    _csv(out / "table.csv",
         ["task", "env_steps", "agent", "seeds", "eval_return", "train_return_last_10k"], rows)
    lines, rows = aggregates(runs)
    (out / "aggregates.md").write_text("\n".join(lines) + "\n")
    _csv(out / "aggregates.csv", ["agent", "metric", "estimate", "low", "high"], rows)
    summary = {"sweeps": [str(f) for f in folders], "runs": [provenance(r) for r in runs]}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    summary["plot"] = plot(curve_rows, out / "curves.png")
    return summary


def _csv(path: Path, header: list[str], rows: list[list]) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(header)
        writer.writerows(rows)


def plot(rows: list[dict], path: Path) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "not drawn: matplotlib is missing (pip install -e '.[plot]')"
    tasks = sorted({r["task"] for r in rows})
    columns = max(len(tasks), 1)
    fig, axes = plt.subplots(1, columns, figsize=(4 * columns, 3.4), dpi=110, squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for i, agent in enumerate(sorted({r["agent"] for r in rows if r["task"] == task})):
            mine = [r for r in rows if r["task"] == task and r["agent"] == agent]
            x = [r["env_steps"] for r in mine]
            ax.plot(x, [r["mean"] for r in mine], color=f"C{i}", label=f"{agent} ({mine[0]['seeds']} seeds)")
            ax.fill_between(x, [r["low"] for r in mine], [r["high"] for r in mine], color=f"C{i}", alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel(f"evaluation return (rolling {WINDOW})")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return str(path)
