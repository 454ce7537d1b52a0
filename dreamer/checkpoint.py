"""The checkpoint of a run: ``<logdir>/checkpoint.pt``, everything a resume needs.

It holds tensors and plain data only, so any entry point loads it with ``weights_only`` (a pickled
class would name the module that saved it, ``__main__`` for the CLI): the settings as a dict, the
counters, the agent's and optimisers' state, the random states and how many replay steps it covers
(the replay itself lives in ``<logdir>/replay/``). ``format`` numbers the layout; a checkpoint
without it is format 1, whose RSSM weights had older names (:data:`RENAMED`): they are renamed on load.
Formats 1 and 2 predate ``model.field_multiple`` and were made with field counts rounded plainly: they
load with ``field_multiple=1``, the sizes their weights have.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import torch

from cli import UserError

from .config import TrainConfig
from .storage import atomic_write

CHECKPOINT = "checkpoint.pt"
WEIGHTS = "weights.pt"  # the agent alone, as dreamer.export writes it; loaded by the same load()
FORMAT = 3
# the settings a checkpoint must share with the command that resumes it
COMPARED = ("task", "agent", "action_repeat", "exact_symmetry", "model", "encoder", "batch", "length",
            "capacity")
# format 1 → 2: the RSSM's GRU input and posterior layers took the names of what they compute
RENAMED = {".rssm.img_in_": ".rssm.gru_in_", ".rssm.post_": ".rssm.posterior_"}


class TrainingStopped(RuntimeError):
    """The run cannot go on (diverged, or its files cannot be written); one line for the user."""


def save(path: Path, cfg: TrainConfig, counters: dict, agent, rng, replay, device: torch.device) -> None:
    """Write the checkpoint atomically (a crash leaves the previous one whole), after flushing the
    replay; then delete the replay chunks it no longer needs."""
    if not all(torch.isfinite(p).all() for p in agent.parameters()):  # unreachable while updates are guarded
        raise TrainingStopped(f"refusing to overwrite {path} with non-finite weights")
    replay.flush()
    optimizers = {k: o.state_dict() for k, o in agent.optimizers().items()}
    state = {"format": FORMAT, "config": dataclasses.asdict(cfg), "counters": dict(counters),
             "agent": agent.state_dict(), "optimizers": optimizers, "rng": rng_state(rng, device),
             "replay_total": replay.total}
    atomic_write(path, lambda f: torch.save(state, f))
    replay.prune(replay.total)  # only now: until the new checkpoint is durable the old one may be resumed


def load(path: Path, cfg: TrainConfig | None = None) -> dict:
    """The checkpoint at ``path`` with its config as a :class:`TrainConfig`; a UserError (one line) if it
    is unreadable, of a newer format, or (given ``cfg``) made with other settings than ``cfg``."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        version = ckpt.get("format", 1)
    except Exception as e:  # noqa: BLE001 - any unreadable checkpoint is the same user-facing error
        raise UserError(f"checkpoint {path} is corrupt or unreadable ({type(e).__name__}); "
                        "delete it or choose another logdir") from None
    if version > FORMAT:
        raise UserError(f"checkpoint {path} has format {version}, newer than this code reads ({FORMAT}); "
                        "update EquiDreamer to resume or evaluate it")
    if version == 1 and isinstance(ckpt.get("agent"), dict):
        ckpt["agent"] = {_renamed(k): v for k, v in ckpt["agent"].items()}
    try:
        if version <= 2:
            ckpt["config"]["model"].setdefault("field_multiple", 1)
        ckpt["config"] = TrainConfig.from_dict(ckpt["config"])
        ckpt["counters"], ckpt["agent"]  # noqa: B018 - a truncated file fails here
    except Exception as e:  # noqa: BLE001 - as above
        raise UserError(f"checkpoint {path} is corrupt or unreadable ({type(e).__name__}); "
                        "delete it or choose another logdir") from None
    if cfg is not None:
        mine, theirs = dataclasses.asdict(cfg), dataclasses.asdict(ckpt["config"])
        diff = [k for k in COMPARED if mine[k] != theirs[k]]
        if diff:
            raise UserError(f"checkpoint {path} was made with other settings ({', '.join(diff)}); "
                            "use the same settings or another logdir")
    return ckpt


def _renamed(key: str) -> str:
    for old, new in RENAMED.items():
        key = key.replace(old, new)
    return key


def restore(ckpt: dict, agent, rng, replay, device: torch.device) -> dict:
    """Put a loaded checkpoint's weights, optimiser states, random states and replay back; returns its
    counters. An unreadable replay chunk is a UserError naming it."""
    agent.load_state_dict(ckpt["agent"])
    for name, opt in agent.optimizers().items():
        opt.load_state_dict(ckpt["optimizers"][name])
    torch.set_rng_state(ckpt["rng"]["torch"])
    if device.type == "cuda" and "cuda" in ckpt["rng"]:
        torch.cuda.set_rng_state(ckpt["rng"]["cuda"], device)
    rng.bit_generator.state = ckpt["rng"]["numpy"]
    try:
        replay.restore(total=ckpt["replay_total"])
    except ValueError as e:
        raise UserError(str(e)) from None
    return ckpt["counters"]


def rng_state(rng, device: torch.device) -> dict:
    """torch's, CUDA's (on a GPU) and the run's numpy random states."""
    state = {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state
