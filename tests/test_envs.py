import os
import subprocess
import sys

import numpy as np
import pytest

from patchail.envs import PAPER_TASKS, UnknownTaskError, make_env


@pytest.fixture(scope="module")
def cartpole():
    env = make_env("cartpole_swingup", seed=0, image_size=32, fast_render=True)
    yield env
    env.close()


def test_observation_contract(cartpole):
    obs, info = cartpole.reset()
    assert obs.shape == (9, 32, 32) and obs.dtype == np.uint8
    assert cartpole.observation_space.contains(obs)
    assert cartpole.action_space.shape == (1,)
    assert (cartpole.action_space.low == -1).all() and (cartpole.action_space.high == 1).all()
    # at reset the stack holds the first frame three times
    np.testing.assert_array_equal(obs[:3], obs[6:])
    obs2, reward, terminated, truncated, info = cartpole.step(np.zeros(1))
    assert info["frames"] == 2 and info["physics_states"].shape[0] == 2
    assert info["physics_rewards"].shape == (2,)
    assert reward == pytest.approx(info["physics_rewards"].sum())
    np.testing.assert_array_equal(obs2[:6], obs[3:])  # the stack shifts by one frame


@pytest.mark.parametrize("repeat,steps", [(2, 500), (4, 250)])
def test_episode_is_1000_physics_steps_and_truncated(repeat, steps):
    env = make_env("cartpole_swingup", seed=1, action_repeat=repeat, image_size=16, fast_render=True)
    env.reset()
    n = frames = 0
    while True:
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        n += 1
        frames += info["frames"]
        if terminated or truncated:
            break
    assert (n, frames) == (steps, 1000)
    assert truncated and not terminated  # DMC episodes end by time limit
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(1))


def test_determinism_per_seed():
    def rollout(seed):
        env = make_env("walker_walk", seed=seed, image_size=24, fast_render=True)
        obs, _ = env.reset()
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(5):
            out.append(env.step(rng.uniform(-1, 1, 6))[0])
        return np.stack(out)

    a, b, c = rollout(3), rollout(3), rollout(4)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_reset_seed_reseeds():
    env = make_env("cartpole_swingup", seed=0, image_size=16, fast_render=True)
    a = env.reset(seed=7)[1]["physics_states"]
    env.reset(seed=8)
    b = env.reset(seed=7)[1]["physics_states"]
    np.testing.assert_array_equal(a, b)


def test_cameras_and_action_sizes():
    quad = make_env("quadruped_run", image_size=16, fast_render=True)
    assert quad.camera == 2 and quad.action_space.shape == (12,)
    assert make_env("cheetah_run", image_size=16).camera == 0
    obs0 = make_env("quadruped_run", image_size=32, camera=0, fast_render=True).reset(seed=1)[0]
    obs2 = make_env("quadruped_run", image_size=32, fast_render=True).reset(seed=1)[0]
    assert not np.array_equal(obs0, obs2)


def test_all_paper_tasks_build():
    for task in PAPER_TASKS:
        env = make_env(task, image_size=16, fast_render=True)
        obs, _ = env.reset()
        assert obs.shape == (9, 16, 16), task
        env.close()


def test_state_replay_renders_the_same_frame():
    env = make_env("cheetah_run", seed=2, image_size=32)
    env.reset()
    for _ in range(10):
        obs, *_ , info = env.step(env.action_space.sample())
    state = info["physics_states"][-1]
    other = make_env("cheetah_run", seed=9, image_size=32)
    other.reset()
    np.testing.assert_array_equal(other.render_state(state), obs[-3:])


def test_a_state_renders_as_in_the_agents_episodes_on_a_task_that_was_never_reset():
    # finger_spin hides its target and tip sites when an episode starts; demo frames are rendered
    # by an environment that has run no episode, and must not show them
    env = make_env("finger_spin", seed=1, image_size=48)
    env.reset()
    for _ in range(5):
        obs, *_, info = env.step(env.action_space.sample())
    fresh = make_env("finger_spin", seed=7, image_size=48)
    np.testing.assert_array_equal(fresh.render_state(info["physics_states"][-1]), obs[-3:])
    np.testing.assert_array_equal(fresh.render_state(info["physics_states"][0]), env.render_state(info["physics_states"][0]))


def test_fast_render_changes_pixels_not_shapes():
    slow = make_env("cheetah_run", seed=0, image_size=32).reset()[0]
    fast = make_env("cheetah_run", seed=0, image_size=32, fast_render=True).reset()[0]
    assert slow.shape == fast.shape and not np.array_equal(slow, fast)


def test_unknown_task_lists_known_ones():
    with pytest.raises(UnknownTaskError, match="known tasks: cartpole_swingup, cheetah_run"):
        make_env("cartpole_swingdown")


def test_bad_action_rejected(cartpole):
    cartpole.reset()
    with pytest.raises(ValueError, match="finite"):
        cartpole.step(np.array([np.nan]))


def test_import_needs_no_environment_variables():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = ("from patchail.envs import make_env; e = make_env('cartpole_swingup', image_size=16);"
            "print(e.reset()[0].shape)")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "(9, 16, 16)"
    assert "Traceback" not in out.stderr


def test_missing_gl_names_the_debian_packages(monkeypatch):
    from patchail.envs import rendering

    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco")  # as on a first import
    monkeypatch.setattr(rendering, "_can_load", lambda backend: False)
    with pytest.raises(rendering.RenderingUnavailableError, match="apt-get install libegl1 .*libosmesa6"):
        rendering.ensure_gl_backend()


def test_mujoco_imported_first_gets_a_clear_error():
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = "import mujoco\nimport patchail.envs"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode != 0
    assert "import patchail.envs first, or set MUJOCO_GL=egl" in out.stderr


def test_state_observations_for_experts():
    env = make_env("walker_walk", seed=0, obs_type="states")
    obs, _ = env.reset()
    assert obs.dtype == np.float32 and obs.shape == env.observation_space.shape == (24,)
    obs2, reward, *_ = env.step(np.zeros(6))
    assert obs2.shape == (24,) and not np.array_equal(obs, obs2)
    with pytest.raises(ValueError, match="obs_type"):
        make_env("walker_walk", obs_type="depth")
