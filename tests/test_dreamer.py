"""The equivariant world model and actor-critic: whole-model equivariance, overfitting, gradients."""
import math
from unittest import mock

import pytest
import torch

from dreamer import AGENTS, Agent, EncoderConfig, ModelConfig, TrainConfig
from dreamer.agent import replayed
from dreamer.config import RECIPES, recipe
from dreamer.observations import ObservationLayout
from dreamer.session import Session
from dreamer.swav import swapped_loss
from envs.dmc.domains import DOMAINS
from envs.manipulation.tasks import SYMMETRY as MANIPULATION
from envs.symmetry import Symmetry
from groups import transform_image
from equinn.fourier import FourierProduct

# The symmetries the tasks declare (envs): cartpole/acrobot (D_1 sign), cup catch (D_1 standard),
# reacher (D_2, torques negate under both mirrors), manipulation (C_4: p, (dx, dy), dz, dθ).
def _declared(domain):
    d = DOMAINS[domain]
    return Symmetry(d.group, d.action, {"image": d.group.trivial * 3})


SYMMETRIES = {
    "cartpole D_1": _declared("cartpole"),
    "cup D_1": _declared("ball_in_cup"),
    "reacher D_2": _declared("reacher"),
    "manipulation C_4": MANIPULATION,
}
EMBED_FIELDS = 3
SIZES = dict(units=24, deter=16, stoch=8, reward_bins=15, horizon=5, cnn_depth=4)
SMALL = ModelConfig(**SIZES)
# the SwAV agents at the test sizes, the prototypes learning from the first update, views unshifted
# (the loss is then a function of the batch alone; a drawn shift is equivariant in distribution only),
# with the norm term on so that the invariance tests cover it
SWAV = SMALL.replace(swav_prototypes=16, swav_dim=4, swav_freeze=0, swav_shift=0, swav_norm=1.0)


def small(cfg: ModelConfig) -> ModelConfig:
    """``cfg`` at the test sizes."""
    return cfg.replace(**SIZES)
RTOL = 1e-5  # float32, whole model: several layers of rounding at width ≤ 64
# bfloat16 (unit roundoff u = 2^-8): an equivariant layer under autocast rounds its input and its
# output once each, so g·x and x differ by at most 2u per layer where ρ(g) is not a signed
# permutation (where it is, bf16 rounding commutes with it and the error is that of the float32
# reductions); 8u bounds the ≤ 4 such layers on any path to a loss, relative to the loss.
BF16_RTOL = 8 * 2.0**-8


def _layout(name, size=16):
    """size × size images, and the vectors the symmetry declares (the gripper pose for manipulation)."""
    obs = SYMMETRIES[name].observation
    return ObservationLayout((obs["image"].dim, size, size), None,
                             {k: r.dim for k, r in obs.items() if k != "image"})


def _rho_embed(kind, symmetry, fields=EMBED_FIELDS):
    """A stand-in for the frozen encoder's output representation: ``fields`` regular fields of the
    agent's group."""
    return AGENTS[kind].symmetry(symmetry).group.regular * fields


def _agent(name, kind="equidreamer", cfg=SMALL):
    torch.manual_seed(0)
    agent = Agent(kind, SYMMETRIES[name], cfg, _layout(name), _rho_embed(kind, SYMMETRIES[name]))
    with torch.no_grad():  # move every weight off its initial value (zero-initialised heads included)
        for p in agent.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return agent


def _act(rho, g, x):
    return x @ torch.tensor(rho(g), dtype=x.dtype).T


def _close(a, b, what, rtol=RTOL, scale=0.0):
    """‖a − b‖ ≤ rtol·(‖b‖ + scale) + 1e-6, ``scale`` the magnitude of what b was computed from
    where b is a difference of larger terms."""
    err, ref = (a - b).norm().item(), b.norm().item()
    assert err <= rtol * (ref + scale) + 1e-6, f"{what}: error {err:.2e}, ‖b‖ {ref:.2e}, scale {scale:.2e}"


def _batch(agent, B=3, T=7):
    wm, layout = agent.world_model, agent.layout
    batch = {
        "embed": torch.randn(B, T, agent.symmetry.group.order * EMBED_FIELDS),
        **{k: torch.randn(B, T, n) for k, n in layout.vectors.items()},
        "image": torch.randint(0, 256, (B, T, *layout.image_shape), dtype=torch.uint8),
        "action": torch.rand(B, T, wm.rssm.rho_action.dim) * 2 - 1,
        "reward": torch.randn(B, T),
        "cont": (torch.rand(B, T) > 0.1).float(),
        "is_first": torch.zeros(B, T),
    }
    batch["is_first"][:, 0] = 1
    batch["is_first"][1, 4] = 1  # an episode boundary inside a sequence
    return batch


def _transform_batch(agent, g, batch):
    wm = agent.world_model
    out = dict(batch)
    out["embed"] = _act(agent.symmetry.group.regular * EMBED_FIELDS, g, batch["embed"])
    for key in agent.layout.vectors:
        out[key] = _act(agent.symmetry.observation[key], g, batch[key])
    out["action"] = _act(wm.rssm.rho_action, g, batch["action"])
    out["image"] = transform_image(g, batch["image"])  # what the SwAV agents' trained encoder reads
    return out


def _transform_state(rssm, g, s):
    return type(s)(_act(rssm.rho_deter, g, s.h), _act(rssm.rho_stoch, g, s.z),
                   _act(rssm.rho_stoch, g, s.mean), _act(rssm.rho_stoch, g, s.std))


@pytest.mark.parametrize("name", SYMMETRIES)
def test_posterior_and_prior_rollouts_are_equivariant(name):
    agent = _agent(name)
    rssm = agent.world_model.rssm
    batch = _batch(agent)
    T, B = batch["embed"].shape[1], batch["embed"].shape[0]
    noise = torch.randn(T, B, rssm.rho_stoch.dim)

    def tm(b):
        return {k: v.transpose(0, 1) for k, v in b.items()}

    embed = agent.world_model.obs_model.embed  # the image embedding and the vectors, in ρ_e
    with torch.no_grad():
        ref = tm(batch)
        post, prior = rssm.observe(embed(ref), ref["action"], ref["is_first"], noise=noise)
        for g in agent.symmetry.group.elements:
            moved = tm(_transform_batch(agent, g, batch))
            post_g, prior_g = rssm.observe(embed(moved), moved["action"], moved["is_first"],
                                           noise=_act(rssm.rho_stoch, g, noise))
            for a, b, what in [(post_g, post, "posterior"), (prior_g, prior, "prior")]:
                expected = _transform_state(rssm, g, b)
                for field in ("h", "z", "mean", "std"):
                    _close(getattr(a, field), getattr(expected, field), f"{what}.{field}, g={g}")

            # imagination from transformed states under transformed actions (prior samples transformed too)
            start = post.flatten()
            actions = torch.rand(4, start.h.shape[0], rssm.rho_action.dim) * 2 - 1
            eps = torch.randn(4, start.h.shape[0], rssm.rho_stoch.dim)

            def run(s, acts, prior_noise):
                it = iter(acts)
                return rssm.imagine(s, lambda f: next(it), 4, prior_noise)

            traj, _ = run(start, actions, eps)
            eps_g = _act(rssm.rho_stoch, g, eps)
            traj_g, _ = run(_transform_state(rssm, g, start), _act(rssm.rho_action, g, actions), eps_g)
            expected = _transform_state(rssm, g, traj)
            for field in ("h", "z", "mean", "std"):
                _close(getattr(traj_g, field), getattr(expected, field), f"imagination.{field}, g={g}")


@pytest.mark.parametrize("name", SYMMETRIES)
def test_heads_actor_and_critic(name):
    agent = _agent(name)
    wm, ac = agent.world_model, agent.actor_critic
    feat = torch.randn(10, wm.rho_feat.dim)
    with torch.no_grad():
        mean, std = ac.actor(feat)
        for g in agent.symmetry.group.elements:
            feat_g = _act(wm.rho_feat, g, feat)
            mean_g, std_g = ac.actor(feat_g)
            _close(mean_g, _act(wm.rssm.rho_action, g, mean), f"actor mean, g={g}")
            _close(std_g, std, f"actor std (invariant), g={g}")
            for head in (wm.reward_head, wm.cont_head, ac.critic.net):
                _close(head(feat_g), head(feat), f"invariant head, g={g}")
            _close(wm.obs_model.predictor(feat_g),
                   _act(wm.obs_model.rho_embed, g, wm.obs_model.predictor(feat)),
                   f"embedding predictor, g={g}")


def _losses(agent, batch, post_noise, imag_noise):
    """World-model, actor and critic loss of a batch under the agent's precision, each with the scale
    its rounding is relative to: the actor loss is a mean of log π · advantage (REINFORCE) or of
    advantages (backprop), differences of returns that the randomised heads here make ~1e7, so its
    rounding scales with its terms, not with the mean itself (a small difference of large terms)."""
    wm, ac = agent.world_model, agent.actor_critic
    ac.return_scale.fill_(1.0)
    with agent.autocast():
        wm_loss, _, post = wm.loss(batch, noise=post_noise)
    actor_loss, critic_loss, metrics = agent.actor_critic_loss(post, batch, noise=imag_noise)
    assert all(x.dtype == torch.float32 for x in (wm_loss, actor_loss, critic_loss))  # losses in float32
    scale = metrics["advantage_abs"].item()
    if agent.cfg.actor_grad == "reinforce":
        scale *= metrics["logp_abs"].item()
    return {"world model": (wm_loss.detach(), 0.0), "actor": (actor_loss.detach(), scale),
            "critic": (critic_loss.detach(), 0.0)}


def _assert_losses_invariant(agent, batch, rtol, what="", vector=False):
    """Each loss of the transformed batch (and transformed noise) equals the original's within its own
    bound; with ``vector`` the three together within the bound of their vector too."""
    rssm = agent.world_model.rssm
    B, T = batch["reward"].shape
    # imagination starts from the trained steps, or their last imag_last
    trained = T - agent.cfg.burn_in
    H, N = agent.cfg.horizon, B * min(agent.cfg.imag_last or trained, trained)
    noise = torch.randn(T, B, rssm.rho_stoch.dim)
    ac_noise = {"latent": torch.randn(H, N, rssm.rho_stoch.dim),
                "action": torch.randn(H, N, rssm.rho_action.dim)}
    ref = _losses(agent, batch, noise, ac_noise)
    for g in agent.symmetry.group.elements:
        moved_noise = {"latent": _act(rssm.rho_stoch, g, ac_noise["latent"]),
                       "action": _act(rssm.rho_action, g, ac_noise["action"])}
        moved = _losses(agent, _transform_batch(agent, g, batch), _act(rssm.rho_stoch, g, noise), moved_noise)
        for key, (value, scale) in ref.items():
            _close(moved[key][0], value, f"{what}{key} loss, g={g}", rtol, scale)
        if vector:  # the three together, as before: no loss may be further off than the vector bound allows
            _close(torch.stack([v for v, _ in moved.values()]), torch.stack([v for v, _ in ref.values()]),
                   f"{what}[world model, actor, critic] loss, g={g}", rtol)


@pytest.mark.parametrize("name", SYMMETRIES)
@pytest.mark.parametrize("product", ["dense", "fourier"])
@pytest.mark.parametrize("precision", ["float32", "bfloat16"])
def test_total_loss_is_invariant(name, product, precision, block_product):
    """Each loss (world model, actor, critic) of a transformed batch equals the original's, in
    float32 to rounding and under bfloat16 autocast to bf16's (BF16_RTOL), with the dense and the
    Fourier-basis products."""
    # at this batch every layer out of regular fields takes the product under test
    block_product("always" if product == "fourier" else "never")
    agent = _agent(name)
    agent.compute_dtype = getattr(torch, precision)
    batch = _batch(agent, B=8, T=64)  # 512 rows: the layers out of regular fields take their large-batch path
    calls = []
    original = FourierProduct.apply
    with mock.patch.object(FourierProduct, "apply", lambda *a: calls.append(1) or original(*a)):
        _assert_losses_invariant(agent, batch, RTOL if precision == "float32" else BF16_RTOL, vector=True)
    # the block-diagonal path ran
    assert bool(calls) == (product == "fourier" and agent.symmetry.group.order > 1)


@pytest.mark.parametrize("kind", ["equidreamer", "dreamer_plus", "dreamerv3"])
def test_world_model_overfits_a_tiny_dataset(kind):
    agent = _agent("reacher D_2", kind, SMALL.replace(model_lr=3e-3))
    batch = _batch(agent, B=4, T=12)
    batch["reward"] = torch.sin(torch.arange(12.0))[None].expand(4, 12) + batch["action"][..., 0]
    first = None
    for _ in range(150):
        metrics, _ = agent.train_world_model(batch)
        first = first if first is not None else metrics["loss/world_model"].item()
    last = metrics["loss/world_model"].item()
    assert last < 0.5 * first, f"{kind}: world-model loss went from {first:.3f} to {last:.3f}"


@pytest.mark.parametrize("name", ["cup D_1", "manipulation C_4"])  # without and with vector observations
@pytest.mark.parametrize("kind", list(AGENTS))
def test_one_full_update_gives_finite_gradients_everywhere(kind, name):
    torch.manual_seed(0)
    agent = Agent(kind, SYMMETRIES[name], SWAV, _layout(name), _rho_embed(kind, SYMMETRIES[name]))
    batch = _batch(agent)
    metrics = agent.train_step(batch)
    assert all(torch.isfinite(torch.as_tensor(v)).all() for v in metrics.values())
    modules = [agent.world_model, agent.actor_critic.actor, agent.actor_critic.critic]
    for module in modules:
        for param_name, p in module.named_parameters():
            if p.requires_grad:  # not the SwAV targets' momentum copy
                assert p.grad is not None and torch.isfinite(p.grad).all(), f"{kind}, {name}: {param_name}"


def test_parameter_counts_stay_close_across_groups():
    counts = {name: Agent("equidreamer", sym, layout=_layout(name, 64),
                          rho_embed=_rho_embed("equidreamer", sym, 512)).parameter_counts()
              for name, sym in SYMMETRIES.items()}
    plain_symmetry = SYMMETRIES["cartpole D_1"]
    plain = Agent("dreamer_plus", plain_symmetry, rho_embed=_rho_embed("dreamer_plus", plain_symmetry, 512)
                  ).parameter_counts()
    for name, c in counts.items():
        for module in ("model", "actor", "critic"):
            assert 0.7 < c[module] / plain[module] < 1.3, (name, module, c[module], plain[module])


def test_field_counts_are_size_over_sqrt_order_rounded_to_the_multiple():
    from dreamer.config import regular_fields
    from groups import C, D

    # 512/√2 = 362.04, 256/√2 = 181.02, 32/√2 = 22.6; 512/√8 = 181.02, 256/√8 = 90.5
    assert [regular_fields(s, D(1)) for s in (512, 256, 32)] == [362, 181, 23]
    assert [regular_fields(s, D(1), 16) for s in (512, 256, 32)] == [368, 176, 23]
    assert [regular_fields(s, C(8), 16) for s in (512, 256, 32)] == [176, 96, 11]
    assert [regular_fields(s, D(2), 16) for s in (512, 256, 32)] == [256, 128, 16]
    assert [regular_fields(s, C(1), 16) for s in (512, 256, 32, 3)] == [512, 256, 32, 3]
    assert regular_fields(1, C(8), 16) == 1
    with pytest.raises(ValueError, match="field_multiple must be a positive integer"):
        ModelConfig(field_multiple=0)


def test_bad_agent_names_valid_ones():
    with pytest.raises(ValueError, match="valid: equidreamer, dreamer_plus, dreamerv3"):
        Agent("dreamer", SYMMETRIES["cartpole D_1"], SMALL)
    with pytest.raises(ValueError, match="unknown model setting"):
        SMALL.replace(unitz=3)


@pytest.mark.parametrize("kind", ["equidreamer", "dreamer_plus", "dreamerv3"])
def test_a_session_builds_the_agent_of_each_declared_task(kind):
    for task, group in [("cartpole_swingup", "D_1"), ("reacher_easy", "D_2"), ("block_pulling", "C_4")]:
        cfg = TrainConfig(task=task, agent=kind, model=SMALL, encoder=EncoderConfig(weights="random"))
        session = Session(cfg, torch.device("cpu"))
        try:
            agent = session.agent
            assert str(agent.symmetry.group) == (group if kind == "equidreamer" else "C_1")
            if session.encoder is not None:  # the encoder's output is the embedding the model predicts
                assert agent.world_model.obs_model.image_dim == session.encoder.rho_out.dim
        finally:
            session.close()


def test_imagined_dynamics_see_actions_clipped_like_the_environment():
    """The replay only holds actions in [−1, 1]; imagination must not feed the dynamics more."""
    agent = _agent("cartpole D_1")
    wm, ac, rssm = agent.world_model, agent.actor_critic, agent.world_model.rssm
    batch = _batch(agent)
    _, _, post = wm.loss(batch)
    N, H = post.flatten().h.shape[0], agent.cfg.horizon
    seen = []
    original = rssm.imagine_step
    with mock.patch.object(rssm, "imagine_step", lambda s, a, eps: seen.append(a) or original(s, a, eps)):
        ac.loss(wm, post.flatten(), noise={"latent": torch.randn(H, N, rssm.rho_stoch.dim),
                                           "action": 10 * torch.randn(H, N, rssm.rho_action.dim)})
    actions = torch.stack(seen)
    assert actions.abs().max() == 1.0 and (actions.abs() == 1.0).float().mean() > 0.5


@pytest.mark.parametrize("name", SYMMETRIES)
@pytest.mark.parametrize("recipe_name", RECIPES)
def test_total_loss_is_invariant_for_every_recipe(name, recipe_name):
    """Each recipe's losses (its GRU cell, critic targets, slowreg, repval, backprop actor) of a
    transformed batch equal the original's, in float32 to rounding."""
    agent = _agent(name, cfg=small(recipe(recipe_name)))
    _assert_losses_invariant(agent, _batch(agent), RTOL, f"{recipe_name}: ")


@pytest.mark.parametrize("name", SYMMETRIES)
def test_total_loss_with_imagination_from_the_last_steps_is_invariant(name):
    """Starting imagination (and repval) from the last steps of each window only selects states, each
    an equivariant function of the batch: the losses of a transformed batch equal the original's,
    in float32 to rounding (with repval, which reads the same steps)."""
    agent = _agent(name, cfg=SMALL.replace(imag_last=2, repval=0.3, critic_target="online"))
    _assert_losses_invariant(agent, _batch(agent), RTOL, "imag_last: ")


@pytest.mark.parametrize("name", SYMMETRIES)
@pytest.mark.parametrize("kind", ["equidreamer", "dreamerv3"])
def test_total_loss_with_a_burn_in_is_invariant(name, kind):
    """The burn-in steps only build the first state, an equivariant function of them: the losses
    of a transformed batch equal the original's, in float32 to rounding."""
    agent = _agent(name, kind, SMALL.replace(burn_in=3))
    _assert_losses_invariant(agent, _batch(agent), RTOL, "burn_in: ")


def test_burn_in_trains_the_later_steps_from_the_state_the_first_ones_give():
    """With burn_in K the world model's per-step terms and posterior states are those of steps K …
    T − 1 of the same pass without it (the same recurrence, the same noise); the first K steps take
    no gradient, the imagination and repval start from the later ones only, and an episode that
    begins at step K makes the first K steps irrelevant."""
    K, B, T = 3, 3, 7
    plain, burnt = _agent("cartpole D_1"), _agent("cartpole D_1", cfg=SMALL.replace(burn_in=K))
    burnt.load_state_dict(plain.state_dict())
    batch = _batch(plain, B, T)
    batch["embed"].requires_grad_(True)
    noise = torch.randn(T, B, plain.world_model.rssm.rho_stoch.dim)
    ref_terms, ref_post = plain.world_model.terms(batch, noise)
    terms, post = burnt.world_model.terms(batch, noise)
    for key in ("obs", "reward", "cont", "dyn", "rep"):
        torch.testing.assert_close(terms[key], ref_terms[key][K:], msg=key)
    for field in ("h", "z", "mean", "std"):
        torch.testing.assert_close(getattr(post, field), getattr(ref_post, field)[K:], msg=field)
    grad, = torch.autograd.grad(sum(v.sum() for k, v in terms.items() if not k.startswith("_")),
                                batch["embed"])
    assert (grad[:, :K] == 0).all() and (grad[:, K:] != 0).any()
    loss, _, post = burnt.world_model.loss(batch, noise)
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in burnt.world_model.rssm.gru.parameters())
    replay = replayed(post.detach(), batch)
    torch.testing.assert_close(replay["reward"], batch["reward"][:, K:].T)
    assert post.flatten().h.shape[0] == B * (T - K)
    # a new episode at step K: the burn-in is forgotten, the loss that of steps K … T − 1 alone
    batch["is_first"][:, K] = 1
    tail = {k: v[:, K:] for k, v in batch.items()}
    torch.testing.assert_close(burnt.world_model.loss(batch, noise)[0],
                               plain.world_model.loss(tail, noise[K:])[0])


@pytest.mark.parametrize("name", ["cartpole D_1", "reacher D_2", "manipulation C_4"])
def test_swav_agent_losses_are_invariant_and_its_posterior_equivariant(name):
    """The equivariant SwAV observation model (app. B): the whole-model losses of a transformed batch
    (images transformed too) equal the original's in float32, and the posterior of transformed images
    is the transformed posterior."""
    agent = _agent(name, "equidreamer_swav", SWAV)
    batch = _batch(agent)
    _assert_losses_invariant(agent, batch, RTOL, "swav: ", vector=True)
    wm = agent.world_model
    rssm, embed = wm.rssm, wm.obs_model.embed
    T, B = batch["reward"].shape[1], batch["reward"].shape[0]
    noise = torch.randn(T, B, rssm.rho_stoch.dim)
    tm = {k: v.transpose(0, 1) for k, v in batch.items()}
    with torch.no_grad():
        post = rssm.posterior(embed(tm), tm["action"], tm["is_first"], noise=noise)
        for g in agent.symmetry.group.elements:
            moved = {k: v.transpose(0, 1) for k, v in _transform_batch(agent, g, batch).items()}
            post_g = rssm.posterior(embed(moved), moved["action"], moved["is_first"],
                                    noise=_act(rssm.rho_stoch, g, noise))
            expected = _transform_state(rssm, g, post)
            for field in ("h", "z", "mean", "std"):
                _close(getattr(post_g, field), getattr(expected, field), f"swav posterior.{field}, g={g}")


def test_swav_momentum_copy_and_frozen_prototypes():
    """The targets' encoder trails the trained one by the momentum step; the prototypes stay put for
    ``swav_freeze`` updates, then learn."""
    agent = _agent("cartpole D_1", "equidreamer_swav", SWAV.replace(swav_freeze=2, swav_momentum=0.25))
    obs = agent.world_model.obs_model
    batch = _batch(agent)
    protos = obs.prototypes.weight.detach().clone()
    slow, fast = (next(m.parameters()).detach().clone() for m in (obs.momentum["encoder"], obs.encoder))
    agent.train_world_model(batch)
    expected = slow + 0.25 * (next(obs.encoder.parameters()).detach() - slow)
    torch.testing.assert_close(next(obs.momentum["encoder"].parameters()), expected)
    assert not torch.equal(next(obs.encoder.parameters()), fast)
    agent.train_world_model(batch)
    assert torch.equal(obs.prototypes.weight, protos) and obs.updates.item() == 2
    agent.train_world_model(batch)
    assert not torch.equal(obs.prototypes.weight, protos)


def test_swav_baseline_is_the_loss_of_uniform_predictions():
    """The logged bar ``loss/obs_baseline`` in closed form, 2 |G| log K, against L_swav + L_temp of
    predictions uniform over the prototypes, on the batch's own targets (two shifted views)."""
    agent = _agent("manipulation C_4", "equidreamer_swav", SWAV.replace(swav_shift=2))
    obs = agent.world_model.obs_model
    tm = obs.prepare({k: v.transpose(0, 1) for k, v in _batch(agent).items()})
    with torch.no_grad():
        w1, w2 = (obs.prototypes.targets(obs.momentum["obs_proj"](obs._x(obs.momentum["encoder"], tm[view])),
                                         SWAV.swav_eps, SWAV.swav_iterations) for view in ("view1", "view2"))
        uniform = torch.full_like(w1, -math.log(SWAV.swav_prototypes))
        explicit = swapped_loss(uniform, uniform, w1, w2) + swapped_loss(uniform, uniform, w1, w2)
        baseline = obs.baseline(tm, obs.embed(tm))
    assert baseline.shape == explicit.shape == tm["reward"].shape
    torch.testing.assert_close(baseline, explicit, rtol=1e-6, atol=0.0)  # float32 sums of K·|G| terms
