"""ROT: the Sinkhorn plan, optimal-transport rewards, the soft Q-filter, BC pretraining, real runs."""

import csv
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from patchail.agents import ROT, make_agent
from patchail.agents.learner import bc_actor_term
from patchail.agents import make_config
from patchail.config import parse_schedule
from patchail.data import random_replay_batch
from patchail.rewards import cosine_cost, ot_rewards, sinkhorn_plan
from patchail.training import load_checkpoint
from sinkhorn_reference import reference_ot_rewards

PATCHAIL = [sys.executable, "-m", "patchail.cli"]
OBS = (9, 32, 32)


def test_sinkhorn_plan_of_a_simple_cost():
    cost = torch.tensor([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5]])
    plan = sinkhorn_plan(cost, eps=0.05, iters=100)
    torch.testing.assert_close(plan.sum(1), torch.full((3,), 1 / 3), atol=1e-6, rtol=0)
    torch.testing.assert_close(plan.sum(0), torch.full((2,), 1 / 2), atol=1e-6, rtol=0)
    # a square cost with a zero diagonal: the plan goes (almost) all along the diagonal, 1/n each
    plan = sinkhorn_plan(torch.ones(4, 4) - torch.eye(4), eps=0.01, iters=200)
    torch.testing.assert_close(plan, torch.eye(4) / 4, atol=1e-6, rtol=0)


@pytest.mark.parametrize("eps,iters,column_atol", [(0.05, 100, 1e-6), (0.01, 1000, 1e-6), (0.01, 100, 2e-5)])
def test_sinkhorn_plan_marginals_match_on_a_random_cost(eps, iters, column_atol):
    # each Sinkhorn-Knopp iteration ends by rescaling the rows, so the row sums are exact after any
    # number of them; at ROT's eps = 0.01 and 100 iterations the column sums are still 8.5e-6 off
    # 1/90 (0.08 %) on this cost, and within 1e-6 from about 150 iterations on
    g = torch.Generator().manual_seed(0)
    cost = cosine_cost(torch.randn(125, 50, generator=g), torch.randn(90, 50, generator=g)).double()
    plan = sinkhorn_plan(cost, eps=eps, iters=iters)
    assert plan.dtype == torch.float64 and (plan >= 0).all()
    torch.testing.assert_close(plan.sum(1), torch.full((125,), 1 / 125, dtype=torch.float64), atol=1e-12, rtol=0)
    torch.testing.assert_close(plan.sum(0), torch.full((90,), 1 / 90, dtype=torch.float64), atol=column_atol,
                               rtol=0)


def test_pot_rewards_agree_with_the_log_domain_reference_at_the_same_eps():
    g = torch.Generator().manual_seed(3)
    agent = torch.randn(125, 50, generator=g)
    experts = [torch.randn(n, 50, generator=g) for n in (80, 125, 100)]
    rewards, _ = ot_rewards(agent, experts, eps=0.05, iters=100)
    reference = reference_ot_rewards(agent, experts, eps=0.05, iters=100)
    assert reference.abs().max() > 1e-3  # rewards of a size where 1e-7 is a real agreement
    torch.testing.assert_close(rewards.double(), reference, atol=1e-7, rtol=0)


def test_cosine_cost_by_hand():
    x = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    y = torch.tensor([[3.0, 0.0], [-1.0, 0.0], [1.0, 1.0]])
    expected = torch.tensor([[0.0, 2.0, 1 - 2 ** -0.5], [1.0, 1.0, 1 - 2 ** -0.5]])
    torch.testing.assert_close(cosine_cost(x, y), expected)


def test_the_expert_trajectory_itself_earns_the_highest_reward():
    g = torch.Generator().manual_seed(0)
    experts = [torch.randn(12, 8, generator=g) for _ in range(3)]
    candidates = {"expert 1": experts[1].clone(), "expert 1, noisy": experts[1] + 0.5 * torch.randn(12, 8, generator=g),
                  "random": torch.randn(12, 8, generator=g)}
    totals = {}
    for name, traj in candidates.items():
        rewards, best = ot_rewards(traj, experts)
        assert rewards.shape == (12,) and (rewards <= 1e-6).all()  # minus a cost
        totals[name] = float(rewards.sum())
        if name == "expert 1":
            assert best == 1  # matched against the trajectory it copies
    assert totals["expert 1"] > totals["expert 1, noisy"] > totals["random"]
    assert totals["expert 1"] == pytest.approx(0.0, abs=1e-3)


class FixedCritic(torch.nn.Module):
    """Q(s, a) = w * sum(a): rates actions by their sign, whatever the state."""

    def __init__(self, w: float) -> None:
        super().__init__()
        self.w = w

    def forward(self, h, action):
        q = self.w * action.float().sum(1)
        return q, q


@pytest.mark.parametrize("expert_sign,expected", [(1.0, 1.0), (-1.0, 0.0)])
def test_soft_q_filter_counts_where_the_expert_action_dominates(expert_sign, expected):
    agent = make_agent(OBS, 2, make_config("smoke", method="rot"))
    learner = agent.learner
    learner.critic = FixedCritic(10.0)
    with torch.no_grad():  # a policy that outputs 0: |pi(s)| < 1 = |a_E| everywhere
        for p in learner.actor.policy.parameters():
            p.zero_()
    batch = random_replay_batch(16, OBS, 2)
    action = torch.full((16, 2), expert_sign)
    assert learner.q_filter(batch.obs, action).item() == expected


class ConstantCritic(torch.nn.Module):
    """Q(s, a) = q whatever the state and action."""

    def __init__(self, q: float) -> None:
        super().__init__()
        self.q = q

    def forward(self, h, action):
        q = torch.full((len(h),), self.q)
        return q, q


def zero_policy(learner) -> None:
    """The actor's mean action is tanh(0) = 0 for every observation."""
    with torch.no_grad():
        for p in learner.actor.policy.parameters():
            p.zero_()


@pytest.mark.parametrize("bc_sign,expected", [(1.0, 1.0), (-1.0, 0.0)])
def test_rot_q_filter_compares_the_frozen_bc_policy_with_the_policy_on_replay_states(bc_sign, expected):
    agent = make_agent(OBS, 2, make_config("smoke", method="rot"))
    assert agent.cfg.rot_q_filter == "bc-snapshot"
    agent.learner.critic = FixedCritic(10.0)  # Q rates actions by the sign of their sum
    zero_policy(agent.learner)  # pi(s) = 0
    agent.bc_policy = lambda obs: torch.full((len(obs), 2), bc_sign)  # pi_BC(s) = +-1 everywhere
    replay = random_replay_batch(16, OBS, 2)
    expert = random_replay_batch(16, OBS, 2)._replace(action=torch.full((16, 2), -bc_sign))  # never consulted
    assert agent.q_filter(replay.obs, expert).item() == expected


class MeanPixelEncoder(torch.nn.Module):
    """h(s) = mean pixel of s - 127.5: positive on bright observations, negative on dark ones."""

    def forward(self, obs):
        return obs.float().mean((1, 2, 3)).unsqueeze(1) - 127.5


class StateCritic(torch.nn.Module):
    """Q(s, a) = h(s) * sum(a): on bright states larger actions are better, on dark ones worse."""

    def forward(self, h, action):
        q = h[:, 0] * action.float().sum(1)
        return q, q


class ZeroActor(torch.nn.Module):
    """The policy's mean action is 0 on every state."""

    def forward(self, h):
        return torch.zeros(len(h), 2)


def test_rot_q_filter_is_the_share_of_replay_states_where_the_bc_policy_wins():
    # pi_BC(s) = (1, 1), pi(s) = 0: Q(s, pi_BC(s)) = 2 h(s) > 0 = Q(s, pi(s)) exactly on the bright
    # states. 5 of the 16 replay states are bright, 12 of the 16 expert states: the filter must
    # give 5/16, a share of the replay batch (the expert batch, or a max or any, would not)
    agent = make_agent(OBS, 2, make_config("smoke", method="rot"))
    learner = agent.learner
    learner.encoder, learner.critic, learner.actor = MeanPixelEncoder(), StateCritic(), ZeroActor()
    agent.bc_policy = lambda obs: torch.ones(len(obs), 2)
    replay_obs = torch.zeros(16, *OBS, dtype=torch.uint8)
    replay_obs[[0, 3, 7, 8, 15]] = 255
    expert_obs = torch.zeros(16, *OBS, dtype=torch.uint8)
    expert_obs[:12] = 255
    expert = random_replay_batch(16, OBS, 2)._replace(obs=expert_obs, action=-torch.ones(16, 2))
    assert agent.q_filter(replay_obs, expert).item() == 5 / 16
    # rot_q_filter=expert compares the expert's action (-1, -1) with the policy's on the expert
    # states: Q(s_E, a_E) = -2 h(s_E) > 0 on the 4 dark ones (pi_BC there would give 12/16)
    agent.cfg = agent.cfg.replace(rot_q_filter="expert")
    assert agent.q_filter(replay_obs, expert).item() == 4 / 16


@pytest.mark.parametrize("preset,floor", [("cpu", 0.01), ("paper", 0.01)])
def test_rot_on_atari_keeps_epsilon_at_the_floor_after_pretraining(preset, floor):
    cfg = make_config(preset, method="rot", task="freeway", device="cpu")
    assert cfg.rot_std_schedule == str(floor)
    rl = make_config(preset, task="freeway", device="cpu")
    learner_epsilon = parse_schedule(rl.std_schedule)
    assert learner_epsilon(0) == 1.0 and learner_epsilon(10 ** 9) == floor  # the learner's own schedule and its floor
    agent = make_agent((4, 84, 84), 3, cfg)
    assert [agent.learner.epsilon(step) for step in (0, 1, 10_000, 10 ** 6)] == [floor] * 4


def test_rot_freezes_the_pretrained_policy_when_phase_two_starts():
    agent = make_agent(OBS, 2, make_config("smoke", method="rot"))
    obs = random_replay_batch(8, OBS, 2).obs
    before = agent.learner.policy_snapshot()(obs)
    agent.q_filter(obs, None)  # the first Q-filter of phase 2 freezes pi_BC
    zero_policy(agent.learner)  # the policy moves on; pi_BC does not
    torch.testing.assert_close(agent.bc_policy(obs), before)
    assert not any(p.requires_grad for p in agent.bc_policy.parameters())
    restored = make_agent(OBS, 2, make_config("smoke", method="rot"))
    restored.load_state_dict(agent.state_dict())
    torch.testing.assert_close(restored.bc_policy(obs), before)


@pytest.mark.parametrize("lam", [0.0, 0.25, 1.0])
def test_rot_actor_loss_by_hand(lam):
    """-(1 - l) * Q - 0.03 * l * mean_i sum_d log N(a_E; mu, 0.1), with mu = 0 and Q = 5."""
    cfg = make_config("smoke", method="rot")
    assert (cfg.rot_actor_loss, cfg.rot_alpha, cfg.bc_std) == ("mixed-logprob", 0.03, 0.1)
    agent = make_agent(OBS, 2, cfg)
    learner = agent.learner
    learner.critic = ConstantCritic(5.0)
    zero_policy(learner)
    a_e = torch.tensor([[0.1, -0.2]] * 4 + [[0.3, 0.0]] * 4)
    expert = random_replay_batch(8, OBS, 2)._replace(action=a_e)
    term, nll = bc_actor_term(learner, expert.obs, expert.action, torch.tensor(lam), cfg.rot_actor_loss,
                              cfg.rot_alpha, cfg.bc_std)
    # log N(a; 0, 0.1) per dimension: -a^2 / 0.02 - log 0.1 - log(2 pi) / 2
    per_dim = lambda a: -a ** 2 / 0.02 - math.log(0.1) - 0.5 * math.log(2 * math.pi)  # noqa: E731
    mean_log_lik = (4 * (per_dim(0.1) + per_dim(-0.2)) + 4 * (per_dim(0.3) + per_dim(0.0))) / 8
    assert nll.item() == pytest.approx(-mean_log_lik, rel=1e-6)
    assert term.loss.item() == pytest.approx(-0.03 * lam * mean_log_lik, rel=1e-6, abs=1e-9)
    h = learner.encoder(random_replay_batch(8, OBS, 2).obs).detach()
    metrics = learner.update_actor(h, step=0, extra=term)
    assert metrics["train/actor_loss"].item() == pytest.approx(-(1 - lam) * 5.0 - 0.03 * lam * mean_log_lik,
                                                               rel=1e-6)


def test_rot_embedding_targets_are_hard_copies_refreshed_every_10000_steps():
    agent = make_agent(OBS, 2, make_config("smoke", method="rot", rot_target_every_steps=10_000))
    obs = random_replay_batch(6, OBS, 2).obs
    first = agent.embed(obs)  # the first episode's end: copies of the pretrained encoder and actor trunk
    torch.testing.assert_close(first, agent.learner.actor.trunk(agent.learner.encoder(obs)).detach())
    with torch.no_grad():
        for p in agent.learner.actor.trunk.parameters():
            p.add_(0.5)
    for step in (1, 5_000, 9_999):
        agent.refresh_embedder(step)
        torch.testing.assert_close(agent.embed(obs), first)  # not before step 10 000
    agent.refresh_embedder(10_000)
    moved = agent.embed(obs)
    assert not torch.allclose(moved, first)
    torch.testing.assert_close(moved, agent.learner.actor.trunk(agent.learner.encoder(obs)).detach())
    assert agent.embed_copies == 1


@pytest.mark.parametrize("preset", ["cpu", "paper"])
def test_rot_explores_with_a_fixed_std_after_pretraining(preset):
    cfg = make_config(preset, method="rot", device="cpu")
    assert cfg.rot_std_schedule == "0.1" and cfg.exploration_steps == 0
    agent = make_agent(OBS, 2, cfg.replace(image_size=32, encoder_strides="2,1,1,1"))
    # the learner's exploration (and target smoothing) std, from the first online step on
    assert [agent.learner.std(step) for step in (0, 1, 10_000, 10 ** 6)] == [0.1] * 4
    rl = make_config(preset, device="cpu")
    assert rl.std_schedule.startswith("linear(1.0")  # the learner's own schedule starts at 1.0


def test_rot_paper_preset_pretrains_as_long_as_rot():
    assert make_config("paper", method="rot").rot_bc_pretrain_steps == 55_000  # 110 000 frames at repeat 2


def test_bc_pretraining_lowers_the_bc_loss():
    agent = make_agent(OBS, 2, make_config("smoke", method="rot", lr=1e-3))
    assert isinstance(agent, ROT) and agent.pretrain_steps() == 20 and "critic" in agent.state_dict()
    obs = random_replay_batch(32, OBS, 2).obs // 2
    obs[16:] += 128
    expert = random_replay_batch(32, OBS, 2)._replace(obs=obs, action=torch.tensor([[0.5, -0.5]] * 16 + [[-0.5, 0.5]] * 16))
    losses = agent.pretrain(lambda n: expert, 60)
    assert losses[-1] < 0.3 * losses[0] and agent.pretrain_steps() == 0


def test_bc_pretraining_holds_no_tensor_of_a_past_step(monkeypatch):
    # each step's loss is copied out and its tensor dropped: holding them all to the end grew the
    # CPU process by about 2 MB a step in a real cpu-preset run (heap blocks pinned between steps)
    import weakref

    from patchail.agents import methods

    agent = make_agent(OBS, 2, make_config("smoke", method="rot"))
    expert = random_replay_batch(8, OBS, 2)
    real, alive_before, values, refs = methods.bc_step, [], [], []

    def spy(*args):
        alive_before.append(sum(r() is not None for r in refs))
        loss = real(*args)
        refs.append(weakref.ref(loss))
        values.append(float(loss))
        return loss

    monkeypatch.setattr(methods, "bc_step", spy)
    losses = agent.pretrain(lambda n: expert, 6)
    assert alive_before == [0] * 6  # no earlier step's loss tensor is still referenced
    assert losses == pytest.approx(values, rel=1e-6) and len(losses) == 6


def test_rewards_are_scaled_once_by_the_first_episode():
    agent = make_agent(OBS, 1, make_config("smoke", method="rot", rot_reward_target=10.0))
    g = torch.Generator().manual_seed(1)
    episode = torch.randint(0, 256, (20, *OBS), generator=g, dtype=torch.uint8)
    expert = [torch.randint(0, 256, (25, *OBS), generator=g, dtype=torch.uint8)]
    first = agent.episode_rewards(episode, expert)
    assert float(first.sum().abs()) == pytest.approx(10.0, rel=1e-5)
    scale = agent.ot_scale
    second = agent.episode_rewards(episode[:10], expert)
    assert agent.ot_scale == scale and float(second.abs().sum()) != pytest.approx(10.0)


def rot_cmd(out, frames=1600):
    # the first episode ends at frame 1000 (its OT rewards come then), with a checkpoint there
    return PATCHAIL + ["train", "--method", "rot", "--task", "cartpole_swingup", "--preset", "smoke", "--episodes",
                       "1", "--frames", str(frames), "--out", str(out), "--no-progress", "--set",
                       "eval_every_frames=1000", "--set", "log_every_frames=200"]


def run(out, frames=1600, check=True):
    cmd = rot_cmd(out, frames)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env={**os.environ, "OMP_NUM_THREADS": "1"})
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def test_rot_trains_end_to_end_and_resumes_exactly_after_sigkill(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    proc = run(a)
    assert "pretrained on the demos for 20 steps" in proc.stdout and "done: rot 1600 frames" in proc.stdout
    state = load_checkpoint(a / "checkpoint.pt")
    assert state["agent"]["pretrained_steps"] == 20 and np.isfinite(state["agent"]["ot_scale"])
    rewards = np.concatenate([np.load(f) for f in sorted((a / "replay").glob("rewards_*.npy"))])[:1600]
    assert (rewards[1:500] < 0).all()  # the finished first episode got its OT rewards (minus a cost)
    train = list(csv.DictReader(open(a / "train.csv")))
    logged = [r for r in train if r["q_filter"] not in ("", "nan")]
    assert logged and all(0.0 <= float(r["q_filter"]) <= 1.0 for r in logged)  # a share of the batch
    # bc_loss is -mean log N(a_E; mu(s_E), 0.1), finite on every row the Q-filter is logged
    assert all(np.isfinite(float(r["bc_loss"])) for r in logged) and np.isfinite(float(train[-1]["critic_loss"]))
    killed = subprocess.Popen(rot_cmd(b), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, "OMP_NUM_THREADS": "1"})
    deadline = time.time() + 300
    # killed once the run is past its first checkpoint (frame 1000): train.csv has a row beyond it
    while not (b / "train.csv").exists() or max(int(r["frame"]) for r in csv.DictReader(open(b / "train.csv"))) <= 1000:
        assert killed.poll() is None and time.time() < deadline, "run ended before it could be killed"
        time.sleep(0.2)
    assert (b / "checkpoint.pt").exists()
    os.kill(killed.pid, signal.SIGKILL)
    assert killed.wait() == -signal.SIGKILL  # killed mid-run, not after it finished
    run(b)
    ra = [r["return"] for r in csv.DictReader(open(a / "eval.csv"))]
    rb = [r["return"] for r in csv.DictReader(open(b / "eval.csv"))]
    assert ra == rb  # pretraining, OT scale, BC optimizer and replay rewards were restored exactly
