"""The evaluation protocol of every run: which environment, which seeds, what is summed.

A run's evaluation at frame F plays ``eval_episodes`` episodes on its own evaluation environment
(seeded ``seed + 10 000``, apart from the training one), episode e reset with the seed drawn from
``SeedSequence([seed, F, e])``, and scores each by its true return. On Atari that is the paper's
protocol: sticky actions (0.25), 4 emulator frames per agent step, a game to its end. Trainer
and :mod:`patchail.experiments.reference` both play through :func:`play_episodes`, so a fixed
reference policy (always UP, uniform random) is scored exactly as a learned one.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from patchail.config import Config
from patchail.envs import make_env

#: the evaluation environment's seed is the run's seed plus this
EVAL_SEED_OFFSET = 10_000


def env_kwargs(cfg: Config) -> dict[str, Any]:
    """The environment arguments a run's config sets (the Atari domain ignores the DMC ones)."""
    return dict(action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack, image_size=cfg.image_size,
                fast_render=cfg.fast_render, obs_type=cfg.obs_type, max_episode_steps=cfg.max_episode_steps)


def make_eval_env(cfg: Config):
    """The evaluation environment of a run of ``cfg``."""
    return make_env(cfg.task, seed=cfg.seed + EVAL_SEED_OFFSET, **env_kwargs(cfg))


def episode_seed(seed: int, frame: int, episode: int) -> int:
    """The reset seed of evaluation episode ``episode`` at frame ``frame`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, frame, episode]).generate_state(1)[0])


def play_episodes(env, act: Callable[[np.ndarray], Any], seed: int, frame: int, episodes: int) -> list[float]:
    """The true return of each of ``episodes`` evaluation episodes of ``act`` (observation -> action)."""
    returns = []
    for ep in range(episodes):
        obs, _ = env.reset(seed=episode_seed(seed, frame, ep))
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += reward
            done = terminated or truncated
        returns.append(total)
    return returns
