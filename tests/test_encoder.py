"""The frozen frame-averaged ResNet-18: weight loading, sources, equivariance."""
import sys
import urllib.error
from pathlib import Path

import pytest
import torch

from dreamer.config import EncoderConfig, TrainConfig
from dreamer.encoder import EncoderWeightsError, build_encoder, imagenet_weights, load_resnet_weights
from dreamer.pretrain_encoder import cache_path
from dreamer.resnet import ResNet18
from groups import C, D, transform_image


@pytest.fixture
def offline(monkeypatch, tmp_path):
    """No hub cache and no network, as on these machines."""
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch_home"))

    def no_network(*args, **kwargs):
        raise urllib.error.URLError("offline")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", no_network)
    return tmp_path


def _torchvision_like_file(path):
    torch.manual_seed(1)
    net = ResNet18()
    with torch.no_grad():  # non-trivial BatchNorm statistics, as in real ImageNet weights
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.normal_(0, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    torch.save(net.state_dict(), path)
    return net.eval()


def test_imagenet_state_dict_loads_as_is(offline):
    path = offline / "resnet18-f37072fd.pth"
    reference = _torchvision_like_file(path)
    enc = build_encoder(EncoderConfig(weights="imagenet", imagenet_path=str(path)), C(1))
    frames = torch.randint(0, 256, (3, 3, 64, 64), dtype=torch.uint8)
    assert enc.source.startswith("imagenet")
    torch.testing.assert_close(enc(frames), reference(frames.float() / 255), rtol=0, atol=0)


def test_download_announcement_leaves_stdout_to_results(offline, monkeypatch, capsys):
    """torch.hub announces a download on stdout, where the CLIs print their JSON: a download that
    happened is announced on stderr, a failed attempt not at all (the caller says it in one line)."""
    def announce(url, **kwargs):
        sys.stdout.write(f'Downloading: "{url}"\n')
        if fail:
            raise urllib.error.URLError("offline")
        return {"w": torch.zeros(1)}

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", announce)
    fail = True
    state, why = imagenet_weights(EncoderConfig(weights="auto"))
    assert state is None and "no download (URLError)" in why
    assert capsys.readouterr() == ("", "")
    fail = False
    state, where = imagenet_weights(EncoderConfig(weights="auto"))
    assert set(state) == {"w"} and where.startswith("https://")
    out, err = capsys.readouterr()
    assert out == "" and err.startswith("Downloading")


def test_hub_cache_is_found(offline):
    checkpoints = offline / "torch_home" / "hub" / "checkpoints"
    checkpoints.mkdir(parents=True)
    _torchvision_like_file(checkpoints / "resnet18-f37072fd.pth")
    assert (build_encoder(EncoderConfig(weights="auto"), D(1), task="cartpole_swingup")
            .source.startswith("imagenet"))


def test_bad_weight_files_give_one_clear_error(offline):
    with pytest.raises(EncoderWeightsError, match="does not exist"):
        load_resnet_weights(offline / "nope.pth")
    corrupt = offline / "corrupt.pth"
    corrupt.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(EncoderWeightsError, match="could not read"):
        load_resnet_weights(corrupt)
    wrong = offline / "wrong.pth"
    state = ResNet18().state_dict()
    state.pop("layer4.1.bn2.weight")
    state["fc.weight"] = torch.zeros(10, 512)
    torch.save(state, wrong)
    with pytest.raises(EncoderWeightsError, match="missing: layer4.1.bn2.weight; wrong shape: fc.weight"):
        load_resnet_weights(wrong)
    with pytest.raises(EncoderWeightsError, match="ImageNet weights requested but not available"):
        build_encoder(EncoderConfig(weights="imagenet"), D(1))
    with pytest.raises(ValueError, match="valid: auto, imagenet, in_domain, random"):
        EncoderConfig(weights="resnet")


@pytest.mark.parametrize("group", [D(1), D(2), C(4)])
@pytest.mark.parametrize("resolution", [64, 96])
def test_real_encoder_is_exactly_equivariant(group, resolution):
    enc = build_encoder(EncoderConfig(weights="random", resolution=resolution), group)
    frames = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    emb = enc(frames)
    assert emb.shape == (2, 512 * group.order)
    for g in group.elements:
        moved = enc(transform_image(g, frames))
        expected = emb @ torch.tensor(enc.rho_out(g), dtype=emb.dtype).T
        assert (moved - expected).norm() <= 1e-6 * expected.norm()


def test_encoder_is_frozen():
    enc = build_encoder(EncoderConfig(weights="random"), D(1)).train()
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())


def test_default_offline_path_builds_and_then_reuses_the_in_domain_encoder(offline, monkeypatch):
    from dreamer import pretrain_encoder

    cfg = EncoderConfig(cache_dir=str(offline / "cache"), pretrain_frames=24, pretrain_steps=2,
                        pretrain_batch=4)
    said = []
    first = build_encoder(cfg, D(1), "cartpole_swingup", log=said.append)
    assert (said[0].startswith("ImageNet weights not available")
            and "in-domain encoder for cartpole_swingup" in said[0])
    assert first.source.startswith("in_domain") and len(list((offline / "cache").glob("*.pt"))) == 1

    def must_not_run(*args, **kwargs):
        raise AssertionError("the cached encoder should have been reused")

    monkeypatch.setattr(pretrain_encoder, "pretrain", must_not_run)
    second = build_encoder(cfg, D(1), "cartpole_swingup", log=said.append)
    frames = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    assert torch.equal(first(frames), second(frames))
    # other settings or another task → another cache entry, never a stale one
    other = EncoderConfig(cache_dir=cfg.cache_dir, pretrain_frames=24, pretrain_steps=3, pretrain_batch=4)
    assert len({cache_path(cfg, "cartpole_swingup"), cache_path(other, "cartpole_swingup"),
                cache_path(cfg, "reacher_easy")}) == 3


def test_pretraining_does_not_depend_on_the_callers_threads(tmp_path):
    """ψ is pretrained on one thread whatever the caller runs on (two threads' sums round otherwise),
    and the caller's thread count comes back."""
    from dreamer.pretrain_encoder import pretrain

    cfg = EncoderConfig(weights="in_domain", pretrain_frames=16, pretrain_steps=3, pretrain_batch=4)
    before, weights = torch.get_num_threads(), []
    try:
        for threads in (2, 1):
            torch.set_num_threads(threads)
            path = pretrain("cartpole_swingup", cfg, tmp_path / f"psi-{threads}.pt", log=lambda msg: None)
            assert torch.get_num_threads() == threads
            weights.append(torch.load(path, weights_only=True)["state_dict"])
    finally:
        torch.set_num_threads(before)
    assert weights[0].keys() == weights[1].keys()
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])


def test_pretrain_cli_rejects_bad_input(capsys):
    from dreamer.pretrain_encoder import main

    assert main(["task=cartpole_swingup", "epochs=3"]) == 2
    assert "unknown key 'epochs'" in capsys.readouterr().err
    assert main(["task=nope"]) == 2
    assert "valid tasks:" in capsys.readouterr().err


def test_building_the_encoder_leaves_the_run_seed_stream_alone():
    """The encoder draws from its own seed on a forked generator: runs of different seeds keep
    different noise afterwards (exploration, posterior and imagination samples), the same seed the
    same noise, and the encoder itself depends only on encoder.seed."""
    from dreamer.session import Session

    draws, weights = [], []
    for seed in (0, 1, 0):
        torch.manual_seed(seed)
        session = Session(TrainConfig(encoder=EncoderConfig(weights="random")), torch.device("cpu"))
        session.close()
        draws.append(torch.randn(8))
        weights.append(next(session.encoder.parameters()).detach().clone())
    assert not torch.equal(draws[0], draws[1]) and torch.equal(draws[0], draws[2])
    assert torch.equal(weights[0], weights[1])


def test_pretraining_frames_from_drawn_states(capsys):
    from dreamer import pretrain_encoder

    import envs

    env = envs.make("cartpole_swingup")
    try:
        frames = pretrain_encoder.collect_frames(env, 6, seed=0, source="states")
    finally:
        env.close()
    assert frames.shape == (6, 3, 64, 64) and frames.dtype == torch.uint8
    assert len({f.numpy().tobytes() for f in frames}) == 6  # every frame a different scene
    # the default source keeps the cache key earlier encoders were stored under
    assert "pretrain_source" not in EncoderConfig().pretrain_settings()
    assert cache_path(EncoderConfig(pretrain_source="states"), "t") != cache_path(EncoderConfig(), "t")
    # exactly symmetric frames are another pretraining set; the benchmark's look keeps its keys
    assert cache_path(EncoderConfig(), "t", exact_symmetry=True) != cache_path(EncoderConfig(), "t")
    assert cache_path(EncoderConfig(), "t", exact_symmetry=False) == cache_path(EncoderConfig(), "t")
    assert pretrain_encoder.main(["task=block_pulling", "source=states"]) == 2
    assert "use pretrain_source=policy" in capsys.readouterr().err
    with pytest.raises(ValueError, match="valid: policy, states"):
        EncoderConfig(pretrain_source="replay")


def test_resnet_matches_torchvision_on_a_committed_fixture():
    """Our ResNet-18 against torchvision's own ``resnet18`` (eval mode), run once on formula weights
    and images by tests/fixtures/make_resnet_fixture.py; the output is committed."""
    sys.path.insert(0, str(Path(__file__).parent / "fixtures"))
    import resnet_formula

    reference = torch.load(Path(__file__).parent / "fixtures" / "resnet18_torchvision.pt", weights_only=True)
    net = ResNet18()
    net.load_state_dict(resnet_formula.weights([(k, tuple(v.shape)) for k, v in net.state_dict().items()]))
    with torch.no_grad():
        ours = net.eval()(resnet_formula.image())  # normalises internally, as torchvision's users do outside
    assert reference["torchvision"].startswith("0.29")
    torch.testing.assert_close(ours, reference["features"], rtol=1e-5,
                               atol=1e-5 * reference["features"].abs().max().item())
