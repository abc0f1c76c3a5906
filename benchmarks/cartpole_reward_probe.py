"""What a cartpole_swingup imitation run's discriminator pays for (a diagnostic, not a test).

    .venv/bin/python benchmarks/cartpole_reward_probe.py RUN_DIR [--checkpoint FILE]

Prints, for the run's checkpoint (copy it first if the run is still writing it):

1. the learner's reward along the expert's first demo episode, a greedy episode of the agent and
   a uniform random episode, as means over 10 agent steps (the expert swings up, then balances);
2. the reward of free-motion pairs (3 agent steps of zero action) started centred at a pole angle from upright
   and a pole speed, which separates "pose" from "motion";
3. the agent's greedy episode: cart position, cos(pole angle), pole speed, action, true and
   imitation reward, per 10 agent steps.

The numbers in docs/results.md come from this script.
"""

from __future__ import annotations

import argparse

import numpy as np
import torch


def windows(values: np.ndarray, width: int = 10) -> str:
    n = len(values) // width * width
    return " ".join(f"{v:+.2f}" for v in values[:n].reshape(-1, width).mean(1))


def pair_reward(agent, obs: np.ndarray, next_obs: np.ndarray) -> float:
    """The learner's reward of one pair of stacked observations ``(3k, H, W)``."""
    from patchail.explain.run import Samples, learner_rewards

    pair = Samples("pair", torch.from_numpy(obs[None]), torch.from_numpy(next_obs[None]))
    return learner_rewards(agent, pair, None).item()


def free_motion_reward(env, agent, angle: float, speed: float, repeat: int) -> float:
    """Reward of the pair (frames 0-2, frames 1-3) of 3 agent steps of zero action."""
    physics = env.physics
    with physics.reset_context():
        physics.named.data.qpos["slider"] = 0.0
        physics.named.data.qpos["hinge_1"] = angle
        physics.named.data.qvel["slider"] = 0.0
        physics.named.data.qvel["hinge_1"] = speed
    frames = [env.render_frame()]
    for _ in range(3):
        for _ in range(repeat):
            physics.set_control(np.zeros(1))
            physics.step()
        frames.append(env.render_frame())
    return pair_reward(agent, np.concatenate(frames[:3]), np.concatenate(frames[1:]))


def greedy_episode(env, agent, seed: int) -> np.ndarray:
    """Rows ``(x, cos(theta), theta_dot, action, true reward, imitation reward)`` per agent step."""
    obs, _ = env.reset(seed=seed)
    physics, rows = env.physics, []
    while True:
        action = agent.act(obs, 10**9, eval_mode=True)
        next_obs, reward, terminated, truncated, _ = env.step(action)
        rows.append((physics.named.data.qpos["slider"][0], np.cos(physics.named.data.qpos["hinge_1"][0]),
                     physics.named.data.qvel["hinge_1"][0], float(action[0]), reward,
                     pair_reward(agent, obs, next_obs)))
        obs = next_obs
        if terminated or truncated:
            return np.array(rows)


def main() -> None:
    from patchail.envs import make_env
    from patchail.explain.run import collect, learner_rewards, load_run

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="run directory of `patchail train --task cartpole_swingup`")
    parser.add_argument("--checkpoint", help="checkpoint file (default: the run's)")
    parser.add_argument("--seed", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    cfg, agent, frame = load_run(args.run, args.checkpoint)
    if cfg.task != "cartpole_swingup":
        raise SystemExit(f"cartpole_reward_probe: {args.run} trains {cfg.task}, not cartpole_swingup")
    print(f"{args.run}: checkpoint at {frame} frames")

    print("\n1. learner reward per pair, means over 10 agent steps")
    for kind in ("expert", "agent", "random"):
        r = learner_rewards(agent, collect(cfg, agent, kind, 125, args.seed, None), None).numpy()
        print(f"  {kind:7s} sum {r.sum():+7.1f}: {windows(r)}")

    env = make_env(cfg.task, seed=args.seed, action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack,
                   image_size=cfg.image_size, fast_render=cfg.fast_render)
    env.reset(seed=args.seed)
    angles = np.linspace(0, np.pi, 7)
    print("\n2. free-motion pairs, centred cart; columns: starting pole angle from upright", " ".join(f"{a:.2f}" for a in angles))
    for speed in (0.0, 3.0, 6.0, 9.0):
        row = [free_motion_reward(env, agent, a, speed, cfg.action_repeat) for a in angles]
        print(f"  pole speed {speed:3.0f} rad/s: " + " ".join(f"{v:+.2f}" for v in row))

    rows = greedy_episode(env, agent, args.seed)
    env.close()
    print(f"\n3. greedy episode: true return {rows[:, 4].sum():.1f}, imitation return {rows[:, 5].sum():.1f}")
    for i in range(0, len(rows), 10):
        w = rows[i:i + 10]
        print(f"  t {i:3d}: x {w[:, 0].mean():+.2f}  cos {w[:, 1].mean():+.2f}  |pole speed| {np.abs(w[:, 2]).mean():4.1f}"
              f"  action {w[:, 3].mean():+.2f} (|a| {np.abs(w[:, 3]).mean():.2f})  true {w[:, 4].mean():.2f}"
              f"  imitation {w[:, 5].mean():+.2f}")


if __name__ == "__main__":
    main()
