"""``python -m dreamer.report logdir=runs/… out=results/…``: a run's learning curve as files to commit;
``python -m dreamer.report sweep=sweeps/…[,sweeps/…] out=results/…``: the statistics of one or more sweeps
(:mod:`dreamer.sweep_report`).

Reads ``<logdir>/metrics.jsonl`` and writes, under ``out``:
- ``eval.csv``: env_steps, wall_s (training time so far), eval_return (mean of the episodes), eval_return_std;
- ``train.csv``: env_steps, wall_s, return of every training episode;
- ``updates.csv``: env_steps, wall_s and every logged update metric (losses, KLs, gradient norms, the
  policy's entropy, the return range S, the mean imagined λ-return) at each logging interval;
- ``config.json``: the run's settings, as the run directory has them (what ``python -m dreamer.ablate
  reports=…`` needs to tabulate a run from its report alone);
- ``summary.json``: task, agent, train ratio, steps reached, the evaluation returns, the mean
  training-episode return over each 10k env steps, training time per 10k env steps between
  consecutive evaluations, the date and machine, and the run's sittings
  (each start or resume: time, env steps, code commit, machine — from ``sittings.jsonl``);
- ``curve.png``: evaluation (and training-episode) return against env steps, and below it the
  actor's diagnostics (entropy, return range S, imagined return) — needs matplotlib
  (``pip install -e ".[plot]"``); without it the other files are still written and the command says so.
"""
from __future__ import annotations

import csv
import datetime
import json
import sys
from pathlib import Path

import cli
from cli import UserError

from .config import ReportConfig
from .provenance import machine
from .runs import REPORT_CSVS, TRAIN_WINDOW, column, read_metrics, read_sittings, train_return


def summarise(config: dict, rows: list[dict]) -> dict:
    evals = [r for r in rows if "eval/return" in r]
    timed = [r for r in rows if "wall_s" in r]
    last = max((r["env_steps"] for r in rows), default=0)
    # training time between consecutive evaluations (evaluation included), scaled to 10k env steps
    per_10k = {}
    marks = [r for r in evals if "wall_s" in r]
    for a, b in zip(marks, marks[1:]):
        per_10k[f"{a['env_steps']}-{b['env_steps']}"] = round(
            (b["wall_s"] - a["wall_s"]) / (b["env_steps"] - a["env_steps"]) * 10_000, 1)
    # the training-episode return as DreamerV3 reports it, over each 10k env steps
    episodes = [{"env_steps": r["env_steps"], column("train/return"): r["train/return"]}
                for r in rows if "train/return" in r]
    train = {f"{end - TRAIN_WINDOW}-{end}": train_return(episodes, end)
             for end in range(TRAIN_WINDOW, last + 1, TRAIN_WINDOW)}
    return {
        "task": config["task"], "agent": config["agent"], "seed": config["seed"],
        "train_ratio": config["train_ratio"], "action_repeat": config["action_repeat"],
        "env_steps_reached": last, "env_steps_planned": config["steps"],
        "eval_return": {str(r["env_steps"]): round(r["eval/return"], 1) for r in evals},
        "train_return_per_10k_env_steps": {k: None if v is None else round(v, 1) for k, v in train.items()},
        "training_s_per_10k_env_steps": per_10k,
        "training_time_s": round(timed[-1]["wall_s"], 1) if timed else None,
        "date": datetime.date.today().isoformat(), "machine": machine(),
    }


def _round(value) -> str:
    """Six significant digits: float32 metrics carry about seven, and a KL of 1e-6 keeps its digits."""
    return "" if value is None else f"{value:.6g}"


def write(logdir: str | Path, out: str | Path) -> dict:
    logdir, out = Path(logdir), Path(out)
    config, rows = read_metrics(logdir)
    out.mkdir(parents=True, exist_ok=True)
    updates = [r for r in rows if "updates" in r]
    update_keys = sorted({k for r in updates for k in r} - {"env_steps", "wall_s"})
    episodes = [r for r in rows if "train/return" in r]  # with their joints' motion, on DMC tasks
    episode_keys = sorted({k for r in episodes for k in r} - {"env_steps", "wall_s", "train/return"})
    tables = {"eval": ("eval/return", ["eval/return", "eval/return_std"]),
              "train": ("train/return", ["train/return", *episode_keys]), "updates": ("updates", update_keys)}
    for name in REPORT_CSVS:
        key, columns = tables[name]
        with open(out / f"{name}.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["env_steps", "wall_s", *map(column, columns)])
            for r in rows:
                if key in r:
                    w.writerow([r["env_steps"], r.get("wall_s", ""), *(_round(r.get(k)) for k in columns)])
    (out / "config.json").write_text(json.dumps(config, indent=1) + "\n")
    summary = {**summarise(config, rows), "sittings": read_sittings(logdir)}
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    summary["plot"] = plot(summary, rows, out / "curve.png")
    return summary


def plot(summary: dict, rows: list[dict], path: Path) -> str:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return "not written: matplotlib is not installed (pip install -e \".[plot]\")"
    train = [(r["env_steps"], r["train/return"]) for r in rows if "train/return" in r]
    evals = [(r["env_steps"], r["eval/return"], r.get("eval/return_std", 0.0))
             for r in rows if "eval/return" in r]
    updates = [r for r in rows if "entropy" in r]
    fig, (ax, diag) = plt.subplots(2, 1, figsize=(6, 6), dpi=120, sharex=True,
                                   gridspec_kw={"height_ratios": (3, 2)})
    if train:
        ax.scatter(*zip(*train), s=6, alpha=0.35, color="tab:gray", label="training episodes")
    if evals:
        x, y, s = zip(*evals)
        ax.errorbar(x, y, yerr=s, marker="o", capsize=3, color="tab:blue",
                    label="evaluation (mode, mean ± std)")
    ax.set_ylabel("episode return")
    ax.set_title(f"{summary['agent']} on {summary['task']}, train ratio {summary['train_ratio']:g}")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize=8)
    # why the policy explores or not: its entropy against the scale its advantages are divided by (eq. 2)
    if updates:
        x = [r["env_steps"] for r in updates]
        diag.plot(x, [r["entropy"] for r in updates], color="tab:red", label="policy entropy (left)")
        diag.set_ylabel("entropy (nats)")
        scale = diag.twinx()
        scale.plot(x, [r["return_scale"] for r in updates], color="tab:green", label="return range S (right)")
        scale.plot(x, [r["return"] for r in updates], color="tab:purple", ls="--",
                   label="imagined λ-return (right)")
        handles = diag.get_legend_handles_labels()[0] + scale.get_legend_handles_labels()[0]
        diag.legend(handles=handles, loc="center right", fontsize=7)
    diag.grid(alpha=0.3)
    diag.set_xlabel("environment steps")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return str(path)


def main(argv: list[str]) -> int:
    def run() -> dict:
        cfg = cli.parse(argv, ReportConfig, required={"out": "<folder>"})
        if bool(cfg.logdir) == bool(cfg.sweep):
            raise UserError("give logdir=<run directory> or sweep=<sweep folder>[,<folder>…]")
        if cfg.sweep:
            from . import sweep_report

            return sweep_report.write(cfg.sweep, cfg.out, cfg.tasks, cfg.agents)
        if cfg.tasks or cfg.agents:
            raise UserError("tasks= and agents= choose among a sweep's runs; give sweep=<sweep folder>")
        return write(cfg.logdir, cfg.out)

    return cli.report(run)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
