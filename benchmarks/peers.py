"""One update of an installable peer, timed beside ours: SheepRL's DreamerV3.

    python benchmarks/peers.py --precision float32 --rounds 5 --threads 2   # prints one JSON line

SheepRL cannot share an environment with EquiDreamer: its hydra-core 1.3 pins omegaconf < 2.4, and
our command-line parser needs omegaconf 2.4. So it lives in a venv of its own, and
``benchmarks/dreamer_speed.py --peer-python <venv>/bin/python`` runs this script there, after its own
contenders, in the same run on the same machine::

    python -m venv /opt/peers && /opt/peers/bin/pip install torch==2.13.0 sheeprl==0.8.4

SheepRL's own DMC experiment from pixels (``exp=dreamer_v3_dmc_walker_walk``: model size S, 64 × 64
frames), set to cartpole's one action and to our batch, 16 sequences of 64 steps; one call of its
``train`` (world model, imagination of its horizon 15 from every posterior state, actor and critic)
on a batch of random frames, actions and rewards — the cost of an update does not depend on the
values. Precision through Fabric: ``32-true`` or ``bf16-mixed``. SheepRL's ``torch.compile`` option
stays at its default (off), as ours.
"""
from __future__ import annotations

import argparse
import json
import statistics
import time

import torch

EXPERIMENT = "dreamer_v3_dmc_walker_walk"
FABRIC_PRECISION = {torch.float32: "32-true", torch.bfloat16: "bf16-mixed"}


def sheeprl_dreamer_v3(dtype: torch.dtype, rounds: int, batch: int = 16, length: int = 64,
                       actions: int = 1) -> dict:
    """Median seconds of one SheepRL DreamerV3 update (after 2 warm-up updates), its matrix-product
    FLOPs (torch's counter, as for ours) and its parameter count."""
    import gymnasium as gym
    import hydra
    import numpy as np
    from hydra import compose, initialize_config_module
    from lightning import Fabric
    from omegaconf import OmegaConf
    from sheeprl.algos.dreamer_v3.agent import build_agent
    from sheeprl.algos.dreamer_v3.dreamer_v3 import train
    from sheeprl.algos.dreamer_v3.utils import Moments
    from sheeprl.utils.utils import dotdict
    from torch.utils.flop_counter import FlopCounterMode

    overrides = [f"exp={EXPERIMENT}", "env.wrapper.domain_name=cartpole", "env.wrapper.task_name=swingup",
                 "env.screen_size=64", f"algo.per_rank_batch_size={batch}",
                 f"algo.per_rank_sequence_length={length}", "metric.log_level=0", "fabric.accelerator=cpu",
                 f"fabric.precision={FABRIC_PRECISION[dtype]}"]
    with initialize_config_module("sheeprl.configs", version_base="1.3"):
        cfg = dotdict(OmegaConf.to_container(compose("config", overrides=overrides), resolve=True))
    fabric = Fabric(accelerator="cpu", devices=1, precision=cfg.fabric.precision)
    obs_space = gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (3, 64, 64), np.uint8)})
    world_model, actor, critic, target_critic, _ = build_agent(fabric, (actions,), True, cfg, obs_space)
    optimizers = [
        hydra.utils.instantiate(cfg.algo[part].optimizer, params=module.parameters(), _convert_="all")
        for part, module in (("world_model", world_model), ("actor", actor), ("critic", critic))
    ]
    optimizers = fabric.setup_optimizers(*optimizers)
    m = cfg.algo.actor.moments
    moments = Moments(m.decay, m.max, m.percentile.low, m.percentile.high)
    data = {
        "rgb": torch.randint(0, 256, (length, batch, 3, 64, 64)).float(),
        "actions": torch.rand(length, batch, actions) * 2 - 1,
        "rewards": torch.rand(length, batch, 1),
        "terminated": torch.zeros(length, batch, 1),
        "truncated": torch.zeros(length, batch, 1),
        "is_first": torch.zeros(length, batch, 1),
    }

    def update():
        start = time.perf_counter()
        batch_data = {k: v.clone() for k, v in data.items()}  # train marks the first step of each sequence
        train(fabric, world_model, actor, critic, target_critic, *optimizers, batch_data, None, cfg, True,
              (actions,), moments)
        return time.perf_counter() - start

    for _ in range(2):
        update()
    seconds = statistics.median(update() for _ in range(rounds))
    with FlopCounterMode(display=False) as counter:
        update()
    params = sum(p.numel() for module in (world_model, actor, critic) for p in module.parameters())
    import sheeprl

    return {"seconds": seconds, "flops": counter.get_total_flops(), "parameters": params,
            "version": f"sheeprl {sheeprl.__version__}, torch {torch.__version__}"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--precision", choices=("float32", "bfloat16"), default="float32")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--length", type=int, default=64)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    result = sheeprl_dreamer_v3(getattr(torch, args.precision), args.rounds, args.batch, args.length)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
