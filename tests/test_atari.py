"""Atari environments: ROMs, shapes, action counts, the paper's protocol, exact replay from seed plus actions."""

import hashlib

import numpy as np
import pytest

from patchail.envs import make_env
from patchail.envs.atari import ATARI_GAMES, AtariEnv
from patchail.envs.dmc import UnknownTaskError


@pytest.mark.parametrize("task,actions", [("freeway", 3), ("pong", 6), ("boxing", 18), ("krull", 18)])
def test_the_papers_games_have_their_roms_shapes_and_action_counts(task, actions):
    env = make_env(task, seed=0)
    assert isinstance(env, AtariEnv) and env.action_space.n == actions
    obs, _ = env.reset()
    assert obs.shape == (4, 84, 84) and obs.dtype == np.uint8
    assert all(np.array_equal(obs[0], obs[k]) for k in range(4))  # the first frame repeats at reset
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs.shape == (4, 84, 84) and info["frames"] == 4 and isinstance(reward, float)
    assert not (terminated or truncated)
    env.close()


def test_unknown_atari_tasks_are_one_clear_error():
    assert set(ATARI_GAMES) == {"freeway", "boxing", "pong", "krull"}
    assert make_env("atari/Breakout", seed=0).action_space.n == 4
    with pytest.raises(UnknownTaskError, match="unknown Atari task 'atari/NoSuchGame'"):
        make_env("atari/NoSuchGame")


def episode_hashes(task, seed, actions):
    env = make_env(task, seed=seed)
    obs, _ = env.reset()
    hashes, total = [hashlib.sha1(obs.tobytes()).hexdigest()], 0.0
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        hashes.append(hashlib.sha1(obs.tobytes()).hexdigest())
        total += r
        if term or trunc:
            break
    return hashes, total


def test_seed_plus_actions_replays_exactly():
    actions = np.random.default_rng(3).integers(0, 18, 300)
    a, ra = episode_hashes("boxing", 7, actions)
    b, rb = episode_hashes("boxing", 7, actions)  # a fresh environment, as a replaying process has
    assert a == b and ra == rb
    c, _ = episode_hashes("boxing", 8, actions)  # the seed draws the stickiness: another trajectory
    assert c != a


def test_a_seeded_reset_starts_the_same_game_whatever_was_played_before():
    # evaluation episodes are reset with their own seeds on one environment: an episode must not
    # depend on the games before it (the emulator's generator used to carry over)
    def up_episode(env, seed):
        env.reset(seed=seed)
        total, hashes = 0.0, []
        for step in range(600):
            # mostly UP (crossings, whose count depends on the cars met), a NOOP in four steps
            # so that the seed's sticky repeats change the game
            obs, r, *_ = env.step((1, 1, 1, 0)[step % 4])
            total += r
            hashes.append(hashlib.sha1(obs.tobytes()).hexdigest())
        return total, hashes

    fresh = up_episode(AtariEnv("freeway", seed=10_001), 7)
    played = AtariEnv("freeway", seed=10_001)
    up_episode(played, 3)
    up_episode(played, 4)
    assert up_episode(played, 7) == fresh and fresh[0] >= 5
    assert up_episode(played, 8)[1] != fresh[1]  # another seed: other sticky repeats, another game


def test_a_planners_clone_and_restore_leave_the_trajectory_unchanged():
    actions = np.random.default_rng(4).integers(0, 3, 120)
    reference, _ = episode_hashes("freeway", 1, actions)
    env = make_env("freeway", seed=1)
    obs, _ = env.reset()
    hashes = [hashlib.sha1(obs.tobytes()).hexdigest()]
    for a in actions:
        saved = env.clone_state()
        for probe in range(3):  # look ahead with every action, then go back
            env.step(probe)
        env.restore_state(saved)
        obs, *_ = env.step(a)
        hashes.append(hashlib.sha1(obs.tobytes()).hexdigest())
    assert hashes == reference


def test_sticky_actions_repeat_the_previous_emulator_action_a_quarter_of_the_time():
    # one emulator frame per step and actions that never repeat within 6 steps: the executed
    # action differs from the chosen one exactly when the frame's draw repeated the previous one
    env = AtariEnv("pong", seed=0, frame_skip=1)
    env.reset()
    kept = 0
    for t in range(3000):
        env.step(t % 6)
        kept += int(env._previous != t % 6)
        if env.ale.game_over():
            env.reset()
    assert abs(kept / 3000 - 0.25) < 0.03
    env = AtariEnv("pong", seed=0, frame_skip=1, sticky=0.0)
    env.reset()
    assert all(env.step(t % 6) and env._previous == t % 6 for t in range(50))
