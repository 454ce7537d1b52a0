"""The RL arithmetic on hand-computable cases: λ-returns, symlog and two-hot, the KL with free bits
and its balance, return normalisation, the slow critic, the actor loss, and each recipe setting
(critic targets, slowreg, repval, the backprop actor, the GRU's update bias)."""
import math
from unittest import mock

import pytest
import torch

from dreamer import Agent, ModelConfig
from dreamer.actor_critic import actor_loss, clip_action, lambda_returns, return_range
from dreamer.agent import replayed
from dreamer.config import RECIPES, recipe
from dreamer.distributions import TwoHot, gaussian_kl, symexp, symlog
from equinn import EquivariantGRUCell
from groups import D

from test_dreamer import SMALL, SYMMETRIES, _agent, _batch, small


def test_lambda_returns_by_hand():
    reward = torch.tensor([9.0, 1.0, 2.0])  # r_0 is never used
    cont = torch.tensor([9.0, 1.0, 0.5])
    value = torch.tensor([0.0, 10.0, 20.0])
    # R_2 = v_2 = 20; R_1 = 2 + .9·.5·(.5·20 + .5·20) = 11; R_0 = 1 + .9·1·(.5·10 + .5·11) = 10.45
    assert lambda_returns(reward, cont, value, 0.9, 0.5).tolist() == pytest.approx([10.45, 11.0])
    # λ = 1: discounted rewards bootstrapped by the last value; λ = 0: one-step TD targets
    assert lambda_returns(reward, cont, value, 0.9, 1.0).tolist() == pytest.approx(
        [1 + 0.9 * (2 + 0.45 * 20), 11.0])
    assert lambda_returns(reward, cont, value, 0.9, 0.0).tolist() == pytest.approx([1 + 9.0, 2 + 0.45 * 20])
    # a restart at s_2 (a new episode in a replayed sequence): nothing leads there, R_1 = v_1
    restart = torch.tensor([0.0, 0.0, 1.0])
    assert lambda_returns(reward, cont, value, 0.9, 0.5, restart).tolist() == pytest.approx(
        [1 + 0.9 * (5 + 5), 10.0])


def test_symlog_and_two_hot_by_hand():
    x = torch.tensor([-1e4, -3.0, 0.0, 0.5, 7.0])
    assert torch.allclose(symexp(symlog(x)), x, rtol=1e-6)
    assert symlog(torch.tensor(math.e - 1)).item() == pytest.approx(1.0)
    logits = torch.randn(5)
    dist = TwoHot(logits)  # bins −20, −10, 0, 10, 20 in symlog space
    logp = logits.log_softmax(-1)
    # symlog(target) = 5: halfway between the bins 0 and 10
    assert dist.log_prob(symexp(torch.tensor(5.0))).item() == pytest.approx(
        (0.5 * logp[2] + 0.5 * logp[3]).item())
    # on a bin, all its weight; beyond the last bin, clamped to it
    assert dist.log_prob(symexp(torch.tensor(10.0))).item() == pytest.approx(logp[3].item())
    assert dist.log_prob(symexp(torch.tensor(50.0))).item() == pytest.approx(logp[4].item())
    peaked = TwoHot(torch.tensor([-1e9, -1e9, -1e9, 0.0, -1e9]))
    assert peaked.mean.item() == pytest.approx(symexp(torch.tensor(10.0)).item(), rel=1e-6)


def test_gaussian_kl_by_hand():
    one = torch.ones(1)
    assert gaussian_kl(one, one, 0 * one, one).item() == pytest.approx(0.5)  # ½ (μ_q − μ_p)²
    expected = 0.5 * (0.25 - 1 - math.log(0.25))  # KL(N(0, 1) ‖ N(0, 2²))
    assert gaussian_kl(0 * one, one, 0 * one, 2 * one).item() == pytest.approx(expected)
    assert (gaussian_kl(torch.ones(3), torch.ones(3), torch.zeros(3), torch.ones(3)).item()
            == pytest.approx(1.5))


def _rssm_grads(wm, term, batch):
    terms, _ = wm.terms(batch)
    params = dict(wm.rssm.named_parameters())
    grads = torch.autograd.grad(terms[term].mean(), list(params.values()), allow_unused=True)
    return {n: (0.0 if g is None else g.abs().sum().item()) for n, g in zip(params, grads)}


def test_kl_balance_and_free_bits():
    """kl_dyn trains only the prior, kl_rep only the posterior (stop-gradients), each scaled by
    its β and clamped below at the free nats."""
    agent = _agent("cartpole D_1", cfg=SMALL.replace(free_nats=0.0))
    wm = agent.world_model
    batch = {k: v[:, :1] for k, v in _batch(agent).items()}  # one step: h_0 does not see the posterior
    rep, dyn = _rssm_grads(wm, "rep", batch), _rssm_grads(wm, "dyn", batch)
    prior = [n for n in rep if n.startswith("prior_net")]
    posterior = [n for n in rep if n.startswith("posterior_")]
    assert all(rep[n] == 0 for n in prior) and any(rep[n] > 0 for n in posterior)
    assert all(dyn[n] == 0 for n in posterior) and any(dyn[n] > 0 for n in prior)
    terms, _ = wm.terms(batch)
    assert torch.equal(terms["dyn"], SMALL.beta_dyn * terms["_kl_dyn"])
    assert torch.equal(terms["rep"], SMALL.beta_rep * terms["_kl_rep"])
    # with free nats above every KL the terms are the constant β·free and carry no gradient
    high = 1 + max(terms["_kl_dyn"].max().item(), terms["_kl_rep"].max().item())
    wm.cfg = SMALL.replace(free_nats=high)
    terms, _ = wm.terms(batch)
    assert torch.equal(terms["dyn"], torch.full_like(terms["dyn"], SMALL.beta_dyn * high))
    assert all(v == 0 for v in _rssm_grads(wm, "rep", batch).values())


def test_return_normalisation_and_slow_critic_by_hand():
    returns = torch.arange(101.0)  # 5 % and 95 % percentiles: 5 and 95
    assert return_range(returns).item() == pytest.approx(90.0)
    agent = _agent("cartpole D_1", cfg=SMALL.replace(slow_critic=0.75))
    ac = agent.actor_critic
    slow = [p.clone() for p in ac.slow_critic.parameters()]
    online = [p.clone() for p in ac.critic.parameters()]
    ac.update_slow_critic()
    for s, o, new in zip(slow, online, ac.slow_critic.parameters()):
        assert torch.allclose(new, 0.75 * s + 0.25 * o)  # Polyak: slow ← τ slow + (1 − τ) online


def test_return_scale_is_an_ema_and_divides_only_above_one():
    agent = _agent("cartpole D_1", cfg=SMALL.replace(return_decay=0.5))
    wm, ac = agent.world_model, agent.actor_critic
    _, _, post = wm.loss(_batch(agent))
    captured = {}
    original = lambda_returns

    def spy(*a, **k):
        captured["returns"] = original(*a, **k)
        return captured["returns"]

    ac.return_scale.fill_(3.0)
    with mock.patch("dreamer.actor_critic.lambda_returns", spy):
        _, _, metrics = ac.loss(wm, post.flatten())
    expected = 0.5 * 3.0 + 0.5 * return_range(captured["returns"])
    assert metrics["return_scale"].item() == pytest.approx(expected.item(), rel=1e-6)


def test_actor_loss_sign_weights_and_entropy():
    logp = torch.tensor([0.0, 0.0], requires_grad=True)
    entropy = torch.tensor([1.0, 2.0], requires_grad=True)
    advantage = torch.tensor([2.0, -1.0])
    weight = torch.tensor([1.0, 0.5])
    loss = actor_loss(logp, advantage, entropy, weight, eta=0.1, backprop=False)
    assert loss.item() == pytest.approx(-(1.0 * (0 + 0.1) + 0.5 * (0 + 0.2)) / 2)
    loss.backward()
    # descending the loss raises log π where the advantage is positive and lowers it where negative,
    # each step weighted by w; the entropy bonus always pushes entropy up, by η·w
    assert logp.grad.tolist() == pytest.approx([-1.0, 0.25])
    assert entropy.grad.tolist() == pytest.approx([-0.05, -0.025])
    adv = advantage.clone().requires_grad_(True)
    actor_loss(logp, adv, entropy, weight, eta=0.1, backprop=True).backward()
    assert adv.grad.tolist() == pytest.approx([-0.5, -0.25])  # backprop: the advantage itself is maximised


def test_clip_action_is_exact_and_passes_a_scaled_gradient():
    a = torch.tensor([-3.0, -0.5, 0.25, 2.0], requires_grad=True)
    out = clip_action(a)
    assert out.tolist() == [-1.0, -0.5, 0.25, 1.0]
    out.sum().backward()
    assert a.grad.tolist() == pytest.approx([1 / 3, 1.0, 1.0, 0.5])


def _critic_targets(cfg):
    """Every two-hot target the critic loss uses, the critics' inputs and the replay, for one loss."""
    agent = _agent("cartpole D_1", cfg=cfg)
    wm, ac = agent.world_model, agent.actor_critic
    with torch.no_grad():  # the slow copy differs from the online critic
        for p in ac.slow_critic.parameters():
            p.add_(0.3 * torch.randn_like(p))
    batch = _batch(agent)
    _, _, post = wm.loss(batch)
    post = post.detach()
    replay = replayed(post, batch)
    targets, inputs = [], []
    log_prob, forward = TwoHot.log_prob, type(ac.critic).forward
    with mock.patch.object(TwoHot, "log_prob", lambda self, y: targets.append(y) or log_prob(self, y)), \
            mock.patch.object(type(ac.critic), "forward",
                              lambda self, f: inputs.append((self, f)) or forward(self, f)):
        ac.loss(wm, post.flatten(), replay=replay)
    return agent, targets, inputs, replay


@pytest.mark.parametrize("target", ["slow", "online"])
def test_critic_targets_slowreg_and_repval(target):
    cfg = SMALL.replace(critic_target=target, slowreg=1.0, repval=0.3)
    agent, targets, inputs, replay = _critic_targets(cfg)
    wm, ac = agent.world_model, agent.actor_critic
    critic, feat = inputs[0]
    assert critic is (ac.critic if target == "online" else ac.slow_critic)  # the values inside the returns
    with torch.no_grad():
        returns = lambda_returns(wm.reward(feat), wm.cont(feat), critic(feat).mean, cfg.gamma, cfg.lam)
        slow = ac.slow_critic(feat[:-1]).mean
    returns_target, slowreg_target, repval_target = targets
    torch.testing.assert_close(returns_target, returns)
    torch.testing.assert_close(slowreg_target, slow)  # slowreg pulls towards the slow copy's values
    T, B = replay["reward"].shape
    boot = returns[0].reshape(T, B)  # each replayed state's imagined return
    expected = lambda_returns(replay["reward"], replay["cont"], boot, cfg.gamma, cfg.lam, replay["is_first"])
    torch.testing.assert_close(repval_target, expected)
    assert torch.equal(inputs[-1][1], replay["feat"][:-1])  # repval is the critic on the replayed states


def test_recipe_settings_without_slowreg_or_repval_use_one_target():
    _, targets, _, _ = _critic_targets(SMALL)
    assert len(targets) == 1


def test_backprop_actor_gradient_runs_through_the_dynamics():
    """With a zero critic and no entropy bonus the backprop actor's only path to its loss is
    a_t → dynamics → rewards and continues; over one step (where the actor's input, sg(s_0), does
    not depend on its weights) its gradient matches finite differences (float64), and it reaches
    neither the world model nor the critic."""
    cfg = SMALL.replace(actor_grad="backprop", entropy=0.0, return_decay=1.0, horizon=1)
    agent = _agent("cartpole D_1", cfg=cfg).double()
    wm, ac, rssm = agent.world_model, agent.actor_critic, agent.world_model.rssm
    for critic in (ac.critic, ac.slow_critic):
        torch.nn.init.zeros_(critic.net[-1].coefficients)  # zero logits: v ≡ 0
        torch.nn.init.zeros_(critic.net[-1].bias_coefficients)
    batch = {k: (v.double() if v.is_floating_point() else v) for k, v in _batch(agent).items()}
    _, _, post = wm.loss(batch, noise=torch.zeros(7, 3, rssm.rho_stoch.dim, dtype=torch.float64))
    start = post.detach().flatten()
    N, H = start.h.shape[0], cfg.horizon
    noise = {"latent": torch.randn(H, N, rssm.rho_stoch.dim, dtype=torch.float64),
             "action": torch.zeros(H, N, rssm.rho_action.dim, dtype=torch.float64)}  # a = tanh(·): no clip

    def loss():
        ac.return_scale.fill_(1.0)
        return ac.loss(wm, start, noise=noise)[0]

    weight = next(ac.actor.parameters())
    (grad,) = torch.autograd.grad(loss(), [weight])
    assert grad.abs().max() > 0
    direction = torch.randn_like(weight)
    eps = 1e-6
    with torch.no_grad():
        weight.add_(eps * direction)
        up = loss()
        weight.sub_(2 * eps * direction)
        down = loss()
        weight.add_(eps * direction)
    numeric = (up - down) / (2 * eps)
    assert numeric.item() == pytest.approx((grad * direction).sum().item(), rel=1e-5)
    metrics = agent.train_actor_critic(post.detach(), batch)
    assert all(p.grad is None for p in wm.parameters())  # the world model keeps its own gradient only
    assert metrics["grad_norm/actor"] > 0


def test_imag_last_starts_imagination_and_repval_from_the_last_steps():
    K = 2
    agent = _agent("cartpole D_1", cfg=SMALL.replace(imag_last=K, repval=0.3))
    batch = _batch(agent)
    _, _, post = agent.world_model.loss(batch)
    post = post.detach()
    seen = {}
    original = agent.actor_critic.loss

    def spy(wm, start, noise=None, replay=None):
        seen.update(start=start, replay=replay)
        return original(wm, start, noise=noise, replay=replay)

    with mock.patch.object(agent.actor_critic, "loss", spy):
        metrics = agent.train_actor_critic(post, batch)
    B = batch["reward"].shape[0]
    assert seen["start"].h.shape[0] == K * B
    for name in ("h", "z", "mean", "std"):  # the last K steps of every window, time-major
        assert torch.equal(getattr(seen["start"], name), getattr(post, name)[-K:].flatten(0, 1))
    assert torch.equal(seen["replay"]["feat"], post.feat[-K:])
    for key in ("reward", "cont", "is_first"):
        assert torch.equal(seen["replay"][key], batch[key][:, -K:].transpose(0, 1).float())
    assert "loss/repval" in metrics and metrics["grad_norm/critic"] > 0


def test_reinforce_actor_gradient_needs_no_graph_through_the_dynamics():
    agent = _agent("cartpole D_1")
    wm, ac = agent.world_model, agent.actor_critic
    _, _, post = wm.loss(_batch(agent))
    seen = []
    original = wm.reward
    with mock.patch.object(wm, "reward", lambda f: seen.append(f.requires_grad) or original(f)):
        actor, _, _ = ac.loss(wm, post.detach().flatten())
    assert seen == [False] and actor.requires_grad


def test_gru_update_bias_by_hand():
    """With zero weights every gate pre-activation is 0: u = σ(b) weighs the candidate n = tanh(0) = 0,
    so h' = (1 − σ(b)) h; DreamerV3's b = −1 keeps 73 % of h."""
    G = D(1)
    for norm in (False, True):
        cell = EquivariantGRUCell(G.regular, G.regular * 2, norm=norm, update_bias=-1.0)
        with torch.no_grad():
            for p in cell.parameters():
                p.zero_()
        h = torch.randn(3, 4)
        torch.testing.assert_close(cell(torch.randn(3, 2), h), (1 - torch.sigmoid(torch.tensor(-1.0))) * h)
    plain = EquivariantGRUCell(G.regular, G.regular * 2)
    with torch.no_grad():
        for p in plain.parameters():
            p.zero_()
    h = torch.randn(3, 4)
    torch.testing.assert_close(plain(torch.randn(3, 2), h), 0.5 * h)
    with pytest.raises(ValueError, match="nn.GRUCell"):
        EquivariantGRUCell(G.regular, G.regular, norm=True).export()


def test_recipes_are_valid_settings():
    assert RECIPES["paper_table2"] == {}
    assert recipe("paper_table2") == ModelConfig()
    assert recipe("table2_backprop") == ModelConfig(actor_grad="backprop", imag_last=16)
    assert recipe("critic_fast") == recipe("table2_backprop").replace(
        critic_target="online", slowreg=1.0, repval=0.3, slow_critic=0.98, critic_lr=2.4e-4)
    assert recipe("critic_fast").entropy == 3e-4  # table 2's
    assert recipe("critic_fast_entropy") == recipe("critic_fast").replace(entropy=3e-3)
    code = recipe("paper_code")
    assert ((code.model_lr, code.lam, code.actor_grad, code.critic_target)
            == (1e-4, 0.95, "backprop", "online"))
    assert recipe("dreamerv3_2024").repval == 0.3
    valid = ("valid: paper_table2, table2_backprop, critic_fast, critic_fast_entropy, paper_code, "
             "dreamerv3_2024")
    with pytest.raises(ValueError, match=valid):
        recipe("dreamerv4")
    with pytest.raises(ValueError, match="actor_grad must be one of reinforce, backprop"):
        ModelConfig(actor_grad="pathwise")


@pytest.mark.parametrize("name", RECIPES)
def test_one_update_of_every_recipe_is_finite(name):
    cfg = small(recipe(name))
    torch.manual_seed(0)
    agent = Agent("equidreamer", SYMMETRIES["reacher D_2"], cfg, _agent("reacher D_2").layout,
                  rho_embed=SYMMETRIES["reacher D_2"].group.regular * 3)
    metrics = agent.train_step(_batch(agent))
    assert all(torch.isfinite(torch.as_tensor(v)).all() for v in metrics.values())
    assert ("loss/repval" in metrics) == (cfg.repval > 0)


def test_imagination_check_sums_the_predicted_and_received_rewards_after_each_state():
    """``dreamer.evaluate``'s imagination check: out of each state with H steps left, the imagined
    reward sum against r_{t+1} + … + r_{t+H}. With a reward head that predicts 1 everywhere the
    imagined sums are H; the received ones are window sums of the episode's rewards."""
    from dreamer.evaluate import imagination_check
    from dreamer.rssm import State

    agent = _agent("cartpole D_1")
    rssm = agent.world_model.rssm
    states = [State(torch.randn(1, rssm.rho_deter.dim), torch.randn(1, rssm.rho_stoch.dim),
                    torch.randn(1, rssm.rho_stoch.dim), torch.rand(1, rssm.rho_stoch.dim) + 0.1)
              for _ in range(5)]
    rewards = [1.0, 2.0, 3.0, 4.0, 5.0]  # rewards[t] = r_{t+1}, earned by the action at s_t
    with mock.patch.object(type(agent.world_model), "reward", lambda self, feat: torch.ones(feat.shape[:-1])):
        out = imagination_check(agent, [states, states[:1]], [rewards, rewards[:1]], 2, False, 0)
    # windows of 2 over the first episode: 3, 5, 7, 9 (the second episode is too short to count)
    assert out == {"horizon": 2, "steps": 4, "predicted_mean": 2.0, "actual_mean": 6.0,
                   "mean_abs_error": 4.0, "correlation": None}
