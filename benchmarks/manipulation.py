"""The manipulation tasks: env speed, scripted-expert success, and the C_4 symmetry audit.

    python benchmarks/manipulation.py       # prints the tables, writes benchmarks/results/manipulation.md

Speed: env steps per second under uniform random actions, resets included (targets: ≥ 100 a task),
with the time of a step split into physics and rendering. Experts: success over seeded episodes
(seeds 0 … N−1; target ≥ 90 %). Audit: :func:`envs.manipulation.audit`, the table that
``python -m envs.audit task=NAME`` prints.
"""
from __future__ import annotations

import argparse
import datetime
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import envs.manipulation as manipulation
from envs.audit import markdown
from envs.manipulation import experts

sys.path.insert(0, str(Path(__file__).parent))
from common import ENVS_ONLY, provenance, write_report  # noqa: E402


def speed(task: str, steps: int) -> tuple[float, float, float]:
    """Env steps per second (resets included), and ms per step in physics and in rendering."""
    env = manipulation.make(task)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 5).astype(np.float32))
        if terminated or truncated:
            env.reset(seed=i)
    rate = steps / (time.perf_counter() - start)
    physics, render = [], []
    for _ in range(200):
        t = time.perf_counter()
        env.scene.move(0.04, *rng.uniform(-0.03, 0.03, 3), 0.0)
        physics.append(time.perf_counter() - t)
        t = time.perf_counter()
        env.scene.height_map()
        render.append(time.perf_counter() - t)
    env.close()
    return rate, statistics.median(physics) * 1e3, statistics.median(render) * 1e3


def expert_success(task: str, episodes: int) -> tuple[float, float]:
    """Success rate and mean episode length of the scripted expert over seeds 0 … episodes − 1."""
    env = manipulation.make(task)
    successes, lengths = [], []
    for seed in range(episodes):
        env.reset(seed=seed)
        expert = experts.make(env, seed)
        length = 0
        for _ in range(env.max_steps):
            _, reward, terminated, truncated, _ = env.step(expert())
            length += 1
            if terminated or truncated:
                break
        successes.append(reward == 1.0)
        lengths.append(length)
    env.close()
    return float(np.mean(successes)), float(np.mean(lengths))


def pybullet_version() -> str:
    import pybullet

    return f"pybullet API {pybullet.getAPIVersion()}"


def main():
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=3000, help="env steps timed per task")
    parser.add_argument("--episodes", type=int, default=100, help="seeded expert episodes per task")
    parser.add_argument("--samples", type=int, default=20, help="audit samples per task")
    parser.add_argument(
        "--audit-steps", type=int, default=100, help="audit rollout length (the CLI's default)"
    )
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "manipulation.md")
    args = parser.parse_args()

    lines = [
        f"# Manipulation tasks — {datetime.date.today().isoformat()}",
        "",
        f"{provenance(pybullet_version(), precision=ENVS_ONLY)}. "
        "64×64 depth images, action repeat 1, ≤ 100 steps an episode.",
        "",
        "| task | env steps/s (random actions, resets included) | physics ms/step | render ms/frame | "
        f"expert success ({args.episodes} seeded episodes) | expert mean episode length |",
        "|---|---|---|---|---|---|",
    ]
    ok = True
    for task in manipulation.TASKS:
        rate, physics, render = speed(task, args.steps)
        success, length = expert_success(task, args.episodes)
        ok &= rate >= 100 and success >= 0.9
        lines.append(f"| {task} | {rate:.0f} | {physics:.2f} | {render:.2f} | {success:.0%} | {length:.1f} |")
        print(lines[-1], flush=True)
    lines += [
        "",
        "Targets: ≥ 100 env steps/s and ≥ 90 % expert success per task: " + ("met." if ok else "MISSED."),
        "",
    ]
    lines += [
        f"## Symmetry audit ({args.samples} samples, {args.audit_steps} steps; "
        "`python -m envs.audit task=NAME`)",
        "",
        "Rotated scene vs rotated observation at t0, then rollouts from the rotated scene under rotated "
        "actions (see envs/manipulation/equivariance.py).",
    ]
    for task in manipulation.TASKS:
        lines += [
            "", f"**{task}**", "", markdown(manipulation.audit(task, args.samples, 0, args.audit_steps))
        ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
