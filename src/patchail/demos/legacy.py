"""Import the legacy pickle layouts of ROT / the official PatchAIL code into a pixels demo file.

The DMC layout is one pickle holding ``[observations, states, actions, rewards]``, each a list
with one array per episode: observations ``(T, 3k, H, W)`` uint8 frame stacks (oldest frame
first), low-dimensional states ``(T, S)``, actions ``(T, A)`` and rewards ``(T,)``.

The Atari layout (RL Unplugged-derived data) is ``[observations, terminals, actions, rewards]``
with arrays ``(N, T, 4, 84, 84)`` uint8, ``(N, T)``, ``(N, T)`` action indices and ``(N, T)``.

Pickles can run code when loaded, so this importer uses an unpickler that only reconstructs
NumPy arrays and plain containers and refuses every other global.
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import numpy as np

from patchail.demos.format import FORMAT, FORMAT_VERSION, Demos, DemoFormatError

_ALLOWED = {
    ("numpy.core.multiarray", "_reconstruct"), ("numpy._core.multiarray", "_reconstruct"),
    ("numpy", "ndarray"), ("numpy", "dtype"),
    ("numpy.core.multiarray", "scalar"), ("numpy._core.multiarray", "scalar"),
    ("builtins", "list"), ("builtins", "tuple"), ("builtins", "dict"),
}


class _ArrayOnlyUnpickler(pickle.Unpickler):
    def find_class(self, module: str, name: str):
        if (module, name) in _ALLOWED:
            return super().find_class(module, name)
        raise pickle.UnpicklingError(f"refusing to load {module}.{name} (only NumPy arrays are allowed)")


def import_legacy_pickle(path: str | Path, task: str, action_repeat: int = 2) -> Demos:
    """Read a legacy ``[observations, states, actions, rewards]`` pickle into a pixels demo.

    Each episode's observations must have the first frame repeated in its first stack (as at a
    reset); the newest frame of every stack is kept. Actions and rewards may have one entry per
    transition, or one per observation. In the second case the layout is read as "what led to
    this observation" (dm_env time steps, with a zero action and reward at the reset) when the
    first action is all zeros and the first reward is 0, and those first entries are dropped;
    otherwise the last entries (after the final observation) are dropped.
    """
    path = Path(path)
    data = _load(path)
    if not isinstance(data, (list, tuple)) or len(data) != 4:
        raise DemoFormatError(f"{path}: expected [observations, states, actions, rewards], "
                              f"got a {type(data).__name__} of length {len(data) if hasattr(data, '__len__') else '?'}")
    observations, _states, actions, rewards = data
    if not (len(observations) == len(actions) == len(rewards)) or len(observations) == 0:
        raise DemoFormatError(f"{path}: observations, actions and rewards have different episode counts "
                              f"({len(observations)}, {len(actions)}, {len(rewards)})")
    frames, steps, acts, rews = [], [], [], []
    stack = None
    for ep, (obs, act, rew) in enumerate(zip(observations, actions, rewards)):
        obs, act, rew = np.asarray(obs), np.asarray(act, np.float32), np.asarray(rew, np.float64).reshape(-1)
        if obs.ndim != 4 or obs.dtype != np.uint8 or obs.shape[1] % 3:
            raise DemoFormatError(f"{path}: episode {ep}: observations must be (T, 3k, H, W) uint8, got "
                                  f"{obs.shape} {obs.dtype}")
        k = obs.shape[1] // 3
        stack = k if stack is None else stack
        n = len(obs) - 1
        if len(act) == len(obs) and len(rew) == len(obs):
            arrival = not np.any(act[0]) and rew[0] == 0.0
            act, rew = (act[1:], rew[1:]) if arrival else (act[:-1], rew[:-1])
        if len(act) != n or len(rew) != n:
            raise DemoFormatError(f"{path}: episode {ep}: {len(obs)} observations but {len(act)} actions and "
                                  f"{len(rew)} rewards")
        frames.append(obs[:, -3:])
        steps.append(n)
        acts.append(np.clip(act.reshape(n, -1), -1.0, 1.0))
        rews.append(rew)
    size = int(frames[0].shape[-1])
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "kind": "pixels", "task": task,
        "camera": None, "expert": {"kind": "legacy-pickle", "source": path.name},
        "seed": None, "image_size": size, "action_repeat": int(action_repeat), "frame_stack": int(stack),
        "returns": [float(r.sum()) for r in rews],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    return Demos(meta=meta, episode_steps=np.asarray(steps, np.int64), frames=np.concatenate(frames),
                 actions=np.concatenate(acts), rewards=np.concatenate(rews), path=str(path))


def _load(path: Path):
    try:
        with open(path, "rb") as fh:
            return _ArrayOnlyUnpickler(fh).load()
    except FileNotFoundError:
        raise DemoFormatError(f"{path}: no such file") from None
    except (pickle.UnpicklingError, EOFError, AttributeError, ValueError, TypeError, ImportError) as exc:
        raise DemoFormatError(f"{path}: not a legacy demo pickle ({exc})") from None


def import_atari_pickle(path: str | Path, task: str) -> Demos:
    """Read an RL Unplugged-derived ``[observations, terminals, actions, rewards]`` pickle of an
    Atari game into a pixels demo of grayscale frames ``(sum(T_i + 1), 1, 84, 84)``.

    Episode ``i`` keeps its observations up to its first terminal (all ``T`` without one); the
    action and reward of the step that leaves the last kept observation are dropped, as no
    observation follows them. Actions must be indices into the game's minimal action set.
    """
    from patchail.envs.atari import atari_num_actions

    path = Path(path)
    data = _load(path)
    if not isinstance(data, (list, tuple)) or len(data) != 4:
        raise DemoFormatError(f"{path}: expected [observations, terminals, actions, rewards] for an Atari game")
    obs, terminals, actions, rewards = (np.asarray(x) for x in data)
    if obs.ndim != 5 or obs.dtype != np.uint8 or obs.shape[2:] != (4, 84, 84):
        raise DemoFormatError(f"{path}: observations must be (N, T, 4, 84, 84) uint8, got {obs.shape} {obs.dtype}")
    n, t = obs.shape[:2]
    for name, arr in (("terminals", terminals), ("actions", actions), ("rewards", rewards)):
        if arr.shape != (n, t):
            raise DemoFormatError(f"{path}: {name} must be ({n}, {t}) like the observations, got {arr.shape}")
    num_actions = atari_num_actions(task)
    frames, steps, acts, rews = [], [], [], []
    for ep in range(n):
        ends = np.flatnonzero(terminals[ep])
        kept = int(ends[0]) + 1 if len(ends) else t  # observations of this episode
        if kept < 2:
            raise DemoFormatError(f"{path}: episode {ep} ends after {kept} observation(s); it needs 2 or more")
        frames.append(obs[ep, :kept, -1:])
        steps.append(kept - 1)
        acts.append(actions[ep, :kept - 1].reshape(-1, 1))
        rews.append(rewards[ep, :kept - 1].astype(np.float64))
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "kind": "pixels", "task": task, "camera": None,
        "expert": {"kind": "rl-unplugged-pickle", "source": path.name}, "seed": None, "image_size": 84,
        "action_repeat": 4, "frame_stack": 4, "num_actions": num_actions,
        "returns": [float(r.sum()) for r in rews], "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    actions_out = np.concatenate(acts)
    if not np.issubdtype(actions_out.dtype, np.integer):
        raise DemoFormatError(f"{path}: actions must be integer action indices, got {actions_out.dtype}")
    return Demos(meta=meta, episode_steps=np.asarray(steps, np.int64), frames=np.concatenate(frames),
                 actions=actions_out.astype(np.float32), rewards=np.concatenate(rews), path=str(path))
