"""The training loop: acting, replay, updates, evaluation, logging and resumable checkpoints.

A run directory holds:

* ``config.json`` - the fully resolved :class:`~patchail.config.Config`;
* ``train.csv`` - ``frame, step, episode, fps, elapsed_s, episode_return`` and averaged metrics;
* ``eval.csv`` - ``frame, step, return, return_std, episodes`` (true return of the evaluation);
* ``tb/`` - TensorBoard events with the same scalars;
* ``checkpoint.pt`` - everything needed to continue exactly (networks, optimizers, replay,
  random states, counters), replaced atomically at episode ends.

Running the same configuration with the same directory again resumes from the checkpoint.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from patchail.agents import DrQV2Agent
from patchail.config import Config, ConfigError, config_from_dict
from patchail.data import ReplayBuffer
from patchail.envs import make_env
from patchail.training.checkpoint import CHECKPOINT_NAME, load_checkpoint, save_checkpoint
from patchail.training.logger import CSVLog

#: Keys that may differ when resuming: training longer is allowed.
RESUMABLE_CHANGES = ("frames", "stop_return", "max_minutes")


class RunDirError(RuntimeError):
    """The output directory holds a run that this configuration cannot continue."""


@dataclass
class Counters:
    step: int = 0  # agent steps
    frame: int = 0  # physics control steps
    episode: int = 0
    next_eval: int = 0
    next_log: int = 0
    next_checkpoint: int = 0
    elapsed: float = 0.0  # wall seconds over all sessions of this run
    last_eval_return: float = float("nan")
    last_eval_frame: int = -1


def check_compatible(cfg: Config, old: dict[str, Any], where: str) -> None:
    """Raise :class:`RunDirError` if ``old`` (a config dict) differs from ``cfg`` beyond ``RESUMABLE_CHANGES``."""
    new_d = cfg.to_dict()
    defaults = Config().to_dict()  # keys added to Config after the old run was written
    diff = sorted(k for k in new_d if new_d[k] != old.get(k, defaults[k]) and k not in RESUMABLE_CHANGES)
    if diff:
        pairs = ", ".join(f"{k}: {old.get(k)!r} -> {new_d[k]!r}" for k in diff)
        raise RunDirError(f"{where} holds a run with a different config ({pairs}); "
                          "use another --out or the same settings")


def check_run_dir(cfg: Config, out: Path) -> None:
    """Check that the run ``out`` may hold (if any) has a compatible configuration."""
    path = out / "config.json"
    if path.exists():
        try:
            old = config_from_dict(json.loads(path.read_text()))
        except (json.JSONDecodeError, ConfigError, TypeError) as exc:
            raise RunDirError(f"{path}: unreadable config ({exc})") from None
        check_compatible(cfg, old.to_dict(), f"--out {out}")


def write_config(cfg: Config, out: Path) -> None:
    from patchail.training.checkpoint import atomic_write_bytes

    text = json.dumps(cfg.to_dict(), indent=2, sort_keys=True) + "\n"
    atomic_write_bytes(out / "config.json", lambda fh: fh.write(text.encode()))


class Trainer:
    """Owns the loop of one run. ``Trainer(cfg, out).run()`` trains (or resumes) to ``cfg.frames``."""

    def __init__(self, cfg: Config, out: str | Path, progress: bool = True) -> None:
        self.cfg = cfg.validate()
        self.out = Path(out)
        self.progress = progress
        check_run_dir(self.cfg, self.out)
        if cfg.device.startswith("cuda") and not torch.cuda.is_available():
            raise ConfigError("config key 'device' is cuda but torch sees no CUDA device "
                              f"(torch {torch.__version__}); use --device cpu or a CUDA build of torch")
        if cfg.num_threads > 0:
            torch.set_num_threads(cfg.num_threads)
        env_kwargs = dict(action_repeat=cfg.action_repeat, frame_stack=cfg.frame_stack,
                          image_size=cfg.image_size, fast_render=cfg.fast_render, obs_type=cfg.obs_type)
        self.env = make_env(cfg.task, seed=cfg.seed, **env_kwargs)
        self.eval_env = make_env(cfg.task, seed=cfg.seed + 10_000, **env_kwargs)
        obs_shape = self.env.observation_space.shape
        self.action_dim = self.env.action_space.shape[0]
        self.agent = self.make_agent(obs_shape)
        stack = self.env.frame_stack
        frame_shape = (obs_shape[0] // stack, *obs_shape[1:])
        self.replay = ReplayBuffer(cfg.replay_capacity, frame_shape, self.action_dim, frame_stack=stack,
                                   nstep=cfg.nstep, gamma=cfg.gamma, seed=cfg.seed + 1,
                                   dtype=self.env.observation_space.dtype)
        self.rng = np.random.default_rng(cfg.seed + 2)  # uniform exploration actions
        self.c = Counters()
        self.train_log = CSVLog(self.out / "train.csv")
        self.eval_log = CSVLog(self.out / "eval.csv")
        self._tb = None
        self._purge_step: int | None = None  # on resume: drop TensorBoard events newer than the checkpoint
        self._metric_sums: dict[str, torch.Tensor] = {}
        self._metric_count = 0
        write_config(self.cfg, self.out)  # only once everything was built from it

    def make_agent(self, obs_shape):
        return DrQV2Agent(obs_shape, self.action_dim, self.cfg)

    def stored_reward(self, reward: float) -> float:
        """The reward written to replay (imitation stores 0: the true reward is only logged)."""
        return reward

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.out / CHECKPOINT_NAME

    def state_dict(self) -> dict[str, Any]:
        return {
            "format": "patchail-checkpoint-1",
            "config": self.cfg.to_dict(),
            "counters": dict(vars(self.c)),
            "agent": self.agent.state_dict(),
            "replay": self.replay.state_dict(),
            "rng": self.rng.bit_generator.state,
            "env_rng": self.env.get_rng_state(),
        }

    def load_extra_state(self, state: dict[str, Any]) -> None:
        """Hook for subclasses: restore what their :meth:`state_dict` added."""

    def save(self) -> None:
        save_checkpoint(self.checkpoint_path, self.state_dict())

    def try_resume(self) -> bool:
        if not self.checkpoint_path.exists():
            return False
        # on the CPU: replay and RNG states are host data; modules copy to their device themselves
        state = load_checkpoint(self.checkpoint_path, map_location="cpu")
        check_compatible(self.cfg, state.get("config", {}), f"checkpoint {self.checkpoint_path}")
        self.agent.load_state_dict(state["agent"])
        self.replay.load_state_dict(state["replay"])
        self.rng.bit_generator.state = state["rng"]
        self.env.set_rng_state(state["env_rng"])
        self.load_extra_state(state)
        self.c = Counters(**state["counters"])
        self.train_log.truncate_after(self.c.frame)
        self.eval_log.truncate_after(self.c.frame)
        self._purge_step = self.c.frame + 1
        return True

    # ------------------------------------------------------------------ logging
    @property
    def tb(self):
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(str(self.out / "tb"), purge_step=self._purge_step)
        return self._tb

    def _accumulate(self, metrics: dict[str, torch.Tensor]) -> None:
        for k, v in metrics.items():
            v = v.detach().float()
            self._metric_sums[k] = self._metric_sums[k] + v if k in self._metric_sums else v
        self._metric_count += 1

    def _log_train(self, fps: float, episode_return: float) -> None:
        row: dict[str, Any] = {"frame": self.c.frame, "step": self.c.step, "episode": self.c.episode,
                               "fps": fps, "elapsed_s": self.c.elapsed, "episode_return": episode_return}
        row.update({k.split("/", 1)[-1]: float("nan") for k in self.agent.metric_keys})
        for k, v in self._metric_sums.items():  # the one host sync per log interval
            row[k.split("/", 1)[-1]] = float(v) / max(self._metric_count, 1)
            self.tb.add_scalar(k, row[k.split("/", 1)[-1]], self.c.frame)
        self.tb.add_scalar("train/fps", fps, self.c.frame)
        if episode_return == episode_return:
            self.tb.add_scalar("train/episode_return", episode_return, self.c.frame)
        self._metric_sums, self._metric_count = {}, 0
        self.train_log.write(row)

    # ------------------------------------------------------------------ evaluation
    def evaluate(self) -> dict[str, float]:
        """Mean true return of ``eval_episodes`` deterministic episodes (seeded by the eval index)."""
        returns = []
        self.agent.train(False)
        for ep in range(self.cfg.eval_episodes):
            seed = int(np.random.SeedSequence([self.cfg.seed, self.c.frame, ep]).generate_state(1)[0])
            obs, _ = self.eval_env.reset(seed=seed)
            total, done = 0.0, False
            while not done:
                action = self.agent.act(obs, self.c.step, eval_mode=True)
                obs, reward, terminated, truncated, _ = self.eval_env.step(action)
                total += reward
                done = terminated or truncated
            returns.append(total)
        self.agent.train(True)
        result = {"frame": self.c.frame, "step": self.c.step, "return": float(np.mean(returns)),
                  "return_std": float(np.std(returns)), "episodes": len(returns)}
        self.eval_log.write(result)
        self.tb.add_scalar("eval/return", result["return"], self.c.frame)
        self.c.last_eval_return, self.c.last_eval_frame = result["return"], self.c.frame
        return result

    # ------------------------------------------------------------------ the loop
    def update(self) -> None:
        batch = self.replay.sample(self.cfg.batch_size)
        self._accumulate(self.agent.update(batch, self.c.step))

    def reached_stop_return(self) -> bool:
        """True once the last evaluation reached ``cfg.stop_return`` (experts stop there)."""
        return self.cfg.stop_return > 0 and self.c.last_eval_return >= self.cfg.stop_return

    def out_of_time(self) -> bool:
        """True once the run's wall time over all its sessions reached ``cfg.max_minutes``."""
        return self.cfg.max_minutes > 0 and self.c.elapsed >= 60.0 * self.cfg.max_minutes

    def run(self) -> dict[str, Any]:
        cfg = self.cfg
        resumed = self.try_resume()
        bar = None
        if self.progress:
            from tqdm import tqdm

            bar = tqdm(total=cfg.frames, initial=min(self.c.frame, cfg.frames), unit="frame",
                       dynamic_ncols=True, mininterval=1.0, desc=f"{cfg.task} seed {cfg.seed}")
            if resumed:
                bar.write(f"resumed from {self.checkpoint_path} at frame {self.c.frame}")
        session_start = time.perf_counter()
        elapsed_base, session_frame = self.c.elapsed, self.c.frame
        log_t, log_frame = session_start, self.c.frame
        episode_return, last_return = 0.0, float("nan")
        obs = None
        try:
            if self.c.frame == 0 and self.c.next_eval == 0:
                self.evaluate()
                self.c.next_eval = cfg.eval_every_frames
            every = cfg.eval_every_frames
            while self.c.frame < cfg.frames and not self.reached_stop_return() and not self.out_of_time():
                if obs is None:
                    obs, _ = self.env.reset()
                    self.replay.add_first(obs)
                    episode_return = 0.0
                if self.c.step < cfg.exploration_steps:
                    action = self.rng.uniform(-1.0, 1.0, self.action_dim).astype(np.float32)
                else:
                    action = self.agent.act(obs, self.c.step, eval_mode=False)
                obs, reward, terminated, truncated, info = self.env.step(action)
                self.replay.add(action, self.stored_reward(reward), obs, terminated)
                episode_return += reward
                self.c.step += 1
                self.c.frame += info["frames"]
                if self.c.step >= cfg.exploration_steps and self.c.step % cfg.update_every_steps == 0:
                    self.update()
                now = time.perf_counter()
                self.c.elapsed = elapsed_base + now - session_start
                if self.c.frame >= self.c.next_log:
                    fps = (self.c.frame - log_frame) / max(now - log_t, 1e-9)
                    self._log_train(fps, last_return)
                    log_t, log_frame = now, self.c.frame
                    self.c.next_log += cfg.log_every_frames
                if self.c.frame >= self.c.next_eval or self.c.frame >= cfg.frames:
                    self.evaluate()  # before any checkpoint at this frame, so a resume never repeats it
                    self.c.next_eval = (self.c.frame // every + 1) * every
                if bar is not None:
                    bar.update(info["frames"])
                    if self.c.step % 50 == 0:
                        bar.set_postfix(eval_return=f"{self.c.last_eval_return:.1f}", refresh=False)
                if terminated or truncated:
                    self.c.episode += 1
                    last_return = episode_return
                    obs = None
                    if self.c.frame >= self.c.next_checkpoint or self.c.frame >= cfg.frames:
                        self.c.next_checkpoint = self.c.frame + cfg.checkpoint_every_frames
                        self.save()
            timed_out = self.c.frame > session_frame and self.out_of_time()
            if timed_out and self.c.last_eval_frame != self.c.frame:
                self.evaluate()  # the wall-time budget ended between evaluations: measure where it stopped
            # the loop ended mid-episode (a budget or the stop return), or an episode end's evaluation reached
            # the stop return between checkpoints: keep that state. A rerun of an ended run writes nothing.
            if obs is not None or timed_out or (self.c.frame > session_frame and self.reached_stop_return()):
                self.save()
        finally:
            if bar is not None:
                bar.close()
            if self._tb is not None:
                self._tb.flush()
        return {"frame": self.c.frame, "step": self.c.step, "episode": self.c.episode,
                "replay_steps": self.replay.num_steps, "eval_return": self.c.last_eval_return,
                "elapsed_s": self.c.elapsed, "timed_out": self.out_of_time()}

    def close(self) -> None:
        self.env.close()
        self.eval_env.close()
        if self._tb is not None:
            self._tb.close()
