"""Training: ``python -m dreamer.train task=acrobot_swingup [agent=… seed=… steps=… key=value …]``.

Algorithm 1 (app. D.2): a random-policy prefill, then environment steps interleaved with updates
(world model, imagination, actor-critic) at ``train_ratio`` replayed steps per agent step.

Counting: ``steps`` are *environment* steps, the unit of the DMC "100k steps" benchmarks; an
agent (policy) step is ``action_repeat`` environment steps. ``train_ratio`` is DreamerV3's: replayed
steps per agent step, so 512 with batch 16 × 64 is one update every 2 agent steps (≈ 25k updates per
100k environment steps at repeat 2).

Overrides use OmegaConf's ``key=value`` dotlist syntax against the typed :class:`TrainConfig`
(nested ``model.*`` and ``encoder.*``); an unknown key or a bad value exits with status 2, one line
naming the valid choices, and writes nothing. Rerunning a command with the same ``logdir`` resumes
from its last checkpoint (model, optimisers, replay, counters, random states).
"""
from __future__ import annotations

import dataclasses
import datetime
import json
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np
import torch

import envs
from envs import UserError

from .agent import make_agent
from .config import AGENTS, RECIPES, ModelConfig, recipe
from .encoder import EncoderConfig, EncoderWeightsError, build_encoder
from .provenance import code_version, machine
from .replay import Replay
from .runtime import PRECISIONS, configure, resolve_device, resolve_precision
from .storage import StorageError, atomic_write, read_jsonl
from .video import write_gif

CHECKPOINT = "checkpoint.pt"


class TrainingStopped(RuntimeError):
    """The run cannot go on (diverged, or its files cannot be written); one line for the user."""


@dataclass
class TrainConfig:
    task: str = "cartpole_swingup"
    agent: str = "equidreamer"
    seed: int = 0
    steps: int = 100_000            # environment steps (action repeat included)
    action_repeat: Optional[int] = None  # None: the task's own (DMC 2, manipulation 1)
    prefill: int = 5_000            # environment steps of uniformly random actions before training
    train_ratio: float = 512.0      # replayed steps per agent step
    batch: int = 16
    length: int = 64
    capacity: int = 500_000         # replay capacity in agent steps
    eval_every: int = 10_000        # environment steps
    eval_episodes: int = 5
    eval_video: bool = False        # a GIF of each evaluation's first episode in <logdir>/videos/
    checkpoint_every: int = 10_000  # environment steps
    log_every: int = 1_000          # environment steps
    logdir: str = ""                # default runs/<task>-<agent>-<seed>
    device: str = "auto"            # auto: cuda when available, else cpu
    # float32 | bfloat16 | auto (bf16 where the device multiplies natively in it). float32 stays the
    # default until a learning A/B shows that bf16 learns as float32 does.
    precision: str = "float32"
    threads: int = 2                # CPU threads for torch
    progress: bool = True
    # the model settings start from this recipe (dreamer.config.RECIPES); model.* keys then override them
    recipe: str = "paper_table2"
    # gradient norm of each world-model loss term on the RSSM, at every log_every (5 extra backwards)
    diagnose: bool = True
    # an update whose loss or gradient is NaN or infinite is skipped (weights untouched) and counted;
    # this many in a row stop the run, naming the last good checkpoint
    max_nonfinite: int = 20
    model: ModelConfig = field(default_factory=ModelConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)


def parse(argv: list[str]) -> TrainConfig:
    """Overrides → a validated config; UserError (one line) for anything wrong."""
    from omegaconf import OmegaConf
    from omegaconf.errors import ConfigKeyError, OmegaConfBaseException

    for arg in argv:
        if "=" not in arg:
            raise UserError(f"arguments are key=value, got {arg!r}")
    chosen = [arg.partition("=")[2] for arg in argv if arg.partition("=")[0] == "recipe"]
    name = chosen[-1] if chosen else TrainConfig.recipe
    if name not in RECIPES:
        raise UserError(f"unknown recipe {name!r}; valid: {', '.join(RECIPES)}")
    base = OmegaConf.structured(TrainConfig(recipe=name, model=recipe(name)))
    OmegaConf.set_readonly(base, False)
    try:
        merged = OmegaConf.merge(base, OmegaConf.from_dotlist(argv))
        cfg = OmegaConf.to_object(merged)
    except ConfigKeyError as e:
        # OmegaConf says "Key 'unitz' not in 'ModelConfig'": name the valid keys of that section
        found = re.search(r"Key '([^']+)' not in '(\w+)'", str(e))
        key, owner = found.groups() if found else (str(e), "TrainConfig")
        sections = {type(getattr(TrainConfig(), f.name)).__name__: f.name for f in dataclasses.fields(TrainConfig)
                    if dataclasses.is_dataclass(getattr(TrainConfig(), f.name))}
        section = sections.get(owner)
        valid = dataclasses.fields(getattr(TrainConfig(), section) if section else TrainConfig)
        raise UserError(f"unknown key {key!r}; valid keys{' of ' + section if section else ''}: "
                        f"{', '.join(f.name for f in valid)}") from None
    except (OmegaConfBaseException, ValueError) as e:
        raise UserError(str(e).splitlines()[0]) from None
    if cfg.agent not in AGENTS:
        raise UserError(f"unknown agent {cfg.agent!r}; valid: {', '.join(AGENTS)}")
    if cfg.task not in envs.tasks():
        raise UserError(f"unknown task {cfg.task!r}; valid tasks: {', '.join(sorted(envs.tasks()))}")
    if cfg.device not in ("auto", "cpu") and not cfg.device.startswith("cuda"):
        raise UserError(f"device must be auto, cpu or cuda[:N], got {cfg.device!r}")
    if cfg.precision not in PRECISIONS:
        raise UserError(f"precision must be one of {', '.join(PRECISIONS)}, got {cfg.precision!r}")
    for name in ("steps", "batch", "length", "capacity", "eval_every", "checkpoint_every", "log_every", "action_repeat",
                 "max_nonfinite"):
        if getattr(cfg, name) is not None and getattr(cfg, name) < 1:
            raise UserError(f"{name} must be >= 1, got {getattr(cfg, name)}")
    return cfg


class Setup:
    """Environment factory, agent, frozen encoder and replay spec for a config (shared with evaluate)."""

    def __init__(self, cfg: TrainConfig, device: torch.device, log=print):
        self.cfg, self.device = cfg, device
        self.compute_dtype = resolve_precision(cfg.precision, device)
        self.agent = make_agent(cfg.task, cfg.agent, cfg.model, compute_dtype=self.compute_dtype).to(device)
        self.layout = self.agent.layout
        self.action_dim = self.agent.symmetry.action.dim
        self.encoder = None
        if cfg.agent != "dreamerv3":  # embeddings from the frozen encoder, computed once per observation
            self.encoder = build_encoder(cfg.encoder, self.agent.symmetry.group, cfg.task, log=log).to(device)
            self.obs_spec = {"embed": ((self.encoder.rho_out.dim,), np.float16)}
        else:
            self.obs_spec = {"image": (self.layout.image_shape, np.uint8)}
        self.obs_spec.update(self.layout.vector_spec())

    def make_env(self):
        return envs.make(self.cfg.task, action_repeat=self.cfg.action_repeat)

    def observe(self, obs: dict) -> dict[str, np.ndarray]:
        """What the replay and the policy get for one observation: the image's embedding (or the
        uint8 frame, for DreamerV3) and the vectors."""
        pixels = self.layout.pixels(obs["image"])
        if self.encoder is None:
            image = {"image": pixels}
        else:
            with self.agent.autocast():
                embed = self.encoder(torch.from_numpy(pixels[None]))[0]
            image = {"embed": embed.half().cpu().numpy()}
        return {**image, **{k: np.asarray(obs[k], np.float32) for k in self.layout.vectors}}

    def obs_batch(self, x: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
        return {k: torch.from_numpy(np.asarray(v)[None]).to(self.device) for k, v in x.items()}


class Policy:
    """The acting side of the agent: keeps the posterior state and the previous action of one env."""

    def __init__(self, setup: Setup):
        self.setup, self.state, self.prev_action = setup, None, np.zeros(setup.action_dim, np.float32)

    def reset(self) -> None:
        self.state, self.prev_action = None, np.zeros_like(self.prev_action)

    def __call__(self, x: dict[str, np.ndarray], is_first: bool, explore: bool) -> np.ndarray:
        agent, device = self.setup.agent, self.setup.device
        prev = torch.from_numpy(self.prev_action[None]).to(device)
        action, self.state = agent.act(self.setup.obs_batch(x), prev, torch.tensor([float(is_first)], device=device),
                                       self.state, explore)
        self.prev_action = action[0].cpu().numpy()
        return self.prev_action


def evaluate_policy(setup: Setup, env, episodes: int, seed: int, video: Path | None = None,
                    on_step=None) -> list[float]:
    """Returns of ``episodes`` episodes with the policy's mode (no exploration noise); with
    ``video``, the first episode's observations are written there as a GIF. ``on_step(episode,
    state, reward)``, if given, sees each posterior state s_t and the reward r_{t+1} its action earned."""
    setup.agent.eval()
    actor, returns, frames = Policy(setup), [], []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        actor.reset()
        total, first, done = 0.0, True, False
        while not done:
            if video is not None and episode == 0:
                frames.append(setup.layout.pixels(obs["image"]))
            action = actor(setup.observe(obs), first, explore=False)
            obs, reward, terminated, truncated, _ = env.step(action)
            if on_step is not None:
                on_step(episode, actor.state, float(reward))
            total, first, done = total + reward, False, terminated or truncated
        returns.append(total)
    if video is not None:
        frames.append(setup.layout.pixels(obs["image"]))
        write_gif(frames, video, fps=env.metadata.get("render_fps") or 10)
    return returns


class Logger:
    """Metrics as JSON lines (metrics.jsonl) and TensorBoard scalars (tb/). Every row carries
    ``wall_s``, the run's training time so far (summed over resumed sittings, pauses excluded).

    Resuming from a checkpoint at ``resume_step`` drops what was logged after it (the steps a
    killed run lost and will redo), so each step appears once in both logs."""

    def __init__(self, logdir: Path, wall_s: float = 0.0, resume_step: int | None = None):
        from torch.utils.tensorboard import SummaryWriter

        path = logdir / "metrics.jsonl"
        if resume_step is not None and path.exists():
            kept = "".join(json.dumps(row) + "\n" for row in read_jsonl(path) if row["env_steps"] <= resume_step)
            atomic_write(path, lambda f: f.write(kept.encode()))
        self.file = open(path, "a")
        self.tb = SummaryWriter(str(logdir / "tb"), purge_step=None if resume_step is None else resume_step + 1)
        self.wall_offset, self.start = wall_s, time.perf_counter()

    def wall_s(self) -> float:
        return self.wall_offset + time.perf_counter() - self.start

    def write(self, env_steps: int, metrics: dict) -> None:
        row = {"env_steps": env_steps, "wall_s": round(self.wall_s(), 2), **{k: float(v) for k, v in metrics.items()}}
        self.file.write(json.dumps(row) + "\n")
        self.file.flush()
        for k, v in row.items():
            if k not in ("env_steps", "wall_s"):
                self.tb.add_scalar(k, v, env_steps)

    def close(self) -> None:
        self.file.close()
        self.tb.close()


def _comparable(cfg: TrainConfig) -> dict:
    """The settings a checkpoint must share with the command that resumes it."""
    d = dataclasses.asdict(cfg)
    return {k: d[k] for k in ("task", "agent", "action_repeat", "model", "encoder", "batch", "length", "capacity")}


def config_from_dict(d: dict) -> TrainConfig:
    """The inverse of ``dataclasses.asdict`` for a TrainConfig (how checkpoints store it)."""
    return TrainConfig(**{**d, "model": ModelConfig(**d["model"]), "encoder": EncoderConfig(**d["encoder"])})


def load_checkpoint(path: Path, cfg: TrainConfig | None = None) -> dict:
    """A checkpoint holds tensors and plain data only (loadable with ``weights_only``, by any entry
    point: a pickled class would name the module that saved it, ``__main__`` for the CLI)."""
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
        ckpt["config"] = config_from_dict(ckpt["config"])
        ckpt["counters"], ckpt["agent"]  # noqa: B018 - a truncated file fails here
    except Exception as e:  # noqa: BLE001 - any unreadable checkpoint is the same user-facing error
        raise UserError(f"checkpoint {path} is corrupt or unreadable ({type(e).__name__}); "
                        "delete it or choose another logdir") from None
    if cfg is not None:
        mine, theirs = _comparable(cfg), _comparable(ckpt["config"])
        diff = [k for k in mine if mine[k] != theirs[k]]
        if diff:
            raise UserError(f"checkpoint {path} was made with other settings ({', '.join(diff)}); "
                            "use the same settings or another logdir")
    return ckpt


def train(cfg: TrainConfig) -> dict:
    if cfg.action_repeat is None:
        cfg = dataclasses.replace(cfg, action_repeat=envs.default_action_repeat(cfg.task))
    runtime = configure(cfg.threads)
    device = resolve_device(cfg.device)
    logdir = Path(cfg.logdir or f"runs/{cfg.task}-{cfg.agent}-{cfg.seed}")
    if logdir.exists() and not logdir.is_dir():
        raise UserError(f"logdir {logdir} is a file; give a directory (new, or a run's to resume it)")
    ckpt_path = logdir / CHECKPOINT
    ckpt = load_checkpoint(ckpt_path, cfg) if ckpt_path.exists() else None
    torch.manual_seed(cfg.seed)
    setup = Setup(cfg, device, log=lambda m: print(m, file=sys.stderr))
    agent = setup.agent
    logdir.mkdir(parents=True, exist_ok=True)
    spec = {**setup.obs_spec, "action": ((setup.action_dim,), np.float32), "reward": ((), np.float32),
            "cont": ((), np.float32), "is_first": ((), bool)}
    replay = Replay(cfg.capacity, spec, logdir / "replay")
    rng = np.random.default_rng(cfg.seed)
    counters = {"env_steps": 0, "agent_steps": 0, "updates": 0, "episodes": 0, "update_credit": 0.0}
    if ckpt is not None:
        agent.load_state_dict(ckpt["agent"])
        for name, opt in agent.optimizers().items():
            opt.load_state_dict(ckpt["optimizers"][name])
        counters = ckpt["counters"]
        torch.set_rng_state(ckpt["rng"]["torch"])
        if device.type == "cuda" and "cuda" in ckpt["rng"]:
            torch.cuda.set_rng_state(ckpt["rng"]["cuda"], device)
        rng.bit_generator.state = ckpt["rng"]["numpy"]
        try:
            replay.restore(total=ckpt["replay_total"])
        except ValueError as e:
            raise UserError(str(e)) from None
        print(f"resuming {logdir} at {counters['env_steps']} env steps", file=sys.stderr)
    encoder = {} if setup.encoder is None else {"encoder_source": setup.encoder.source,
                                                  "encoder_sha": setup.encoder.fingerprint()}
    config_text = json.dumps({**dataclasses.asdict(cfg), **encoder}, indent=1)
    atomic_write(logdir / "config.json", lambda f: f.write(config_text.encode()))
    with open(logdir / "sittings.jsonl", "a") as f:  # one line per start or resume: what ran, where
        f.write(json.dumps({"started": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
                            "env_steps": counters["env_steps"], "code": code_version(), "torch": torch.__version__,
                            "device": str(device), "precision": str(setup.compute_dtype).removeprefix("torch."),
                            **runtime, **encoder, "machine": machine()}) + "\n")
    logger = Logger(logdir, counters.get("wall_s", 0.0), None if ckpt is None else counters["env_steps"])
    env, eval_env = setup.make_env(), setup.make_env()
    actor = Policy(setup)
    updates_per_agent_step = cfg.train_ratio / (cfg.batch * cfg.length)

    saved_at, nonfinite_streak = [counters["env_steps"] if ckpt is not None else 0], 0

    def save() -> None:
        if not all(torch.isfinite(p).all() for p in agent.parameters()):  # unreachable while updates are guarded
            raise TrainingStopped(f"refusing to overwrite {ckpt_path} with non-finite weights")
        counters["wall_s"] = logger.wall_s()
        replay.flush()
        rng_state = {"torch": torch.get_rng_state(), "numpy": rng.bit_generator.state}
        if device.type == "cuda":
            rng_state["cuda"] = torch.cuda.get_rng_state(device)
        state = {"config": dataclasses.asdict(cfg), "counters": dict(counters), "agent": agent.state_dict(),
                 "optimizers": {k: o.state_dict() for k, o in agent.optimizers().items()},
                 "rng": rng_state, "replay_total": replay.total}
        atomic_write(ckpt_path, lambda f: torch.save(state, f))
        replay.prune(replay.total)  # only now: until the new checkpoint is durable the old one may be resumed
        saved_at[0] = counters["env_steps"]

    bar = None
    if cfg.progress:
        from tqdm import tqdm

        bar = tqdm(total=cfg.steps, initial=counters["env_steps"], unit="env step", dynamic_ncols=True)
    obs, _ = env.reset(seed=cfg.seed * 100_000 + counters["episodes"])
    actor.reset()
    reward, terminated, first, episode_return = 0.0, False, True, 0.0
    last = {"train/return": float("nan"), "eval/return": float("nan")}
    train_metrics, start, start_updates = {}, time.perf_counter(), counters["updates"]
    while counters["env_steps"] < cfg.steps:  # alg. 1
        x = setup.observe(obs)  # the encoder's only run on this observation
        replay.add({**x, "action": actor.prev_action, "reward": reward, "cont": 0.0 if terminated else 1.0,
                    "is_first": first})
        if counters["env_steps"] < cfg.prefill:
            action = rng.uniform(-1, 1, setup.action_dim).astype(np.float32)
            actor.prev_action = action
        else:
            agent.eval()
            action = actor(x, first, explore=True)
        obs, reward, terminated, truncated, _ = env.step(action)
        first, episode_return = False, episode_return + reward
        counters["agent_steps"] += 1
        counters["env_steps"] += cfg.action_repeat
        if terminated or truncated:
            replay.add({**setup.observe(obs), "action": action, "reward": reward, "cont": 0.0 if terminated else 1.0,
                        "is_first": False})
            counters["episodes"] += 1
            last["train/return"] = episode_return
            logger.write(counters["env_steps"], {"train/return": episode_return})
            obs, _ = env.reset(seed=cfg.seed * 100_000 + counters["episodes"])
            actor.reset()
            reward, terminated, first, episode_return = 0.0, False, True, 0.0
        if counters["env_steps"] >= cfg.prefill and len(replay) >= cfg.length:
            counters["update_credit"] += updates_per_agent_step
            agent.train()
            while counters["update_credit"] >= 1:
                batch = {k: v.to(device) for k, v in replay.sample(cfg.batch, cfg.length, rng).items()}
                train_metrics = agent.train_step(batch)
                counters["updates"] += 1
                counters["update_credit"] -= 1
                if train_metrics["skipped"]:
                    counters["nonfinite_updates"] = counters.get("nonfinite_updates", 0) + 1
                    nonfinite_streak += 1
                    if nonfinite_streak >= cfg.max_nonfinite:
                        raise TrainingStopped(
                            f"{nonfinite_streak} updates in a row had a non-finite loss or gradient (skipped, weights "
                            f"untouched); the last good checkpoint is {ckpt_path} at {saved_at[0]} env steps: resume "
                            f"from it with other settings (e.g. a lower model.model_lr) or start a new logdir")
                else:
                    nonfinite_streak = 0
        steps = counters["env_steps"]
        if cfg.eval_episodes and (steps % cfg.eval_every < cfg.action_repeat or steps >= cfg.steps):
            video = logdir / "videos" / f"eval_{steps:07d}.gif" if cfg.eval_video else None
            returns = evaluate_policy(setup, eval_env, cfg.eval_episodes, seed=10**9 + steps, video=video)
            last["eval/return"] = float(np.mean(returns))
            logger.write(steps, {"eval/return": last["eval/return"], "eval/return_std": float(np.std(returns))})
        if steps % cfg.log_every < cfg.action_repeat and train_metrics:
            if cfg.diagnose:
                train_metrics.update(agent.diagnose(batch))
            elapsed = time.perf_counter() - start
            logger.write(steps, {**train_metrics, "updates": counters["updates"],
                                 "nonfinite_updates": counters.get("nonfinite_updates", 0),
                                 "updates_per_s": (counters["updates"] - start_updates) / max(elapsed, 1e-9)})
        if steps % cfg.checkpoint_every < cfg.action_repeat:
            save()
        if bar is not None:
            bar.update(cfg.action_repeat)
            bar.set_postfix(updates=counters["updates"],
                            upd_s=f"{(counters['updates'] - start_updates) / max(time.perf_counter() - start, 1e-9):.2f}",
                            ret=f"{last['train/return']:.0f}", eval=f"{last['eval/return']:.0f}", refresh=False)
    save()
    if bar is not None:
        bar.close()
    logger.close()
    env.close(), eval_env.close()
    return {**counters, **last}


def main(argv: list[str]) -> int:
    try:
        cfg = parse(argv)
        result = train(cfg)
    except (UserError, EncoderWeightsError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (TrainingStopped, StorageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    print(json.dumps({k: result[k] for k in ("env_steps", "agent_steps", "updates", "train/return", "eval/return")}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
