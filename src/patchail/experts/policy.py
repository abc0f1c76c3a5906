"""Experts that are trained policies: a state-based DDPG run made by ``patchail expert``."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from patchail.config import config_from_dict
from patchail.envs.dmc import flatten_observation


class StatePolicyExpert:
    """Acts from the low-dimensional observation with the deterministic policy of a state run.

    The run was trained with ``action_repeat`` physics steps per action, so each action is held
    for that many physics steps, exactly as in training.
    """

    kind = "state-ddpg"

    def __init__(self, physics, run_dir: str | Path) -> None:
        from patchail.agents import DrQV2Agent
        from patchail.training.checkpoint import CHECKPOINT_NAME, load_checkpoint

        self.run_dir = Path(run_dir)
        cfg = config_from_dict(json.loads((self.run_dir / "config.json").read_text()))
        if cfg.obs_type != "states":
            raise ValueError(f"{self.run_dir}: not a state-based run (obs_type {cfg.obs_type!r})")
        state = load_checkpoint(self.run_dir / CHECKPOINT_NAME)
        self.agent = DrQV2Agent((state_dim(cfg.task),), physics.model.nu, cfg.replace(device="cpu"))
        self.agent.load_state_dict(state["agent"])
        self.agent.train(False)
        self.repeat = cfg.action_repeat
        self.frames = int(state["counters"]["frame"])
        self.eval_return = float(state["counters"]["last_eval_return"])
        self._t = 0
        self._action = None

    def reset(self, physics) -> None:
        self._t = 0

    def act(self, physics, observation) -> np.ndarray:
        if self._t % self.repeat == 0:
            self._action = self.agent.act(flatten_observation(observation), step=0, eval_mode=True)
        self._t += 1
        return self._action

    def describe(self) -> dict:
        return {"kind": self.kind, "run": str(self.run_dir), "trained_frames": self.frames,
                "last_eval_return": self.eval_return, "action_repeat": self.repeat}


def state_dim(task: str) -> int:
    """Length of the task's flattened low-dimensional observation (what a state expert sees)."""
    return sum(int(np.prod(v.shape)) for v in _observation_spec(task).values())


def _observation_spec(task: str):
    from dm_control import suite

    from patchail.envs import split_task

    domain, name = split_task(task)
    return suite.load(domain, name).observation_spec()
