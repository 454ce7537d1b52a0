"""The compiled posterior scan (``RSSM.compile_posterior``, ``compile=true``): the same floats and
gradients as eager to rounding, exactly equivariant in float64, one compilation for every later
sequence, eager where compiling fails — with the dense products and with the Fourier-basis ones
(custom autograd)."""
import warnings

import pytest
import torch
import torch._dynamo

import equinn.fourier
from dreamer.rssm import RSSM
from equinn.testing import act
from groups import D

G = D(1)  # cartpole's group: the action is the sign irrep


def _have_compiler() -> bool:
    from torch._inductor import cpp_builder

    try:
        cpp_builder.get_cpp_compiler()
    except RuntimeError:
        return False
    return True


needs_compiler = pytest.mark.skipif(not _have_compiler(), reason="inductor needs a C++ compiler (none found)")
TOL = 1e-12  # float64: compiled and eager differ by the order of their floating-point sums only


def _rssm():
    torch.manual_seed(0)
    rho = G.regular
    rssm = RSSM(G.irrep(1, 0), rho * 3, rho * 8, rho * 4, rho * 8, gru_norm=True, gru_update_bias=-1.0)
    return rssm.double()


def _inputs(rssm, T=4, B=16, seed=1):  # B ≥ equinn.fourier.MIN_ROWS: the Fourier product applies
    g = torch.Generator().manual_seed(seed)
    embed = torch.randn(T, B, rssm.rho_embed.dim, generator=g, dtype=torch.float64)
    action = torch.rand(T, B, rssm.rho_action.dim, generator=g, dtype=torch.float64) * 2 - 1
    is_first = torch.zeros(T, B, dtype=torch.bool)
    is_first[0], is_first[2, 1] = True, True  # a new episode inside the window
    noise = torch.randn(T, B, rssm.rho_stoch.dim, generator=g, dtype=torch.float64)
    actions = torch.rand(4, T * B, rssm.rho_action.dim, generator=g, dtype=torch.float64) * 2 - 1
    prior_noise = torch.randn(4, T * B, rssm.rho_stoch.dim, generator=g, dtype=torch.float64)
    return embed, action, is_first, noise, actions, prior_noise


def _imagine(rssm, start, actions, noise):
    """Imagination under given actions (the policy's samples, in order)."""
    it = iter(actions)
    return rssm.imagine(start, lambda feat: next(it), len(actions), noise)[0]


def _loops(rssm, embed, action, is_first, noise, actions, prior_noise, retain=False):
    """The posterior scan (compiled or not) and the imagination out of its states, a loss of both, and its
    gradients; with ``retain``, after a backward that keeps the graph, as the world model's gradient
    diagnostics take (at a log step, after updates whose backward did not)."""
    rssm.zero_grad(set_to_none=True)
    post, prior = rssm.observe(embed, action, is_first, noise=noise)
    traj = _imagine(rssm, post.flatten(), actions, prior_noise)
    loss = sum(s.feat.sin().sum() + s.std.log().sum() for s in (post, prior, traj))
    if retain:
        torch.autograd.grad(post.feat.sum(), list(rssm.parameters()), retain_graph=True, allow_unused=True)
    loss.backward()
    grads = [p.grad.clone() for p in rssm.parameters() if p.grad is not None]
    return [post.feat, prior.mean, prior.std, traj.feat, traj.mean, traj.std], grads


def _relative(a, b):
    return ((a - b).norm() / b.norm().clamp(min=1e-300)).item()


@pytest.fixture(scope="module", params=["never", "always"])
def compiled_rssm(request):
    """A compiled RSSM, its layers taking the dense product ("never") or the Fourier one ("always")."""
    torch._dynamo.reset()
    previous = equinn.fourier.set_block_product(request.param)
    rssm = _rssm()
    rssm.compile_posterior()
    yield rssm
    equinn.fourier.set_block_product(previous)
    torch._dynamo.reset()


@needs_compiler
def test_the_compiled_scan_gives_eager_floats_and_gradients_and_compiles_once(compiled_rssm):
    eager = _rssm()
    for seed in range(3):
        inputs = _inputs(eager, seed=seed)
        # after the first sequence (which compiles), new weights and inputs must reuse the compilation
        # and compile as one graph: a graph break would warn and run eagerly
        with torch._dynamo.config.patch(error_on_recompile=seed > 0), warnings.catch_warnings():
            warnings.filterwarnings("error", message="torch.compile of")
            outs, grads = _loops(compiled_rssm, *inputs, retain=seed > 0)
        outs_e, grads_e = _loops(eager, *inputs, retain=seed > 0)
        assert len(grads) == len(grads_e) == len(list(eager.parameters()))
        for a, b in zip(outs + grads, outs_e + grads_e):
            assert _relative(a, b) <= TOL
        with torch.no_grad():  # an optimiser step: the next sequence expands new weights
            for p, q in zip(compiled_rssm.parameters(), eager.parameters()):
                step = 0.05 * torch.randn_like(p)
                p.add_(step)
                q.add_(step)


@needs_compiler
def test_the_compiled_scan_is_equivariant(compiled_rssm):
    rssm = compiled_rssm
    embed, action, is_first, noise, actions, prior_noise = _inputs(rssm, seed=7)
    # with gradients on, as in training, so the graphs compiled for it serve (no second compilation)
    with torch._dynamo.config.patch(error_on_recompile=True):
        post, _ = rssm.observe(embed, action, is_first, noise=noise)
        traj = _imagine(rssm, post.flatten(), actions, prior_noise)
        for g in G.elements:
            post_g, _ = rssm.observe(act(rssm.rho_embed, g, embed), act(rssm.rho_action, g, action), is_first,
                                     noise=act(rssm.rho_stoch, g, noise))
            traj_g = _imagine(rssm, post_g.flatten(), act(rssm.rho_action, g, actions),
                              act(rssm.rho_stoch, g, prior_noise))
            for moved, ref in [(post_g, post), (traj_g, traj)]:
                assert _relative(moved.feat, act(rssm.rho_feat, g, ref.feat)) <= TOL
                assert _relative(moved.std, act(rssm.rho_stoch, g, ref.std)) <= TOL


def test_a_step_whose_compiling_fails_runs_eagerly_after_one_warning():
    import torch._inductor.config

    torch._dynamo.reset()
    rssm, eager = _rssm(), _rssm()
    rssm.compile_posterior()
    inputs = _inputs(eager)
    with torch._inductor.config.patch({"cpp.cxx": ("no-such-c++-compiler",)}):
        with pytest.warns(UserWarning, match=r"torch.compile of RSSM\.posterior_step failed") as caught:
            outs, grads = _loops(rssm, *inputs)
        assert len([w for w in caught if "torch.compile of" in str(w.message)]) == 1
        outs_e, grads_e = _loops(eager, *inputs)
        for a, b in zip(outs + grads, outs_e + grads_e):
            assert torch.equal(a, b)  # the eager functions themselves
        with warnings.catch_warnings():  # warned once: later sequences run eagerly without a word
            warnings.filterwarnings("error", message="torch.compile of")
            _loops(rssm, *inputs)
    torch._dynamo.reset()


U = 2.0**-8  # bfloat16's unit roundoff


@needs_compiler
def test_the_compiled_scan_in_bfloat16_matches_eager_and_is_equivariant_to_its_rounding():
    # Under autocast the compiled step rounds where eager does not (a fused elementwise chain keeps
    # float32 inside and rounds once), so the two differ by bf16 roundings: ≤ 2u per layer output,
    # and the GRU's state, a convex mix of the old one and the candidate, does not amplify them.
    # Bound 4u relative per step, as one bf16 layer's (tests/test_precision.py).
    torch._dynamo.reset()
    rssm, eager = _rssm().float(), _rssm().float()
    rssm.compile_posterior()
    embed, action, is_first, noise, *_ = (t.float() if t.is_floating_point() else t
                                          for t in _inputs(rssm, T=6))

    def scan(model, embed, action, noise):
        with torch.autocast("cpu", dtype=torch.bfloat16), warnings.catch_warnings():
            warnings.filterwarnings("error", message="torch.compile of")  # compiled, as one graph
            return model.observe(embed, action, is_first, noise=noise)[0].feat.float()

    feat, feat_eager = scan(rssm, embed, action, noise), scan(eager, embed, action, noise)
    for t in range(len(feat)):
        assert _relative(feat[t], feat_eager[t]) <= 4 * U
    for g in G.elements:  # the inputs moved in float32, outside autocast
        moved = scan(rssm, act(rssm.rho_embed, g, embed), act(rssm.rho_action, g, action),
                     act(rssm.rho_stoch, g, noise))
        for t in range(len(feat)):
            assert _relative(moved[t], act(rssm.rho_feat, g, feat[t])) <= 4 * U
    torch._dynamo.reset()
