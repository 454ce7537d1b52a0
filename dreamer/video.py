"""Episode videos as animated GIFs (Pillow): what the agent saw, frame by frame.

GIF needs no codec (no ffmpeg on a bare machine) and plays in a browser, TensorBoard's file view
and GitHub's README rendering. Frames are the agent's own 64×64 observations, enlarged ``scale``
times with nearest-neighbour so every pixel the agent saw stays visible.
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np


def write_gif(frames: list[np.ndarray], path: str | os.PathLike, fps: float, scale: int = 4) -> Path:
    """Write uint8 frames (C, H, W) with C = 3 (RGB) or 1 (grey) to ``path`` (atomically)."""
    from PIL import Image

    if not frames:
        raise ValueError("a video needs at least one frame")
    images = []
    for frame in frames:
        array = np.asarray(frame)
        if array.dtype != np.uint8 or array.ndim != 3 or array.shape[0] not in (1, 3):
            raise ValueError(
                f"frames must be uint8 (C, H, W) with C in (1, 3), got {array.dtype} {array.shape}"
            )
        array = array.repeat(scale, 1).repeat(scale, 2).transpose(1, 2, 0)
        images.append(Image.fromarray(array[..., 0] if array.shape[-1] == 1 else array))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    images[0].save(
        tmp, format="GIF", save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0
    )
    os.replace(tmp, path)
    return path
