"""The pybullet manipulation tasks: API, seeding, experts, C_4 symmetry, the POMDP's fixed block."""
import itertools
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import envs
import envs.manipulation as manipulation
from envs.manipulation import experts
from envs.manipulation.scene import HALF_VIEW, MAX_OPENING, MOVE
from groups import C, D

G = C(4)


@pytest.fixture(scope="module", params=manipulation.TASKS)
def env(request):
    env = manipulation.make(request.param)
    yield env
    env.close()


def play_expert(env, seed, steps=None):
    """Reset with ``seed``, run the expert; the number of steps taken and whether it succeeded."""
    env.reset(seed=seed)
    expert = experts.make(env, seed)
    for t in range(steps or env.max_steps):
        _, reward, terminated, truncated, _ = env.step(expert())
        if terminated or truncated:
            return t + 1, reward == 1.0
    return steps, False


def edge_pixels(image, tolerance=1e-3):
    """Pixels with a 4-neighbour whose height differs by more than ``tolerance``."""
    h = image[0]
    edge = np.zeros(h.shape, bool)
    vertical = np.abs(np.diff(h, axis=0)) > tolerance
    horizontal = np.abs(np.diff(h, axis=1)) > tolerance
    edge[1:] |= vertical
    edge[:-1] |= vertical
    edge[:, 1:] |= horizontal
    edge[:, :-1] |= horizontal
    return edge


# -- API -----------------------------------------------------------------------------------------------
@pytest.mark.parametrize("task", manipulation.TASKS)
def test_gymnasium_api_checker(task):
    env = manipulation.make(task)
    check_env(env, skip_render_check=True)  # closes env, twice
    assert isinstance(env.observation_space, gym.spaces.Dict)
    assert env.observation_space["image"].shape == (1, 64, 64)
    assert env.observation_space["gripper"].shape == (6,)
    assert env.action_space.shape == (5,)


@pytest.mark.parametrize("task", manipulation.TASKS)
def test_gym_make_and_project_factory(task):
    # A one-line gym.make: gymnasium imports the module named before the colon, registering the ids.
    wrapped = gym.make(f"envs.manipulation:EquiDreamer/{task}-v0")
    obs, _ = wrapped.reset(seed=0)
    assert wrapped.observation_space.contains(obs)
    assert wrapped.unwrapped.symmetry.group is G
    wrapped.close()
    made = envs.make(task, "C_2")
    assert made.unwrapped.symmetry.group is C(2)
    made.close()


def test_user_errors_name_the_choices():
    with pytest.raises(envs.UserError, match="block_pulling_pomdp"):
        manipulation.make("block_pushing")
    with pytest.raises(envs.UserError, match="action_repeat"):
        manipulation.make("block_pulling", frame_skip=2)
    with pytest.raises(envs.UserError, match="max_steps must be an integer >= 1, got 0"):
        manipulation.make("block_pulling", max_steps=0)
    with pytest.raises(envs.UserError, match="C_1, C_2, C_4"):
        manipulation.make("block_pulling", D(1))
    with pytest.raises(envs.UserError, match="at least 1"):
        manipulation.audit("block_pulling", samples=0, seed=0, steps=1)


def test_episode_limit_and_action_repeat():
    env = manipulation.make("block_pulling", max_steps=3, action_repeat=2)
    env.reset(seed=0)
    still = np.array([1, 0, 0, 0, 0], np.float32)
    x0 = env.observation()["gripper"][2]
    results = (
        [env.step(np.array([1, 1, 0, 0, 0], np.float32))[1:4] for _ in range(2)]
        + [env.step(still)[1:4]]
    )
    assert [truncated for _, _, truncated in results] == [False, False, True]
    assert all(reward == 0.0 and not terminated for reward, terminated, _ in results)
    # Two steps of dx = 1 with action repeat 2: four moves of MOVE each.
    assert env.observation()["gripper"][2] - x0 == pytest.approx(4 * MOVE, abs=1e-4)
    env.close()


# -- seeding -------------------------------------------------------------------------------------------
def test_seeding(env):
    actions = np.random.default_rng(0).uniform(-1, 1, (10, 5)).astype(np.float32)

    def trajectory(seed):
        obs, _ = env.reset(seed=seed)
        out = [obs]
        for a in actions:
            out.append(env.step(a)[0])
        return out

    first, again, other = trajectory(3), trajectory(3), trajectory(4)
    for a, b in zip(first, again):
        assert np.array_equal(a["image"], b["image"]) and np.array_equal(a["gripper"], b["gripper"])
    assert not np.array_equal(first[0]["image"], other[0]["image"])


# -- experts -------------------------------------------------------------------------------------------
def test_expert_succeeds(env):
    for seed in range(5):
        steps, success = play_expert(env, seed)
        assert success, f"{env.task_name}: expert failed on seed {seed} after {steps} steps"


def test_pomdp_expert_finds_the_fixed_block():
    env = manipulation.make("block_pulling_pomdp")
    for seed in range(6):
        env.reset(seed=seed)
        expert = experts.make(env, seed)
        tries_fixed_first = env.task.blocks[expert.order[0]] == env.task.blocks[env.task.fixed]
        for _ in range(env.max_steps):
            if env.step(expert())[2]:
                break
        assert env.task.success(env.scene)
        assert expert.known == tries_fixed_first  # it swapped blocks exactly when it had to
    env.close()


# -- group actions ------------------------------------------------------------------------------------
def test_declared_actions_are_representations(env):
    symmetry = env.symmetry
    obs, _ = env.reset(seed=0)
    action = np.random.default_rng(1).uniform(-1, 1, 5).astype(np.float32)
    for rho in (symmetry.action, *symmetry.observation.values()):
        for g, h in itertools.product(G.elements, repeat=2):
            np.testing.assert_array_equal(rho(g * h), rho(g) @ rho(h))
    for g, h in itertools.product(G.elements, repeat=2):
        gh_obs = symmetry.transform_observation(g * h, obs)
        g_h_obs = symmetry.transform_observation(g, symmetry.transform_observation(h, obs))
        for key in obs:
            np.testing.assert_array_equal(gh_obs[key], g_h_obs[key])
        np.testing.assert_array_equal(
            symmetry.transform_action(g * h, action),
            symmetry.transform_action(g, symmetry.transform_action(h, action)),
        )
    r = G.elements[1]
    # (p, dx, dy, dz, dθ) → (p, −dy, dx, dz, dθ); the gripper's (x, y) turns, (cos 2θ, sin 2θ) flips sign.
    np.testing.assert_array_equal(
        symmetry.transform_action(r, action), action[[0, 2, 1, 3, 4]] * [1, -1, 1, 1, 1]
    )
    np.testing.assert_allclose(
        symmetry.transform_observation(r, obs)["gripper"],
        obs["gripper"][[0, 1, 3, 2, 4, 5]] * [1, 1, -1, 1, -1, -1],
    )


def test_camera_axes_and_height_units():
    env = manipulation.make("block_pulling")
    env.reset(seed=0)
    scene = env.scene
    scene.clear()
    scene.place_gripper(-0.15, -0.15, 0.1, 0.0, MAX_OPENING)  # parked in a corner
    scene.add_box([0.02, 0.02, 0.02], [0.1, 0.0])  # 4 cm tall, right of the centre (+x)
    scene.add_box([0.01, 0.01, 0.03], [0.0, 0.1])  # 6 cm tall, above the centre (+y)
    image = scene.height_map()[0]
    pixel = 2 * HALF_VIEW / 64

    def col(x):
        return int((x + HALF_VIEW) / pixel)

    def row(y):
        return int((HALF_VIEW - y) / pixel)

    assert image[row(0.0), col(0.1)] == pytest.approx(0.04, abs=1e-4)
    assert image[row(0.1), col(0.0)] == pytest.approx(0.06, abs=1e-4)
    assert image[row(0.1), col(0.1)] == pytest.approx(0.0, abs=1e-4)  # the table top
    # the gripper's palm top: fingertips at 0.1 m, fingers 5 cm, palm 2 cm
    assert image[row(-0.15), col(-0.15)] == pytest.approx(0.17, abs=1e-4)
    # a block of 4 cm covers 6.4 pixels: 6 or 7 columns and rows
    assert np.sum(image[row(0.0)] > 0.03) in (6, 7) and np.sum(image[:, col(0.1)] > 0.03) in (6, 7)
    env.close()


@pytest.mark.parametrize("task", manipulation.TASKS)
def test_rotating_the_scene_rotates_the_image(task):
    """Rotating every pose about the camera axis by g gives transform_image(g, image) (np.rot90) up to
    pixels on depth edges; measured on states along expert episodes, so blocks touch, drawers open."""
    source, rotated = manipulation.make(task), manipulation.make(task)
    symmetry = source.symmetry
    mismatched = total = 0
    for seed in range(4):
        source.reset(seed=seed)
        expert = experts.make(source, seed)
        for t in range(12):
            if t % 4 == 0:
                state = source.get_state()
                obs = source.observation()
                for g in G.elements:
                    rotated.reset(seed=seed)
                    rotated.set_state(symmetry.state(g, state))
                    seen = rotated.observation()
                    expected = symmetry.transform_observation(g, obs)
                    np.testing.assert_allclose(seen["gripper"], expected["gripper"], atol=1e-6)
                    wrong = np.abs(seen["image"] - expected["image"]) > 1e-3
                    assert not (wrong[0] & ~edge_pixels(expected["image"])).any(), "mismatch away from edges"
                    mismatched += wrong.sum()
                    total += wrong.size
            source.step(expert())
    # Pixel centres map onto pixel centres, so only ties on edges may differ: at most 0.1 % (4 a frame).
    assert mismatched / total <= 1e-3
    source.close(), rotated.close()


def test_rotated_scene_and_actions_give_rotated_dynamics():
    """The audit: row e is exact (restored states replay), the half turn exact to rounding, quarter turns
    close (Bullet's friction directions follow the world axes)."""
    rows = manipulation.audit("block_pulling", samples=3, seed=0, steps=5)
    assert [row["element"] for row in rows] == ["e", "r", "r^2", "r^3"]
    assert all(row.keys() == rows[0].keys() for row in rows)
    e, r, r2, r3 = rows
    assert all(v == 0 for k, v in e.items() if "error" in k or "pixels" in k)
    assert r2["positions t1: max error (m, rad)"] < 1e-9
    for row in rows:
        assert row["image t0: pixels off by > 1 mm"] <= 1e-3
        assert row["gripper t0: max error"] < 1e-6
        assert row["positions t1: max error (m, rad)"] < 1e-3
        assert row["positions t5: median error"] < 1e-4
        assert row["rewards equal (fraction of samples)"] == 1.0


# -- the POMDP ---------------------------------------------------------------------------------------
def fixed_block_pose(env):
    return env.scene.sim.getBasePositionAndOrientation(env.task.blocks[env.task.fixed])


@pytest.fixture(scope="module")
def pomdp():
    env = manipulation.make("block_pulling_pomdp")
    yield env
    env.close()


@settings(max_examples=8)
@given(seed=st.integers(0, 10_000), actions=arrays(np.float32, (25, 5), elements=st.floats(-1, 1, width=32)))
def test_pomdp_fixed_block_never_moves_under_random_actions(pomdp, seed, actions):
    pomdp.reset(seed=seed)
    before = fixed_block_pose(pomdp)
    for a in actions:
        pomdp.step(a)
    assert fixed_block_pose(pomdp) == before


def test_pomdp_fixed_block_never_moves_when_pushed(pomdp):
    for seed in range(4):
        pomdp.reset(seed=seed)
        before = fixed_block_pose(pomdp)
        expert = experts.make(pomdp, seed)
        expert.order = [pomdp.task.fixed, 1 - pomdp.task.fixed]  # push the fixed block, and keep at it
        expert.known = True
        pushes = 0
        for _ in range(40):
            pomdp.step(expert())
            pushes += expert.pushing
        assert pushes >= 3
        assert fixed_block_pose(pomdp) == before
        assert not pomdp.task.success(pomdp.scene)


def test_pomdp_observation_does_not_tell_the_blocks_apart(pomdp):
    """Swapping which block is fixed leaves the initial observation unchanged."""
    pomdp.reset(seed=5)
    state, fixed = pomdp.get_state(), pomdp.task.fixed
    obs = pomdp.observation()
    scene = pomdp.scene
    scene.clear()
    (a, b) = state["objects"][:, :2]
    yaws = [2 * math.atan2(q[2], q[3]) for q in state["objects"][:, 3:7]]
    pomdp.task.blocks = [
        scene.add_box([0.02] * 3, xy, yaw, mass=0.1 if i == fixed else 0.0)
        for i, (xy, yaw) in enumerate(zip((a, b), yaws))
    ]
    scene.place_gripper(*state["gripper"][:4, 0], MAX_OPENING)
    swapped = pomdp.observation()
    np.testing.assert_array_equal(swapped["image"], obs["image"])
    np.testing.assert_allclose(swapped["gripper"], obs["gripper"], atol=1e-6)
