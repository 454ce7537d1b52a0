"""Hyperparameters. Defaults follow the paper's table 2 and, where it is silent, DreamerV3."""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from groups import Group

AGENTS = ("equidreamer", "dreamer_plus", "dreamerv3")


@dataclass(frozen=True)
class ModelConfig:
    # sizes of the plain (C_1) model; equivariant models get fields(size) regular fields (see below)
    units: int = 512          # hidden units of every MLP
    deter: int = 256          # deterministic state h_t
    stoch: int = 32           # Gaussian stochastic state z_t
    mlp_layers: int = 2       # hidden layers of the actor, critic and embedding predictor (table 2)
    head_layers: int = 1      # hidden layers of the reward and continue heads (DreamerV3)
    min_std: float = 0.1      # of the latent Gaussians
    reward_bins: int = 255    # two-hot symlog bins of the reward and value heads
    # world-model loss (§2, eq. 7): β_pred, β_dyn, β_rep and DreamerV3's free bits
    beta_pred: float = 1.0
    beta_dyn: float = 0.5
    beta_rep: float = 0.1
    free_nats: float = 1.0
    # behaviour (§4.2)
    horizon: int = 15         # imagination horizon
    gamma: float = 0.99       # table 2
    lam: float = 0.9          # TD(λ), table 2
    entropy: float = 3e-4     # DreamerV3's actor entropy scale η
    slow_critic: float = 0.99  # Polyak factor of the target critic, table 2
    return_decay: float = 0.99  # EMA of the 5–95 % return range (DreamerV3 return normalisation)
    action_min_std: float = 0.1
    action_max_std: float = 1.0
    # optimisation
    model_lr: float = 1e-3    # table 2
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    model_clip: float = 1000.0
    ac_clip: float = 100.0
    # DreamerV3 baseline: CNN encoder/decoder depth
    cnn_depth: int = 32

    def replace(self, **changes) -> "ModelConfig":
        valid = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - valid)
        if bad:
            raise ValueError(f"unknown model setting {', '.join(bad)}; valid: {', '.join(sorted(valid))}")
        return dataclasses.replace(self, **changes)


def fields(size: int, group: Group) -> int:
    """Regular fields for a plain layer of ``size`` units: size/√|G|, so that the parameter count
    (fields² · |G| per layer) stays that of the plain model, as the paper's reference code does."""
    return max(1, round(size / math.sqrt(group.order)))
