"""Speed and pixel fidelity of the DMC pixel environments, against their speed targets.

    python benchmarks/dmc_speed.py            # prints the table, writes benchmarks/results/dmc_speed.md

Throughput is env steps per second (control steps, action repeat included) of a loop of random
actions with one 64×64 camera-0 frame per agent step (action repeat 2), median over rounds:

- standard: dm_control's suite environment, ``env.step`` twice and ``physics.render(64, 64, camera_id=0)``;
- fast: ``envs.dmc.make(task)`` (the default; see envs/dmc/render.py for what it changes);
- exact: ``envs.dmc.make(task, exact_symmetry=True)``.

The standard loops run first and free their dm_control renderers before any ``mujoco.Renderer``
exists (the two must not alternate in one thread, see ``envs.dmc.render.standard_frames``). Pixel
fidelity: the fast frames of sampled scenes against dm_control's own frames of the same scenes.
"""
from __future__ import annotations

import argparse
import datetime
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from dm_control import suite  # noqa: E402

sys.path.insert(0, str(Path(__file__).parent))
from common import ENVS_ONLY, provenance, write_report  # noqa: E402

import envs.dmc as dmc  # noqa: E402
import envs.dmc.render  # noqa: E402
from envs.dmc.domains import SPLIT, set_scene  # noqa: E402
from envs.dmc.equivariance import sample_states  # noqa: E402
from envs.dmc.render import standard_frames  # noqa: E402

REPEAT = 2
TARGETS = {"cartpole_swingup": 250, "cup_catch": 100}  # target env steps/s on the 2-core CPU
# Cheaper renderings NOT used by default, measured so that their cost in pixels is known; each is
# applied on top of the library's default rendering (mujoco.Renderer, offscreen buffer the frame's size).
DEFAULT_SHADOW = envs.dmc.render.SHADOW_SIZE
CUTS = {
    f"default (shadow map {DEFAULT_SHADOW}², 4× MSAA)": {},
    "shadow map 256²": {"shadowsize": 256},
    "shadow map 128²": {"shadowsize": 128},
    "floor grid 2× coarser (¼ of its triangles)": {"floor": 2.0},
    "shadow map 256² + floor grid 2× coarser": {"shadowsize": 256, "floor": 2.0},
    "no floor reflection": {"reflection": False},
    "no MSAA": {"offsamples": 0},
}


def rate(loop, rounds: int, agent_steps: int) -> float:
    """Median env steps/s of ``loop(agent_steps)`` over ``rounds`` after one warm-up round."""
    loop(agent_steps)
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        loop(agent_steps)
        times.append(time.perf_counter() - start)
    return REPEAT * agent_steps / statistics.median(times)


def standard_rate(task: str, rounds: int, agent_steps: int) -> tuple[float, float]:
    start = time.perf_counter()
    env = suite.load(*SPLIT[task], task_kwargs={"random": 0})
    env.reset()
    env.physics.render(64, 64, camera_id=0)
    first = time.perf_counter() - start
    rng = np.random.default_rng(0)
    spec = env.action_spec()

    def loop(n):
        for _ in range(n):
            action = rng.uniform(-1, 1, spec.shape)
            for _ in range(REPEAT):
                if env.step(action).last():
                    env.reset()
            env.physics.render(64, 64, camera_id=0)

    result = rate(loop, rounds, agent_steps)
    env.physics.free()
    return result, first


def env_rate(task: str, rounds: int, agent_steps: int, **options) -> tuple[float, float]:
    start = time.perf_counter()
    env = dmc.make(task, action_repeat=REPEAT, **options)
    env.reset(seed=0)
    first = time.perf_counter() - start
    env.action_space.seed(0)

    def loop(n):
        for _ in range(n):
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                env.reset()

    result = rate(loop, rounds, agent_steps)
    env.close()
    return result, first


def fidelity(task: str, samples: int) -> tuple[float, float, int]:
    """(mean |fast − standard| on 0–255, % of pixels changed, largest channel error)."""
    env = dmc.make(task)
    states = sample_states(env.unwrapped, samples, seed=0)
    frames = []
    for state in states:
        env.unwrapped.set_state(state)
        frames.append(env.render())
    env.close()
    diff = np.abs(np.array(frames, np.int64) - standard_frames(task, states))
    return float(diff.mean()), float(100 * (diff > 0).any(-1).mean()), int(diff.max())


def cut_costs(task: str, samples: int, rounds: int) -> dict[str, tuple[float, float, float]]:
    """For each of ``CUTS``: (median ms per frame, MAE against the standard frames, % of pixels changed).
    The variants render in turn, frame by frame, so that drift in the machine's speed hits all alike."""
    sampler = dmc.make(task)
    states = sample_states(sampler.unwrapped, samples, seed=0)
    sampler.close()
    reference = standard_frames(task, states)
    variants = {}
    for name, cut in CUTS.items():
        env = suite.load(*SPLIT[task], task_kwargs={"random": 0})
        env.reset()
        model = env.physics.model.ptr
        model.vis.quality.shadowsize = cut.get("shadowsize", DEFAULT_SHADOW)
        model.vis.global_.offwidth = model.vis.global_.offheight = 64
        model.vis.quality.offsamples = cut.get("offsamples", model.vis.quality.offsamples)
        model.geom_size[model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE, 2] *= cut.get("floor", 1.0)
        variants[name] = (env.physics, mujoco.Renderer(model, 64, 64), cut.get("reflection", True))
    frames = {name: [] for name in CUTS}
    times = {name: [] for name in CUTS}
    for k in range(rounds + 1):  # round 0 warms up and keeps the frames
        for state in states:
            for name, (physics, renderer, reflection) in variants.items():
                set_scene(physics, None, state)
                start = time.perf_counter()
                renderer.update_scene(physics.data.ptr, camera=0)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = reflection
                frame = renderer.render()
                if k == 0:
                    frames[name].append(frame)
                else:
                    times[name].append(time.perf_counter() - start)
    out = {}
    for name, (_, renderer, _) in variants.items():
        renderer.close()
        diff = np.abs(np.array(frames[name], np.int64) - reference)
        out[name] = (
            1e3 * statistics.median(times[name]), float(diff.mean()), float(100 * (diff > 0).any(-1).mean())
        )
    return out


def arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--agent-steps", type=int, default=100, help="agent steps per round")
    parser.add_argument("--samples", type=int, default=20, help="scenes for the pixel comparison")
    parser.add_argument("--shadow-size", type=int, default=envs.dmc.render.SHADOW_SIZE,
                        help="shadow map of the fast and exact envs (to weigh another default)")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "dmc_speed.md")
    return parser.parse_args()


def main() -> int:
    args = arguments()
    envs.dmc.render.SHADOW_SIZE = args.shadow_size

    tasks = dmc.PAPER_TASKS
    standard = {task: standard_rate(task, args.rounds, args.agent_steps) for task in tasks}
    fast = {task: env_rate(task, args.rounds, args.agent_steps) for task in tasks}
    exact = {task: env_rate(task, args.rounds, args.agent_steps, exact_symmetry=True) for task in tasks}
    pixels = {task: fidelity(task, args.samples) for task in tasks}
    cut_task = "cartpole_swingup"
    cuts = cut_costs(cut_task, args.samples, args.rounds)

    ok = all(fast[task][0] >= target for task, target in TARGETS.items())
    lines = [
        f"# DMC environments: speed and pixel fidelity — {datetime.date.today().isoformat()}",
        "",
        provenance(f"{os.cpu_count()} cores", "MUJOCO_GL=" + os.environ["MUJOCO_GL"], precision=ENVS_ONLY)
        + ".",
        "",
        f"Env steps/s with action repeat {REPEAT} and one 64×64 frame per agent step "
        f"(median of {args.rounds} rounds "
        f"of {args.agent_steps} agent steps); first frame = construction + reset + first render.",
        "",
        "| task | standard (suite env + `physics.render`) | fast (default) | target | exact symmetry | "
        "first frame, standard / fast | fast vs standard frames: MAE / pixels changed / max |",
        "|---|---|---|---|---|---|---|",
    ]
    for task in tasks:
        mae, changed, worst = pixels[task]
        target = f"≥ {TARGETS[task]}" if task in TARGETS else ""
        lines.append(
            f"| {task} | {standard[task][0]:.0f} | {fast[task][0]:.0f} | {target} | {exact[task][0]:.0f} | "
            f"{standard[task][1]:.2f} s / {fast[task][1]:.2f} s | {mae:.3f} / {changed:.2f} % / {worst} |"
        )
    lines += [
        "",
        f"Pixel comparison over {args.samples} scenes per task (0–255 scale, all three channels).",
        "",
        f"Cheaper renderings of {cut_task} that the default does not use (frame = `update_scene` + `render`, "
        f"median over {args.rounds} × {args.samples} frames; pixels against the same standard frames):",
        "",
        "| rendering | ms per frame | MAE | pixels changed |",
        "|---|---|---|---|",
        *[
            f"| {name} | {ms:.2f} | {mae:.3f} | {changed:.2f} % |"
            for name, (ms, mae, changed) in cuts.items()
        ],
        "",
        "All targets met." if ok else "Targets missed: " + ", ".join(
            f"{task} ({fast[task][0]:.0f} < {target})"
            for task, target in TARGETS.items()
            if fast[task][0] < target
        ),
    ]
    write_report("\n".join(lines) + "\n", args.out)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
