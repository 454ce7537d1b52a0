"""``python -m dreamer.evaluate logdir=runs/cartpole_swingup-equidreamer-0 [episodes=5] [seed=…] [video=…]``:
the trained agent of a run directory, E episodes with the policy's mode, returns printed as JSON;
``video=eval.gif`` also writes the first episode as a GIF (:mod:`dreamer.video`)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from envs import UserError, key_values

from .encoder import EncoderWeightsError
from .train import CHECKPOINT, Setup, evaluate_policy, load_checkpoint, resolve_device

KEYS = ("logdir", "episodes", "seed", "device", "video")


def evaluate(logdir: str, episodes: int = 5, seed: int = 0, device: str = "auto", video: str | None = None) -> list[float]:
    path = Path(logdir) / CHECKPOINT
    if not path.is_file():
        raise UserError(f"no checkpoint in {logdir} (expected {path}); train first with python -m dreamer.train")
    ckpt = load_checkpoint(path)
    cfg = ckpt["config"]
    torch.set_num_threads(cfg.threads)
    setup = Setup(cfg, resolve_device(device), log=lambda m: print(m, file=sys.stderr))
    setup.agent.load_state_dict(ckpt["agent"])
    env = setup.make_env()
    try:
        return evaluate_policy(setup, env, episodes, seed=seed, video=None if video is None else Path(video))
    finally:
        env.close()


def main(argv: list[str]) -> int:
    try:
        options: dict = key_values(argv, KEYS)
        if "logdir" not in options:
            raise UserError("give logdir=<run directory>")
        for key in ("episodes", "seed"):
            if key in options:
                if not options[key].isdigit() or (key == "episodes" and int(options[key]) < 1):
                    raise UserError(f"{key} must be a {'positive' if key == 'episodes' else 'non-negative'} integer, "
                                    f"got {options[key]!r}")
                options[key] = int(options[key])
        returns = evaluate(**options)
    except (UserError, EncoderWeightsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    report = {"returns": returns, "mean": float(np.mean(returns)), "std": float(np.std(returns))}
    if "video" in options:
        report["video"] = options["video"]
    print(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
