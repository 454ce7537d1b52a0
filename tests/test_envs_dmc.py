"""DMC pixel tasks: spaces, seeding, step counts, the declared symmetries against the real
simulator (actions, dynamics, rewards, frames), the audit CLI and the errors users can make."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from hypothesis import given
from hypothesis import strategies as st

import envs
import envs.dmc as dmc
from envs.audit import main as audit_main
from envs.dmc.domains import DOMAINS, SPLIT, StateMap
from envs.dmc.equivariance import dynamics_error, image_error, sample_states
from envs.dmc.render import standard_frames
from groups import C, D

ACTION_DIM = {
    "cartpole_swingup": 1, "acrobot_swingup": 1, "cup_catch": 2, "reacher_easy": 2, "reacher_hard": 2
}
GROUP = {
    "cartpole_swingup": D(1), "acrobot_swingup": D(1), "cup_catch": D(1), "reacher_easy": D(2),
    "reacher_hard": D(2),
}
EXACT_BOUND = 0.1  # the required bound on mean |render(g·s) − g·render(s)|, on 0–255


@pytest.fixture(scope="module")
def standard():
    made = {task: dmc.make(task) for task in dmc.PAPER_TASKS}
    yield made
    for env in made.values():
        env.close()


@pytest.fixture(scope="module")
def exact():
    made = {task: dmc.make(task, exact_symmetry=True) for task in dmc.PAPER_TASKS}
    yield made
    for env in made.values():
        env.close()


@pytest.fixture(scope="module")
def states(standard):
    return {task: sample_states(env, 3, seed=11) for task, env in standard.items()}


# -- the registry ----------------------------------------------------------------------------------
def test_tasks_are_the_suites_and_import_without_mujoco():
    from dm_control import suite

    assert set(SPLIT.values()) <= set(suite.ALL_TASKS)
    assert set(dmc.PAPER_TASKS) <= set(dmc.TASKS)
    code = "import sys, envs.dmc; assert 'mujoco' not in sys.modules and 'dm_control' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


@pytest.mark.parametrize("preset, expected", [(None, "egl"), ("osmesa", "osmesa")])
def test_mujoco_gl_defaults_to_egl_unless_set(preset, expected):
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"} | (
        {"MUJOCO_GL": preset} if preset else {}
    )
    out = subprocess.run([sys.executable, "-c", "import os, envs.dmc; print(os.environ['MUJOCO_GL'])"],
                         env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == expected


# -- spaces, gymnasium API, seeding, step counts -------------------------------------------------------
@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_spaces_match_the_declaration(standard, task):
    env = standard[task]
    obs, info = env.reset(seed=0)
    space = env.observation_space["image"]
    assert space.shape == (3, 64, 64) and space.dtype == np.uint8
    assert (
        obs["image"].shape == (3, 64, 64) and obs["image"].dtype == np.uint8 and obs in env.observation_space
    )
    assert env.action_space.shape == (ACTION_DIM[task],) and env.action_space.dtype == np.float32
    assert np.all(env.action_space.low == -1) and np.all(env.action_space.high == 1)
    symmetry = env.unwrapped.symmetry
    assert symmetry.group is GROUP[task] and symmetry.action.dim == ACTION_DIM[task]
    assert symmetry.observation["image"] == GROUP[task].trivial * 3
    # CHW layout: the observation is the rendered (H, W, 3) frame with channels moved first
    np.testing.assert_array_equal(obs["image"].transpose(1, 2, 0), env.render())


def test_image_size_option():
    env = dmc.make("acrobot_swingup", image_size=84)
    assert env.reset(seed=0)[0]["image"].shape == (3, 84, 84) == env.observation_space["image"].shape
    env.close()


@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_gymnasium_env_checker(standard, task):
    check_env(standard[task], skip_render_check=True)


def test_gymnasium_make_and_env_checker_with_rendering():
    env = gym.make("EquiDreamer/cartpole_swingup-v0", render_mode="rgb_array")
    check_env(env.unwrapped)
    assert env.unwrapped.symmetry.group is D(1)
    env.close()


@pytest.mark.parametrize("task", ["cartpole_swingup", "reacher_hard"])
def test_same_seed_same_frames_and_rewards(standard, task):
    env = standard[task]
    actions = np.random.default_rng(0).uniform(-1, 1, (15, *env.action_space.shape)).astype(np.float32)

    def run(seed):
        obs, _ = env.reset(seed=seed)
        frames, rewards = [obs["image"]], []
        for a in actions:
            obs, reward, *_ = env.step(a)
            frames.append(obs["image"])
            rewards.append(reward)
        return np.array(frames), np.array(rewards)

    frames, rewards = run(3)
    again, rewards_again = run(3)
    np.testing.assert_array_equal(frames, again)
    np.testing.assert_array_equal(rewards, rewards_again)
    assert not np.array_equal(run(4)[0][0], frames[0])  # another seed, another start


def test_episode_is_1000_env_steps_and_500_agent_steps(standard):
    env = standard["cartpole_swingup"]
    env.reset(seed=0)
    action = np.zeros(1, np.float32)
    for k in range(1, 501):
        _, _, terminated, truncated, info = env.step(action)
        assert (info["agent_steps"], info["env_steps"]) == (k, 2 * k)
        assert not terminated and truncated == (k == 500)


def test_action_repeat_sums_the_rewards_of_its_env_steps():
    env = dmc.make("reacher_easy", action_repeat=3)
    env.reset(seed=1)
    start = env.unwrapped.get_state()
    action = np.array([0.7, -0.4], np.float32)
    _, reward, _, _, info = env.step(action)
    _, rewards = env.unwrapped.rollout(start, np.repeat(action[None], 3, 0))
    assert (info["env_steps"], info["agent_steps"]) == (3, 1)
    assert reward == pytest.approx(rewards.sum(), abs=1e-12)
    np.testing.assert_array_equal(info["physics_state"], env.unwrapped.get_state()["physics_state"])
    env.close()


@pytest.mark.parametrize("task", ["cup_catch", "reacher_easy"])
def test_physics_state_in_info_restores_the_scene(standard, task):
    env = standard[task]
    env.reset(seed=5)
    for _ in range(10):
        obs, _, _, _, info = env.step(env.action_space.sample())
    assert ("target_position" in info) == task.startswith("reacher")
    env.reset(seed=6)
    env.unwrapped.set_state({k: info[k] for k in ("physics_state", "target_position") if k in info})
    np.testing.assert_array_equal(env.unwrapped.observe()["image"], obs["image"])


# -- the declared symmetry ------------------------------------------------------------------------------
@pytest.mark.parametrize("name", sorted(DOMAINS))
def test_action_representation_is_a_representation(name):
    rho, G = DOMAINS[name].action, DOMAINS[name].group
    np.testing.assert_array_equal(rho(G.identity), np.eye(rho.dim))
    for g in G.elements:
        for h in G.elements:
            np.testing.assert_allclose(rho(g) @ rho(h), rho(g * h), atol=1e-12)


@pytest.mark.parametrize("name", sorted(DOMAINS))
@given(data=st.data())
def test_state_maps_are_a_group_action(name, data):
    """state(g, state(h, s)) = state(g h, s), angles modulo 2π (checked on reacher's 2-joint layout)."""
    domain = DOMAINS[name]
    n = 4 if name == "ball_in_cup" else 2
    values = data.draw(st.lists(st.floats(-10, 10), min_size=2 * n + 2, max_size=2 * n + 2))
    s = {"physics_state": np.array(values[: 2 * n])}
    if domain.target_geom:
        s["target_position"] = np.array(values[2 * n :])
    g, h = (
        data.draw(st.sampled_from(domain.group.elements)),
        data.draw(st.sampled_from(domain.group.elements)),
    )
    a, b = domain.state(g, domain.state(h, s)), domain.state(g * h, s)
    diff = a["physics_state"] - b["physics_state"]
    if name == "reacher":  # its maps add π to the shoulder angle: compositions agree modulo 2π
        diff[:n] = (diff[:n] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(diff).max() < 1e-9
    if domain.target_geom:
        np.testing.assert_allclose(a["target_position"], b["target_position"], atol=1e-12)


def test_identity_map_is_the_identity():
    s = {"physics_state": np.arange(4.0), "target_position": np.ones(2)}
    out = StateMap()(s)
    assert all(np.array_equal(out[k], s[k]) for k in s)


@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_pixel_action_is_the_declared_flip(standard, task):
    """f is the left-right flip (world x → −x); for reacher r f is the up-down flip (y → −y)."""
    env = standard[task]
    obs = env.reset(seed=0)[0]
    symmetry, G = env.unwrapped.symmetry, env.unwrapped.symmetry.group
    f = G.element(0, 1)
    np.testing.assert_array_equal(symmetry.transform_observation(f, obs)["image"], obs["image"][..., ::-1])
    if G.n == 2:
        np.testing.assert_array_equal(
            symmetry.transform_observation(G.element(1, 1), obs)["image"], obs["image"][:, ::-1]
        )


@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_dynamics_and_rewards_are_symmetric(standard, states, task):
    env = standard[task]
    rng = np.random.default_rng(2)
    for s in states[task]:
        actions = rng.uniform(-1, 1, (100, *env.action_space.shape))
        for g in env.unwrapped.symmetry.group.elements:
            dynamics, reward = dynamics_error(env.unwrapped, g, s, actions)
            assert dynamics <= 1e-9 and reward <= 1e-9, (g, dynamics, reward)


@pytest.mark.parametrize(
    "task", ["cartpole_balance", "cartpole_two_poles", "cartpole_three_poles", "acrobot_swingup_sparse"]
)
def test_other_tasks_of_a_domain_share_its_symmetry(task):
    env = dmc.make(task)
    symmetry = env.unwrapped.symmetry
    assert symmetry.group is D(1)
    s = sample_states(env.unwrapped, 1, seed=0)[0]
    actions = np.random.default_rng(0).uniform(-1, 1, (100, *env.action_space.shape))
    assert max(dynamics_error(env.unwrapped, symmetry.group.element(0, 1), s, actions)) <= 1e-9
    env.close()


def test_a_domain_without_declared_symmetry_gets_the_trivial_group():
    env = dmc.make("walker_walk")
    symmetry = env.unwrapped.symmetry
    assert symmetry.group is C(1) and symmetry.action == C(1).trivial * 6
    check_env(env, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_exact_symmetry_frames_are_symmetric(exact, states, task):
    env = exact[task].unwrapped
    for g in env.symmetry.group.elements:
        errors = [image_error(env, g, s) for s in states[task]]
        assert max(errors) <= EXACT_BOUND, (g, errors)


@pytest.mark.parametrize("task", dmc.PAPER_TASKS)
def test_fast_frames_stay_the_benchmarks(standard, states, task):
    """Against dm_control's own physics.render(64, 64, camera_id=0): benchmarks/dmc_speed.py reports
    the figures (cup_catch's straight string is the largest change, ~0.2 MAE, ~0.5 % of pixels)."""
    env = standard[task].unwrapped
    reference = standard_frames(task, states[task])
    frames = []
    for s in states[task]:
        env.set_state(s)
        frames.append(env.render())
    diff = np.abs(np.array(frames, np.int64) - reference)
    assert diff.mean() <= 0.3 and (diff > 0).any(-1).mean() <= 0.01


def test_restricting_to_a_subgroup(states):
    env = envs.make("reacher_easy", group="D_1")
    symmetry = env.unwrapped.symmetry
    assert symmetry.group is D(1)
    f = D(1).element(0, 1)  # the embedded mirror x → −x
    np.testing.assert_array_equal(symmetry.transform_action(f, np.array([0.3, -0.2])), [-0.3, 0.2])
    actions = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    assert max(dynamics_error(env.unwrapped, f, states["reacher_easy"][0], actions)) <= 1e-9
    assert envs.make("cup_catch", group="C_1").unwrapped.symmetry.group is C(1)


# -- the audit ------------------------------------------------------------------------------------------
def test_audit_rows():
    rows = dmc.audit("reacher_easy", samples=2, seed=0, steps=20)
    assert [row["element"] for row in rows] == ["e", "r", "f", "r f"]
    assert all(list(row) == list(rows[0]) for row in rows)
    assert all(isinstance(v, float) for row in rows for k, v in row.items() if k != "element")
    assert all(row["image MAE, exact, worst frame"] <= EXACT_BOUND for row in rows)
    assert all(
        row["dynamics max error (20 steps)"] <= 1e-9 and row["reward max error"] <= 1e-9 for row in rows
    )
    assert rows[0]["image MAE, standard"] == 0 and min(row["image MAE, standard"] for row in rows[1:]) > 1


def test_audit_cli_prints_the_table(capsys):
    assert audit_main(["task=cup_catch", "samples=2", "steps=10"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("### cup_catch") and lines[2].startswith("| element |")
    assert [line.split("|")[1].strip() for line in lines[4:]] == ["e", "f"]


@pytest.mark.parametrize("argv, message", [
    (["task=cartpole_swingupp"], "valid tasks: "),
    ([], "give task=<name>"),
    (["task=cup_catch", "sample=3"], "valid keys: task, samples, seed, steps"),
    (["task=cup_catch", "steps=0"], "steps must be >= 1, got 0"),
    (["task=cup_catch", "seed=x"], "seed must be int, got 'x'"),
    (["cup_catch"], "arguments are key=value"),
])
def test_audit_cli_user_errors_are_one_line(capsys, argv, message):
    assert audit_main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_audit_cli_entry_point_has_no_traceback():
    out = subprocess.run([sys.executable, "-m", "envs.audit", "task=nope"], capture_output=True, text=True)
    assert out.returncode == 2 and "Traceback" not in out.stderr and "cartpole_swingup" in out.stderr


def test_audit_report_names_machine_commit_and_command(tmp_path, capsys):
    """benchmarks/dmc_audit.py: the tables of the audit CLI under a provenance line."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import dmc_audit

    out = tmp_path / "audit.md"
    assert dmc_audit.main(["--tasks", "cup_catch", "--samples", "1", "--steps", "2", "--out", str(out)]) == 0
    text = out.read_text()
    assert "Machine: " in text and "Code: " in text and "precision none" in text
    table = text.split("### cup_catch\n\n", 1)[1].strip().splitlines()
    assert table[0].startswith("| element |")
    assert [line.split("|")[1].strip() for line in table[2:]] == ["e", "f"]
    with pytest.raises(SystemExit) as stop:
        dmc_audit.main(["--tasks", "cartpole"])
    assert stop.value.code == 2 and "unknown task 'cartpole'; valid: " in capsys.readouterr().err


def test_camera_view_counts_the_cart_along_its_rail(tmp_path, capsys):
    """benchmarks/camera_view.py: the cart in view mid-rail, out of it past the rail's ends; a task
    without a sliding body is one error line and exit 2."""
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    import camera_view

    out = tmp_path / "view.md"
    assert camera_view.main(["--points", "3", "--out", str(out)]) == 0
    text = out.read_text()
    assert "Machine: " in text and "Code: " in text
    rows = [line.split("|")[1:4] for line in text.splitlines()
            if line.startswith("| ") and "position" not in line]
    counts = {cell[0].strip(): (int(cell[1]), int(cell[2])) for cell in rows}
    assert list(counts) == ["-1.98 (past the limit)", "-1.80", "+0.00", "+1.80", "+1.98 (past the limit)"]
    assert min(counts["+0.00"]) > 50
    assert counts["-1.98 (past the limit)"] == counts["+1.98 (past the limit)"] == (0, 0)
    assert camera_view.main(["--task", "reacher_easy", "--out", str(tmp_path / "none.md")]) == 2
    assert capsys.readouterr().err.count("\n") == 1 and not (tmp_path / "none.md").exists()


# -- errors users make ----------------------------------------------------------------------------------
@pytest.mark.parametrize("call, message", [
    (lambda: envs.make("cartpole_swingupp"), "valid tasks: "),
    (lambda: dmc.make("cartpole_swingupp"), "cup_catch"),
    (lambda: envs.make("cartpole_swingup", group="D_2"), "D_2 is not a symmetry of cartpole_swingup"),
    (lambda: envs.make("reacher_easy", group="C_4"), "subgroups here are C_1, C_2, D_1, D_2"),
    (lambda: envs.make("walker_walk", group="D_1"), "its group is C_1"),
    (lambda: envs.make("cup_catch", group="Z_3"), "unknown group"),
    (lambda: dmc.make("cup_catch", repeat=2), "valid options: action_repeat"),
    (lambda: dmc.make("cup_catch", action_repeat=0), "action_repeat must be an integer >= 1"),
    (lambda: dmc.make("cup_catch", exact_symmetry="yes"), "exact_symmetry must be True or False"),
    (lambda: dmc.make("cup_catch", render_mode="human"), "render_mode must be None or 'rgb_array'"),
])
def test_user_errors(call, message):
    with pytest.raises(envs.UserError, match=message.replace("(", r"\(")):
        call()


def test_sample_state_covers_every_joint_range():
    """Drawn scenes span the state space — cartpole's pole upright included, which a random policy
    almost never shows — at rest and inside every limited joint's range."""
    env = envs.make("cartpole_swingup").unwrapped
    rng = np.random.default_rng(0)
    states = np.array([env.sample_state(rng)["physics_state"] for _ in range(400)])
    cart, pole, velocities = states[:, 0], states[:, 1], states[:, 2:]
    assert np.all(np.abs(cart) <= 1.8) and cart.std() > 0.8
    assert (np.cos(pole) > 0.95).mean() > 0.05 and (np.cos(pole) < -0.95).mean() > 0.05
    assert np.all(velocities == 0)
    env.close()


def test_motion_counts_turns_time_at_a_limit_and_speed():
    """Hand-made cartpole states: the pole turns twice forwards and half a turn back, the cart sits at
    its upper limit (1.8) for 2 of 5 steps and once past it; speeds are the qvel given."""
    env = envs.make("cartpole_swingup").unwrapped
    pole = np.array([0.0, 2.0, 4.0, 5.0, 4.5]) * np.pi
    cart = np.array([0.0, 1.0, 1.79, 1.8, 1.9])
    states = [np.array([x, q, 1.0, -3.0]) for x, q in zip(cart, pole)]
    motion = env.motion(states)
    assert set(motion) == {"slider", "hinge_1"}
    slider, hinge = motion["slider"], motion["hinge_1"]
    assert slider["type"] == "slide" and hinge["type"] == "hinge"
    assert (slider["min"], slider["max"]) == (0.0, 1.9)
    assert slider["at_limit"] == 3 / 5  # within 2 % of the range (0.072) from 1.8, or past it
    assert slider["mean_abs_velocity"] == 1.0 and hinge["mean_abs_velocity"] == 3.0
    assert "turns" not in slider and "at_limit" not in hinge  # the hinge is unlimited
    assert hinge["turns"] == pytest.approx(2.25) and hinge["turns_total"] == pytest.approx(2.75)
    env.close()


def test_scene_variables_are_smooth_per_joint_and_carry_reacher_target():
    """Hand-made states: a hinge gives cos, sin and velocity (two full turns apart, the same cos and
    sin), a slide position and velocity; reacher adds its target's x and y, which are not in qpos."""
    env = envs.make("cartpole_swingup").unwrapped
    scenes = [{"physics_state": np.array([0.5, 0.3, -1.0, 2.0])},
              {"physics_state": np.array([0.7, 0.3 + 4 * np.pi, 1.0, -2.0])}]
    variables = env.scene_variables(scenes)
    env.close()
    assert list(variables) == ["slider position", "slider velocity", "hinge_1 cos", "hinge_1 sin",
                               "hinge_1 velocity"]
    np.testing.assert_allclose(variables["hinge_1 cos"], np.cos([0.3, 0.3]), rtol=1e-12)
    np.testing.assert_allclose(variables["hinge_1 sin"], np.sin([0.3, 0.3]), rtol=1e-12)
    assert list(variables["slider position"]) == [0.5, 0.7] and list(variables["slider velocity"]) == [-1, 1]
    assert list(variables["hinge_1 velocity"]) == [2, -2]
    reacher = envs.make("reacher_easy").unwrapped
    scene = reacher.get_state()
    variables = reacher.scene_variables([scene])
    reacher.close()
    assert [v[0] for k, v in variables.items() if k.startswith("target")] == list(scene["target_position"])
    assert sum(k.endswith(" cos") for k in variables) == 2  # shoulder and wrist
