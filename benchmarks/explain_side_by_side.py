"""The patch-reward maps of several runs in one figure, one panel per run, one above the other.

Runs `patchail explain --run RUN` for each ``RUN@NAME`` (its checkpoint, the same sample kinds,
steps and seed for all) and stacks the ``rewards.png`` it writes under a title naming the run:

    python benchmarks/explain_side_by_side.py --out docs/images/equal_input_explain.png --steps 60 \
        'runs/quickstart@patches on the pose' 'runs/stack@patches on the s′ stack'

Each panel keeps the colour scale `patchail explain` gave it (one per run: the runs' rewards
differ in range). The explain directories are kept under ``--work`` (default: beside OUT) with
each run's ``summary.json`` (mean learner reward per sample kind), which is printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path


def parse_run(text: str) -> tuple[Path, str]:
    """``RUN@NAME`` -> ``(RUN, NAME)`` (a sweep's run directories hold ``=``, so ``@`` parts
    them); NAME defaults to the run's directory name."""
    run, sep, name = text.rpartition("@")
    return (Path(run), name) if sep else (Path(text), Path(text).name)


def explain(run: Path, out: Path, steps: int, seed: int) -> dict:
    """``patchail explain`` of ``run`` into ``out``; its summary (a one-line exit on failure)."""
    cmd = [sys.executable, "-m", "patchail", "explain", "--run", str(run), "--out", str(out),
           "--steps", str(steps), "--seed", str(seed)]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no message"])[-1]
        raise SystemExit(f"explain_side_by_side: patchail explain --run {run} failed: {last}")
    return json.loads((out / "summary.json").read_text())


def stack(panels: list[tuple[str, Path]], out: Path) -> None:
    """One figure of the images ``panels`` (title, PNG), one above the other."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.image import imread

    images = [imread(path) for _, path in panels]
    width = max(im.shape[1] for im in images)
    heights = [im.shape[0] * width / im.shape[1] for im in images]
    fig = Figure(figsize=(10, 10 * sum(heights) / width + 0.4 * len(images)))
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(images), 1, gridspec_kw={"height_ratios": heights}, squeeze=False)[:, 0]
    for ax, (title, _), im in zip(axes, panels, images):
        ax.imshow(im)
        ax.set_title(title, fontsize=12)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="RUN@NAME: a run directory of `patchail train` and its panel title")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write")
    parser.add_argument("--steps", type=int, default=60, help="agent steps (pairs) per sample kind")
    parser.add_argument("--seed", type=int, default=0, help="seed of the agent and random rollouts")
    parser.add_argument("--work", type=Path, help="where the explain directories go (default: OUT's stem + _runs)")
    args = parser.parse_args(argv)
    work = args.work or args.out.with_name(args.out.stem + "_runs")
    panels = []
    for i, (run, name) in enumerate(map(parse_run, args.runs)):
        summary = explain(run, work / f"{i}", args.steps, args.seed)
        rewards = {k: round(v["mean_reward"], 3) for k, v in summary["samples"].items()}
        print(f"{name}: frame {summary['frame']}, mean learner reward {rewards}")
        panels.append((f"{name} ({summary['method']}, frame {summary['frame']})", work / f"{i}" / "rewards.png"))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    stack(panels, args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main(sys.argv[1:])
