"""Hyperparameters. Defaults follow the paper's table 2 and, where it is silent, DreamerV3.

The settings where the paper's table 2, the paper's own code (aagha6/EquiDreamer, preset
``dmc_vision_equidreamer``, a fork of the 2023 DreamerV3) and the 2024 DreamerV3 differ are each a
field here, and :data:`RECIPES` sets them together (``recipe=…`` on the command line). Which recipe
is the default is decided by the learning A/B (``dreamer.ablate``), not by argument.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from groups import Group

AGENTS = ("equidreamer", "dreamer_plus", "dreamerv3")
CRITIC_TARGETS = ("slow", "online")
ACTOR_GRADS = ("reinforce", "backprop")


@dataclass(frozen=True)
class ModelConfig:
    # sizes of the plain (C_1) model; equivariant models get fields(size) regular fields (see below)
    units: int = 512          # hidden units of every MLP
    deter: int = 256          # deterministic state h_t
    stoch: int = 32           # Gaussian stochastic state z_t
    mlp_layers: int = 2       # hidden layers of the actor, critic and embedding predictor (table 2)
    head_layers: int = 1      # hidden layers of the reward and continue heads
    # GRU cell of the RSSM: "torch" gating (nn.GRUCell) or DreamerV3's, which normalises the gates'
    # pre-activations (a LayerNorm with tied gains) and resets the whole candidate
    gru_norm: bool = False
    # added to the pre-activation of the update gate u (h' = u·n + (1 − u)·h); DreamerV3's −1 keeps
    # most of h_{t-1} at initialisation
    gru_update_bias: float = 0.0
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
    slow_critic: float = 0.99  # Polyak factor of the slow critic (table 2; DreamerV3's rate 0.02 is 0.98)
    # whose values enter the λ-returns and the advantage baseline: "slow" (table 2) or "online" (DreamerV3)
    critic_target: str = "slow"
    slowreg: float = 0.0      # scale of −log p_v(v_slow(s)), pulling the critic to its slow copy (DreamerV3: 1)
    repval: float = 0.0       # scale of the critic's loss on replayed states with real rewards (DreamerV3 2024: 0.3)
    # how the actor's gradient is formed: "reinforce" (log π · advantage) or "backprop" (through the
    # imagined dynamics, rewards and values: the 2023 DreamerV3 and the paper's code, continuous actions)
    actor_grad: str = "reinforce"
    return_decay: float = 0.99  # EMA of the 5–95 % return range (DreamerV3 return normalisation)
    action_min_std: float = 0.1
    action_max_std: float = 1.0
    # optimisation
    model_lr: float = 1e-3    # table 2
    actor_lr: float = 3e-5
    critic_lr: float = 3e-5
    model_eps: float = 1e-8   # Adam's ε
    ac_eps: float = 1e-8      # Adam's ε of the actor and critic (DreamerV3: 1e-5)
    model_clip: float = 1000.0
    ac_clip: float = 100.0
    # DreamerV3 baseline: CNN encoder/decoder depth
    cnn_depth: int = 32

    def __post_init__(self):
        for name, valid in (("critic_target", CRITIC_TARGETS), ("actor_grad", ACTOR_GRADS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {', '.join(valid)}, got {getattr(self, name)!r}")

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


# The recipes the learning A/B compares, as changes to the defaults (= the paper's table 2).
# paper_code: aagha6/EquiDreamer's dmc_vision_equidreamer preset (2023 DreamerV3 settings, 2-layer
#   MLPs everywhere, horizon 333 → γ = 1 − 1/333).
# dreamerv3_2024: the 2024 release's critic (online targets, slowreg, repval) and REINFORCE actor;
#   its learning rate 4e-5 for all three optimisers, with Adam standing in for LaProp.
_DREAMERV3 = dict(gru_norm=True, gru_update_bias=-1.0, lam=0.95, gamma=0.997, slow_critic=0.98,
                  critic_target="online", slowreg=1.0, ac_eps=1e-5)
RECIPES: dict[str, dict] = {
    "paper_table2": {},
    "paper_code": dict(_DREAMERV3, head_layers=2, model_lr=1e-4, actor_grad="backprop"),
    "dreamerv3_2024": dict(_DREAMERV3, repval=0.3, model_lr=4e-5, actor_lr=4e-5, critic_lr=4e-5),
}


def recipe(name: str) -> ModelConfig:
    """The model settings of a named recipe."""
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; valid: {', '.join(RECIPES)}")
    return ModelConfig().replace(**RECIPES[name])
