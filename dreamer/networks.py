"""DreamerV3's convolutional encoder and decoder for the pixel baseline (no equivariance)."""
from __future__ import annotations

import torch
from torch import nn


# The convolutions keep their maps and weights channels-last (B, H, W, C in memory): oneDNN's
# convolutions run faster so on CPU, and the channel norm's permute is then free
# (benchmarks/conv_layout.py measures both layouts).
CONV_LAYOUT = torch.channels_last


class _ChannelNorm(nn.LayerNorm):
    """LayerNorm over the channels of a (B, C, H, W) map, as DreamerV3 normalises its conv layers."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


def _stages(image_size: int) -> int:
    if image_size < 8 or image_size & (image_size - 1):
        raise ValueError(f"the CNN needs square images whose side is a power of two ≥ 8, got {image_size}")
    return max(1, (image_size // 4).bit_length() - 1)  # downsample to 4×4


class ConvEncoder(nn.Module):
    """Stride-2 4×4 convolutions (depth, 2·depth, …) down to 4×4, then flatten."""

    def __init__(self, image_shape: tuple[int, int, int], depth: int = 32):
        super().__init__()
        channels, size, _ = image_shape
        layers, c = [], channels
        for i in range(_stages(size)):
            layers += [nn.Conv2d(c, depth * 2**i, 4, 2, 1, bias=False), _ChannelNorm(depth * 2**i), nn.SiLU()]
            c = depth * 2**i
        self.net = nn.Sequential(*layers, nn.Flatten()).to(memory_format=CONV_LAYOUT)
        self.out_dim = c * 4 * 4

    def forward(self, image: torch.Tensor) -> torch.Tensor:
        return self.net(image.contiguous(memory_format=CONV_LAYOUT))


class ConvDecoder(nn.Module):
    """The encoder mirrored: features → 4×4 map → transposed convolutions → image."""

    def __init__(self, in_dim: int, image_shape: tuple[int, int, int], depth: int = 32):
        super().__init__()
        channels, size, _ = image_shape
        stages = _stages(size)
        top = depth * 2 ** (stages - 1)
        self.top = top
        self.project = nn.Linear(in_dim, top * 4 * 4)
        layers, c = [], top
        for i in reversed(range(stages - 1)):
            layers += [
                nn.ConvTranspose2d(c, depth * 2**i, 4, 2, 1, bias=False),
                _ChannelNorm(depth * 2**i),
                nn.SiLU(),
            ]
            c = depth * 2**i
        layers.append(nn.ConvTranspose2d(c, channels, 4, 2, 1))
        self.net = nn.Sequential(*layers).to(memory_format=CONV_LAYOUT)

    def forward(self, feat: torch.Tensor) -> torch.Tensor:
        return self.net(self.project(feat).view(-1, self.top, 4, 4).contiguous(memory_format=CONV_LAYOUT))
