"""Experts that are trained policies: a state-based DDPG run made by ``patchail expert``, or a
pixel DrQ-v2 run of ``patchail rl`` (the paper's kind of expert)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from patchail.agents.registry import config_from_dict
from patchail.envs.dmc import flatten_observation


class RunPolicyExpert:
    """The deterministic policy of a trained run (its latest checkpoint) as an expert.

    The run was trained with ``action_repeat`` physics steps per action, so each action is held
    for that many physics steps, exactly as in training. Subclasses say which observations the
    run learned from (``obs_type``) and how to build one (:meth:`observation`).
    """

    kind: str
    obs_type: str

    def __init__(self, physics, run_dir: str | Path) -> None:
        from patchail.agents import DrQV2Agent
        from patchail.rundir import RunDir

        self.run_dir = Path(run_dir)
        rundir = RunDir(self.run_dir)
        self.cfg = cfg = config_from_dict(json.loads(rundir.config.read_text()))
        if cfg.obs_type != self.obs_type:
            raise ValueError(f"{self.run_dir}: not a {self.obs_type} run (obs_type {cfg.obs_type!r})")
        state = rundir.load_checkpoint()
        self.agent = DrQV2Agent(self.obs_shape(cfg), physics.model.nu, cfg.replace(device="cpu"))
        self.agent.load_state_dict(state["agent"])
        self.agent.train(False)
        self.repeat = cfg.action_repeat
        self.frames = int(state["counters"]["frame"])
        self.eval_return = float(state["counters"]["last_eval_return"])
        self._t = 0
        self._action = None

    def obs_shape(self, cfg) -> tuple[int, ...]:
        raise NotImplementedError

    def observation(self, physics, observation) -> np.ndarray:
        """What the policy sees at the current physics state (``observation``: dm_control's dict)."""
        raise NotImplementedError

    def reset(self, physics) -> None:
        self._t = 0

    def act(self, physics, observation) -> np.ndarray:
        if self._t % self.repeat == 0:
            self._action = self.agent.act(self.observation(physics, observation), step=0, eval_mode=True)
        self._t += 1
        return self._action

    def describe(self) -> dict:
        return {"kind": self.kind, "run": str(self.run_dir), "trained_frames": self.frames,
                "last_eval_return": self.eval_return, "action_repeat": self.repeat}


class StatePolicyExpert(RunPolicyExpert):
    """A state-based DDPG run of ``patchail expert``: acts from the low-dimensional observation."""

    kind = "state-ddpg"
    obs_type = "states"

    def obs_shape(self, cfg) -> tuple[int, ...]:
        return (state_dim(cfg.task),)

    def observation(self, physics, observation) -> np.ndarray:
        return flatten_observation(observation)


class PixelPolicyExpert(RunPolicyExpert):
    """A pixel DrQ-v2 run of ``patchail rl``: acts from a stack of rendered frames.

    It renders the physics state at the run's image size, camera and render settings and stacks
    the newest ``frame_stack`` frames (the first repeated at the start of an episode, as the
    environment does).
    """

    kind = "drqv2-pixels"
    obs_type = "pixels"

    def __init__(self, physics, run_dir: str | Path) -> None:
        from collections import deque

        from patchail.envs import make_env

        super().__init__(physics, run_dir)
        # a second environment of the run's settings renders what the policy saw in training
        self.view = make_env(self.cfg.task, action_repeat=1, frame_stack=1, image_size=self.cfg.image_size,
                             fast_render=self.cfg.fast_render)
        self.stack: deque = deque(maxlen=self.cfg.frame_stack)

    def obs_shape(self, cfg) -> tuple[int, ...]:
        return (3 * cfg.frame_stack, cfg.image_size, cfg.image_size)

    def reset(self, physics) -> None:
        super().reset(physics)
        self.stack.clear()

    def observation(self, physics, observation) -> np.ndarray:
        """The stacked observation ``(3k, H, W)`` uint8 of the current physics state."""
        frame = self.view.render_state(np.asarray(physics.get_state()))
        if not self.stack:
            self.stack.extend([frame] * self.stack.maxlen)
        else:
            self.stack.append(frame)
        return np.concatenate(list(self.stack), axis=0)


def state_dim(task: str) -> int:
    """Length of the task's flattened low-dimensional observation (what a state expert sees)."""
    return sum(int(np.prod(v.shape)) for v in _observation_spec(task).values())


def _observation_spec(task: str):
    from dm_control import suite

    from patchail.envs import split_task

    domain, name = split_task(task)
    return suite.load(domain, name).observation_spec()
