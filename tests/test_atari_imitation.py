"""Atari imitation: the demo format (seed + actions + frame hashes), planner experts, the Atari
patch discriminator, the reward clip, and every method trained on Freeway through real processes."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from dataclasses import replace

import numpy as np
import pytest
import torch

from patchail.agents import IMITATION_METHODS, make_agent
from patchail.agents import make_config
from patchail.demos import DemoFormatError, demo_replay, load_demos, save_demos
from patchail.demos.atari import AtariReplayMismatchWarning, frame_hash, record_atari_demos, replay_atari_frames
from patchail.envs.atari import AtariEnv
from patchail.experts.atari import LookaheadPlanner, PlannerParams, planner_params
from patchail.training import load_checkpoint

PATCHAIL = [sys.executable, "-m", "patchail.cli"]
#: a quick Freeway planner: one step of lookahead, then keep walking up
QUICK = PlannerParams(horizon=2, continuation="1", progress="freeway_height", preferred=(1, 0, 2))


@pytest.fixture(scope="module")
def freeway_demos(tmp_path_factory):
    demos = record_atari_demos("freeway", LookaheadPlanner(QUICK), episodes=2, seed=5, max_episode_steps=60)
    path = tmp_path_factory.mktemp("demos") / "freeway.npz"
    save_demos(demos, path)
    return path


def test_atari_demo_round_trip(freeway_demos):
    demos = load_demos(freeway_demos, task="freeway")
    assert demos.kind == "atari" and demos.num_episodes == 2 and demos.has_actions
    assert demos.episode_steps.tolist() == [60, 60] and demos.episode_seeds.tolist() == [5, 6]
    assert demos.actions.dtype == np.int64 and set(demos.actions.tolist()) <= {0, 1, 2}
    assert demos.meta["env"] == {"frame_skip": 4, "frame_stack": 4, "image_size": 84, "sticky": 0.25,
                                 "max_episode_steps": 60}
    assert demos.meta["versions"]["ale-py"] and demos.meta["expert"]["kind"] == "atari-planner"
    summary = demos.summary()
    assert summary["episodes"] == 2 and summary["frames_per_episode"] == [240, 240]  # 4 emulator frames a step
    assert summary["return_mean"] == pytest.approx(np.mean([demos.rewards[:60].sum(), demos.rewards[60:].sum()]))
    one = demos.select(1)
    assert one.num_episodes == 1 and len(one.frame_hashes) == 61 and one.episode_seeds.tolist() == [5]


def test_seed_and_actions_replay_the_recorded_frames_exactly(freeway_demos, tmp_path):
    demos = load_demos(freeway_demos)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no mismatch warning
        frames, steps = replay_atari_frames(demos)
    assert frames.shape == (122, 1, 84, 84) and steps.tolist() == [60, 60]
    assert [frame_hash(f[0]) for f in frames] == demos.frame_hashes.tolist()
    buf = demo_replay(demos, image_size=84, action_repeat=4, frame_stack=4, cache_dir=tmp_path)
    batch = buf.sample(16, next_obs_1=True)
    assert batch.obs.shape == (16, 4, 84, 84) and batch.next_obs_1.shape == (16, 4, 84, 84)
    assert set(batch.action.view(-1).tolist()) <= {0.0, 1.0, 2.0}
    # another action in episode 0 changes what follows it: the replay warns with the count
    changed = demos.actions.copy()
    changed[10] = (changed[10] + 1) % 3
    with pytest.warns(AtariReplayMismatchWarning, match=r"\d+ of 122 replayed frames differ"):
        replay_atari_frames(replace(demos, actions=changed, path="x"))


def test_atari_demo_validation_names_the_problem(freeway_demos):
    demos = load_demos(freeway_demos)
    bad = demos.actions.copy()
    bad[0] = 7
    with pytest.raises(DemoFormatError, match=r"action indices in 0\.\.2"):
        replace(demos, actions=bad)
    with pytest.raises(DemoFormatError, match="frame_hashes has shape"):
        replace(demos, frame_hashes=demos.frame_hashes[:-1])
    with pytest.raises(DemoFormatError, match="recorded at 84px, frame skip 4, frame stack 4"):
        demo_replay(demos, image_size=84, action_repeat=4, frame_stack=3)


def test_planner_prefers_the_rewarding_action_and_leaves_the_trajectory_alone():
    env = AtariEnv("freeway", seed=0)
    env.reset(seed=0)
    planner = LookaheadPlanner(replace(QUICK, horizon=1))
    assert planner.act(env) == 1  # only UP raises the chicken
    # planning never moves the real episode: same seed and actions, no planning, same frames
    twin = AtariEnv("freeway", seed=0)
    twin.reset(seed=0)
    for _ in range(30):
        action = planner.act(env)
        a, *_ = env.step(action)
        b, *_ = twin.step(action)
        assert np.array_equal(a, b)
    assert planner_params(QUICK, ["horizon=5", "candidates=0,1"]).candidates == (0, 1)
    with pytest.raises(ValueError, match="known keys are horizon"):
        planner_params(QUICK, ["depth=3"])


def test_patch_methods_use_the_atari_discriminator_on_pairs_of_four_frame_stacks():
    cfg = make_config("paper", method="patchail", task="freeway", device="cpu")
    agent = make_agent((4, 84, 84), 3, cfg)
    assert agent.disc.variant == "atari" and agent.disc.in_channels == 8  # (s, s') pairs, 4 frames each
    assert agent.disc.geometry(84).grid == 19 and agent.disc.geometry(84).receptive_field == 34
    x = torch.randint(0, 256, (2, 8, 84, 84), dtype=torch.uint8)
    assert agent.disc(x).shape == (2, 19, 19)
    assert cfg.reward_clip == 10.0 and (cfg.gp_form, cfg.gp_output, cfg.disc_init) == ("authors", "sum", "orthogonal")
    indep = make_agent((4, 84, 84), 3, make_config("smoke", method="indep-enc", task="freeway", device="cpu"))
    assert type(indep.disc.encoder).__name__ == "NatureEncoder"


def test_reward_clip_bounds_each_pair_before_the_nstep_sum():
    cfg = make_config("smoke", method="patchail", task="freeway", device="cpu", reward_clip=0.5)
    agent = make_agent((4, 84, 84), 3, cfg)
    per_pair = torch.tensor([3.0, -2.0, 0.2, 0.4, -0.1, 9.0])  # 2 samples x 3 pairs
    agent.pair_reward = lambda logits, expert: (per_pair, torch.ones_like(per_pair))
    seq = torch.randint(0, 256, (2, 4, 4, 84, 84), dtype=torch.uint8)
    weights = torch.tensor([[1.0, 0.9, 0.81], [1.0, 0.9, 0.0]])
    reward, _ = agent.relabel(seq, weights, seq[:, 0])
    by_hand = torch.tensor([0.5 - 0.9 * 0.5 + 0.81 * 0.2, 0.4 - 0.9 * 0.1])
    torch.testing.assert_close(reward, by_hand)


def smoke_cmd(out, method, demos):
    return PATCHAIL + ["train", "--method", method, "--task", "freeway", "--preset", "smoke", "--demos",
                       str(demos), "--out", str(out), "--no-progress", "--frames", "480", "--set",
                       "exploration_steps=40", "--set", "max_episode_steps=40", "--set", "eval_every_frames=480",
                       "--set", "checkpoint_every_frames=160", "--set", "log_every_frames=160"]


def run(cmd):
    proc = subprocess.run(cmd, capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    return proc


def frame_of(out):
    return int(load_checkpoint(out / "checkpoint.pt")["counters"]["frame"])


def kill_after_first_checkpoint(out, method, demos):
    """Start a smoke run on freeway and SIGKILL it once its first checkpoint (frame 160) is written."""
    proc = subprocess.Popen(smoke_cmd(out, method, demos), stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 300
    while not (out / "checkpoint.pt").exists() or frame_of(out) < 160:
        assert proc.poll() is None, "run ended before it could be killed"
        assert time.time() < deadline
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # killed mid-run, after its first checkpoint
    assert frame_of(out) < 480


def check_resumed_run(out, method, stdout):
    """What every method's killed-and-resumed freeway run must show."""
    assert f"done: {method} 480 frames" in stdout
    evals = [int(r["frame"]) for r in csv.DictReader(open(out / "eval.csv"))]
    assert evals == [0, 480]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["task"] == "freeway" and cfg["reward_clip"] == 10.0
    rows = list(csv.DictReader(open(out / "train.csv")))
    frames = [int(r["frame"]) for r in rows]
    assert frames == sorted(set(frames))  # the resumed run neither repeats nor skips its log rows
    key = {"bc": "bc_loss", "rot": "critic_loss"}.get(method, "loss")
    assert np.isfinite(float(rows[-1][key]))


# patchail's run is checked, more strictly, by test_atari_imitation_resumes_exactly
@pytest.mark.parametrize("method", [m for m in IMITATION_METHODS if m != "patchail"])
def test_every_method_trains_on_freeway_and_resumes_after_sigkill(method, freeway_demos, tmp_path):
    out = tmp_path / method
    kill_after_first_checkpoint(out, method, freeway_demos)
    check_resumed_run(out, method, run(smoke_cmd(out, method, freeway_demos)).stdout)


def test_atari_imitation_resumes_exactly(freeway_demos, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    run(smoke_cmd(a, "patchail", freeway_demos))
    kill_after_first_checkpoint(b, "patchail", freeway_demos)
    check_resumed_run(b, "patchail", run(smoke_cmd(b, "patchail", freeway_demos)).stdout)
    ca, cb = (load_checkpoint(d / "checkpoint.pt") for d in (a, b))
    drop = lambda c: {k: v for k, v in c.items() if k != "elapsed"}  # noqa: E731 (wall time differs)
    assert drop(ca["counters"]) == drop(cb["counters"])
    for key, value in ca["agent"]["disc"].items():
        torch.testing.assert_close(value, cb["agent"]["disc"][key], rtol=0, atol=0)
    # the run explains itself: heatmaps on the grayscale frames, from the 19 x 19 patch grid
    run(PATCHAIL + ["explain", "--run", str(a), "--out", str(tmp_path / "explain"), "--steps", "4"])
    summary = json.loads((tmp_path / "explain" / "summary.json").read_text())
    assert (summary["task"], summary["patch_grid"], summary["receptive_field"]) == ("freeway", 19, 34)
    assert {"rewards.png", "attention.png", "gradcam.png"} <= set(summary["files"])


def test_rl_unplugged_pickle_imports_as_grayscale_pixel_demos(tmp_path, cli_here):
    import pickle

    rng = np.random.default_rng(0)
    n, t = 2, 8
    obs = rng.integers(0, 256, (n, t, 4, 84, 84), dtype=np.uint8)
    terminals = np.zeros((n, t), bool)
    terminals[1, 5] = True  # episode 1 ends at its 6th observation
    actions = rng.integers(0, 6, (n, t))
    rewards = rng.integers(-1, 2, (n, t)).astype(np.float32)
    src = tmp_path / "pong.pkl"
    src.write_bytes(pickle.dumps([obs, terminals, actions, rewards]))
    out = tmp_path / "pong.npz"
    assert cli_here("demos", "import", src, "--task", "pong", "--out", out)[0] == 0
    code, stdout, _ = cli_here("demos", "info", out, "--json")
    assert code == 0
    info = json.loads(stdout)
    assert info["episodes"] == 2 and info["frames_per_episode"] == [28, 20]  # 7 and 5 steps, 4 frames each
    assert info["return_mean"] == pytest.approx((rewards[0, :7].sum() + rewards[1, :5].sum()) / 2)
    demos = load_demos(out, task="pong")
    assert demos.frames.shape == (14, 1, 84, 84)
    assert np.array_equal(demos.frames[8:], obs[1, :6, -1:])  # the newest frame of each stack
    assert np.array_equal(demos.actions[:7, 0], actions[0, :7])
    batch = demo_replay(demos, image_size=84, action_repeat=4, frame_stack=4).sample(4, next_obs_1=True)
    assert batch.obs.shape == (4, 4, 84, 84)
    bad = tmp_path / "bad.pkl"
    bad.write_bytes(pickle.dumps([obs[:, :, :3], terminals, actions, rewards]))
    code, _, err = cli_here("demos", "import", bad, "--task", "pong", "--out", out)
    assert code == 2 and "observations must be (N, T, 4, 84, 84)" in err and len(err.strip().splitlines()) == 1


def test_an_interrupted_atari_recording_continues_where_it_stopped(freeway_demos, tmp_path):
    out = tmp_path / "rec.npz"
    planner = LookaheadPlanner(QUICK)
    record_atari_demos("freeway", planner, episodes=1, seed=5, max_episode_steps=60, out=out)
    assert load_demos(out).num_episodes == 1  # what an interruption after episode 1 leaves
    resumed = record_atari_demos("freeway", planner, episodes=2, seed=5, max_episode_steps=60, out=out)
    whole = load_demos(freeway_demos)  # the same two episodes, recorded in one go
    assert np.array_equal(resumed.actions, whole.actions)
    assert np.array_equal(resumed.frame_hashes, whole.frame_hashes)
    assert load_demos(out).num_episodes == 2
    with pytest.raises(DemoFormatError, match="already holds other demos"):
        record_atari_demos("freeway", planner, episodes=3, seed=6, max_episode_steps=60, out=out)


def test_sweep_and_report_on_an_atari_game(freeway_demos, tmp_path):
    # a sweep over freeway with and without imitation, and over the same game by its ROM name
    # (atari/Freeway, two path parts): the report labels each run by its sweep variant, draws
    # each game's curves, and its table cells are the runs' eval returns
    out, rep = tmp_path / "sweep", tmp_path / "report"
    common = ["--seeds", "1", "--preset", "smoke", "--frames", "320", "--set", "exploration_steps=40",
              "--set", "max_episode_steps=40", "--set", "eval_every_frames=160", "--out", str(out), "--workers", "1"]
    run(PATCHAIL + ["sweep", "--tasks", "freeway", "--methods", "rl,patchail", "--demos-dir",
                    str(freeway_demos.parent), *common])
    run(PATCHAIL + ["sweep", "--tasks", "atari/Freeway", "--methods", "rl", *common])
    run(PATCHAIL + ["report", str(out), "--at", "320", "--out", str(rep)])
    with open(rep / "table.csv", newline="") as fh:
        rows = {(r["task"], r["method"]): r for r in csv.DictReader(fh)}
    label = "+eval_every_frames=160,exploration_steps=40,max_episode_steps=40"
    assert set(rows) == {("freeway", "rl" + label), ("freeway", "patchail" + label), ("atari/Freeway", "rl" + label)}
    for (task, method), row in rows.items():
        run_dir = out / task / method / "seed1"
        with open(run_dir / "eval.csv", newline="") as fh:
            last = [r for r in csv.DictReader(fh) if int(r["frame"]) == 320]
        assert float(row["mean"]) == pytest.approx(float(last[0]["return"]))
        assert json.loads((run_dir / "config.json").read_text())["task"] == task
    assert (rep / "curves_freeway.png").stat().st_size > 5000
    assert (rep / "curves_atari_Freeway.png").stat().st_size > 5000
