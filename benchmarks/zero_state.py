"""How far a replayed window that starts mid-episode from the zero state is from the state it should have.

    python benchmarks/zero_state.py --run RUN_DIR [--run RUN_DIR …] [--episodes 32] [--offset 64,256]
        [--length 64] [--out benchmarks/results/zero_state.md]

Training replays windows of ``length`` steps drawn anywhere in the replay, and the RSSM starts each
from the zero state unless an episode begins inside it (``model.burn_in`` spends its first steps on
building the state instead). For each run's checkpoint and replay: from ``--episodes`` stored episodes,
the posterior carried from the episode's first step, and the posterior of a window that starts
``offset`` steps into the episode from the zero state, both with the latent means (no sampling
noise); per step k of the window, the relative distance ‖h⁰_k − h_k‖ / ‖h_k‖ of the deterministic
states and the observation loss (eq. 7, 1 − cos against the stored embedding) of each. The burn-in
worth paying is where the zero-started window has caught up.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from dreamer import checkpoint
from dreamer.distributions import wide
from dreamer.replay import stored_steps
from dreamer.runtime import configure
from dreamer.session import Session

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, torch_details, write_report  # noqa: E402 - needs the sys.path entry above

STEPS = (0, 1, 2, 4, 8, 16, 32, 63)  # the window steps k the table shows


def probe(run: Path, episodes: int, offsets: list[int], length: int, rng: np.random.Generator) -> dict:
    """Per offset, per window step k: mean relative h distance and the two observation losses."""
    ckpt = checkpoint.load(run / checkpoint.CHECKPOINT)
    cfg = ckpt["config"]
    if cfg.agent not in ("equidreamer", "dreamer_plus"):
        raise SystemExit(f"{run}: a {cfg.agent} run; the probe reads the embedding agents "
                         "(equidreamer, dreamer_plus)")
    session = Session(cfg, torch.device("cpu"), log=lambda m: None)
    try:
        agent = session.agent
        agent.load_state_dict(ckpt["agent"])
        agent.eval()
        keys = list(session.replay_spec())
        data = stored_steps(run / "replay", keys)
    finally:
        session.close()
    starts = np.flatnonzero(data["is_first"])
    span = max(offsets) + length
    whole = [s for s, e in zip(starts, [*starts[1:], len(data["is_first"])]) if e - s >= span]
    if len(whole) < episodes:
        raise SystemExit(f"{run}: {len(whole)} stored episodes of ≥ {span} steps, "
                         f"fewer than --episodes {episodes}")
    chosen = rng.choice(whole, episodes, replace=False)
    tm = {k: torch.from_numpy(np.stack([data[k][s:s + span] for s in chosen], 1)) for k in keys}
    wm = agent.world_model
    rssm, obs_model, critic = wm.rssm, wm.obs_model, agent.actor_critic.critic
    d = obs_model.image_dim
    out = {"config": cfg, "env_steps": ckpt["counters"]["env_steps"], "episodes": episodes, "rows": {}}
    with torch.no_grad():
        embed = obs_model.embed(tm)
        action, reward = wide(tm["action"]), wide(tm["reward"])
        zeros = torch.zeros(span, episodes, rssm.rho_stoch.dim)
        carried = rssm.posterior(embed, action, tm["is_first"], noise=zeros)

        def obs_loss(feat, target):  # eq. (7), the image part
            return 1 - F.cosine_similarity(wide(obs_model.predictor(feat))[..., :d], target[..., :d], dim=-1)

        for offset in offsets:
            w = slice(offset, offset + length)
            mid = rssm.posterior(embed[w], action[w], torch.zeros(length, episodes), noise=zeros[w])
            value, value_carried = critic(mid.feat).mean, critic(carried.feat[w]).mean
            out["rows"][offset] = {
                "h": ((mid.h - carried.h[w]).norm(dim=-1) / carried.h[w].norm(dim=-1)).mean(1),
                "obs_zero": obs_loss(mid.feat, embed[w]).mean(1),
                "obs_carried": obs_loss(carried.feat[w], embed[w]).mean(1),
                "value": (value - value_carried).abs().mean(1), "value_scale": value_carried.abs().mean(1),
                "reward_zero": (wm.reward(mid.feat) - reward[w]).abs().mean(1),
                "reward_carried": (wm.reward(carried.feat[w]) - reward[w]).abs().mean(1)}
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run", type=Path, action="append", required=True)
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--offset", default="64,256")
    parser.add_argument("--length", type=int, default=64)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "zero_state.md")
    args = parser.parse_args()
    configure(args.threads)
    offsets = [int(o) for o in args.offset.split(",")]
    lines = [
        "# Replayed windows from the zero state against the state carried from the episode start",
        "",
        f"{provenance(*torch_details(), precision='float32')} "
        "(latent means, no sampling noise; episodes drawn "
        "with seed 0).",
        "",
        "Per window step k: ‖h⁰_k − h_k‖ / ‖h_k‖ (the zero-started window's deterministic state against the "
        "one carried from the episode's first step); the observation loss 1 − cos (eq. 7) of each; the "
        "critic's value of the zero-started state against the carried one's (mean |difference| / mean "
        "|value|: what an imagination start from it is worth); the reward head's error against the reward "
        "received, |r̂ − r|, of each. Means "
        "over the episodes.",
        "",
    ]
    for run in args.run:
        result = probe(run, args.episodes, offsets, args.length, np.random.default_rng(0))
        cfg = result["config"]
        lines += [f"## {run.name}: {cfg.task}, {cfg.agent}, recipe {cfg.recipe}, at "
                  f"{result['env_steps']} env steps ({result['episodes']} episodes)", "",
                  "| offset | " + " | ".join(f"k={k}" for k in STEPS) + " |",
                  "|---|" + "---|" * len(STEPS)]
        for offset, row in result["rows"].items():
            shown = [k for k in STEPS if k < args.length]
            lines.append(f"| {offset}: ‖Δh‖/‖h‖ | " + " | ".join(f"{row['h'][k]:.3f}" for k in shown) + " |")
            lines.append(f"| {offset}: L_obs zero / carried | " + " | ".join(
                f"{row['obs_zero'][k]:.4f} / {row['obs_carried'][k]:.4f}" for k in shown) + " |")
            lines.append(f"| {offset}: critic \\|Δv\\| / \\|v\\| | " + " | ".join(
                f"{row['value'][k]:.2f} / {row['value_scale'][k]:.2f}" for k in shown) + " |")
            lines.append(f"| {offset}: reward error \\|r̂ − r\\| zero / carried | " + " | ".join(
                f"{row['reward_zero'][k]:.3f} / {row['reward_carried'][k]:.3f}" for k in shown) + " |")
        lines.append("")
    write_report("\n".join(lines), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
