"""Where bfloat16's rounding enters an update: replayed batches through the world model and one
imagination each, in float64, float32 and bfloat16, from the same weights with the same noise.

    python benchmarks/precision_drift.py --run RUN_DIR [--batches 4] [--threads 1]
        [--out benchmarks/results/precision_drift.md]

For each quantity an update reads — along the replayed window the deterministic state h, the
posterior mean, ``kl_dyn``, the reward head's mean and the critic's value; along the imagined
horizon h, the actor's mean, the reward, the target value v̄ and the λ-returns — the relative error
of float32 and of bfloat16 against float64 per step, ‖x_p[t] − x_64[t]‖ over the batch divided by
the quantity's mean size ‖x_64[t]‖ over the steps. An error
that grows along the steps is rounding that the recurrence carries forward; one that stays flat is
each step's own. float64 is the reference because the layers are exact there (tests/); the noise is
one float64 draw per batch, so the three differ only in rounding. Forward passes only, no weight
changes: ``no_grad``, training mode (the weights expanded once per sequence, as an update does).
"""
from __future__ import annotations

import copy
import datetime
import sys
from pathlib import Path

import numpy as np
import torch

from dreamer.runtime import configure

sys.path.insert(0, str(Path(__file__).parent))
from common import provenance, write_report  # noqa: E402 - needs the sys.path entry above
from precision_ab import parsed, restored, run_parser  # noqa: E402

BATCH_SEED = 12345
PRECISIONS = ("float32", "bfloat16")


def trace(agent, batch: dict, noise: dict) -> dict[str, torch.Tensor]:
    """The quantities of the module docstring, time-major: ``window/<name>`` (T, B, …) and
    ``horizon/<name>`` (H or H + 1, N, …)."""
    wm, ac = agent.world_model, agent.actor_critic
    with torch.no_grad(), agent.autocast():
        terms, post = wm.terms(batch, noise["posterior"])
        starts = post.last(agent.cfg.imag_last).flatten()
        roll = ac.imagine(wm, starts, {"latent": noise["latent"], "action": noise["action"]})
        value = ac.critic(post.feat).mean
        return {"window/h": post.h, "window/posterior mean": post.mean, "window/kl_dyn": terms["_kl_dyn"],
                "window/reward": wm.reward(post.feat), "window/value": value,
                "horizon/h": roll["feat"][..., :post.h.shape[-1]], "horizon/actor mean": roll["mean"],
                "horizon/reward": roll["reward"], "horizon/target value": roll["value"],
                "horizon/λ-return": roll["returns"]}


def relative_error(x: torch.Tensor, ref: torch.Tensor) -> np.ndarray:
    """‖x[t] − ref[t]‖ / mean_t ‖ref[t]‖, norms over everything but the first (time) axis: one number
    per step, relative to the quantity's typical size (a step where it passes near zero — a reward,
    say — would make a per-step ratio meaningless)."""
    x, ref = x.detach().double().flatten(1), ref.detach().flatten(1)
    scale = torch.linalg.vector_norm(ref, dim=1).mean()
    return (torch.linalg.vector_norm(x - ref, dim=1) / scale).numpy()


def noise_for(agent, batch_size: int, window: int) -> dict[str, torch.Tensor]:
    cfg, rssm = agent.cfg, agent.world_model.rssm
    steps = window - cfg.burn_in
    starts = batch_size * (min(cfg.imag_last, steps) if cfg.imag_last else steps)
    z, a = rssm.rho_stoch.dim, agent.symmetry.action.dim
    return {"posterior": torch.randn(window, batch_size, z, dtype=torch.float64),
            "latent": torch.randn(cfg.horizon, starts, z, dtype=torch.float64),
            "action": torch.randn(cfg.horizon, starts, a, dtype=torch.float64)}


def measure(run: Path, batches: int, log=print) -> tuple[dict, dict]:
    """Per precision and quantity, the per-step relative errors averaged over ``batches`` batches."""
    session, replay = restored(run, "float32", log)
    cfg = session.cfg
    try:
        agent = session.agent
        agent.train()
        reference = copy.deepcopy(agent).double()
        rng = np.random.default_rng(BATCH_SEED)
        torch.manual_seed(BATCH_SEED)
        errors: dict[str, dict[str, list]] = {p: {} for p in PRECISIONS}
        for i in range(batches):
            batch = replay.sample(cfg.batch, cfg.window, rng)
            noise = noise_for(agent, cfg.batch, cfg.window)
            wide = {k: v.double() if v.is_floating_point() else v for k, v in batch.items()}
            ref = trace(reference, wide, noise)
            for precision in PRECISIONS:
                agent.compute_dtype = getattr(torch, precision)
                got = trace(agent, batch, {k: v.float() for k, v in noise.items()})
                for key in ref:
                    errors[precision].setdefault(key, []).append(relative_error(got[key], ref[key]))
            log(f"batch {i + 1}/{batches}")
        shapes = {"window": cfg.length, "horizon": cfg.model.horizon,
                  "starts": noise["latent"].shape[1], "batch": cfg.batch}
    finally:
        session.close()
    return {p: {k: np.mean(v, 0) for k, v in e.items()} for p, e in errors.items()}, shapes


def report(args, errors: dict, shapes: dict) -> str:
    u = 2.0 ** -8
    lines = [
        f"# Where bfloat16's rounding enters an update — {datetime.date.today()}", "",
        provenance(f"{args.threads} threads", f"torch {torch.__version__}",
                   precision="float32 and bfloat16 against float64") + ".",
        "",
        f"From the checkpoint of `{args.run}`: {args.batches} replayed batches of {shapes['batch']} × "
        f"{shapes['window']} steps and imagination of {shapes['horizon']} steps from {shapes['starts']} "
        "starts each, the same weights and noise in every precision. Error against float64 per step, "
        f"‖x_p[t] − x_64[t]‖ / mean_t ‖x_64[t]‖, mean over batches; bfloat16's unit roundoff "
        f"u = 2⁻⁸ = {u:.4f}.",
        "",
        "| quantity | float32: first, last step | bfloat16: first, middle, last step | bfloat16 last / u |",
        "|---|---|---|---|",
    ]
    for key in errors["float32"]:
        f, b = errors["float32"][key], errors["bfloat16"][key]
        lines.append(f"| {key.replace('/', ': ')} | {f[0]:.2e}, {f[-1]:.2e} | "
                     f"{b[0]:.2e}, {b[len(b) // 2]:.2e}, {b[-1]:.2e} | {b[-1] / u:.2f} |")
    lines += ["", "Per step, bfloat16:", ""]
    for key, e in errors["bfloat16"].items():
        lines.append(f"- {key}: " + ", ".join(f"{x:.3g}" for x in e))
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = run_parser(__doc__)
    parser.add_argument("--batches", type=int, default=4)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "precision_drift.md")
    args = parsed(parser)
    configure(args.threads)
    errors, shapes = measure(args.run, args.batches)
    write_report(report(args, errors, shapes), args.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
