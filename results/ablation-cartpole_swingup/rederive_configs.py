"""Re-derives ``config.json`` for the reports of this A/B whose run directories were lost with the Intel
Xeon they ran on: the trainer's own parser, at the runs' commit, on the command ``dreamer.ablate``
gives each (arm, seed), plus the encoder fields of the run's last sitting; each result is checked
against what the report's ``summary.json`` recorded. Run it from a checkout of that commit:

    git worktree add /tmp/ab-93ab5dc 93ab5dc
    cd /tmp/ab-93ab5dc && PYTHONPATH=. python <this file> <repo>/results/ablation-cartpole_swingup

A report that has a ``config.json`` keeps it: ``dreamer.report`` copies the run's own wherever the
run directory still exists (``dreamerv3_2024``, ``encoder_states``).
"""
import dataclasses
import json
import sys
from pathlib import Path

import envs
from dreamer import ablate
from dreamer.train import parse

results = Path(sys.argv[1])
forwarded = ["task=cartpole_swingup", "steps=50000", "train_ratio=64", "threads=1"]
options = {"arms": list(ablate.ARMS), "seeds": [0, 1], "out": Path("/work/runs/ab"), "parallel": 2}
commands = ablate.commands(options, forwarded)
# the arms added to dreamer.ablate after the runs' commit, whose runs were started at it by hand
LATER = {"critic_lr": ["model.critic_lr=2.4e-4"],
         "critic_fast": ["model.critic_target=online", "model.slowreg=1.0", "model.repval=0.3",
                         "model.slow_critic=0.98", "model.critic_lr=2.4e-4"],
         "backprop_critic_fast": ["model.actor_grad=backprop", "model.critic_target=online",
                                  "model.slowreg=1.0", "model.repval=0.3", "model.slow_critic=0.98",
                                  "model.critic_lr=2.4e-4"]}
for arm, overrides in LATER.items():
    for seed in (0, 1):
        commands[arm, seed] = [*overrides, *forwarded, f"seed={seed}", "progress=false",
                               f"logdir=/work/runs/ab/runs/{arm}-s{seed}"]
for (arm, seed), args in commands.items():
    folder = results / f"{arm}-s{seed}"
    if not (folder / "summary.json").is_file() or (folder / "config.json").is_file():
        continue
    summary = json.loads((folder / "summary.json").read_text())
    cfg = parse(args)
    if cfg.action_repeat is None:  # as the trainer resolves it before it writes config.json
        cfg = dataclasses.replace(cfg, action_repeat=envs.default_action_repeat(cfg.task))
    cfg = dataclasses.asdict(cfg)
    last = summary["sittings"][-1]
    cfg.update({k: last[k] for k in ("encoder_source", "encoder_sha") if k in last})
    for key, recorded in [("task", "task"), ("seed", "seed"), ("train_ratio", "train_ratio"),
                          ("action_repeat", "action_repeat"), ("steps", "env_steps_planned")]:
        assert cfg[key] == summary[recorded], (arm, seed, key, cfg[key], summary[recorded])
    assert cfg["precision"] == last["precision"] and cfg["threads"] == last["threads"], (arm, seed)
    (folder / "config.json").write_text(json.dumps(cfg, indent=1))
    print(arm, seed, "->", folder / "config.json")
