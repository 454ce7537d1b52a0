"""Every setting of every command, as dataclasses: the agent (:class:`ModelConfig`), the frozen
encoder (:class:`EncoderConfig`), training (:class:`TrainConfig`) and the other entry points. The
command lines parse ``key=value`` into them with :func:`cli.parse`. Defaults follow the paper's
table 2 and, where it is silent, DreamerV3; each field says where its value comes from.

The settings where the paper's table 2, the paper's own code (aagha6/EquiDreamer, preset
``dmc_vision_equidreamer``, a fork of the 2023 DreamerV3) and the 2024 DreamerV3 differ are each a
field here, and :data:`RECIPES` sets them together (``recipe=…`` on the command line). Which recipe
is the default is decided by the learning A/B (``dreamer.ablate``), not by argument.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Optional

import cli
from groups import C, Group


@dataclass(frozen=True)
class AgentSpec:
    """What distinguishes the three agents (§5): the group their networks respect and what the world
    model is taught to predict — the frozen encoder's ``"embedding"`` or the ``"image"``."""
    equivariant: bool
    observation: str

    def symmetry(self, declared):
        """The symmetry the agent respects: the task's own, or its restriction to C_1."""
        return declared if self.equivariant else declared.restrict(C(1))


AGENTS: dict[str, AgentSpec] = {
    "equidreamer": AgentSpec(equivariant=True, observation="embedding"),
    "dreamer_plus": AgentSpec(equivariant=False, observation="embedding"),  # the paper's ablation
    "dreamerv3": AgentSpec(equivariant=False, observation="image"),  # CNN trained end to end
    # the paper's other observation model (app. B): equivariant SwAV, and its plain (DreamerPro) form
    "equidreamer_swav": AgentSpec(equivariant=True, observation="swav"),
    "dreamer_pro": AgentSpec(equivariant=False, observation="swav"),
}
CRITIC_TARGETS = ("slow", "online")
ACTOR_GRADS = ("reinforce", "backprop")


@dataclass(frozen=True)
class ModelConfig:
    # sizes of the plain (C_1) model; equivariant models get regular_fields(size) regular fields (see below)
    units: int = 512          # hidden units of every MLP
    deter: int = 256          # deterministic state h_t
    stoch: int = 32           # Gaussian stochastic state z_t
    # equivariant field counts size/√|G| are rounded to a multiple of this from 4 multiples up: widths
    # such as D_1's 362 fields run the CPU's products ~25 % below its rate, and 16 floats are one
    # AVX-512 vector, two of AVX2's (1: the plain rounding of the paper's code)
    field_multiple: int = 16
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
    # imagination starts from the last K steps of each replayed window (all of them where it is
    # shorter; the 2024 DreamerV3's imag_last), 0: from every step (table 2 and both releases'
    # defaults). The actor-critic update, most of an update's cost, shrinks by length/K, and its
    # starts are the posteriors furthest from each window's zero initial state; repval reads the
    # same K steps
    imag_last: int = 0
    gamma: float = 0.99       # table 2
    lam: float = 0.9          # TD(λ), table 2
    entropy: float = 3e-4     # DreamerV3's actor entropy scale η
    slow_critic: float = 0.99  # Polyak factor of the slow critic (table 2; DreamerV3's rate 0.02 is 0.98)
    # whose values enter the λ-returns and the advantage baseline: "slow" (table 2) or "online" (DreamerV3)
    critic_target: str = "slow"
    # scale of −log p_v(v_slow(s)), pulling the critic to its slow copy (DreamerV3: 1)
    slowreg: float = 0.0
    # scale of the critic's loss on replayed states with real rewards (DreamerV3 2024: 0.3)
    repval: float = 0.0
    # how the actor's gradient is formed: "reinforce" (log π · advantage) or "backprop" (through the
    # imagined dynamics, rewards and values: the 2023 DreamerV3 and the paper's code, continuous actions)
    actor_grad: str = "reinforce"
    return_decay: float = 0.99  # EMA of the 5–95 % return range (DreamerV3 return normalisation)
    # replayed steps before each trained window that only build its first posterior state (no loss,
    # no gradient, no imagination start): a window drawn mid-episode otherwise starts from the zero
    # state. 0: table 2 and the 2023 DreamerV3; the 2024 one starts from stored latents instead
    burn_in: int = 0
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
    # DreamerV3 baseline and SwAV agents: CNN encoder/decoder depth
    cnn_depth: int = 32
    # SwAV agents (app. B; values of DreamerPro's code for DMC): prototypes, their dimension (per
    # fibre), softmax temperature, Sinkhorn-Knopp ε and iterations, the momentum copy's step, the
    # updates before the prototypes learn, the views' largest shift in pixels, and the scale of its
    # norm term (‖fibre‖ − 1)² — 0 in its standard-DMC runs (``norm_off``) and the paper's code, 1
    # in its natural-background runs
    swav_prototypes: int = 2500
    swav_dim: int = 32
    swav_temperature: float = 0.1
    swav_eps: float = 0.0125
    swav_iterations: int = 3
    swav_momentum: float = 0.05
    swav_freeze: int = 10_000
    swav_shift: int = 3
    swav_norm: float = 0.0

    def __post_init__(self):
        if self.field_multiple < 1:
            raise ValueError(f"field_multiple must be a positive integer, got {self.field_multiple!r}")
        if self.burn_in < 0:
            raise ValueError(f"burn_in must be a count of steps >= 0, got {self.burn_in!r}")
        if self.imag_last < 0:
            raise ValueError(f"imag_last must be a count of steps >= 0 (0: every step), "
                             f"got {self.imag_last!r}")
        for name, valid in (("critic_target", CRITIC_TARGETS), ("actor_grad", ACTOR_GRADS)):
            if getattr(self, name) not in valid:
                raise ValueError(f"{name} must be one of {', '.join(valid)}, got {getattr(self, name)!r}")

    def replace(self, **changes) -> "ModelConfig":
        valid = {f.name for f in dataclasses.fields(self)}
        bad = sorted(set(changes) - valid)
        if bad:
            raise ValueError(f"unknown model setting {', '.join(bad)}; valid: {', '.join(sorted(valid))}")
        return dataclasses.replace(self, **changes)


def regular_fields(size: int, group: Group, multiple: int = 1) -> int:
    """Regular fields for a plain layer of ``size`` units: size/√|G|, so that the parameter count
    (fields² · |G| per layer) stays that of the plain model, as the paper's reference code does —
    rounded to a multiple of ``multiple`` where that leaves at least 4 of them (a few percent of the
    parameters, for products at the CPU's vector width)."""
    fields = size / math.sqrt(group.order)
    if round(fields) < 4 * multiple:
        return max(1, round(fields))
    return multiple * round(fields / multiple)


# The recipes, as changes to the ModelConfig defaults (= the paper's table 2).
# table2_backprop: table 2 with the backprop actor gradient (the 2023 DreamerV3's and the paper code's),
#   the learning A/B's choice (results/ablation-cartpole_swingup), and imagination from the last 16
#   steps of each window, which learned as well at 0.4x the wall clock (results/imag_last-cartpole_swingup).
# critic_fast: that with the references' critic (online targets, slowreg towards a 0.02-rate EMA copy,
#   repval) learning 8x table 2's rate; its 100k pair passed critic_fast_entropy's by more than 10
#   (results/critic_only-cartpole_swingup); dreamer.train's default.
# critic_fast_entropy: that with 10x table 2's entropy scale, whose 100k pair first passed the 2023
#   DreamerV3's 217 (results/critic_fast_entropy-cartpole_swingup).
# paper_code: aagha6/EquiDreamer's dmc_vision_equidreamer preset (2023 DreamerV3 settings, 2-layer
#   MLPs everywhere, horizon 333 → γ = 1 − 1/333).
# dreamerv3_2024: the 2024 release's critic (online targets, slowreg, repval) and REINFORCE actor;
#   its learning rate 4e-5 for all three optimisers, with Adam standing in for LaProp.
_DREAMERV3 = dict(gru_norm=True, gru_update_bias=-1.0, lam=0.95, gamma=0.997, slow_critic=0.98,
                  critic_target="online", slowreg=1.0, ac_eps=1e-5)
_TABLE2_BACKPROP = dict(actor_grad="backprop", imag_last=16)
_CRITIC_FAST = dict(_TABLE2_BACKPROP, critic_target="online", slowreg=1.0, repval=0.3, slow_critic=0.98,
                    critic_lr=2.4e-4)
RECIPES: dict[str, dict] = {
    "paper_table2": {},
    "table2_backprop": _TABLE2_BACKPROP,
    "critic_fast": _CRITIC_FAST,
    "critic_fast_entropy": dict(_CRITIC_FAST, entropy=3e-3),
    "paper_code": dict(_DREAMERV3, head_layers=2, model_lr=1e-4, actor_grad="backprop"),
    "dreamerv3_2024": dict(_DREAMERV3, repval=0.3, model_lr=4e-5, actor_lr=4e-5, critic_lr=4e-5),
}


def recipe(name: str) -> ModelConfig:
    """The model settings of a named recipe."""
    if name not in RECIPES:
        raise ValueError(f"unknown recipe {name!r}; valid: {', '.join(RECIPES)}")
    return ModelConfig().replace(**RECIPES[name])


def run_model(model: dict) -> dict:
    """A run's model settings as its config.json keeps them, with those it does not name (added since)
    at their field defaults: a new setting's default is the behaviour from before it."""
    return dataclasses.asdict(ModelConfig()) | model


def matching_recipe(model: dict) -> str | None:
    """The recipe whose model settings a run's model settings (:func:`run_model`) are, if one is: a run
    that set a recipe's values one by one ran that recipe."""
    model = run_model(model)
    for name in RECIPES:
        settings = dataclasses.asdict(recipe(name))
        if all(settings.get(k, v) == v for k, v in model.items()):
            return name
    return None


ENCODER_WEIGHTS = ("auto", "imagenet", "in_domain", "random")
PRETRAIN_SOURCES = ("policy", "states")


@dataclass(frozen=True)
class EncoderConfig:
    """The frozen frame-averaged encoder Ψ (§4.1.1) and, for ``in_domain``, its pretraining."""
    weights: str = "auto"      # auto | imagenet | in_domain | random (dreamer.encoder)
    imagenet_path: Optional[str] = None  # a torchvision ResNet-18 state dict
    resolution: int = 64       # ψ's input side; the paper's code upsampled to 224
    cache_dir: str = "~/.cache/equidreamer/encoders"
    # in-domain pretraining (dreamer.pretrain_encoder), autoencoding frames from a random "policy" or
    # of "states" drawn across the task's state space (every joint over its range; DMC tasks)
    pretrain_source: str = "policy"
    pretrain_frames: int = 5000
    pretrain_steps: int = 400
    pretrain_batch: int = 32
    pretrain_lr: float = 1e-3
    seed: int = 0

    def __post_init__(self):
        if self.weights not in ENCODER_WEIGHTS:
            raise ValueError(f"unknown encoder weights {self.weights!r}; valid: {', '.join(ENCODER_WEIGHTS)}")
        if self.pretrain_source not in PRETRAIN_SOURCES:
            raise ValueError(f"unknown pretrain_source {self.pretrain_source!r}; "
                             f"valid: {', '.join(PRETRAIN_SOURCES)}")

    def pretrain_settings(self) -> dict:
        """The settings that make an in-domain encoder (its cache key)."""
        keys = ("resolution", "pretrain_frames", "pretrain_steps", "pretrain_batch", "pretrain_lr", "seed")
        settings = {k: getattr(self, k) for k in keys}
        # the default leaves the cache keys of earlier encoders as they were
        if self.pretrain_source != "policy":
            settings["pretrain_source"] = self.pretrain_source
        return settings


@dataclass
class TrainConfig:
    """``python -m dreamer.train``: algorithm 1's schedule, where it runs and what it logs.

    Counting: ``steps`` are *environment* steps, the unit of the DMC "100k steps" benchmarks; an
    agent (policy) step is ``action_repeat`` environment steps. ``train_ratio`` is DreamerV3's:
    replayed steps per agent step, so 512 with batch 16 × 64 is one update every 2 agent steps
    (≈ 25k updates per 100k environment steps at repeat 2)."""
    task: str = "cartpole_swingup"
    agent: str = "equidreamer"   # a key of AGENTS
    seed: int = 0
    steps: int = 100_000         # environment steps (action repeat included), the DMC benchmarks' unit
    action_repeat: Optional[int] = None  # None: the task's own (DMC 2, manipulation 1)
    prefill: int = 5_000         # environment steps of uniformly random actions before training
    # share of the prefill's episodes acted by the task's scripted expert instead (manipulation tasks;
    # 0: all random, the setting of every headline number)
    prefill_expert: float = 0.0
    # DMC tasks: frames rendered exactly symmetric (envs.dmc.render) instead of the benchmark's look,
    # whose floor and lighting break the symmetry by a few grey levels
    exact_symmetry: bool = False
    train_ratio: float = 512.0   # replayed steps per agent step (DreamerV3's name and default for DMC)
    batch: int = 16              # sequences per update (table 2)
    length: int = 64             # steps per sequence (table 2)
    capacity: int = 500_000      # replay capacity in agent steps
    eval_every: int = 10_000     # environment steps between evaluations
    eval_episodes: int = 5
    eval_video: bool = False     # a GIF of each evaluation's first episode in <logdir>/videos/
    checkpoint_every: int = 10_000  # environment steps
    log_every: int = 1_000       # environment steps
    logdir: str = ""             # default runs/<task>-<agent>-<seed>
    device: str = "auto"         # auto: cuda when available, else cpu
    # float32 | bfloat16 | auto (bf16 where the device multiplies natively in it). float32 stays the
    # default until a learning A/B shows that bf16 learns as float32 does.
    precision: str = "float32"
    threads: int = 2             # CPU threads for torch
    # the posterior scan's step through torch.compile (RSSM.compile_posterior; inductor, eager where
    # compiling fails): the same floats to rounding, a minute of compiling when a process starts
    compile: bool = False
    progress: bool = True
    # the model settings start from this recipe (RECIPES); model.* keys then override them
    recipe: str = "critic_fast"
    # gradient norm of each world-model loss term on the RSSM, at every log_every (5 extra backwards)
    diagnose: bool = True
    # an update whose loss or gradient is NaN or infinite is skipped (weights untouched) and counted;
    # this many in a row stop the run, naming the last good checkpoint
    max_nonfinite: int = 20
    model: ModelConfig = field(default_factory=ModelConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)

    def __post_init__(self):
        import envs

        from .runtime import PRECISIONS

        cli.one_of("agent", self.agent, AGENTS)
        cli.one_of("recipe", self.recipe, RECIPES)
        envs.family(self.task)  # names the valid tasks
        if self.device not in ("auto", "cpu") and not self.device.startswith("cuda"):
            raise cli.UserError(f"device must be auto, cpu or cuda[:N], got {self.device!r}")
        if self.precision not in PRECISIONS:
            raise cli.UserError(f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}")
        cli.at_least(self, 1, ("steps", "batch", "length", "capacity", "eval_every", "checkpoint_every",
                               "log_every", "action_repeat", "max_nonfinite"))
        if not 0.0 <= self.prefill_expert <= 1.0:
            raise cli.UserError(f"prefill_expert is a share of episodes in [0, 1], got {self.prefill_expert}")
        if self.exact_symmetry and "exact_symmetry" not in envs.family(self.task).OPTIONS:
            raise cli.UserError(f"exact_symmetry is an option of the DMC tasks, not of {self.task!r} "
                                "(the manipulation tasks' frames are exactly symmetric already)")
        if self.prefill_expert and self.task not in envs.expert_tasks():
            raise cli.UserError(f"prefill_expert needs a task with a scripted expert "
                                f"({', '.join(envs.expert_tasks())}), got task {self.task!r}")

    def resolved(self) -> "TrainConfig":
        """This config with ``action_repeat`` set to the task's own where it is None."""
        if self.action_repeat is not None:
            return self
        import envs

        return dataclasses.replace(self, action_repeat=envs.default_action_repeat(self.task))

    @property
    def window(self) -> int:
        """Steps of each replayed sequence: ``model.burn_in`` for its first state, then ``length`` trained."""
        return self.model.burn_in + self.length

    def env_options(self) -> dict:
        """The options ``envs.make`` builds this run's environment with."""
        look = {"exact_symmetry": True} if self.exact_symmetry else {}  # an option of the DMC tasks only
        return {"action_repeat": self.action_repeat, **look}

    @staticmethod
    def from_dict(d: dict) -> "TrainConfig":
        """The inverse of ``dataclasses.asdict`` (how checkpoints and config.json store it)."""
        nested = {"model": ModelConfig(**d["model"]), "encoder": EncoderConfig(**d["encoder"])}
        return TrainConfig(**{**d, **nested})


@dataclass
class EvaluateConfig:
    """``python -m dreamer.evaluate``: a run's agent on fresh episodes."""
    logdir: str = ""             # a run directory (checkpoint.pt) or a dreamer.export folder (weights.pt)
    episodes: int = 5
    seed: int = 0                # episode e starts from seed + e
    device: str = "auto"
    video: Optional[str] = None  # a GIF of the first episode at this path
    values: bool = False         # also compare the critic and reward head with what the episodes gave
    motion: bool = False         # also say how each joint moved (DMC tasks): range, time at a limit, turns
    probe: bool = False          # also fit a linear probe from the world model's state to the physics (DMC)
    explore: bool = False        # act with sampled actions (the policy that trains) instead of its mode
    threads: Optional[int] = None  # CPU threads for torch; None: the run's own setting


@dataclass
class ExportConfig:
    """``python -m dreamer.export``: a run's trained agent without what only a resume needs."""
    logdir: str = ""             # the run directory (its checkpoint.pt)
    out: str = ""                # the folder that gets weights.pt


@dataclass
class ReportConfig:
    """``python -m dreamer.report``: a run's curves and summary, or a sweep's statistics."""
    logdir: str = ""             # a run directory
    sweep: str = ""              # or dreamer.sweep folders, separated by commas (their runs pooled)
    tasks: str = ""              # with sweep: only these tasks' runs (comma-separated; default all)
    agents: str = ""             # with sweep: only these agents' runs (comma-separated; default all)
    out: str = ""


LAUNCHERS = ("local", "ray", "slurm", "submitit_local")


@dataclass
class LaunchConfig:
    """Where the runs of a sweep or an A/B go (:mod:`dreamer.launch`)."""
    launcher: str = "local"      # local | ray | slurm | submitit_local
    parallel: int = 1            # runs at once (local, slurm and submitit_local)
    cpus: int = 0                # CPUs (and torch threads) per run; 0: this machine's CPUs / parallel
    gpus: float = 0.0            # GPUs per run (ray, slurm)
    address: str = ""            # ray: the cluster to join ("": start one on this machine)
    partition: str = ""          # slurm partition ("": the cluster's default)
    time_min: int = 24 * 60      # slurm and submitit_local: time limit per run, minutes
    run: bool = True             # false: only tabulate what the runs have

    def __post_init__(self):
        cli.one_of("launcher", self.launcher, LAUNCHERS)
        cli.at_least(self, 1, ("parallel", "time_min"))
        cli.at_least(self, 0, ("cpus",))

    def cpus_per_run(self) -> int:
        import os

        return self.cpus or max(1, (os.cpu_count() or 1) // self.parallel)


@dataclass
class AblateConfig(LaunchConfig):
    """``python -m dreamer.ablate``: the learning A/B (every other key goes to each training run)."""
    arms: str = "defaults"       # comma-separated names of dreamer.ablate.ARMS
    seeds: str = "0,1"           # comma-separated
    out: str = ""                # the A/B folder: runs/<arm>-s<seed>, ablation.md/.csv/.png
    reports: str = ""            # report the runs into <reports>/<arm>-s<seed>, tabulate from there


@dataclass
class SweepConfig(LaunchConfig):
    """``python -m dreamer.sweep``: every (task, agent, seed) as one training run (every other key goes
    to each run)."""
    tasks: str = "cartpole_swingup"  # comma-separated
    agents: str = "equidreamer"      # comma-separated keys of AGENTS
    seeds: str = "0"                 # comma-separated
    out: str = ""                    # the sweep folder: runs/<task>-<agent>-s<seed>, sweep.json


@dataclass
class PretrainConfig:
    """``python -m dreamer.pretrain_encoder``: the in-domain encoder of a task, into the cache."""
    task: str = ""
    frames: int = EncoderConfig.pretrain_frames
    steps: int = EncoderConfig.pretrain_steps
    batch: int = EncoderConfig.pretrain_batch
    lr: float = EncoderConfig.pretrain_lr
    source: str = EncoderConfig.pretrain_source
    resolution: int = EncoderConfig.resolution
    seed: int = EncoderConfig.seed
    cache_dir: str = EncoderConfig.cache_dir

    def encoder(self) -> EncoderConfig:
        return EncoderConfig(weights="in_domain", resolution=self.resolution, cache_dir=self.cache_dir,
                             pretrain_source=self.source, pretrain_frames=self.frames,
                             pretrain_steps=self.steps, pretrain_batch=self.batch, pretrain_lr=self.lr,
                             seed=self.seed)
