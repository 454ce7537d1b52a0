"""``python -m dreamer.evaluate logdir=runs/cartpole_swingup-equidreamer-0 [episodes=5] [seed=…]``:
the trained agent of a run directory, E episodes with the policy's mode, returns printed as JSON."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

from envs import UserError

from .encoder import EncoderWeightsError
from .train import CHECKPOINT, Setup, evaluate_policy, load_checkpoint, resolve_device

KEYS = ("logdir", "episodes", "seed", "device")


def evaluate(logdir: str, episodes: int = 5, seed: int = 0, device: str = "auto") -> list[float]:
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
        return evaluate_policy(setup, env, episodes, seed=seed)
    finally:
        env.close()


def main(argv: list[str]) -> int:
    try:
        options = {}
        for arg in argv:
            key, sep, value = arg.partition("=")
            if not sep or key not in KEYS:
                raise UserError(f"unknown argument {arg!r}; valid keys: {', '.join(KEYS)}")
            options[key] = value
        if "logdir" not in options:
            raise UserError("give logdir=<run directory>")
        for key in ("episodes", "seed"):
            if key in options:
                if not options[key].isdigit():
                    raise UserError(f"{key} must be a non-negative integer, got {options[key]!r}")
                options[key] = int(options[key])
        returns = evaluate(**options)
    except (UserError, EncoderWeightsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({"returns": returns, "mean": float(np.mean(returns)), "std": float(np.std(returns))}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
