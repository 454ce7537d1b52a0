"""What the frozen encoder knows, and what it costs.

    python benchmarks/encoder_probe.py        # writes benchmarks/results/encoder_probe.md

Linear probe: ridge regression from the frame-averaged embedding of ONE frame to the physical state
(positions and angles as cos/sin; velocities are not in one frame), fitted on frames from 40
random-policy episodes (seeds 0–39) and scored (R²) on 20 other episodes (seeds 1000–1019), for each
weight source (the in-domain encoder pretrained on random-policy frames, and on drawn states).
For cartpole also on upright-pole frames (drawn states with cos θ > 0.9), the states that earn
reward and that a random policy almost never visits; the probe is refitted there, on other
upright frames, since the question is whether the embedding separates those states at all. Many
short episodes, because each reacher episode has its own target position.
The in-domain encoder is pretrained on first use (cached afterwards). Cost: milliseconds per env
step (one frame, all |G| views) for the order-2 and order-4 groups, at 64² and upsampled to 224².
"""
from __future__ import annotations

import argparse
import datetime
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

import envs
from dreamer.config import EncoderConfig
from dreamer.encoder import build_encoder, imagenet_weights
from dreamer.probe import ridge_r2
from groups import D

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above

# physical variables per task, from (physics state [qpos, qvel, act], info)
VARIABLES = {
    "cartpole_swingup": {
        "cart position": lambda s, i: s[0],
        "cos pole": lambda s, i: np.cos(s[1]), "sin pole": lambda s, i: np.sin(s[1]),
    },
    "reacher_easy": {
        "cos shoulder": lambda s, i: np.cos(s[0]), "sin shoulder": lambda s, i: np.sin(s[0]),
        "cos wrist": lambda s, i: np.cos(s[1]), "sin wrist": lambda s, i: np.sin(s[1]),
        "target x": lambda s, i: i["target_position"][0], "target y": lambda s, i: i["target_position"][1],
    },
}


def collect(task: str, seeds, frames_per_seed: int):
    env = envs.make(task)
    rng = np.random.default_rng(0)
    images, targets = [], []
    for seed in seeds:
        obs, info = env.reset(seed=seed)
        for _ in range(frames_per_seed):
            images.append(obs["image"])
            targets.append([f(info["physics_state"], info) for f in VARIABLES[task].values()])
            obs, _, term, trunc, info = env.step(
                rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
            if term or trunc:
                obs, info = env.reset()
    env.close()
    return torch.from_numpy(np.stack(images)), np.array(targets)


def collect_upright(task: str, n: int, seed: int):
    """``n`` frames of drawn scenes with the pole within 25° of upright, and their variables."""
    env = envs.make(task)
    rng = np.random.default_rng(seed)
    images, targets = [], []
    while len(images) < n:
        state = env.unwrapped.sample_state(rng)
        if np.cos(state["physics_state"][1]) > 0.9:
            images.append(env.unwrapped.observe()["image"])
            targets.append([f(state["physics_state"], state) for f in VARIABLES[task].values()])
    env.close()
    return torch.from_numpy(np.stack(images)), np.array(targets)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=60, help="frames per episode (from the start)")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "encoder_probe.md")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

    have_imagenet = imagenet_weights(EncoderConfig())[0] is not None
    sources = {**({"imagenet": EncoderConfig(weights="imagenet")} if have_imagenet else {}),
               "in_domain (policy frames)": EncoderConfig(weights="in_domain"),
               "in_domain (drawn states)": EncoderConfig(weights="in_domain", pretrain_source="states"),
               "random": EncoderConfig(weights="random")}
    lines = [f"# Encoder probe — {datetime.date.today().isoformat()}", "",
             f"{provenance(*torch_details(), precision='float32')}.",
             f"Fit on {40 * args.frames} frames (episodes of seeds 0–39), "
             f"R² on {20 * args.frames} held-out frames "
             "(seeds 1000–1019).",
             "" if have_imagenet else ("ImageNet weights are not available on this machine "
                                       "(no file, no network): not probed."),
             ""]
    for task, names in VARIABLES.items():
        train_x, train_y = collect(task, range(40), args.frames)
        test_x, test_y = collect(task, range(1000, 1020), args.frames)
        group = envs.make(task).unwrapped.symmetry.group
        lines += [f"## {task} ({group})", "", "| weights | " + " | ".join(names) + " |",
                  "|---|" + "---|" * len(names)]
        upright = task == "cartpole_swingup"
        if upright:
            up_train = collect_upright(task, 40 * args.frames, seed=0)
            up_test = collect_upright(task, 20 * args.frames, seed=1)
            lines[-2] += " upright: " + " | upright: ".join(names) + " |"
            lines[-1] += "---|" * len(names)
        for source, cfg in sources.items():
            enc = build_encoder(cfg, group, task)
            r2 = list(ridge_r2(enc(train_x).numpy(), train_y, enc(test_x).numpy(), test_y)[0])
            if upright:
                r2 += list(ridge_r2(enc(up_train[0]).numpy(), up_train[1],
                                    enc(up_test[0]).numpy(), up_test[1])[0])
            lines.append(f"| {source} | " + " | ".join(f"{v:.3f}" for v in r2) + " |")
            print(lines[-1], flush=True)
        lines.append("")

    lines += cost_table()
    write_report("\n".join(lines) + "\n", args.out)
    return 0


def cost_table() -> list[str]:
    """Milliseconds per observation of the frame-averaged encoder, as markdown lines."""
    lines = ["## Cost per env step (one frame through all |G| views, batch 1)", "",
             "| group | 64×64 | upsampled to 224×224 |", "|---|---|---|"]
    frame = torch.randint(0, 256, (1, 3, 64, 64), dtype=torch.uint8)
    for group in (D(1), D(2)):
        row = []
        for resolution in (64, 224):
            enc = build_encoder(EncoderConfig(weights="random", resolution=resolution), group)
            enc(frame)
            times = []
            for _ in range(20):
                t = time.perf_counter()
                enc(frame)
                times.append(time.perf_counter() - t)
            row.append(f"{statistics.median(times) * 1e3:.1f} ms")
        lines.append(f"| {group} (order {group.order}) | " + " | ".join(row) + " |")
    return lines


if __name__ == "__main__":
    sys.exit(main())
