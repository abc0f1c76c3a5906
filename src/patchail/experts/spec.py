"""``expert.json``: the description of an expert that ``patchail expert`` writes and
``patchail demos record --expert DIR`` reads.

Format (JSON object)::

    {"task": "cartpole_swingup", "kind": "scripted-cartpole", "params": {...}}   # a scripted controller
    {"task": "walker_walk", "kind": "state-ddpg", "run": "."}                    # a state-based run
    {"task": "walker_walk", "kind": "drqv2-pixels", "run": "."}                  # a pixel DrQ-v2 run
    {"task": "freeway", "kind": "atari-planner", "params": {...}}               # an Atari lookahead planner

``run`` is the trained expert's run directory, relative to the directory of ``expert.json``; the
expert is that run's latest checkpoint, so it can be recorded from while it still trains. A run
directory of ``patchail rl`` needs no ``expert.json``: its ``config.json`` says which kind it is.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Callable

from patchail.errors import PatchailError
from patchail.io import atomic_write_json
from patchail.rundir import CHECKPOINT_NAME, RunDir

EXPERT_FILE = "expert.json"
#: The kinds of expert an ``expert.json`` may describe.
EXPERT_KINDS = ("scripted-cartpole", "state-ddpg", "drqv2-pixels", "atari-planner")


class ExpertError(PatchailError, ValueError):
    """An expert directory that cannot be used; one line naming the file and the problem."""


def write_expert_spec(expert_dir: str | Path, spec: dict[str, Any]) -> Path:
    """Write ``expert_dir/expert.json`` atomically (``spec`` needs ``task`` and ``kind``)."""
    if spec.get("kind") not in EXPERT_KINDS or not isinstance(spec.get("task"), str):
        raise ExpertError(f"an expert needs a task and a kind in {EXPERT_KINDS}, got {spec!r}")
    return atomic_write_json(Path(expert_dir) / EXPERT_FILE, spec)


def read_expert_spec(expert_dir: str | Path, task: str) -> dict[str, Any]:
    """The validated ``expert.json`` of ``expert_dir``, which must be an expert for ``task``."""
    path = Path(expert_dir) / EXPERT_FILE
    if not path.is_file() and RunDir(expert_dir).config.is_file():
        return _spec_of_run(Path(expert_dir), task)
    if not path.is_file():
        raise ExpertError(f"{expert_dir}: no expert here (expected {EXPERT_FILE}, or the run directory of "
                          "`patchail rl`); make one with `patchail expert` or `patchail rl`")
    try:
        spec = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExpertError(f"{path}: not a valid expert description ({exc})") from None
    if not isinstance(spec, dict) or spec.get("task") != task:
        raise ExpertError(f"{path}: expert is for task {spec.get('task') if isinstance(spec, dict) else None!r}, "
                          f"not {task!r}")
    if spec.get("kind") not in EXPERT_KINDS:
        raise ExpertError(f"{path}: unknown expert kind {spec.get('kind')!r}")
    return spec


def _spec_of_run(run: Path, task: str) -> dict[str, Any]:
    """The spec of a ``patchail rl`` run directory used as an expert."""
    try:
        cfg = json.loads(RunDir(run).config.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ExpertError(f"{RunDir(run).config}: unreadable config ({exc})") from None
    if cfg.get("task") != task:
        raise ExpertError(f"{run}: the run is of task {cfg.get('task')!r}, not {task!r}")
    from patchail.agents.registry import is_imitation

    if is_imitation(cfg.get("method", "")):
        raise ExpertError(f"{run}: a {cfg.get('method')} run learned by imitation; an expert is a `patchail rl` run")
    kind = "drqv2-pixels" if cfg.get("obs_type", "pixels") == "pixels" else "state-ddpg"
    return {"task": task, "kind": kind, "run": "."}


def expert_factory(expert_dir: str | Path, task: str) -> Callable:
    """The expert of ``expert_dir`` as ``factory(physics) -> Expert`` (see :mod:`patchail.demos.record`);
    for an Atari planner, ``factory() -> LookaheadPlanner`` (see :mod:`patchail.experts.atari`)."""
    spec = read_expert_spec(expert_dir, task)
    if spec["kind"] == "atari-planner":
        from patchail.experts.atari import planner_from_spec

        try:
            planner = planner_from_spec(spec["params"])
        except (TypeError, ValueError) as exc:
            raise ExpertError(f"{Path(expert_dir) / EXPERT_FILE}: invalid planner params ({exc})") from None
        return lambda: planner
    if spec["kind"] == "scripted-cartpole":
        from patchail.experts.cartpole import CartpoleSwingUpExpert, SwingUpParams

        params = SwingUpParams(**{k: tuple(v) if isinstance(v, list) else v for k, v in spec["params"].items()})
        return lambda physics: CartpoleSwingUpExpert(physics, params)
    from patchail.experts.policy import PixelPolicyExpert, StatePolicyExpert

    run = (Path(expert_dir) / spec.get("run", ".")).resolve()
    if not RunDir(run).has_checkpoint():
        raise ExpertError(f"{run}: the expert's run has no {CHECKPOINT_NAME} yet (its training saves one every "
                          "checkpoint_every_frames); train it longer")
    cls = PixelPolicyExpert if spec["kind"] == "drqv2-pixels" else StatePolicyExpert
    return lambda physics: cls(physics, run)
