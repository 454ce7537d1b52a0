"""What the agents read from an observation (dreamer/observations.py): images as uint8, vectors as float32."""
import gymnasium as gym
import numpy as np
import pytest

from dreamer import Agent, ModelConfig
from dreamer.observations import DMC_PIXELS, ObservationLayout
from envs.manipulation.tasks import SYMMETRY as MANIPULATION


def _space(image, **vectors):
    return gym.spaces.Dict({"image": image, **vectors})


def test_float_image_is_quantised_over_its_range_and_vectors_are_listed():
    layout = ObservationLayout.of(_space(gym.spaces.Box(0.0, 0.3, (1, 4, 4), np.float32),
                                         gripper=gym.spaces.Box(-1, 1, (6,), np.float32)))
    # the float32 bounds
    assert layout.image_shape == (1, 4, 4) and layout.image_range == pytest.approx((0.0, 0.3))
    assert layout.vectors == {"gripper": 6} and layout.vector_spec() == {"gripper": ((6,), np.float32)}
    depth = np.array([0.0, 0.3 / 255, 0.16, 0.3, 0.31, -0.01], np.float32).reshape(1, 1, 6)
    pixels = layout.pixels(depth)
    # clipped at the bounds
    assert pixels.dtype == np.uint8 and pixels.ravel().tolist() == [0, 1, 136, 255, 255, 0]
    # one level is 0.3 m / 255 ≈ 1.2 mm: the round trip errs by at most half of it
    heights = np.random.default_rng(0).uniform(0, 0.3, (1, 8, 8)).astype(np.float32)
    assert np.abs(layout.pixels(heights) * (0.3 / 255) - heights).max() <= 0.3 / 255 / 2 + 1e-7


def test_uint8_frames_pass_through_unchanged():
    layout = ObservationLayout.of(_space(gym.spaces.Box(0, 255, (3, 8, 8), np.uint8)))
    assert layout == ObservationLayout((3, 8, 8), None, {})
    frame = np.random.default_rng(0).integers(0, 256, (3, 8, 8), dtype=np.uint8)
    assert layout.pixels(frame) is frame


@pytest.mark.parametrize("space, message", [
    (gym.spaces.Dict({"rgb": gym.spaces.Box(0, 255, (3, 8, 8), np.uint8)}),
     "need an observation key 'image'"),
    (_space(gym.spaces.Box(0, 255, (3, 8, 8), np.uint8), grid=gym.spaces.Box(0, 1, (2, 2), np.float32)),
     "only vectors are read"),
    (_space(gym.spaces.Box(-np.inf, np.inf, (1, 8, 8), np.float32)), "finite bounds"),
])
def test_unreadable_observations_are_refused_with_the_reason(space, message):
    with pytest.raises(ValueError, match=message):
        ObservationLayout.of(space)


def test_agent_refuses_a_layout_that_does_not_match_the_declared_vectors():
    small = ModelConfig(units=8, deter=8, stoch=4, reward_bins=5)
    with pytest.raises(
        ValueError, match=r"declares vectors \['gripper'\] but the observation layout has \[\]"
    ):
        Agent("equidreamer", MANIPULATION, small, layout=DMC_PIXELS, rho_embed=MANIPULATION.group.regular * 2)
    Agent(
        "equidreamer", MANIPULATION, small, rho_embed=MANIPULATION.group.regular * 2,
        layout=ObservationLayout((1, 64, 64), (0.0, 0.3), {"gripper": 6}),
    )
