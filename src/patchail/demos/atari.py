"""Atari demonstrations (``kind == "atari"``): a seed and the actions of each episode, re-rendered at load.

The emulator is deterministic once stickiness is drawn from the environment's seeded generator
(:mod:`patchail.envs.atari`), so an episode is its seed and its action indices, about 2-3 KB. At
load the episodes are played again and every observation's newest frame is compared, by hash,
with the frame seen while recording; a mismatch (another ale-py, another ROM) warns with the count
of differing frames. The arrays, episodes concatenated in order:

==================  ======================  ==============================================
array               shape                   meaning
==================  ======================  ==============================================
``episode_steps``   ``(N,)`` int64          agent steps ``T_i`` of episode ``i``
``episode_seeds``   ``(N,)`` int64          the environment seed of each episode
``actions``         ``(sum(T_i),)`` int64   action index of each agent step
``rewards``         ``(sum(T_i),)``         game score of each agent step
``frame_hashes``    ``(sum(T_i+1),)`` uint64 hash of the newest frame of every observation
==================  ======================  ==============================================

``meta`` adds ``game`` (the ROM), ``num_actions``, ``env`` (the :class:`AtariEnv` settings:
``frame_skip``, ``frame_stack``, ``image_size``, ``sticky``, ``max_episode_steps``) and the
ale-py version in ``versions``.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
import warnings
from pathlib import Path

import numpy as np

from patchail.demos.format import ATARI_ENV_KEYS as ENV_KEYS
from patchail.demos.format import FORMAT, FORMAT_VERSION, Demos, DemoFormatError

#: The AtariEnv settings a demo records (and replays with).


class AtariReplayMismatchWarning(UserWarning):
    """Replaying an Atari demo here gave frames other than the recording's."""


def frame_hash(frame: np.ndarray) -> int:
    """A 64-bit hash of one ``(S, S)`` uint8 frame."""
    return int.from_bytes(hashlib.blake2b(np.ascontiguousarray(frame).tobytes(), digest_size=8).digest(), "little")


def env_settings(env) -> dict:
    return {key: getattr(env, key) for key in ENV_KEYS}


def ale_version() -> str:
    from importlib.metadata import version

    return version("ale-py")


def record_atari_demos(task: str, expert, episodes: int = 20, seed: int = 0, progress=None,
                       max_episode_steps: int = 20_000, out: str | Path | None = None) -> Demos:
    """Play ``expert.act(env) -> action index`` for ``episodes`` episodes of an Atari ``task``.

    Episode ``i`` runs in a fresh environment seeded ``seed + i``, cut after ``max_episode_steps``
    agent steps. ``progress(episode, return, seconds)`` is called after each episode.

    With ``out``, the episodes recorded so far are written there (atomically) after each
    episode, and a recording interrupted earlier continues from the episodes that file holds,
    if it was made by the same expert with the same seed and settings: the result is the file
    an uninterrupted recording writes, since every episode depends on its seed alone.
    """
    import patchail
    from patchail.demos.format import load_demos, save_demos
    from patchail.envs.atari import AtariEnv

    steps, seeds, actions, rewards, hashes, returns = [], [], [], [], [], []
    first = 0
    if out is not None and Path(out).is_file():
        done = load_demos(out, task=task)
        described = json.loads(json.dumps(expert.describe()))  # as the file stores it (tuples are lists)
        same = (done.kind == "atari" and done.meta.get("expert") == described
                and done.meta.get("seed") == seed and done.meta["env"].get("max_episode_steps") == max_episode_steps)
        if not same:
            raise DemoFormatError(f"{out}: already holds other demos (another expert, seed or settings); "
                                  "choose another --out or remove it")
        first = min(done.num_episodes, episodes)
        kept = done.select(first)
        steps, seeds = kept.episode_steps.tolist(), kept.episode_seeds.tolist()
        actions, rewards = kept.actions.tolist(), kept.rewards.tolist()
        hashes, returns = [int(h) for h in kept.frame_hashes], list(kept.meta["returns"])
    env = AtariEnv(task, seed=seed, max_episode_steps=max_episode_steps)

    def demos() -> Demos:
        meta = {
            "format": FORMAT, "format_version": FORMAT_VERSION, "kind": "atari", "task": task, "camera": None,
            "game": env.rom, "num_actions": len(env.actions), "env": env_settings(env),
            "expert": expert.describe(), "seed": seed, "returns": returns,
            "versions": {"patchail": patchail.__version__, "ale-py": ale_version(), "numpy": np.__version__,
                         "python": platform.python_version()},
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        }
        return Demos(meta=meta, episode_steps=np.asarray(steps, np.int64),
                     episode_seeds=np.asarray(seeds, np.int64), actions=np.asarray(actions, np.int64),
                     rewards=np.asarray(rewards, np.float64), frame_hashes=np.asarray(hashes, np.uint64))

    for ep in range(first, episodes):
        t0 = time.perf_counter()
        env = AtariEnv(task, seed=seed + ep, max_episode_steps=max_episode_steps)
        obs, _ = env.reset(seed=seed + ep)
        expert.reset(env)
        hashes.append(frame_hash(obs[-1]))
        n, total = 0, 0.0
        while True:
            action = int(expert.act(env))
            obs, reward, terminated, truncated, _ = env.step(action)
            actions.append(action)
            rewards.append(reward)
            hashes.append(frame_hash(obs[-1]))
            n, total = n + 1, total + reward
            if terminated or truncated:
                break
        steps.append(n)
        seeds.append(seed + ep)
        returns.append(total)
        if out is not None:
            save_demos(demos(), out)
        if progress is not None:
            progress(ep, total, time.perf_counter() - t0)
    return demos()


def replay_atari_frames(demos: Demos, warn: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Play every episode again: the newest frame of each observation ``(F, 1, S, S)`` uint8 and
    the steps per episode ``(N,)``. Warns :class:`AtariReplayMismatchWarning` with the number of
    frames whose hash differs from the recording's."""
    from patchail.envs.atari import AtariEnv

    frames, differ = [], 0
    obs_slices = demos.episode_slices(1)
    for ep, (sl, n) in enumerate(zip(demos.episode_slices(), demos.episode_steps)):
        seed = int(demos.episode_seeds[ep])
        env = AtariEnv(demos.task, seed=seed, **demos.meta["env"])
        obs, _ = env.reset(seed=seed)
        episode = [obs[-1]]
        for action in demos.actions[sl]:
            obs, *_ = env.step(int(action))
            episode.append(obs[-1])
        env.close()
        expected = demos.frame_hashes[obs_slices[ep]]
        differ += sum(frame_hash(f) != int(h) for f, h in zip(episode, expected))
        frames += episode
    if differ and warn:
        here, there = ale_version(), demos.meta.get("versions", {}).get("ale-py")
        warnings.warn(f"{demos.path}: {differ} of {len(frames)} replayed frames differ from the recording "
                      f"(ale-py {here} here, {there} when recorded)", AtariReplayMismatchWarning, stacklevel=2)
    return np.stack(frames)[:, None], demos.episode_steps.copy()


def cached_atari_frames(demos: Demos, cache_dir: Path | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`replay_atari_frames`, cached on disk by file content (replaying 20 episodes takes a
    minute or two; the check runs once per file and machine)."""
    from patchail.demos.cache import default_cache_dir, file_digest, frames_cache

    if not os.path.isfile(demos.path):
        return replay_atari_frames(demos)
    cache_dir = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache_dir / "demo-frames" / f"{file_digest(demos.path)}-{demos.num_episodes}ep-atari.npz"
    return frames_cache(path, lambda: replay_atari_frames(demos))


def check_atari_settings(demos: Demos, image_size: int, action_repeat: int, frame_stack: int) -> None:
    """One line if the learner's observations are not those the demos were recorded with."""
    env = demos.meta["env"]
    if (env["image_size"], env["frame_skip"], env["frame_stack"]) != (image_size, action_repeat, frame_stack):
        raise DemoFormatError(
            f"{demos.path}: Atari demos were recorded at {env['image_size']}px, frame skip {env['frame_skip']}, "
            f"frame stack {env['frame_stack']}; the learner asks for {image_size}px, action repeat "
            f"{action_repeat}, frame stack {frame_stack}")
