"""The ``patchail`` command line.

Errors a user can fix (unknown task, bad config value, incompatible run directory) print one
line to stderr and exit with status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from patchail.config import PRESETS, ConfigError, coerce, make_config


class UsageError(Exception):
    """Raised for problems the user can fix; printed as one line."""


def _parse_sets(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set expects key=value, got {item!r}")
        key, raw = item.split("=", 1)
        out[key.strip()] = coerce(key.strip(), raw.strip())
    return out


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--task", required=True, help="dm_control task, e.g. cartpole_swingup")
    p.add_argument("--preset", default="cpu", choices=sorted(PRESETS), help="hyperparameter preset (default: cpu)")
    p.add_argument("--frames", type=int, help="total environment frames (physics control steps)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random source (default 0)")
    p.add_argument("--out", type=Path, help="run directory (default runs/<command>/<task>/seed<S>)")
    p.add_argument("--device", help="cpu or cuda")
    p.add_argument("--precision", choices=["fp32", "bf16"], help="network precision (bf16 autocast)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config key (repeatable); see `patchail config --preset P`")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _config_from_args(args) -> "Config":  # noqa: F821
    overrides = _parse_sets(args.set)
    for key in ("frames", "device", "precision"):
        if getattr(args, key) is not None:
            overrides[key] = getattr(args, key)
    overrides["task"] = args.task
    overrides["seed"] = args.seed
    return make_config(args.preset, **overrides)


def cmd_rl(args) -> int:
    from patchail.envs import split_task
    from patchail.training.trainer import Trainer

    cfg = _config_from_args(args)
    split_task(cfg.task)  # unknown task: one line listing the known ones
    out = args.out or Path("runs") / "rl" / cfg.task / f"seed{cfg.seed}"
    trainer = Trainer(cfg, out, progress=not args.no_progress)
    try:
        summary = trainer.run()
    finally:
        trainer.close()
    print(f"done: {summary['frame']} frames, last eval return {summary['eval_return']:.1f}, "
          f"{summary['elapsed_s'] / 60:.1f} min; run directory {out}")
    return 0


def cmd_config(args) -> int:
    from patchail.config import field_docs

    cfg = make_config(args.preset)
    docs = field_docs()
    for key, value in cfg.to_dict().items():
        print(f"{key:24s} {value!r:28s} {docs[key]}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="patchail", description="Visual imitation learning with patch rewards")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("rl", help="train DrQ-v2 on the true reward")
    _add_run_args(p)
    p.set_defaults(func=cmd_rl)
    p = sub.add_parser("config", help="print a preset's resolved configuration with docs")
    p.add_argument("--preset", default="paper", choices=sorted(PRESETS))
    p.set_defaults(func=cmd_config)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from patchail.envs import RenderingUnavailableError, UnknownTaskError
    from patchail.training.checkpoint import CheckpointError
    from patchail.training.trainer import RunDirError

    try:
        return args.func(args)
    except (ConfigError, UnknownTaskError, RunDirError, CheckpointError, RenderingUnavailableError,
            UsageError) as exc:
        print(f"patchail {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"patchail {args.command}: interrupted; run the same command again to resume "
              "from the last checkpoint", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
