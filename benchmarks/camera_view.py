"""How much of a sliding body the task's camera sees, along the slide joint's range.

    python benchmarks/camera_view.py [--task cartpole_swingup] [--points 19]
        [--out benchmarks/results/camera_view.md]

A policy can drive a body where the fixed camera that renders the agent's frames (camera 0, as in
DMC's pixel benchmarks) no longer shows it; there the world model gets frames without it. For each
limited slide joint of the task (cartpole's cart), the joint is set to evenly spaced positions over
its range and 5 % past each end (MuJoCo's limits are soft: cartpole's cart reaches ±1.98 on a
±1.8 rail), every hinge at 0 (cartpole: pole upright) and at π (hanging), the rest at the model's
default pose; a pixel counts as the body's where the frame differs by more than 8 of 255 in any
channel from the frame with the joint 100 ranges away (the same scene without the body in view).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import envs
from envs.dmc.env import HINGE, SLIDE

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, write_report  # noqa: E402 - needs the sys.path entry above

THRESHOLD = 8  # of 255: a body's edge pixels, blended by anti-aliasing, still count


def frame(env, slide: int, x: float, hinge_angle: float) -> np.ndarray:
    physics = env.physics
    model, qpos = physics.model, physics.data.qpos
    with physics.reset_context():
        for j in range(model.njnt):
            if int(model.jnt_type[j]) == HINGE:
                qpos[model.jnt_qposadr[j]] = hinge_angle
        qpos[model.jnt_qposadr[slide]] = x
        physics.data.qvel[:] = 0
    return env.render().astype(np.int16)


def visible(env, slide: int, xs: np.ndarray, hinge_angle: float) -> list[int]:
    """Per position, the pixels where the body shows against the frame with it far out of view."""
    low, high = env.physics.model.jnt_range[slide]
    empty = frame(env, slide, high + 100 * (high - low), hinge_angle)
    return [int((np.abs(frame(env, slide, x, hinge_angle) - empty).max(-1) > THRESHOLD).sum()) for x in xs]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="cartpole_swingup")
    parser.add_argument("--points", type=int, default=19)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "camera_view.md")
    args = parser.parse_args(argv)
    env = envs.make(args.task)
    model = env.physics.model
    slides = [j for j in range(model.njnt) if int(model.jnt_type[j]) == SLIDE and model.jnt_limited[j]]
    if not slides:
        print(f"{args.task} has no limited slide joint; this measures sliding bodies (e.g. cartpole_swingup)",
              file=sys.stderr)
        return 2
    lines = [f"# What camera 0 sees of {args.task}'s sliding bodies", "",
             f"{provenance(precision='uint8 frames')}.", "",
             f"Pixels of the {env.observation_space['image'].shape[-1]}² frame where the body shows "
             f"(differs by > {THRESHOLD}/255 from the frame with it far out of view, its shadow included), "
             "the slide joint at each position, every hinge at 0 or at π.", ""]
    for slide in slides:
        low, high = model.jnt_range[slide]
        past = 0.05 * (high - low)
        xs = np.concatenate([[low - past], np.linspace(low, high, args.points), [high + past]])
        upright, hanging = visible(env, slide, xs, 0.0), visible(env, slide, xs, np.pi)
        lines += [f"## `{model.joint(slide).name}`, range [{low:g}, {high:g}]", "",
                  "| position | hinges at 0 | hinges at π |", "|---|---|---|"]
        lines += [f"| {x:+.2f}{'' if low <= x <= high else ' (past the limit)'} | {u} | {h} |"
                  for x, u, h in zip(xs, upright, hanging)]
        lines.append("")
    env.close()
    write_report("\n".join(lines), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
