"""Dueling Double DQN, the Atari learner: the equations by hand, exploration, learning, a real run."""

import json
import os
import subprocess
import sys

import numpy as np
import torch

from patchail.agents import make_agent
from patchail.agents.dqn import DuelingDQNAgent, double_dqn_target, dueling_q
from patchail.agents import make_config
from patchail.data import random_replay_batch

PATCHAIL = [sys.executable, "-m", "patchail.cli"]
OBS = (4, 84, 84)


def test_dueling_aggregation_by_hand():
    value = torch.tensor([[1.0], [-2.0]])
    advantage = torch.tensor([[1.0, 2.0, 3.0], [0.0, 0.0, 3.0]])
    torch.testing.assert_close(dueling_q(value, advantage), torch.tensor([[0.0, 1.0, 2.0], [-3.0, -3.0, 0.0]]))


def test_double_dqn_nstep_target_with_terminals_by_hand():
    reward = torch.tensor([1.0, 2.0, 0.5])  # n-step sums
    discount = torch.tensor([0.99 ** 3, 0.0, 0.99 ** 2])  # the second return ended in a terminal
    online = torch.tensor([[0.0, 5.0], [9.0, 1.0], [2.0, 1.0]])  # picks actions 1, 0, 0
    target = torch.tensor([[7.0, 3.0], [4.0, 8.0], [-1.0, 6.0]])  # and these rate them: 3, 4, -1
    expected = torch.tensor([1.0 + 0.99 ** 3 * 3.0, 2.0, 0.5 + 0.99 ** 2 * -1.0])
    torch.testing.assert_close(double_dqn_target(reward, discount, online, target), expected)


def test_atari_tasks_get_the_dqn_learner_and_their_preset():
    cfg = make_config("paper", task="freeway")
    assert (cfg.frame_stack, cfg.image_size, cfg.batch_size, cfg.lr, cfg.critic_tau, cfg.nstep) == (4, 84, 256, 1e-4, 0.01, 3)
    assert (cfg.replay_capacity, cfg.frames, cfg.eval_every_frames, cfg.gp_form) == (1_000_000, 10_000_000, 40_000, "two-sided")
    agent = make_agent(OBS, 3, make_config("smoke", task="freeway"))
    assert isinstance(agent, DuelingDQNAgent) and agent.q.advantage[-1].out_features == 3


def test_epsilon_greedy_reaches_every_action_and_is_greedy_in_evaluation():
    agent = make_agent(OBS, 18, make_config("smoke", task="boxing", std_schedule="1.0"))
    obs = np.zeros(OBS, np.uint8)
    seen = {int(agent.act(obs, 0, eval_mode=False)) for _ in range(400)}
    assert seen == set(range(18))
    greedy = int(agent.q_values(torch.zeros(1, *OBS, dtype=torch.uint8)).argmax())
    assert {int(agent.act(obs, 0, eval_mode=True)) for _ in range(20)} == {greedy}


def test_td_loss_falls_on_a_fixed_batch():
    agent = make_agent(OBS, 3, make_config("smoke", task="freeway", lr=1e-3))
    batch = random_replay_batch(16, OBS, 1)
    batch = batch._replace(action=torch.randint(0, 3, (16, 1)).float())
    losses = [agent.update(batch, 10_000)["train/critic_loss"].item() for _ in range(60)]
    assert losses[-1] < 0.5 * losses[0]
    assert agent.bc_loss(batch.obs, batch.action, train_encoder=False).item() > 0


def test_dqn_trains_on_freeway_through_the_cli(tmp_path):
    out = tmp_path / "fw"
    cmd = PATCHAIL + ["rl", "--task", "freeway", "--preset", "smoke", "--frames", "2000", "--out", str(out),
                      "--no-progress", "--set", "eval_every_frames=2000", "--set", "exploration_steps=100"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert proc.returncode == 0, proc.stderr
    assert "done: 2000 frames" in proc.stdout
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["frame_stack"], cfg["task"]) == (4, "freeway")
    rows = (out / "train.csv").read_text().splitlines()
    assert "critic_loss" in rows[0] and "epsilon" in rows[0]
    actions = np.load(sorted((out / "replay").glob("actions_*.npy"))[0])[:500]
    assert set(np.unique(actions)) <= {0.0, 1.0, 2.0} and len(np.unique(actions)) == 3  # indices of 3 actions
