"""Training: ``python -m dreamer.train task=acrobot_swingup [agent=… seed=… steps=… key=value …]``.

Algorithm 1 (app. D.2): a random-policy prefill, then environment steps interleaved with updates
(world model, imagination, actor-critic) at ``train_ratio`` replayed steps per agent step. The
settings, and how steps are counted: :class:`dreamer.config.TrainConfig`. A bad setting exits with
status 2 and one line, writing nothing; rerunning with the same ``logdir`` resumes the run from its
checkpoint. SIGTERM or SIGINT (Ctrl-C) stops a run gracefully: it finishes the step it is in
(its updates, or an evaluation that is due), writes a checkpoint and exits with 128 + the
signal's number (143, 130) and one line; a second signal stops it at once. Evaluation runs on the
training environment (one per run): an evaluation due mid-episode ends that training episode
there, as a time limit would (none does when ``eval_every`` is a multiple of the episode length,
DMC's 1000 env steps).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import torch

import cli
import envs
from cli import UserError

from . import checkpoint
from .checkpoint import TrainingStopped
from .config import RECIPES, TrainConfig, recipe
from .logger import Logger, Progress, record_start
from .replay import Replay
from .runs import encoder_sha
from .runtime import configure, resolve_device
from .schedule import Every, Ratio
from .session import Policy, Session
from .signals import StopSignals
from .storage import StorageError


def parse(argv: list[str]) -> TrainConfig:
    """Overrides → a validated config (:meth:`TrainConfig.__post_init__`); UserError (one line) for
    anything wrong. The model settings start from the chosen recipe; model.* keys override them."""
    chosen = [arg.partition("=")[2] for arg in argv if arg.partition("=")[0] == "recipe"]
    name = chosen[-1] if chosen else TrainConfig.recipe
    cli.one_of("recipe", name, RECIPES)
    return cli.parse(argv, TrainConfig, base=TrainConfig(recipe=name, model=recipe(name)))


def same_encoder(session: Session, logdir: Path) -> None:
    """A UserError unless the frozen encoder built here is the one whose embeddings fill the run's
    replay: resuming on another would mix two embedding spaces in one replay."""
    trained_on = encoder_sha(logdir)
    digest = session.encoder_digest(trained_on)
    if digest is not None and not digest[1]:
        raise UserError(f"{logdir} trained on the encoder with sha {trained_on}, and the one built here "
                        f"({session.encoder.source}) has sha {digest[0]}: put the run's encoder file in its "
                        "place (or point encoder.cache_dir at it) to resume, or give another logdir")


class Interrupted(Exception):
    """A stop signal ended the run at a checkpoint; ``status`` is the process's exit status."""

    def __init__(self, message: str, status: int):
        super().__init__(message)
        self.status = status


class Trainer:
    """One run: its session, replay, counters and files; :meth:`run` is algorithm 1."""

    def __init__(self, cfg: TrainConfig):
        cfg = cfg.resolved()
        self.cfg, runtime, self.device = cfg, configure(cfg.threads), resolve_device(cfg.device)
        self.logdir = Path(cfg.logdir or f"runs/{cfg.task}-{cfg.agent}-{cfg.seed}")
        if self.logdir.exists() and not self.logdir.is_dir():
            raise UserError(f"logdir {self.logdir} is a file; "
                            "give a directory (new, or a run's to resume it)")
        self.ckpt_path = self.logdir / checkpoint.CHECKPOINT
        ckpt = checkpoint.load(self.ckpt_path, cfg) if self.ckpt_path.exists() else None
        torch.manual_seed(cfg.seed)
        self.session = session = Session(cfg, self.device, log=lambda m: print(m, file=sys.stderr))
        if ckpt is not None:
            same_encoder(session, self.logdir)
        self.logdir.mkdir(parents=True, exist_ok=True)
        self.replay = Replay(cfg.capacity, session.replay_spec(), self.logdir / "replay")
        self.rng = np.random.default_rng(cfg.seed)
        self.counters = {"env_steps": 0, "agent_steps": 0, "updates": 0, "episodes": 0, "update_credit": 0.0}
        if ckpt is not None:
            self.counters = checkpoint.restore(ckpt, session.agent, self.rng, self.replay, self.device)
            print(f"resuming {self.logdir} at {self.counters['env_steps']} env steps", file=sys.stderr)
        else:  # a sitting killed before its first checkpoint may have left steps and logs: drop them
            self.replay.restore(total=0)
        record_start(self.logdir, cfg, session, self.counters["env_steps"], runtime)
        self.logger = Logger(self.logdir, self.counters.get("wall_s", 0.0), self.counters["env_steps"],
                             self.counters["updates"])
        self.saved_at, self.nonfinite_streak = self.counters["env_steps"] if ckpt is not None else 0, 0

    def save(self) -> None:
        self.counters["wall_s"] = self.logger.wall_s()
        checkpoint.save(self.ckpt_path, self.cfg, self.counters, self.session.agent, self.rng, self.replay,
                        self.device)
        self.saved_at = self.counters["env_steps"]

    def update(self) -> dict:
        """One update of algorithm 1 on a replayed batch (skipped, and counted, if non-finite)."""
        cfg, counters = self.cfg, self.counters
        batch = {k: v.to(self.device) for k, v in self.replay.sample(cfg.batch, cfg.window, self.rng).items()}
        metrics, self.batch = self.session.agent.train_step(batch), batch
        counters["updates"] += 1
        if not metrics["skipped"]:
            self.nonfinite_streak = 0
            return metrics
        counters["nonfinite_updates"] = counters.get("nonfinite_updates", 0) + 1
        self.nonfinite_streak += 1
        if self.nonfinite_streak >= cfg.max_nonfinite:
            raise TrainingStopped(
                f"{self.nonfinite_streak} updates in a row had a non-finite loss or gradient (skipped, "
                f"weights untouched); the last good checkpoint is {self.ckpt_path} at {self.saved_at} env "
                f"steps: resume from it with other settings (e.g. a lower model.model_lr) or start a new "
                f"logdir")
        return metrics

    def log(self, steps: int, metrics: dict) -> None:
        if self.cfg.diagnose:
            metrics.update(self.session.agent.diagnose(self.batch))
        self.logger.write(steps, {**metrics, "updates": self.counters["updates"],
                                  "nonfinite_updates": self.counters.get("nonfinite_updates", 0),
                                  "updates_per_s": self.logger.updates_per_s(self.counters["updates"])})

    def evaluate(self, steps: int) -> float:
        cfg = self.cfg
        video = self.logdir / "videos" / f"eval_{steps:07d}.gif" if cfg.eval_video else None
        returns = self.session.evaluate(cfg.eval_episodes, seed=10**9 + steps, video=video)
        self.logger.write(steps, {"eval/return": float(np.mean(returns)),
                                  "eval/return_std": float(np.std(returns))})
        return float(np.mean(returns))

    def run(self) -> dict:
        """Algorithm 1: act (randomly during the prefill), store, update at the train ratio; evaluate,
        log and checkpoint on their schedules."""
        cfg, counters, session, replay = self.cfg, self.counters, self.session, self.replay
        agent, env, actor = session.agent, session.env, Policy(session)
        ratio = Ratio(cfg.train_ratio, cfg.batch, cfg.length)
        eval_due, log_due, save_due = (Every(n, cfg.action_repeat) for n in
                                       (cfg.eval_every, cfg.log_every, cfg.checkpoint_every))
        bar = Progress(cfg.steps, counters, self.logger, enabled=cfg.progress)
        last = {"train/return": float("nan"), "eval/return": float("nan")}
        metrics = {}
        # a DMC task's joints over each training episode: when a policy settles into, e.g., pushing
        # cartpole's cart against an end of the rail, the log says so, not only the return
        scenes = [] if envs.family(cfg.task) is envs.dmc else None

        def new_episode():
            actor.reset()
            if scenes is not None:
                scenes.clear()
            seed = cfg.seed * 100_000 + counters["episodes"]
            obs = env.reset(seed=seed)[0]
            # drawn only where experts are asked for, so that other runs keep their random stream
            expert = envs.expert(cfg.task, env, seed) if (
                cfg.prefill_expert and counters["env_steps"] < cfg.prefill
                and self.rng.random() < cfg.prefill_expert) else None
            return obs, 0.0, False, True, 0.0, expert

        def end_episode(obs, action, reward, terminated):
            replay.add({**session.observe(obs), "action": action, "reward": reward,
                        "cont": 0.0 if terminated else 1.0, "is_first": False})
            counters["episodes"] += 1

        obs, reward, terminated, first, episode_return, expert = new_episode()
        with StopSignals() as stop:
            while counters["env_steps"] < cfg.steps and not stop.received:  # alg. 1
                x = session.observe(obs)  # the encoder's only run on this observation
                replay.add({**x, "action": actor.prev_action, "reward": reward,
                            "cont": 0.0 if terminated else 1.0, "is_first": first})
                if counters["env_steps"] < cfg.prefill:
                    action = self.rng.uniform(-1, 1, session.action_dim) if expert is None else expert()
                    action = actor.prev_action = np.asarray(action, np.float32)
                else:
                    agent.eval()
                    action = actor(x, first, explore=True)
                obs, reward, terminated, truncated, info = env.step(action)
                if scenes is not None:
                    scenes.append(info["physics_state"])
                first, episode_return = False, episode_return + reward
                counters["agent_steps"] += 1
                counters["env_steps"] += cfg.action_repeat
                steps = counters["env_steps"]
                if terminated or truncated:
                    end_episode(obs, action, reward, terminated)
                    last["train/return"] = episode_return
                    moved = {} if scenes is None else episode_motion(env.unwrapped.motion(scenes))
                    self.logger.write(steps, {"train/return": episode_return, **moved})
                    obs, reward, terminated, first, episode_return, expert = new_episode()
                if steps >= cfg.prefill and len(replay) >= cfg.window:
                    agent.train()
                    for _ in range(ratio(counters)):
                        metrics = self.update()
                if cfg.eval_episodes and (eval_due(steps) or steps >= cfg.steps):
                    if not first:  # the training episode ends here, as at a time limit
                        end_episode(obs, action, reward, terminated)
                    last["eval/return"] = self.evaluate(steps)
                    obs, reward, terminated, first, episode_return, expert = new_episode()
                if log_due(steps) and metrics:
                    self.log(steps, metrics)
                if save_due(steps):
                    self.save()
                bar.update(counters, last)
        self.save()
        bar.close()
        self.logger.close()
        session.close()
        if counters["env_steps"] < cfg.steps:
            raise Interrupted(f"stopped by {stop.received.name} at {counters['env_steps']} env steps, "
                              f"checkpoint written to {self.ckpt_path}: rerun the same command to resume",
                              128 + stop.received.value)
        return {**counters, **last}


def episode_motion(motion: dict[str, dict]) -> dict[str, float]:
    """A training episode's joints (:meth:`envs.dmc.env.DMCEnv.motion`) as log scalars: each limited
    joint's share of steps at a limit, each hinge's total turns."""
    logged = {}
    for joint, stats in motion.items():
        if "at_limit" in stats:
            logged[f"train/at_limit/{joint}"] = stats["at_limit"]
        if "turns_total" in stats:
            logged[f"train/turns/{joint}"] = stats["turns_total"]
    return logged


def main(argv: list[str]) -> int:
    try:
        result = Trainer(parse(argv)).run()
    except UserError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except (TrainingStopped, StorageError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except Interrupted as e:
        print(str(e), file=sys.stderr)
        return e.status
    keys = ("env_steps", "agent_steps", "updates", "train/return", "eval/return")
    print(json.dumps({k: result[k] for k in keys}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
