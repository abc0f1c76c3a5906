"""``patchail reference``: fixed policies scored by a run's own evaluation protocol.

A learning curve means something only beside what no learning gets. On Freeway a policy that
always presses UP crosses the road about 21-23 times a game without looking at the screen, so a
greedy evaluation at that level does not show that anything was learned. This module plays such
reference policies through :func:`patchail.training.evaluation.play_episodes`, on the evaluation
environment and seeds a run of the same preset and seed would use: ``evaluations`` evaluations of
the preset's ``eval_episodes`` episodes each, at frames 0, ``eval_every_frames``, ... .

Policies: ``random`` (uniform over the actions, from the seed), ``always-<ACTION>`` for an Atari
game (``always-up``: the ALE action ``UP`` every step), ``zero`` for continuous control, and
``run:DIR``: the greedy policy of a trained run's last checkpoint. Scored beside a fixed policy on
the same episode seeds and with more games than a run's own evaluations, it says whether the run
learned more than the fixed policy gets (on Freeway: more than pressing UP).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from patchail.config import Config
from patchail.errors import PatchailError
from patchail.stats import mean_std


class ReferenceError(PatchailError, ValueError):
    """A policy name that does not fit the task; one line naming the choices."""


@dataclass(frozen=True)
class ReferenceResult:
    """The scores of one reference policy: ``evaluations[i]`` holds the returns of evaluation i."""

    task: str
    policy: str
    seed: int
    frames: list[int]  # the frame each evaluation stands in for
    evaluations: list[list[float]]

    @property
    def episodes(self) -> list[float]:
        return [r for ev in self.evaluations for r in ev]

    @property
    def evaluation_means(self) -> list[float]:
        """What each evaluation's ``eval.csv`` row would read."""
        return [float(np.mean(ev)) for ev in self.evaluations]

    def summary(self) -> dict[str, Any]:
        ep_mean, ep_std = mean_std(self.episodes)
        ev_mean, ev_std = mean_std(self.evaluation_means)
        return {"task": self.task, "policy": self.policy, "seed": self.seed, "episodes": len(self.episodes),
                "per_evaluation": len(self.evaluations[0]) if self.evaluations else 0,
                "return_mean": ep_mean, "return_std": ep_std,  # over every episode (sample std)
                "return_min": float(min(self.episodes)), "return_max": float(max(self.episodes)),
                "evaluation_mean": ev_mean, "evaluation_std": ev_std,  # of the evaluation means (sample std)
                "evaluation_min": float(min(self.evaluation_means)),
                "evaluation_max": float(max(self.evaluation_means)),
                "frames": self.frames, "evaluations": self.evaluations}


#: prefix of a policy name that is a trained run's directory
RUN_POLICY = "run:"


def run_policy(run_dir: str, cfg: Config) -> Callable[[np.ndarray], Any]:
    """The greedy policy of the run in ``run_dir`` (its last checkpoint), refused unless the run
    saw what the evaluation environment of ``cfg`` shows (task, frame stack, image size, ...)."""
    import torch

    from patchail.hardware import resolve_threads
    from patchail.training.evaluation import RunLoadError, env_kwargs, load_run_agent

    # as a run's trainer does: two scorings side by side, each at every core, oversubscribe the
    # 2 cores, and a network of batch 1 then played 27 times slower (5.5 min against 12 s for
    # 3 Freeway games)
    torch.set_num_threads(resolve_threads(cfg.num_threads))
    try:
        run_cfg, agent, _ = load_run_agent(run_dir)
    except RunLoadError as exc:
        raise ReferenceError(str(exc)) from None
    if run_cfg.task != cfg.task:
        raise ReferenceError(f"{run_dir}: a run of {run_cfg.task}, not of --task {cfg.task}")
    ours, theirs = env_kwargs(cfg), env_kwargs(run_cfg)
    for key, value in ours.items():
        if theirs[key] != value:
            raise ReferenceError(f"{run_dir}: the run's {key}={theirs[key]!r} differs from this protocol's "
                                 f"{value!r}; pass the run's --preset or --set {key}={theirs[key]}")
    return lambda obs: agent.act(obs, 0, eval_mode=True)  # greedy: the step does not matter


def reference_policy(name: str, env, seed: int) -> Callable[[np.ndarray], Any]:
    """The fixed policy ``name`` for ``env`` (observation -> action)."""
    from gymnasium import spaces

    space = env.action_space
    discrete = isinstance(space, spaces.Discrete)
    if name == "random":
        rng = np.random.default_rng(seed)
        if discrete:
            return lambda obs: int(rng.integers(space.n))
        return lambda obs: rng.uniform(-1.0, 1.0, size=space.shape).astype(np.float32)
    if name == "zero" and not discrete:
        return lambda obs: np.zeros(space.shape, dtype=np.float32)
    if name.startswith("always-") and discrete and hasattr(env, "actions"):
        names = [a.name.lower() for a in env.actions]  # the game's minimal action set, in index order
        wanted = name.removeprefix("always-").replace("-", "")
        if wanted in names:
            index = names.index(wanted)
            return lambda obs: index
        raise ReferenceError(f"{env.task} has no action {wanted.upper()!r}; its actions: "
                             + ", ".join(n.upper() for n in names))
    choices = ["random", *(["always-<ACTION>"] if discrete else ["zero"]), f"{RUN_POLICY}DIR"]
    raise ReferenceError(f"unknown reference policy {name!r} for this task; choices: {', '.join(choices)}")


def evaluate_reference(cfg: Config, policy: str, evaluations: int = 1,
                       progress: Callable[[str], None] | None = None) -> ReferenceResult:
    """Score ``policy`` (a fixed policy's name, or ``run:DIR``) as a run of ``cfg`` would be scored
    over its first ``evaluations`` evaluations. ``progress``, if given, receives one line after
    each evaluation: a 30-game reference of a network takes minutes on 2 cores."""
    from patchail.training.evaluation import make_eval_env, play_episodes

    if evaluations < 1:
        raise ReferenceError(f"--evaluations must be at least 1, got {evaluations}")
    env = make_eval_env(cfg)
    try:
        if policy.startswith(RUN_POLICY):
            act = run_policy(policy.removeprefix(RUN_POLICY), cfg)
        else:
            act = reference_policy(policy, env, cfg.seed)
        frames = [i * cfg.eval_every_frames for i in range(evaluations)]
        scores = []
        for i, frame in enumerate(frames):
            scores.append(play_episodes(env, act, cfg.seed, frame, cfg.eval_episodes))
            if progress is not None:
                progress(f"reference {policy}: evaluation {i + 1}/{evaluations} (frame {frame}): "
                         f"mean {np.mean(scores[-1]):.1f} over {len(scores[-1])} episode(s)")
    finally:
        env.close()
    return ReferenceResult(cfg.task, policy, cfg.seed, frames, scores)
