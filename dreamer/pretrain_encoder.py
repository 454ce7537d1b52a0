"""In-domain pretraining of the frozen encoder ψ: ``python -m dreamer.pretrain_encoder task=cartpole_swingup``.

Frames come from a random policy on the task (``pretrain_source=policy``), or from states drawn
across the task's state space (``states``: every joint uniform over its range, at rest) — a random
policy almost never shows the states that earn reward (cartpole's pole upright). The objective is autoencoding: ψ's 512 pooled
features must let a small decoder reconstruct the frame (at 32×32). We chose it over contrastive
objectives because the world model's target must carry the *state* — where the cart, pole, arm and
target are — and contrastive training with crop/shift augmentations is built to discard exactly
that; reconstruction keeps it, needs no augmentation design, and is stable on a CPU budget. Each
frame is moved by a random element of the task's group, since frame averaging feeds ψ every
transformed view. The result is cached by task and settings (``dreamer.encoder.cache_path``).
"""
from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

import envs
from groups import transform_image

from .encoder import EncoderConfig, Upsampled, cache_path
from .networks import ConvDecoder
from .observations import ObservationLayout
from .resnet import ResNet18


def collect_frames(task: str, n: int, seed: int, source: str = "policy") -> tuple[torch.Tensor, "object"]:
    """``n`` uint8 frames (n, C, H, W) from uniformly random actions or drawn states, and the task's symmetry."""
    env = envs.make(task)
    try:
        if source == "states" and not hasattr(env.unwrapped, "sample_state"):
            raise envs.UserError(f"pretrain_source=states needs a task whose scene can be drawn (DMC); {task} "
                                 "cannot: use pretrain_source=policy")
        layout = ObservationLayout.of(env.observation_space)
        rng = np.random.default_rng(seed)
        frames, (obs, _) = [], env.reset(seed=seed)
        while len(frames) < n:
            if source == "states":
                env.unwrapped.sample_state(rng)
                obs = env.unwrapped.observe()
            frames.append(layout.pixels(obs["image"]))
            if source == "policy":
                obs, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))
                if terminated or truncated:
                    obs, _ = env.reset()
        return torch.from_numpy(np.stack(frames)), env.unwrapped.symmetry
    finally:
        env.close()


def pretrain(task: str, cfg: EncoderConfig, path: Path, log=print) -> Path:
    """Train ψ on ``task`` and save it to ``path`` (atomically: a crash leaves no half-written file)."""
    torch.manual_seed(cfg.seed)
    start = time.perf_counter()
    frames, symmetry = collect_frames(task, cfg.pretrain_frames, cfg.seed, cfg.pretrain_source)
    log(f"pretraining the in-domain encoder for {task}: {cfg.pretrain_frames} frames ({cfg.pretrain_source}), "
        f"{cfg.pretrain_steps} steps")
    net = Upsampled(ResNet18(), cfg.resolution)
    decoder = ConvDecoder(ResNet18.out_dim, (frames.shape[1], 32, 32), depth=16)
    params = [*net.parameters(), *decoder.parameters()]
    opt = torch.optim.Adam(params, lr=cfg.pretrain_lr)
    elements = symmetry.group.elements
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
            log(f"  step {step:5d}  reconstruction mse {loss.item():.5f}  ({time.perf_counter() - start:.0f} s)")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".tmp{os.getpid()}")
    torch.save({"state_dict": net.net.state_dict(), "task": task, "settings": cfg.pretrain_settings()}, tmp)
    os.replace(tmp, path)
    log(f"saved {path}")
    return path


def main(argv: list[str]) -> int:
    fields = {f: type(getattr(EncoderConfig(), f)) for f in EncoderConfig.pretrain_settings(EncoderConfig())}
    fields.update(cache_dir=str)
    fields.update(pretrain_source=str)
    names = {"frames": "pretrain_frames", "steps": "pretrain_steps", "batch": "pretrain_batch", "lr": "pretrain_lr",
             "source": "pretrain_source"}
    options, task = {}, None
    try:
        for arg in argv:
            key, sep, value = arg.partition("=")
            if not sep:
                raise ValueError(f"arguments are key=value, got {arg!r}")
            if key == "task":
                task = value
                continue
            name = names.get(key, key)
            if name not in fields:
                raise ValueError(f"unknown key {key!r}; valid: task, {', '.join(sorted({*names, 'resolution', 'seed', 'cache_dir'}))}")
            try:
                options[name] = fields[name](value)
            except ValueError:
                raise ValueError(f"{key} must be {fields[name].__name__}, got {value!r}") from None
        if task is None:
            raise ValueError("give task=<name>")
        if task not in envs.tasks():
            raise ValueError(f"unknown task {task!r}; valid tasks: {', '.join(sorted(envs.tasks()))}")
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    try:
        cfg = EncoderConfig(weights="in_domain", **options)
        path = cache_path(cfg, task)
        if path.is_file():
            print(f"cached: {path}")
            return 0
        pretrain(task, cfg, path)
    except (ValueError, envs.UserError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
