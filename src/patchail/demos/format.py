"""The demonstration file format (``.npz``, version 1), its validation, atomic writing and loading.

A demo file is a NumPy ``.npz`` archive (zip) read with ``allow_pickle=False``: no code can run
on load. It always holds ``meta``, a 0-d string array with JSON metadata::

    {"format": "patchail-demos", "format_version": 1, "kind": "states" | "pixels",
     "task": "cartpole_swingup", "camera": 0, "expert": {"kind": "scripted", ...},
     "seed": 0, "returns": [...], "versions": {"patchail": ..., "mujoco": ..., ...}, ...}

``kind == "states"`` (the bundled demos): what reproduces each trajectory exactly, per
*physics* step, episodes concatenated in order:

==================  ==================  =====================================================
array               shape               meaning
==================  ==================  =====================================================
``episode_steps``   ``(N,)`` int64      physics steps ``T_i`` of episode ``i``
``states``          ``(sum(T_i+1), S)`` simulator state before each step and after the last
``actions``         ``(sum(T_i), A)``   action in ``[-1, 1]`` applied at each physics step
``rewards``         ``(sum(T_i),)``     true reward of each physics step
``ref_frames``      ``(M, 3, R, R)``    frames rendered while recording (renderer check)
``ref_index``       ``(M, 2)`` int64    ``(episode, state index)`` of each reference frame
==================  ==================  =====================================================

``meta["reference_render"]`` gives ``{"image_size": R, "fast_render": bool}`` of ``ref_frames``.

``kind == "pixels"`` (videos, imported legacy files): ``episode_steps`` counts *agent* steps,
``frames`` ``(sum(T_i+1), 3, H, W)`` uint8 holds the newest frame of each observation (stacks
are rebuilt by index), optional ``actions`` ``(sum(T_i), A)`` and ``rewards`` ``(sum(T_i),)``;
``meta`` adds ``image_size``, ``action_repeat`` and ``frame_stack`` of the source. Atari pixel
demos (imported from RL Unplugged-derived pickles) hold ``(sum(T_i+1), 1, 84, 84)`` grayscale
frames and action indices ``(sum(T_i), 1)``; ``meta["num_actions"]`` says how many there are.

``kind == "atari"``: the seed and action indices of each episode, replayed at load and checked
against stored frame hashes (arrays ``episode_seeds``, ``actions`` ``(sum(T_i),)`` int64,
``rewards``, ``frame_hashes``; see :mod:`patchail.demos.atari`).
"""

from __future__ import annotations

import io
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from patchail.errors import PatchailError
from patchail.io import atomic_write_bytes
from patchail.stats import mean_std

FORMAT = "patchail-demos"
FORMAT_VERSION = 1
KINDS = ("states", "pixels", "atari")


class DemoFormatError(PatchailError, ValueError):
    """A demo file is unreadable or inconsistent; the message names the file and the problem."""


@dataclass(frozen=True)
class Demos:
    """Validated demonstrations (see the module doc for shapes). Construct with :func:`load_demos`."""

    meta: dict[str, Any]
    episode_steps: np.ndarray
    states: np.ndarray | None = None
    actions: np.ndarray | None = None
    rewards: np.ndarray | None = None
    frames: np.ndarray | None = None
    ref_frames: np.ndarray | None = None
    ref_index: np.ndarray | None = None
    episode_seeds: np.ndarray | None = None
    frame_hashes: np.ndarray | None = None
    path: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        validate(self)

    # ------------------------------------------------------------------ views
    @property
    def kind(self) -> str:
        return self.meta["kind"]

    @property
    def task(self) -> str:
        return self.meta["task"]

    @property
    def num_episodes(self) -> int:
        return len(self.episode_steps)

    @property
    def has_actions(self) -> bool:
        return self.actions is not None

    def episode_slices(self, extra: int = 0) -> list[slice]:
        """Slices of each episode in the concatenated arrays (``extra=1`` for states/frames)."""
        out, start = [], 0
        for n in self.episode_steps:
            out.append(slice(start, start + int(n) + extra))
            start += int(n) + extra
        return out

    def episode_returns(self) -> np.ndarray:
        """True return of each episode ``(N,)`` (from the stored rewards)."""
        if self.rewards is None:
            return np.asarray(self.meta.get("returns", [np.nan] * self.num_episodes), dtype=np.float64)
        return np.array([self.rewards[s].sum() for s in self.episode_slices()])

    def select(self, episodes: int) -> "Demos":
        """The first ``episodes`` trajectories (the paper's fewer-demonstration ablation)."""
        if not 1 <= episodes <= self.num_episodes:
            raise DemoFormatError(f"{self.path}: asked for {episodes} episodes, the file has {self.num_episodes}")
        step_sl = self.episode_slices()[episodes - 1]
        obs_sl = self.episode_slices(1)[episodes - 1]
        keep_ref = None if self.ref_index is None else self.ref_index[:, 0] < episodes
        meta = dict(self.meta, returns=list(self.meta.get("returns", []))[:episodes])
        return Demos(
            meta=meta,
            episode_steps=self.episode_steps[:episodes],
            states=None if self.states is None else self.states[:obs_sl.stop],
            actions=None if self.actions is None else self.actions[:step_sl.stop],
            rewards=None if self.rewards is None else self.rewards[:step_sl.stop],
            frames=None if self.frames is None else self.frames[:obs_sl.stop],
            ref_frames=None if keep_ref is None else self.ref_frames[keep_ref],
            ref_index=None if keep_ref is None else self.ref_index[keep_ref],
            episode_seeds=None if self.episode_seeds is None else self.episode_seeds[:episodes],
            frame_hashes=None if self.frame_hashes is None else self.frame_hashes[:obs_sl.stop],
            path=self.path,
        )

    def summary(self) -> dict[str, Any]:
        """What ``patchail demos info --json`` prints (``return_std``: the sample std over the
        episodes; NaN, printed as JSON ``null``, for one episode)."""
        returns = self.episode_returns()
        mean, std = mean_std(returns)  # std: the sample std over the episodes (NaN for one episode)
        if self.kind == "atari":  # emulator frames, frame_skip per agent step
            per_episode = self.episode_steps * int(self.meta["env"]["frame_skip"])
        else:
            per_episode = self.episode_steps * (1 if self.kind == "states" else int(self.meta.get("action_repeat", 1)))
        return {
            "path": self.path,
            "task": self.task,
            "kind": self.kind,
            "episodes": self.num_episodes,
            "return_mean": mean,
            "return_std": std,
            "returns": [float(r) for r in returns],
            "frames_per_episode": [int(n) for n in per_episode],
            "has_actions": self.has_actions,
            "camera": self.meta.get("camera"),
            "expert": self.meta.get("expert", {}),
            "seed": self.meta.get("seed"),
            "format_version": self.meta["format_version"],
            "versions": self.meta.get("versions", {}),
        }


def _fail(demos: Demos, problem: str) -> None:
    raise DemoFormatError(f"{demos.path}: {problem}")


def validate(d: Demos) -> None:
    """Check every field; raise :class:`DemoFormatError` naming the first problem."""
    meta = d.meta
    if meta.get("format") != FORMAT:
        _fail(d, f"not a patchail demo file (format {meta.get('format')!r})")
    if meta.get("format_version") != FORMAT_VERSION:
        _fail(d, f"format version {meta.get('format_version')!r} is not supported (this patchail reads {FORMAT_VERSION})")
    if meta.get("kind") not in KINDS:
        _fail(d, f"kind {meta.get('kind')!r} is not one of {KINDS}")
    if not isinstance(meta.get("task"), str):
        _fail(d, "metadata has no task")
    steps = d.episode_steps
    if steps.ndim != 1 or len(steps) == 0 or steps.dtype.kind not in "iu" or (steps < 1).any():
        _fail(d, "episode_steps must be a non-empty 1-d array of positive integers")
    n_steps = int(steps.sum())
    n_obs = n_steps + len(steps)
    if d.kind == "states":
        if d.states is None or d.actions is None or d.rewards is None:
            _fail(d, "a states demo needs states, actions and rewards")
        if d.states.ndim != 2 or len(d.states) != n_obs:
            _fail(d, f"states has {len(d.states)} rows, episode_steps implies {n_obs}")
        if not np.all(np.isfinite(d.states)):
            _fail(d, "states contain non-finite values")
    elif d.kind == "atari":
        _validate_atari(d, n_steps, n_obs)
        return
    else:
        if d.frames is None:
            _fail(d, "a pixels demo needs frames")
        if d.frames.ndim != 4 or d.frames.dtype != np.uint8 or d.frames.shape[1] not in (1, 3):
            _fail(d, f"frames must be (N, 3, H, W) uint8 (or (N, 1, H, W) grayscale), got {d.frames.shape} "
                     f"{d.frames.dtype}")
        if len(d.frames) != n_obs:
            _fail(d, f"frames has {len(d.frames)} rows, episode_steps implies {n_obs}")
        for key in ("image_size", "action_repeat", "frame_stack"):
            if not isinstance(meta.get(key), int):
                _fail(d, f"a pixels demo needs integer metadata {key!r}")
    if d.actions is not None:
        if d.actions.ndim != 2 or len(d.actions) != n_steps:
            _fail(d, f"actions has {len(d.actions)} rows, episode_steps implies {n_steps}")
        if "num_actions" in meta:
            _check_indices(d, d.actions.reshape(-1), int(meta["num_actions"]))
        elif not np.all(np.isfinite(d.actions)) or np.abs(d.actions).max() > 1.0 + 1e-6:
            _fail(d, "actions must be finite and in [-1, 1]")
    if d.rewards is not None and (d.rewards.ndim != 1 or len(d.rewards) != n_steps):
        _fail(d, f"rewards has {len(d.rewards)} rows, episode_steps implies {n_steps}")
    if (d.ref_frames is None) != (d.ref_index is None):
        _fail(d, "ref_frames and ref_index must come together")
    if d.ref_frames is not None:
        if len(d.ref_frames) != len(d.ref_index) or d.ref_frames.dtype != np.uint8:
            _fail(d, "ref_frames and ref_index lengths disagree")
        if "reference_render" not in meta:
            _fail(d, "ref_frames without meta['reference_render']")
        if len(d.ref_index) and ((d.ref_index[:, 0] >= len(steps)).any()
                                 or (d.ref_index[:, 1] > steps[d.ref_index[:, 0]]).any()):
            _fail(d, "ref_index points outside the episodes")


def _check_indices(d: Demos, actions: np.ndarray, n: int) -> None:
    if len(actions) and (not np.all(np.equal(np.mod(actions, 1), 0)) or actions.min() < 0 or actions.max() >= n):
        _fail(d, f"actions must be action indices in 0..{n - 1}")


#: The emulator settings an Atari demo records in ``meta["env"]`` (:mod:`patchail.demos.atari`).
ATARI_ENV_KEYS = ("frame_skip", "frame_stack", "image_size", "sticky", "max_episode_steps")


def _validate_atari(d: Demos, n_steps: int, n_obs: int) -> None:
    meta = d.meta
    if not isinstance(meta.get("env"), dict) or set(ATARI_ENV_KEYS) - set(meta["env"]):
        _fail(d, f"an atari demo needs meta['env'] with {', '.join(ATARI_ENV_KEYS)}")
    if not isinstance(meta.get("num_actions"), int):
        _fail(d, "an atari demo needs integer metadata 'num_actions'")
    for name, length in (("episode_seeds", len(d.episode_steps)), ("actions", n_steps), ("rewards", n_steps),
                         ("frame_hashes", n_obs)):
        arr = getattr(d, name)
        if arr is None:
            _fail(d, f"an atari demo needs {name}")
        if arr.ndim != 1 or len(arr) != length:
            _fail(d, f"{name} has shape {arr.shape}, episode_steps implies ({length},)")
    if d.actions.dtype.kind not in "iu":
        _fail(d, f"atari actions must be integers, got {d.actions.dtype}")
    _check_indices(d, d.actions, int(meta["num_actions"]))


_ARRAYS = ("episode_steps", "states", "actions", "rewards", "frames", "ref_frames", "ref_index", "episode_seeds",
           "frame_hashes")


def save_demos(demos: Demos, path: str | Path) -> Path:
    """Write ``demos`` to ``path`` atomically (compressed ``.npz``)."""
    path = Path(path)
    arrays = {k: getattr(demos, k) for k in _ARRAYS if getattr(demos, k) is not None}
    arrays["meta"] = np.array(json.dumps(demos.meta, sort_keys=True))

    def write(fh) -> None:
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        fh.write(buf.getvalue())

    atomic_write_bytes(path, write)
    return path


def load_demos(path: str | Path, task: str | None = None) -> Demos:
    """Read and validate a demo file; ``task`` (if given) must be the file's task.

    Raises:
        DemoFormatError: one line naming the file and the problem.
    """
    path = Path(path)
    if not path.is_file():
        raise DemoFormatError(f"{path}: no such demo file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            if "meta" not in npz.files:
                raise DemoFormatError(f"{path}: not a patchail demo file (no metadata)")
            meta = json.loads(str(npz["meta"]))
            arrays = {k: npz[k] for k in _ARRAYS if k in npz.files}
    except DemoFormatError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, json.JSONDecodeError) as exc:
        with open(path, "rb") as fh:
            looks_like_zip = fh.read(4) == b"PK\x03\x04"
        if looks_like_zip:
            raise DemoFormatError(f"{path}: truncated or corrupt demo file ({exc})") from None
        raise DemoFormatError(f"{path}: not a patchail demo file ({type(exc).__name__})") from None
    if not isinstance(meta, dict):
        raise DemoFormatError(f"{path}: not a patchail demo file (metadata is not an object)")
    if "episode_steps" not in arrays:
        raise DemoFormatError(f"{path}: not a patchail demo file (no episode_steps)")
    demos = Demos(meta=meta, path=str(path), **arrays)
    if task is not None and demos.task != task:
        raise DemoFormatError(f"{path}: demos are of task {demos.task!r}, not {task!r}")
    return demos
