"""In-domain pretraining of the frozen encoder ψ:

    python -m dreamer.pretrain_encoder task=cartpole_swingup [frames=… steps=… source=policy|states …]


Frames come from a random policy on the task (``pretrain_source=policy``), or from states drawn
across the task's state space (``states``: every joint uniform over its range, at rest) — a random
policy almost never shows the states that earn reward (cartpole's pole upright). The objective is
autoencoding: ψ's 512 pooled
features must let a small decoder reconstruct the frame (at 32×32). We chose it over contrastive
objectives because the world model's target must carry the *state* — where the cart, pole, arm and
target are — and contrastive training with crop/shift augmentations is built to discard exactly
that; reconstruction keeps it, needs no augmentation design, and is stable on a CPU budget. Each
frame is moved by a random element of the task's group, since frame averaging feeds ψ every
transformed view. The result is cached by task and settings (:func:`cache_path`).

Pretraining runs on one CPU thread, whatever the caller's: the convolutions' sums round differently
with the work split over two threads, and 400 Adam steps carry that into every weight (on a 2-core
AMD EPYC three steps already gave other weights at 2 threads than at 1), so a run with ``threads=1``,
one with ``threads=2`` and this command would each have made another ψ. One thread costs ~1.5× the
time on 2 cores (~4 min for the defaults), once per task and settings.
"""
from __future__ import annotations

import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

import cli
import envs
from groups import transform_image

from .config import EncoderConfig, PretrainConfig
from .networks import ConvDecoder
from .observations import ObservationLayout
from .resnet import ResNet18, Upsampled
from .storage import atomic_write


def cache_path(cfg: EncoderConfig, task: str, exact_symmetry: bool = False) -> Path:
    """Where the in-domain encoder of ``task`` made with ``cfg``'s pretraining settings is cached
    (``exact_symmetry``: pretrained on the task's exactly symmetric frames, a key of its own)."""
    look = {"exact_symmetry": True} if exact_symmetry else {}  # the benchmark's look keeps its old keys
    settings = json.dumps({"task": task, **look, **cfg.pretrain_settings()}, sort_keys=True)
    digest = hashlib.sha1(settings.encode()).hexdigest()[:10]
    return Path(cfg.cache_dir).expanduser() / f"{task}-{digest}.pt"


def collect_frames(env, n: int, seed: int, source: str = "policy") -> torch.Tensor:
    """``n`` uint8 frames (n, C, H, W) of ``env`` from uniformly random actions or drawn states."""
    if source == "states" and not hasattr(env.unwrapped, "sample_state"):
        raise cli.UserError(f"pretrain_source=states needs a task whose scene can be drawn (DMC); "
                            f"{type(env.unwrapped).__name__} cannot: use pretrain_source=policy")
    layout = ObservationLayout.of(env.observation_space)
    rng = np.random.default_rng(seed)
    frames, (obs, _) = [], env.reset(seed=seed)
    while len(frames) < n:
        if source == "states":
            env.unwrapped.sample_state(rng)
            obs = env.unwrapped.observe()
        frames.append(layout.pixels(obs["image"]))
        if source == "policy":
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                obs, _ = env.reset()
    return torch.from_numpy(np.stack(frames))


def pretrain(task: str, cfg: EncoderConfig, path: Path, env=None, log=print) -> Path:
    """Train ψ on frames of ``env`` (default: ``task`` built for the purpose) on one thread (see the
    module docstring) and save it to ``path`` (atomically: a crash leaves no half-written file)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        return _pretrain(task, cfg, path, env, log)
    finally:
        torch.set_num_threads(threads)


def _pretrain(task: str, cfg: EncoderConfig, path: Path, env, log) -> Path:
    torch.manual_seed(cfg.seed)
    start = time.perf_counter()
    own = env is None
    env = envs.make(task) if own else env
    try:
        frames = collect_frames(env, cfg.pretrain_frames, cfg.seed, cfg.pretrain_source)
        elements = env.unwrapped.symmetry.group.elements
    finally:
        if own:
            env.close()
    log(f"pretraining the in-domain encoder for {task}: {cfg.pretrain_frames} frames "
        f"({cfg.pretrain_source}), "
        f"{cfg.pretrain_steps} steps, 1 thread")
    net = Upsampled(ResNet18(), cfg.resolution)
    decoder = ConvDecoder(ResNet18.out_dim, (frames.shape[1], 32, 32), depth=16)
    opt = torch.optim.Adam([*net.parameters(), *decoder.parameters()], lr=cfg.pretrain_lr)
    for step in range(cfg.pretrain_steps):
        idx = torch.randint(len(frames), (cfg.pretrain_batch,))
        g = elements[step % len(elements)]
        image = transform_image(g, frames[idx]).float() / 255.0
        target = F.adaptive_avg_pool2d(image, 32)
        loss = F.mse_loss(decoder(net(image)), target)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if step % max(1, cfg.pretrain_steps // 10) == 0 or step == cfg.pretrain_steps - 1:
            elapsed = time.perf_counter() - start
            log(f"  step {step:5d}  reconstruction mse {loss.item():.5f}  ({elapsed:.0f} s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {"state_dict": net.net.state_dict(), "task": task, "settings": cfg.pretrain_settings()}
    atomic_write(path, lambda f: torch.save(state, f))
    log(f"saved {path}")
    return path


def main(argv: list[str]) -> int:
    try:
        options = cli.parse(argv, PretrainConfig, required={"task": "<name>"})
        envs.family(options.task)  # names the valid tasks
        cfg = options.encoder()
        path = cache_path(cfg, options.task)
        if path.is_file():
            print(f"cached: {path}")
            return 0
        pretrain(options.task, cfg, path)
    except cli.UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
