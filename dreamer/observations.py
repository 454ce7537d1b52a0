"""What the agents read from an observation: one image and any number of vectors (§4.1.1, §5.2).

Every task's observation is a dict: ``"image"`` (C, H, W) — RGB uint8 for DMC, a float height map
for manipulation — and vectors such as the gripper's pose. The layout says which is which and
how each is stored:
- the image becomes uint8 before anything sees it: a float image is quantised over its
  observation space's range (manipulation: 0.3 m / 255 ≈ 1.2 mm per level, far below a pixel's
  5 mm), so the frozen encoder, its pretraining, the CNN of the DreamerV3 baseline and the replay
  take one path for every task, and a stored frame costs C·H·W bytes;
- vectors stay float32 and transform by the task's declared representation (the symmetry's
  ``observation[key]``), so the equivariant model reads them as extra input fields.
"""
from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

IMAGE = "image"


@dataclass(frozen=True)
class ObservationLayout:
    image_shape: tuple[int, int, int]
    image_range: tuple[float, float] | None  # (low, high) of a float image; None for uint8 frames
    vectors: dict[str, int]  # name → size, in the observation's order

    @classmethod
    def of(cls, space: gym.spaces.Dict) -> "ObservationLayout":
        if IMAGE not in space.spaces or len(space[IMAGE].shape) != 3:
            raise ValueError(
                f"the agents need an observation key {IMAGE!r} holding a (C, H, W) image; got {space}"
            )
        image = space[IMAGE]
        value_range = None
        if image.dtype != np.uint8:
            low, high = float(np.min(image.low)), float(np.max(image.high))
            if not (np.isfinite(low) and np.isfinite(high) and high > low):
                raise ValueError(
                    f"a float image needs finite bounds to be stored as uint8, got [{low}, {high}]"
                )
            value_range = (low, high)
        vectors = {}
        for key, sub in space.spaces.items():
            if key != IMAGE:
                if len(sub.shape) != 1:
                    raise ValueError(
                        f"observation {key!r} has shape {sub.shape}; besides the image only vectors are read"
                    )
                vectors[key] = int(sub.shape[0])
        return cls(tuple(image.shape), value_range, vectors)

    def pixels(self, image: np.ndarray) -> np.ndarray:
        """The image as uint8 (C, H, W) (or a batch of them)."""
        if self.image_range is None:
            return image
        low, high = self.image_range
        scaled = (np.asarray(image, np.float32) - low) * (255.0 / (high - low))
        return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)

    def vector_spec(self) -> dict[str, tuple[tuple[int, ...], type]]:
        return {key: ((size,), np.float32) for key, size in self.vectors.items()}


DMC_PIXELS = ObservationLayout((3, 64, 64), None, {})  # the DMC tasks' default: one 64×64 RGB frame
