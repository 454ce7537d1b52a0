"""The frozen, frame-averaged image encoder Ψ (§4.1.1, eqs. 4–5) and where its weights come from.

Ψ(o) = FrameAveraging(ψ)(o) with ψ a ResNet-18: 512 features per group element, i.e. 512 regular
fields. ψ is frozen, so Ψ runs once per observation when it is collected (the replay stores the
embedding) and never inside an update.

Weight sources (``EncoderConfig.weights``, :mod:`dreamer.config`):
- ``imagenet``: a torchvision ResNet-18 ImageNet state dict — from ``imagenet_path``, else torch's hub
  cache (``$TORCH_HOME/hub/checkpoints/resnet18-f37072fd.pth``), else downloaded where the network
  allows;
- ``in_domain``: pretrained on the task's own frames (:mod:`dreamer.pretrain_encoder`), cached under
  ``cache_dir`` by task and settings and reused;
- ``random``: frozen random weights (a control);
- ``auto`` (default): ImageNet if available, otherwise — saying so in one line — the in-domain
  encoder, built on first use. Works with no network and no user action.
"""
from __future__ import annotations

import contextlib
import hashlib
import io
import os
import socket
import sys
from pathlib import Path

import torch
from torch import nn

from cli import UserError
from equinn import FrameAveraging
from groups import Group

from . import pretrain_encoder
from .config import EncoderConfig
from .resnet import ResNet18, Upsampled

IMAGENET_URL = "https://download.pytorch.org/models/resnet18-f37072fd.pth"
DOWNLOAD_TIMEOUT_S = 10


class EncoderWeightsError(UserError):
    """A weights file that is missing, unreadable or not a ResNet-18 state dict."""


class FrozenEncoder(nn.Module):
    """uint8 frames (N, 3 or 1, H, W) → Ψ embeddings (N, 512·|G|) in ``group.regular * 512``."""

    def __init__(self, net: ResNet18, group: Group, resolution: int = 64, source: str = ""):
        super().__init__()
        self.source = source
        self.frame_average = FrameAveraging(Upsampled(net, resolution), group, ResNet18.out_dim)
        self.rho_out = self.frame_average.rho_out
        self.requires_grad_(False)
        self.eval()

    def train(self, mode: bool = True):  # frozen: BatchNorm always uses its running statistics
        return super().train(False)

    def fingerprint(self) -> str:
        """A digest of ψ's weights (12 hex digits): which encoder a run's embeddings came from."""
        digest = hashlib.sha256()
        for name, tensor in self.frame_average.state_dict().items():
            digest.update(name.encode())
            digest.update(tensor.detach().cpu().reshape(-1).contiguous().view(torch.uint8).numpy().tobytes())
        return digest.hexdigest()[:12]

    @torch.no_grad()
    def forward(self, frames: torch.Tensor, batch: int = 64) -> torch.Tensor:
        device = next(self.parameters()).device
        out = [self.frame_average(chunk.to(device).float() / 255.0) for chunk in frames.split(batch)]
        return torch.cat(out)


def load_resnet_weights(path: str | os.PathLike) -> dict:
    """A ResNet-18 state dict from ``path``, checked against our module names; one clear error otherwise."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise EncoderWeightsError(f"encoder weights file {path} does not exist")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same user error
        raise EncoderWeightsError(f"could not read encoder weights {path}: {type(e).__name__}: {e}") from None
    if isinstance(state, dict) and "state_dict" in state:
        state = state["state_dict"]
    expected = ResNet18().state_dict()
    if not isinstance(state, dict):
        raise EncoderWeightsError(f"{path} does not hold a state dict")
    missing, unexpected = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    shapes = [k for k in expected if k in state and tuple(state[k].shape) != tuple(expected[k].shape)]
    if missing or unexpected or shapes:
        detail = "; ".join(
            f"{what}: {', '.join(keys[:3])}{' …' if len(keys) > 3 else ''}"
            for what, keys in [("missing", missing), ("unexpected", unexpected), ("wrong shape", shapes)]
            if keys
        )
        raise EncoderWeightsError(f"{path} is not a torchvision ResNet-18 state dict ({detail})")
    return state


def imagenet_weights(cfg: EncoderConfig) -> tuple[dict | None, str]:
    """(state dict, where it came from) or (None, why not)."""
    if cfg.imagenet_path:
        return load_resnet_weights(cfg.imagenet_path), str(cfg.imagenet_path)
    cached = Path(torch.hub.get_dir()) / "checkpoints" / Path(IMAGENET_URL).name
    if cached.is_file():
        return load_resnet_weights(cached), str(cached)
    previous = socket.getdefaulttimeout()
    socket.setdefaulttimeout(DOWNLOAD_TIMEOUT_S)  # a blocked network must not stall training
    # torch.hub announces the download on stdout, where the CLIs print their JSON result: held back,
    # and passed to stderr only for a download that happened (a failed one is the caller's one line)
    announced = io.StringIO()
    try:
        with contextlib.redirect_stdout(announced):
            state = torch.hub.load_state_dict_from_url(IMAGENET_URL, map_location="cpu", progress=False)
    except Exception as e:  # noqa: BLE001 - offline: URLError at once, or a timeout
        return None, f"no file in {cached.parent} and no download ({type(e).__name__})"
    finally:
        socket.setdefaulttimeout(previous)
    sys.stderr.write(announced.getvalue())
    return state, IMAGENET_URL


def build_encoder(cfg: EncoderConfig, group: Group, task: str | None = None, env=None,
                  log=None) -> FrozenEncoder:
    """The frozen frame-averaged encoder for ``task`` under ``group`` (see the module docstring); an
    in-domain encoder not yet in the cache is pretrained on frames of ``env`` (the run's environment;
    default: one built for the purpose).

    Its random draws (initial weights, pretraining) come from ``cfg.seed`` on a forked generator:
    the caller's torch random stream — the run's seed — continues as if the encoder were not built."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        return _build_encoder(cfg, group, task, env, log or (lambda msg: print(msg, file=sys.stderr)))


def _build_encoder(cfg: EncoderConfig, group: Group, task: str | None, env, log) -> FrozenEncoder:
    net = ResNet18()
    source = cfg.weights
    if cfg.weights in ("auto", "imagenet"):
        state, where = imagenet_weights(cfg)
        if state is not None:
            net.load_state_dict(state)
            return FrozenEncoder(net, group, cfg.resolution, f"imagenet ({where})")
        if cfg.weights == "imagenet":
            raise EncoderWeightsError(f"ImageNet weights requested but not available: {where}; "
                                      "pass imagenet_path=<torchvision resnet18 .pth>")
        log(f"ImageNet weights not available ({where}); using the in-domain encoder for {task}")
        source = "in_domain"
    if source == "in_domain":
        if task is None:
            raise ValueError("the in-domain encoder needs a task")
        exact = env is not None and getattr(env.unwrapped, "exact_symmetry", False)  # the frames it learns
        path = pretrain_encoder.cache_path(cfg, task, exact)
        if not path.is_file():
            pretrain_encoder.pretrain(task, cfg, path, env=env, log=log)
        net.load_state_dict(load_resnet_weights(path))
        return FrozenEncoder(net, group, cfg.resolution, f"in_domain ({path})")
    return FrozenEncoder(net, group, cfg.resolution, f"random (seed {cfg.seed})")
