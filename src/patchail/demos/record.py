"""Record expert trajectories as states demos (see :mod:`patchail.demos.format`)."""

from __future__ import annotations

import platform
import time
from typing import Protocol

import numpy as np

from patchail.demos.format import FORMAT, FORMAT_VERSION, Demos


class Expert(Protocol):
    """An expert acts once per physics control step, from the simulator, in ``[-1, 1]^A``."""

    kind: str

    def reset(self, physics) -> None: ...

    def act(self, physics, observation) -> np.ndarray: ...

    def describe(self) -> dict: ...


def software_versions() -> dict[str, str]:
    from importlib.metadata import version

    import mujoco

    import patchail

    return {"patchail": patchail.__version__, "mujoco": mujoco.__version__,
            "dm_control": version("dm-control"), "numpy": np.__version__,
            "python": platform.python_version()}


def record_demos(
    task: str,
    expert_factory,
    episodes: int = 10,
    seed: int = 0,
    reference_image_size: int = 84,
    reference_fast_render: bool = False,
    reference_frames: int = 2,
    progress=None,
) -> Demos:
    """Run ``expert_factory(physics)`` for ``episodes`` episodes of ``task`` and return the demos.

    Each episode stores the state before every physics step and after the last, the action and
    the true reward of every step. ``reference_frames`` frames per episode (first and evenly
    spaced states) are rendered at the reference settings for the renderer check.
    ``progress(episode, return)`` is called after each episode.
    """
    from patchail.envs import make_env

    env = make_env(task, seed=seed, action_repeat=1, image_size=reference_image_size,
                   fast_render=reference_fast_render)
    expert = expert_factory(env.physics)
    states, actions, rewards, steps, returns = [], [], [], [], []
    ref_frames, ref_index = [], []
    dm_env = env.dm_env
    for ep in range(episodes):
        t0 = time.perf_counter()
        ts = dm_env.reset()
        expert.reset(env.physics)
        ep_states = [env.get_physics_state()]
        ep_actions, ep_rewards = [], []
        while not ts.last():
            # round to the stored float32 first, so replaying the stored actions is exact
            action = np.clip(np.asarray(expert.act(env.physics, ts.observation), np.float64), -1.0, 1.0)
            action = action.astype(np.float32)
            ts = dm_env.step(env.to_task_action(action))
            ep_actions.append(action)
            ep_rewards.append(ts.reward or 0.0)
            ep_states.append(env.get_physics_state())
        n = len(ep_actions)
        for t in np.linspace(0, n, reference_frames).astype(int) if reference_frames else []:
            ref_frames.append(env.render_state(ep_states[t]))
            ref_index.append((ep, t))
        env.set_physics_state(ep_states[-1])
        states += ep_states
        actions += ep_actions
        rewards += ep_rewards
        steps.append(n)
        returns.append(float(np.sum(ep_rewards)))
        if progress is not None:
            progress(ep, returns[-1], time.perf_counter() - t0)
    meta = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "kind": "states",
        "task": task,
        "camera": env.camera,
        "expert": expert.describe(),
        "seed": seed,
        "returns": returns,
        "control_timestep": float(dm_env.control_timestep()),
        "reference_render": {"image_size": reference_image_size, "fast_render": reference_fast_render},
        "versions": software_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    env.close()
    return Demos(
        meta=meta,
        episode_steps=np.asarray(steps, dtype=np.int64),
        states=np.stack(states),
        actions=np.stack(actions),
        rewards=np.asarray(rewards, dtype=np.float64),
        ref_frames=np.stack(ref_frames) if ref_frames else None,
        ref_index=np.asarray(ref_index, dtype=np.int64) if ref_index else None,
    )
