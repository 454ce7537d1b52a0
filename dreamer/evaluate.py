"""Evaluation of a trained run:

    python -m dreamer.evaluate logdir=runs/cartpole_swingup-equidreamer-0 [episodes=5] [seed=…] [video=…]
        [values=true] [motion=true] [probe=true] [explore=true] [threads=N]

the trained agent of a run directory (or of a folder that :mod:`dreamer.export` wrote), E episodes
with the policy's mode, returns printed as JSON; ``video=eval.gif`` also writes the first episode as
a GIF (:mod:`dreamer.video`). ``explore=true`` samples the actions instead, as the training episodes
do (the returns DreamerV3 reports): while the policy's std is large, its mode can be a different
policy — one whose mean action alone never swings the pole up, say. ``encoder`` in the report says
whether the frozen encoder built for the evaluation has the digest of the one the run trained on.

``values=true`` also checks the learned heads against what the episodes actually gave:
- the critic v(s_t) against the discounted return-to-go G_t = Σ_k γ^k r_{t+1+k} observed after s_t
  (what the λ-returns of eq. 1 estimate), over the steps whose episode runs on long enough that the
  time limit cuts off at most ``TAIL`` of G (γ^(L−t) ≤ TAIL);
- the reward head r̂(s_t) against the reward r_t received on arriving at observation t.
Episodes too short for that leave the value comparison empty ("steps": 0). The critic learns the
value of the sampling policy and is checked here under its mode, so some gap is expected while the
policy's std is large; a factor of several says the critic has not caught up with the policy.
The episodes run on the posterior's mean z_t; training only ever feeds the heads sampled latents,
so ``sampled`` repeats both comparisons with z_t drawn from q(z_t | h_t, e_t) at every step (the
same h_t): a large difference between the two says the heads rely on the posterior's noise level.
``imagination`` checks what the actor learns from: out of every posterior state s_t, the model
imagines the imagination horizon H under the episodes' policy (its mode, or samples with
``explore``) and its reward head sums the rewards it predicts, against the rewards the episode then
received, r_{t+1} + … + r_{t+H}. With accurate heads on the real states, an imagined sum far above
the received one says the dynamics promise the policy what the environment does not give it.

``probe=true`` (DMC tasks) asks what the world model's state knows of the physics: a ridge regression
from the posterior state s_t = (h_t, mean of z_t) to the scene's variables at observation t (every
joint's cos and sin or position, its velocity, reacher's target), fitted on the even-numbered
episodes and scored on the odd-numbered ones (:mod:`dreamer.probe`), R² and root-mean-square error
per variable; for the agents with a frozen encoder the same from its embedding e_t of observation t,
the posterior's input. Velocities are in no single frame: the RSSM must have integrated them; what
the embedding has and the state lacks, the RSSM has lost.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from pathlib import Path

import numpy as np
import torch

import cli
import envs
import envs.dmc
from cli import UserError

from . import checkpoint
from .config import EvaluateConfig
from .probe import episode_probe
from .rssm import State
from .runs import encoder_sha
from .runtime import configure, resolve_device
from .session import Session

TAIL = 0.05  # the largest share of the return-to-go that the time limit may cut off


def returns_to_go(rewards: np.ndarray, gamma: float) -> np.ndarray:
    """G_t = Σ_{k ≥ 0} γ^k rewards[t + k], up to the end of the episode."""
    out, running = np.zeros(len(rewards)), 0.0
    for t in reversed(range(len(rewards))):
        running = rewards[t] + gamma * running
        out[t] = running
    return out


def _compare(predicted: np.ndarray, actual: np.ndarray) -> dict:
    varies = len(actual) > 1 and actual.std() > 0 and predicted.std() > 0
    corr = float(np.corrcoef(predicted, actual)[0, 1]) if varies else None
    return {"predicted_mean": float(predicted.mean()), "actual_mean": float(actual.mean()),
            "mean_abs_error": float(np.abs(predicted - actual).mean()), "correlation": corr}


def calibration(values: list[np.ndarray], predicted_rewards: list[np.ndarray], rewards: list[np.ndarray],
                gamma: float) -> dict:
    """The critic and reward head against the episodes (per episode, step t: v(s_t), r̂(s_t), r_{t+1})."""
    cut = math.ceil(math.log(TAIL) / math.log(gamma))
    v, g = [], []
    for value, reward in zip(values, rewards):
        keep = max(len(reward) - cut, 0)
        v.append(value[:keep]), g.append(returns_to_go(reward, gamma)[:keep])
    v, g = np.concatenate(v), np.concatenate(g)
    value = {"gamma": gamma, "min_steps_after": cut, "steps": len(g), **(_compare(v, g) if len(g) else {})}
    # r̂(s_t) predicts r_t, the reward of the step before: pair it with the previous step's reward
    r_hat = np.concatenate([p[1:] for p in predicted_rewards])
    r = np.concatenate([x[:-1] for x in rewards])
    return {"value": value, "reward": {"steps": len(r), **_compare(r_hat, r)}}


def evaluate(logdir: str, episodes: int = 5, seed: int = 0, device: str = "auto", video: str | None = None,
             values: bool = False, motion: bool = False, probe: bool = False, explore: bool = False,
             threads: int | None = None) -> dict:
    path = next((p for p in (Path(logdir) / checkpoint.CHECKPOINT, Path(logdir) / checkpoint.WEIGHTS)
                 if p.is_file()), None)
    if path is None:
        raise UserError(f"no checkpoint in {logdir} (expected {checkpoint.CHECKPOINT}, or the "
                        f"{checkpoint.WEIGHTS} of dreamer.export); train first with python -m dreamer.train")
    ckpt = checkpoint.load(path)
    cfg = ckpt["config"]
    for option, asked in (("motion", motion), ("probe", probe)):
        if asked and envs.family(cfg.task) is not envs.dmc:
            raise UserError(f"{option}=true describes the joints of a DMC task "
                            f"({', '.join(envs.dmc.TASKS)}), not {cfg.task}")
    if probe and episodes < 2:
        raise UserError(f"probe=true fits on some episodes and scores on others: episodes must be 2 or "
                        f"more, not {episodes}")
    configure(cfg.threads if threads is None else threads)
    session = Session(cfg, resolve_device(device), log=lambda m: print(m, file=sys.stderr))
    agent = session.agent
    agent.load_state_dict(ckpt["agent"])
    encoder = encoder_check(session, ckpt.get("encoder_sha") or encoder_sha(Path(logdir)))
    feats, rewards = [[] for _ in range(episodes)], [[] for _ in range(episodes)]  # s_t and r_{t+1}
    scenes = [[] for _ in range(episodes)]  # the scene after each step: of observation t + 1
    embeds = [[] for _ in range(episodes)]  # e_t, where the agent has a frozen encoder

    def record(episode, x, state, reward, info):
        if values or probe:
            feats[episode].append(state)
        if values:
            rewards[episode].append(reward)
        if motion or probe:
            scenes[episode].append(info)
        if probe and "embed" in x:
            embeds[episode].append(x["embed"])

    try:
        torch.manual_seed(seed)  # the exploration noise, so that a rerun gives the same returns
        returns = session.evaluate(episodes, seed=seed, video=None if video is None else Path(video),
                                   on_step=record if values or motion or probe else None, explore=explore)
        if motion:
            moved = [session.env.unwrapped.motion([info["physics_state"] for info in episode])
                     for episode in scenes]
        if probe:
            known = latent_probe(session.env.unwrapped, feats, scenes, embeds)
    finally:
        session.close()
    report = {"policy": "sampled" if explore else "mode", "returns": returns, "mean": float(np.mean(returns)),
              "std": float(np.std(returns))}
    if encoder is not None:
        report["encoder"] = encoder
    if video is not None:
        report["video"] = video
    if motion:
        report["motion"] = moved
    if probe:
        report["probe"] = known
    if values:
        report.update(head_calibration(agent, feats, rewards, cfg.model.gamma, seed, session.device))
        report["imagination"] = imagination_check(agent, feats, rewards, cfg.model.horizon, explore, seed)
    return report


def latent_probe(env, feats: list[list], scenes: list[list], embeds: list[list] | None = None) -> dict:
    """:func:`episode_probe` from the posterior states s_t = (h_t, mean of z_t), and from the
    embeddings e_t where given, to the scene at observation t, which is the one after step t − 1:
    step 0, whose scene is the reset's, is left out."""
    variables = [env.scene_variables(episode[:-1]) for episode in scenes]
    posterior = [torch.cat([torch.cat([s.h, s.mean], -1) for s in episode[1:]]).double().cpu().numpy()
                 for episode in feats]
    report = {"posterior": {"features": "posterior state (h, mean of z)",
                            **episode_probe(posterior, variables)}}
    if embeds and all(embeds):
        embedding = [np.asarray(episode[1:], np.float64) for episode in embeds]
        report["embedding"] = {"features": "frozen encoder's embedding e (one frame)",
                               **episode_probe(embedding, variables)}
    return report


def encoder_check(session: Session, run_sha: str | None) -> dict | None:
    """:meth:`Session.encoder_digest` as the report's entry; a mismatch is also said on stderr."""
    digest = session.encoder_digest(run_sha)
    if digest is None:
        return None
    sha, matches = digest
    if not matches:
        print(f"warning: the encoder built here ({session.encoder.source}, sha {sha}) is not the run's "
              f"(sha {run_sha}); the returns are the agent's on a different encoder", file=sys.stderr)
    return {"sha": sha, "matches_run": matches}


def imagination_check(agent, feats: list[list], rewards: list[list], horizon: int, explore: bool,
                      seed: int) -> dict:
    """The H-step reward sums the model imagines out of each posterior state of the episodes against
    those received after it (module docstring), over the steps with H steps left in their episode."""
    torch.manual_seed(seed)
    actor, rssm = agent.actor_critic.actor, agent.world_model.rssm
    policy = (lambda f: actor.sample(f).clamp(-1, 1)) if explore else (lambda f: actor.mode(f).clamp(-1, 1))
    predicted, actual = [], []
    for episode, received in zip(feats, rewards):
        n = len(received) - horizon + 1
        if n <= 0:
            continue
        h, z, mean, std = (torch.cat([getattr(s, k) for s in episode[:n]]) for k in ("h", "z", "mean", "std"))
        noise = None if explore else torch.zeros(horizon, n, rssm.rho_stoch.dim, device=h.device)
        with torch.no_grad(), agent.autocast():
            traj, _ = rssm.imagine(State(h, z, mean, std), policy, horizon, noise)
            predicted.append(agent.world_model.reward(traj.feat[1:]).double().sum(0).cpu().numpy())
        window = np.convolve(np.asarray(received), np.ones(horizon), "valid")  # r_{t+1} + … + r_{t+H}
        actual.append(window[:n])
    if not predicted:
        return {"horizon": horizon, "steps": 0}
    predicted, actual = np.concatenate(predicted), np.concatenate(actual)
    return {"horizon": horizon, "steps": len(actual), **_compare(predicted, actual)}


def head_calibration(agent, feats: list[list], rewards: list[list], gamma: float, seed: int, device) -> dict:
    """:func:`calibration` of the critic and reward head on the episodes' posterior states, on their
    means and (``sampled``) on z drawn from each posterior; the heads run once per episode."""
    generator = torch.Generator(device=device).manual_seed(seed)
    observed = [np.asarray(r) for r in rewards]

    def heads(feat):
        with torch.no_grad(), agent.autocast():
            v = [agent.actor_critic.critic(f).mean.double().cpu().numpy() for f in feat]
            r_hat = [agent.world_model.reward(f).double().cpu().numpy() for f in feat]
        return calibration(v, r_hat, observed, gamma)

    states = [[torch.cat(t) for t in zip(*((s.h, s.mean, s.std) for s in episode))] for episode in feats]
    report = heads([torch.cat([h, mean], -1) for h, mean, _ in states])
    noise = [torch.randn(mean.shape, generator=generator, device=mean.device) for _, mean, _ in states]
    sampled = [torch.cat([h, mean + std * e], -1) for (h, mean, std), e in zip(states, noise)]
    report["sampled"] = heads(sampled)
    return report


def main(argv: list[str]) -> int:
    def run() -> dict:
        cfg = cli.parse(argv, EvaluateConfig, required={"logdir": "<run directory>"})
        cli.at_least(cfg, 1, ("episodes", "threads"))
        cli.at_least(cfg, 0, ("seed",))
        return evaluate(**dataclasses.asdict(cfg))

    return cli.report(run)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
