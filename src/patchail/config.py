"""Run configuration: every hyperparameter in one typed, frozen dataclass, plus named presets.

Units: ``frames`` count physics control steps (as DrQ-v2 does); one agent step is
``action_repeat`` frames. Agent-step quantities say so in their name or doc.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field, fields
from typing import Any


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the key."""


#: ``patchail train --method`` values.
IMITATION_METHODS = ("patchail", "patchail-w", "patchail-b", "shared-enc", "indep-enc", "bc")
AIL_METHODS = IMITATION_METHODS[:5]
#: The methods with a patch discriminator (Eq. 4-10).
PATCH_METHODS = IMITATION_METHODS[:3]
#: Defaults that depend on the method (the paper's table), applied by :func:`make_config`.
METHOD_DEFAULTS = {"patchail-w": {"sim_lambda": 1.3}, "patchail-b": {"sim_lambda": 0.5, "reward_scale": 0.5}}
#: Per-preset changes for every imitation method (docs/presets.md): on 2 CPU cores one
#: discriminator step with its gradient penalty plus the relabelling of 3 pairs per sample
#: cost about 3x a DrQ-v2 update, so the cpu preset updates every 2 agent steps, as the paper does.
IMITATION_PRESET_DEFAULTS = {"cpu": {"update_every_steps": 2}}
#: Per-preset changes for the discriminator-based methods (docs/presets.md): in the cpu budget the
#: imitation reward pays little before the pole is up, so they get twice the frames and their
#: exploration noise decays over the whole run (25 000 agent steps = 200 000 frames at repeat 8).
AIL_PRESET_DEFAULTS = {"cpu": {"frames": 200_000, "std_schedule": "linear(1.0,0.1,25000)"}}
#: Per-preset changes for the patch methods: on cpu the patch discriminator judges the pose in the
#: newest frame only (docs/imitation.md, "the pose discriminator"; docs/results.md says why).
PATCH_PRESET_DEFAULTS = {"cpu": {"disc_pair": False, "disc_frames": 1}}


def _f(default: Any, doc: str):
    return field(default=default, metadata={"doc": doc})


@dataclass(frozen=True)
class Config:
    """Hyperparameters of a run: the DrQ-v2 learner, and the imitation fields used by ``patchail train``."""

    # --- environment
    task: str = _f("cartpole_swingup", "dm_control task, `domain_task`")
    action_repeat: int = _f(2, "physics control steps per agent step")
    frame_stack: int = _f(3, "frames stacked into one observation")
    image_size: int = _f(84, "rendered image height = width, pixels")
    fast_render: bool = _f(False, "no shadows/reflections/multisampling (changes the images)")
    obs_type: str = _f("pixels", "pixels, or states (low-dimensional observations; for experts)")
    # --- run
    seed: int = _f(0, "seed of every random source of the run")
    frames: int = _f(1_000_000, "total environment frames (physics control steps) to train for")
    device: str = _f("cpu", "torch device: cpu or cuda")
    precision: str = _f("fp32", "fp32, or bf16 autocast for network forwards (losses stay fp32)")
    num_threads: int = _f(0, "torch intra-op threads (0: torch's default)")
    # --- replay
    replay_capacity: int = _f(150_000, "steps kept in replay (one frame each)")
    nstep: int = _f(3, "n of the n-step returns")
    gamma: float = _f(0.99, "discount")
    # --- learner (DrQ-v2)
    batch_size: int = _f(256, "mini-batch size")
    lr: float = _f(1e-4, "Adam learning rate of actor, critic and encoder")
    feature_dim: int = _f(50, "trunk output (Linear -> LayerNorm -> Tanh) width")
    hidden_dim: int = _f(1024, "actor/critic MLP width")
    encoder_channels: int = _f(32, "channels of each encoder conv layer")
    critic_tau: float = _f(0.01, "soft-update rate of the target critic")
    std_schedule: str = _f("linear(1.0,0.1,500000)", "exploration std: a float or linear(init,final,agent_steps)")
    std_clip: float = _f(0.3, "clip of the exploration noise in target/actor sampling")
    exploration_steps: int = _f(2000, "agent steps of uniform random actions at the start (counted in the budget)")
    update_every_steps: int = _f(2, "agent steps between updates")
    actor_preact_penalty: float = _f(0.0, "coefficient of mean(pre-tanh mean^2) in the actor loss (0: off, as the paper)")
    aug_pad: int = _f(4, "random-shift padding, pixels (0 disables)")
    # --- imitation (patchail train; ignored by patchail rl)
    method: str = _f("rl", "rl (true reward), or an imitation method: " + ", ".join(IMITATION_METHODS))
    demos: str = _f("", "demonstration file (empty: the bundled demos of the task)")
    episodes: int = _f(0, "use only the first K demo trajectories (0: all)")
    disc_kernel_size: int = _f(4, "patch discriminator kernel size (1: pixel-level patches)")
    disc_width: int = _f(32, "patch discriminator channels (w, 2w, 4w, 1); the paper's is 32")
    disc_pair: bool = _f(True, "discriminator judges (s, s') pairs; false: the observation reached, s'")
    disc_frames: int = _f(0, "newest frames of each observation the patch discriminator sees (0: all "
                             "frame_stack; 1 with disc_pair=false: the pose alone, no motion)")
    disc_aug: str = _f("shift", "discriminator augmentation: shift, cutout, crop_resize, randaugment, none")
    disc_lr: float = _f(1e-4, "Adam learning rate of the discriminator")
    disc_batch_size: int = _f(256, "expert and agent samples per discriminator step (each)")
    disc_hidden_dim: int = _f(1024, "MLP width of the encoder-based baselines' discriminators")
    gp_coef: float = _f(10.0, "gradient penalty coefficient (0 disables)")
    reward_kind: str = _f("airl", "reward transform h: airl (log D - log(1-D)), gail (-log(1-D)), logd (log D)")
    aggregation: str = _f("mean", "patch reward aggregation: mean, max, min, median")
    similarity: str = _f("mean", "PatchAIL-W/B similarity: mean (Eq. 7) or nearest (Eq. 6)")
    sim_lambda: float = _f(1.3, "lambda of PatchAIL-W (Eq. 9) / PatchAIL-B (Eq. 10); method default if unset")
    reward_scale: float = _f(1.0, "multiplies the imitation reward (0.5 for patchail-b by default)")
    feature_target_every_steps: int = _f(20_000, "shared-enc: agent steps between copies of the critic encoder "
                                                 "into the discriminator's feature processor (0: live encoder)")
    bc_weight: float = _f(0.0, "initial weight of the BC loss added to the actor loss (needs demo actions)")
    bc_anneal_steps: int = _f(100_000, "agent steps over which the BC weight decays linearly to 0")
    # --- evaluation, logging, checkpoints
    eval_every_frames: int = _f(20_000, "frames between evaluations (also at frame 0)")
    eval_episodes: int = _f(10, "episodes per evaluation")
    log_every_frames: int = _f(10_000, "frames between train.csv rows")
    checkpoint_every_frames: int = _f(50_000, "frames between checkpoints (taken at episode ends)")
    stop_return: float = _f(0.0, "rl only (experts): stop once an evaluation's mean true return reaches this "
                                 "(0: train for all frames)")
    max_minutes: float = _f(0.0, "stop once the run's wall time over all its sessions reaches this many minutes, "
                                 "with a final evaluation there (0: no limit)")

    # ------------------------------------------------------------------
    def validate(self) -> "Config":
        positive = ["action_repeat", "frame_stack", "image_size", "frames", "replay_capacity", "nstep",
                    "batch_size", "feature_dim", "hidden_dim", "encoder_channels", "update_every_steps",
                    "eval_every_frames", "log_every_frames", "checkpoint_every_frames", "lr",
                    "disc_kernel_size", "disc_width", "disc_batch_size", "disc_hidden_dim", "bc_anneal_steps",
                    "disc_lr", "reward_scale"]
        for key in positive:
            if getattr(self, key) <= 0:
                raise ConfigError(f"config key {key!r} must be > 0, got {getattr(self, key)!r}")
        for key in ["exploration_steps", "eval_episodes", "aug_pad", "num_threads", "seed", "actor_preact_penalty",
                    "episodes", "gp_coef", "bc_weight", "feature_target_every_steps", "sim_lambda",
                    "stop_return", "max_minutes"]:
            if getattr(self, key) < 0:
                raise ConfigError(f"config key {key!r} must be >= 0, got {getattr(self, key)!r}")
        if self.obs_type == "pixels" and self.image_size < 15:
            raise ConfigError(f"config key 'image_size' must be >= 15 for the pixel encoder, got {self.image_size}")
        if self.replay_capacity < self.frame_stack + self.nstep + 1:
            raise ConfigError(f"config key 'replay_capacity' must be >= frame_stack + nstep + 1, "
                              f"got {self.replay_capacity}")
        if not 0.0 < self.gamma <= 1.0:
            raise ConfigError(f"config key 'gamma' must be in (0, 1], got {self.gamma!r}")
        if not 0.0 < self.critic_tau <= 1.0:
            raise ConfigError(f"config key 'critic_tau' must be in (0, 1], got {self.critic_tau!r}")
        if self.obs_type not in ("pixels", "states"):
            raise ConfigError(f"config key 'obs_type' must be pixels or states, got {self.obs_type!r}")
        if self.precision not in ("fp32", "bf16"):
            raise ConfigError(f"config key 'precision' must be fp32 or bf16, got {self.precision!r}")
        if not re.fullmatch(r"(cpu|cuda(:\d+)?)", self.device):
            raise ConfigError(f"config key 'device' must be cpu or cuda[:N], got {self.device!r}")
        if self.stop_return > 0 and self.method != "rl":
            raise ConfigError(f"config key 'stop_return' is for rl runs only: {self.method} may not use the true "
                              "reward, not even to decide when to stop")
        self._validate_imitation()
        try:
            parse_schedule(self.std_schedule)
        except ValueError as exc:
            raise ConfigError(f"config key 'std_schedule': {exc}") from None
        return self

    def _validate_imitation(self) -> None:
        from patchail.augment import DISC_AUGMENTATIONS
        from patchail.rewards.functional import AGGREGATIONS, REWARD_KINDS, SIMILARITY_MODES

        choices = {"method": ("rl", *IMITATION_METHODS), "disc_aug": DISC_AUGMENTATIONS,
                   "reward_kind": REWARD_KINDS, "aggregation": AGGREGATIONS, "similarity": SIMILARITY_MODES}
        for key, allowed in choices.items():
            if getattr(self, key) not in allowed:
                raise ConfigError(f"config key {key!r} must be one of {', '.join(allowed)}, got {getattr(self, key)!r}")
        if not 0 <= self.disc_frames <= self.frame_stack:
            raise ConfigError(f"config key 'disc_frames' must be in 0..frame_stack ({self.frame_stack}), "
                              f"got {self.disc_frames}")
        if self.disc_frames and self.method in ("shared-enc", "indep-enc"):
            raise ConfigError(f"config key 'disc_frames' is for the patch methods; {self.method} judges whole "
                              "observations through an encoder")
        if self.method != "rl" and self.obs_type != "pixels":
            raise ConfigError(f"config key 'obs_type' must be pixels for imitation (method {self.method!r})")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **changes: Any) -> "Config":
        return dataclasses.replace(self, **changes)


def field_docs(cls=Config) -> dict[str, str]:
    return {f.name: f.metadata.get("doc", "") for f in fields(cls)}


def parse_schedule(spec: str):
    """``"0.2"`` or ``"linear(init,final,duration)"`` -> a function of the agent step."""
    spec = str(spec).replace(" ", "")
    try:
        value = float(spec)
        return lambda step: value
    except ValueError:
        pass
    m = re.fullmatch(r"linear\(([^,]+),([^,]+),([^,]+)\)", spec)
    if not m:
        raise ValueError(f"cannot parse schedule {spec!r}; use a float or linear(init,final,steps)")
    init, final, duration = (float(g) for g in m.groups())
    if duration <= 0:
        raise ValueError(f"schedule duration must be > 0 in {spec!r}")

    def schedule(step: int) -> float:
        mix = min(max(step / duration, 0.0), 1.0)
        return (1.0 - mix) * init + mix * final

    return schedule


def _paper() -> Config:
    return Config()


def _cpu() -> Config:
    # A reduced configuration that learns cartpole_swingup on 2 CPU cores in about an hour.
    # See docs/presets.md for what changed and why.
    return Config(
        frames=100_000,
        action_repeat=8,
        image_size=64,
        fast_render=True,
        precision="bf16",
        batch_size=128,
        hidden_dim=256,
        lr=5e-4,
        std_schedule="linear(1.0,0.1,5000)",
        exploration_steps=500,
        update_every_steps=1,
        actor_preact_penalty=1e-3,
        replay_capacity=100_000,
        eval_every_frames=10_000,
        eval_episodes=5,
        log_every_frames=2_000,
        checkpoint_every_frames=20_000,
        disc_lr=5e-4,
        disc_batch_size=64,
        disc_width=8,
        disc_hidden_dim=256,
        feature_target_every_steps=1_000,
        bc_anneal_steps=5_000,
    )


def _smoke() -> Config:
    # Tiny: seconds per run, for tests. Learns nothing useful.
    return Config(
        frames=2_000,
        image_size=32,
        fast_render=True,
        batch_size=16,
        hidden_dim=32,
        feature_dim=16,
        encoder_channels=8,
        replay_capacity=5_000,
        std_schedule="linear(1.0,0.1,1000)",
        exploration_steps=200,
        eval_every_frames=1_000,
        eval_episodes=1,
        log_every_frames=500,
        checkpoint_every_frames=1_000,
        disc_batch_size=8,
        disc_width=8,
        disc_hidden_dim=32,
        feature_target_every_steps=100,
        bc_anneal_steps=500,
    )


def _state_expert() -> Config:
    # DDPG (DrQ-v2 without the encoder) on low-dimensional states, to make experts cheaply on CPU.
    return Config(
        obs_type="states",
        num_threads=1,  # small MLPs: one thread is fastest and leaves a core to other work
        frames=2_000_000,
        action_repeat=2,
        batch_size=256,
        hidden_dim=256,
        lr=3e-4,
        std_schedule="linear(1.0,0.1,100000)",
        exploration_steps=2000,
        update_every_steps=1,
        replay_capacity=1_000_000,
        eval_every_frames=20_000,
        eval_episodes=5,
        log_every_frames=10_000,
        checkpoint_every_frames=50_000,
    )


PRESETS = {"paper": _paper, "cpu": _cpu, "smoke": _smoke, "state-expert": _state_expert}


def coerce(key: str, raw: str) -> Any:
    """Parse ``raw`` (a string from the command line) into the type of field ``key``."""
    types = {f.name: f.type for f in fields(Config)}
    if key not in types:
        raise ConfigError(f"unknown config key {key!r}; known keys: {', '.join(sorted(types))}")
    kind = types[key]
    try:
        if kind in ("bool", bool):
            if raw.lower() in ("1", "true", "yes", "on"):
                return True
            if raw.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(raw)
        if kind in ("int", int):
            try:
                return int(raw)
            except ValueError:
                value = float(raw)  # accepts 1e5
                if not value.is_integer():
                    raise
                return int(value)
        if kind in ("float", float):
            return float(raw)
        return raw
    except ValueError:
        raise ConfigError(f"config key {key!r} expects {kind}, got {raw!r}") from None


def make_config(preset: str = "paper", **overrides: Any) -> Config:
    """The named preset with ``overrides`` applied, validated."""
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; known presets: {', '.join(PRESETS)}")
    base = PRESETS[preset]()
    names = {f.name for f in fields(Config)}
    for key in overrides:
        if key not in names:
            raise ConfigError(f"unknown config key {key!r}; known keys: {', '.join(sorted(names))}")
    overrides = {k: v for k, v in overrides.items() if v is not None}
    method = overrides.get("method", base.method)
    method_defaults = dict(METHOD_DEFAULTS.get(method, {}))
    if method != "rl":
        method_defaults.update(IMITATION_PRESET_DEFAULTS.get(preset, {}))
    if method in AIL_METHODS:
        method_defaults.update(AIL_PRESET_DEFAULTS.get(preset, {}))
    if method in PATCH_METHODS:
        method_defaults.update(PATCH_PRESET_DEFAULTS.get(preset, {}))
    return base.replace(**{**method_defaults, **overrides}).validate()


def config_from_dict(data: dict[str, Any]) -> Config:
    """A config saved by :meth:`Config.to_dict`; keys added to :class:`Config` since take their defaults."""
    names = {f.name for f in fields(Config)}
    unknown = set(data) - names
    if unknown:
        raise ConfigError(f"unknown config keys {sorted(unknown)}")
    return Config(**data).validate()
