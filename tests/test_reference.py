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
    lines = []
    up = evaluate_reference(cfg, "always-up", evaluations=2, progress=lines.append)
    assert [line.split(":")[1] for line in lines] == [" evaluation 1/2 (frame 0)", " evaluation 2/2 (frame 1000)"]
    assert lines[1].endswith(f"mean {np.mean(up.evaluations[1]):.1f} over 2 episode(s)")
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
    assert proc.stderr.strip().endswith(f"evaluation 1/1 (frame 0): mean {row['return_mean']:.1f} over 1 episode(s)")
    proc = subprocess.run(PATCHAIL + ["reference", "--task", "cartpole_swingup", "--policy", "always-up", *sets],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert proc.stderr.strip() == ("patchail reference: error: unknown reference policy 'always-up' for this task; "
                                   "choices: random, zero, run:DIR")


@pytest.fixture(scope="module")
def freeway_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("reference") / "run"
    cmd = PATCHAIL + ["rl", "--task", "freeway", "--preset", "smoke", "--seed", "1", "--frames", "800", "--out",
                      str(out), "--no-progress", "--set", "exploration_steps=50", "--set", "max_episode_steps=300",
                      "--set", "eval_every_frames=400", "--set", "eval_episodes=2"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=600)
    return out


def test_a_run_is_scored_as_its_own_last_evaluation_scored_it(freeway_run):
    import torch

    from patchail.agents import make_agent
    from patchail.rundir import load_checkpoint
    from patchail.training.evaluation import load_run_agent

    # the trained weights are the ones that play, not a fresh network of the same config
    run_cfg, agent, saved_at = load_run_agent(freeway_run)
    saved = load_checkpoint(freeway_run / "checkpoint.pt")["agent"]["q"]
    fresh = make_agent((run_cfg.frame_stack, run_cfg.image_size, run_cfg.image_size), 3, run_cfg)
    assert saved_at == 800 and set(agent.q.state_dict()) == set(saved)
    assert all(torch.equal(v, saved[k]) for k, v in agent.q.state_dict().items())
    assert not all(torch.equal(v, fresh.q.state_dict()[k]) for k, v in saved.items())
    # the reloaded greedy policy on the run's evaluation seeds must replay its last eval.csv row
    last = (freeway_run / "eval.csv").read_text().splitlines()[-1].split(",")
    frame, ret = int(last[0]), float(last[2])
    assert frame == 800
    cfg = make_config("smoke", task="freeway", method=RL, seed=1, max_episode_steps=300, eval_episodes=2,
                      eval_every_frames=frame, num_threads=1)
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        result = evaluate_reference(cfg, f"run:{freeway_run}", evaluations=2)
        assert torch.get_num_threads() == 1  # --set num_threads is the scoring's, as a run's
    finally:
        torch.set_num_threads(threads)
    assert result.frames == [0, 800] and result.policy == f"run:{freeway_run}"
    assert result.evaluation_means[1] == pytest.approx(ret)
    up = evaluate_reference(cfg, "always-up", evaluations=2)  # the same seeds, a different policy
    assert len(up.episodes) == len(result.episodes) == 4


def test_a_run_that_saw_other_observations_is_refused(freeway_run, tmp_path):
    cfg = make_config("smoke", task="freeway", method=RL, seed=1, max_episode_steps=200)
    with pytest.raises(ReferenceError, match="max_episode_steps=300 differs from this protocol's 200"):
        evaluate_reference(cfg, f"run:{freeway_run}")
    pong = make_config("smoke", task="pong", method=RL, seed=1, max_episode_steps=300)
    with pytest.raises(ReferenceError, match="a run of freeway, not of --task pong"):
        evaluate_reference(pong, f"run:{freeway_run}")
    with pytest.raises(ReferenceError, match="not a run directory"):
        evaluate_reference(cfg, f"run:{tmp_path}")
