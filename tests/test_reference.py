"""Reference policies scored by a run's evaluation protocol (`patchail reference`), on the real ALE."""

import json
import subprocess
import sys

import numpy as np
import pytest

from patchail.agents import make_config
from patchail.config import RL
from patchail.experiments.reference import ReferenceError, evaluate_reference, reference_policy
from patchail.training.evaluation import episode_seed, make_eval_env, play_episodes

PATCHAIL = [sys.executable, "-m", "patchail.cli"]


def _freeway(**kw):
    # 300 agent steps (1 200 emulator frames, 20 s of a 136 s game): a few crossings for always-UP
    return make_config("cpu", task="freeway", method=RL, seed=1, max_episode_steps=300, **kw)


def test_always_up_presses_up_and_random_draws_every_action():
    env = make_eval_env(_freeway())
    try:
        assert reference_policy("always-up", env, 0)(None) == 1  # NOOP, UP, DOWN: the minimal action set
        rand = reference_policy("random", env, 3)
        draws = [rand(None) for _ in range(300)]
        assert set(draws) == {0, 1, 2} and abs(np.mean(draws) - 1.0) < 0.15
        with pytest.raises(ReferenceError, match="no action 'FIRE'; its actions: NOOP, UP, DOWN"):
            reference_policy("always-fire", env, 0)
        with pytest.raises(ReferenceError, match="choices: random, always-<ACTION>"):
            reference_policy("zero", env, 0)
    finally:
        env.close()


def test_reference_scores_follow_the_evaluation_seeds_and_always_up_crosses():
    cfg = _freeway(eval_episodes=2, eval_every_frames=1000)
    up = evaluate_reference(cfg, "always-up", evaluations=2)
    assert up.frames == [0, 1000] and [len(ev) for ev in up.evaluations] == [2, 2]
    # the same episodes by hand: the run's eval environment, reset with the seed of (seed, frame, episode)
    env = make_eval_env(cfg)
    by_hand = [play_episodes(env, lambda obs: 1, cfg.seed, frame, 2) for frame in (0, 1000)]
    env.close()
    assert up.evaluations == by_hand
    assert episode_seed(1, 0, 0) != episode_seed(1, 0, 1) != episode_seed(1, 1000, 0)
    assert min(up.episodes) >= 1  # pressing UP crosses in 300 steps
    rand = evaluate_reference(cfg, "random", evaluations=2)
    assert np.mean(rand.episodes) < np.mean(up.episodes)
    s = up.summary()
    assert s["episodes"] == 4 and s["per_evaluation"] == 2
    assert s["return_std"] == pytest.approx(np.std(up.episodes, ddof=1))
    assert s["evaluation_mean"] == pytest.approx(np.mean([np.mean(ev) for ev in by_hand]))


def test_cli_reference_prints_a_table_and_names_a_bad_policy():
    sets = ["--set", "max_episode_steps=300", "--set", "eval_episodes=1"]
    proc = subprocess.run(PATCHAIL + ["reference", "--task", "freeway", "--policy", "always-up", "--json", *sets],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr

    def no_constants(name):
        raise AssertionError(f"{name} in the JSON")

    (row,) = json.loads(proc.stdout, parse_constant=no_constants)  # strict JSON: one episode has a null std
    assert row["policy"] == "always-up" and row["episodes"] == 1 and row["return_std"] is None
    assert row["return_mean"] == row["evaluations"][0][0] >= 1
    proc = subprocess.run(PATCHAIL + ["reference", "--task", "cartpole_swingup", "--policy", "always-up", *sets],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == ("patchail reference: error: unknown reference policy 'always-up' for this task; "
                                   "choices: random, zero")
