"""``patchail explain --runs DIR [DIR ...]``: several runs side by side, as in the paper's Fig. 1 and 5.

One row per run (labelled with its method and task), and for each sample kind (the expert's
demo, a uniform random policy) three columns: the frame, the patch-reward heatmap on it (patch
methods; the encoder baselines have one logit per sample and no patches), and the spatial
attention of the discriminator. Each row keeps its own colour scale: methods' rewards differ in
range, and the figure compares where a discriminator looks, not how much it pays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from patchail.io import atomic_write_bytes

#: The sample kinds of the comparison figure, as in the paper's figures.
COMPARE_KINDS = ("expert", "random")


def comparison_path(out: str | Path) -> Path:
    """``out`` itself if it names a ``.png``, else ``out/compare.png``."""
    out = Path(out)
    return out if out.suffix == ".png" else out / "compare.png"


def explain_compare(run_dirs: list[str | Path], out: str | Path, steps: int = 20, seed: int = 0,
                    demos: str | None = None) -> dict:
    """Write the comparison figure of ``run_dirs``; returns ``{"file", "rows"}``.

    The sample of each kind is the middle pair of the first ``steps`` agent steps of one episode.
    """
    from patchail.explain.run import ExplainError, collect, explain_samples, load_run

    if not run_dirs:
        raise ExplainError("--runs needs at least one run directory")
    if steps < 1:
        raise ExplainError(f"--steps must be >= 1, got {steps}")
    rows = []
    for run in run_dirs:
        cfg, agent, frame = load_run(run)
        sets = {kind: collect(cfg, agent, kind, steps, seed + i, demos) for i, kind in enumerate(COMPARE_KINDS)}
        expert_logits = agent.expert_logits(agent.pixel_pairs(sets["expert"].obs, sets["expert"].next_obs))
        cells = {}
        for kind, samples in sets.items():
            maps = explain_samples(agent, samples, expert_logits)
            k = len(samples.obs) // 2
            cells[kind] = (samples.frames()[k], maps["reward"][k].numpy() if "reward" in maps else None,
                           maps["attention"][k].numpy(), float(maps["reward_scalar"][k]))
        rows.append((f"{cfg.method}\n{cfg.task}\nframe {frame}", cells))
    path = comparison_path(out)
    atomic_write_bytes(path, _figure(rows))
    return {"file": str(path), "rows": [r[0].replace("\n", " ") for r in rows]}


def _figure(rows) -> bytes:
    from matplotlib.figure import Figure

    from patchail.explain.run import _png

    columns = [(kind, part) for kind in COMPARE_KINDS for part in ("frame", "patch reward", "attention")]
    fig = Figure(figsize=(1.9 * len(columns) + 1.0, 2.0 * len(rows) + 0.7))
    axes = fig.subplots(len(rows), len(columns), squeeze=False)
    for r, (label, cells) in enumerate(rows):
        rewards = [cells[k][1] for k in COMPARE_KINDS if cells[k][1] is not None]
        lo, hi = (np.percentile(np.concatenate([m.ravel() for m in rewards]), [1, 99]) if rewards else (0.0, 1.0))
        hi = max(hi, lo + 1e-6)
        for c, (kind, part) in enumerate(columns):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            frame, reward, attention, scalar = cells[kind]
            ax.imshow(frame)
            if part == "patch reward":
                if reward is None:
                    ax.text(0.5, 0.5, "no patches\n(one logit)", ha="center", va="center", transform=ax.transAxes,
                            fontsize=8, color="white", bbox={"facecolor": "black", "alpha": 0.6})
                else:
                    ax.imshow(reward, cmap="inferno", alpha=0.6, vmin=lo, vmax=hi, interpolation="nearest")
            elif part == "attention":
                span = max(float(attention.max() - attention.min()), 1e-12)  # where it looks, not how peaked
                ax.imshow((attention - attention.min()) / span, cmap="viridis", alpha=0.6, vmin=0, vmax=1)
            if r == 0:
                ax.set_title(f"{kind}: {part}", fontsize=8)
            if part == "frame":
                ax.set_xlabel(f"r = {scalar:.2f}", fontsize=7)
            if c == 0:
                ax.set_ylabel(label, fontsize=8)
    fig.suptitle("Patch rewards and attention, expert vs random samples (one row per run)", fontsize=10)
    return _png(fig)
