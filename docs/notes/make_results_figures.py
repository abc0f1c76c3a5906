"""Draw the learning-curve figures of docs/results.md from the CSV files in docs/results/.

Run from the repository root (needs only numpy and matplotlib):

    .venv/bin/python docs/notes/make_results_figures.py

It writes docs/images/results_*.png. The reference lines are typed in here rather than imported
from patchail, so that the script runs without the package: the paper's expert return is
Table 1 of the paper (src/patchail/experiments/paper_table.py, EXPERT), the demos' return is
the bundled cartpole_swingup demos (docs/demos.md).
"""

from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, no display needed
import matplotlib.patches  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
import numpy as np  # noqa: E402

DOCS = Path(__file__).resolve().parents[1]
RESULTS, IMAGES = DOCS / "results", DOCS / "images"
PAPER_EXPERT = 859.0  # the paper's DrQ-v2 expert on cartpole_swingup, Table 1
DEMOS_RETURN = 780.7  # the bundled demos (scripted swing-up + LQR), docs/demos.md
FREEWAY_DEMOS = 27.2  # the bundled Freeway demos, docs/demos.md
FREEWAY_ALWAYS_UP = 21.0  # `patchail reference --task freeway --policy always-up --evaluations 10`
BUDGET_MIN = 90  # --minutes of benchmarks/learning_check.sh

# one colour per method, the same in every figure
COLOURS = {"patchail": "tab:blue", "patchail-w": "tab:orange", "patchail-b": "tab:green",
           "shared-enc": "tab:red", "indep-enc": "tab:purple"}


def read(name: str) -> dict[str, np.ndarray]:
    with open(RESULTS / name, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def minutes_at(frames: np.ndarray, train: dict[str, np.ndarray]) -> np.ndarray:
    """Training minutes at each eval frame, interpolated from train.csv's (frame, elapsed_s).

    An eval after the last train.csv row (the final evaluation where the budget stopped a run)
    is extrapolated at the run's last speed; np.interp alone would clamp it."""
    f, s = train["frame"], train["elapsed_s"]
    out = np.interp(frames, f, s)
    beyond = frames > f[-1]
    out[beyond] = s[-1] + (frames[beyond] - f[-1]) * (s[-1] - s[-2]) / (f[-1] - f[-2])
    return out / 60


def sample_std(ev: dict[str, np.ndarray]) -> np.ndarray:
    """The sample std (ddof = 1) of each evaluation's episodes.

    The eval CSVs in docs/results/ were written when ``return_std`` was the population std
    (ddof = 0); with n episodes the sample std is that times sqrt(n / (n - 1))."""
    n = ev["episodes"]
    return ev["return_std"] * np.sqrt(n / np.maximum(n - 1, 1))


def curve(ax, x, ev, label, colour, marker="o", band=True, linestyle="-"):
    ax.plot(x, ev["return"], linestyle, color=colour, label=label, marker=marker, markersize=3.5, linewidth=1.6)
    if band:  # spread of the 5 evaluation episodes, not of seeds
        std = sample_std(ev)
        ax.fill_between(x, ev["return"] - std, ev["return"] + std, color=colour, alpha=0.12, linewidth=0)


def band_legend(ax, **kw):
    """The legend, with one entry saying what the shading is."""
    handles, labels = ax.get_legend_handles_labels()
    handles.append(matplotlib.patches.Patch(color="gray", alpha=0.25))
    labels.append("± sample std (ddof = 1) of the 5 eval episodes")
    ax.legend(handles, labels, **kw)


def references(ax, demos=True):
    ax.axhline(PAPER_EXPERT, color="black", linestyle="--", linewidth=1,
               label=f"paper's expert ({PAPER_EXPERT:.0f})")
    if demos:
        ax.axhline(DEMOS_RETURN, color="tab:brown", linestyle="--", linewidth=1,
                   label=f"bundled demos ({DEMOS_RETURN})")


def style(ax, xlabel="frames", kilo=True):
    ax.set_xlabel(xlabel)
    ax.set_ylabel("eval return (true reward)")
    ax.set_ylim(0, 1000)
    ax.grid(alpha=0.3)
    if kilo:
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:.0f}K"))


def save(fig, name: str) -> None:
    path = IMAGES / name
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    print(path.relative_to(DOCS.parent))


def drqv2() -> None:
    fig, ax = plt.subplots(figsize=(7, 4.2))
    runs = [("seed 1 (bf16, AMX)", "drqv2_cpu_cartpole_swingup_repeat8_lr5e-4_preact1e-3_seed1_eval.csv", "tab:blue"),
            ("seed 2 (bf16, AMX, stopped at 60K)", "drqv2_cpu_cartpole_swingup_repeat8_lr5e-4_preact1e-3_seed2_eval_partial.csv",
             "tab:orange"),
            ("seed 1 (fp32, no AMX)", "drqv2_cpu_cartpole_swingup_fp32_noamx_seed1_eval.csv", "tab:purple"),
            ("seed 2 (fp32, no AMX)", "drqv2_cpu_cartpole_swingup_fp32_noamx_seed2_eval.csv", "tab:green")]
    for label, name, colour in runs:
        ev = read(name)
        curve(ax, ev["frame"], ev, label, colour)
    references(ax, demos=False)
    style(ax)
    ax.set_xlim(0, 102_000)
    ax.set_title("DrQ-v2 on the true reward, cartpole_swingup, cpu preset")
    band_legend(ax, loc="upper left", bbox_to_anchor=(0, 0.83), fontsize=9)
    save(fig, "results_drqv2_cpu_cartpole_swingup.png")


def patchail() -> None:
    fig, ax = plt.subplots(figsize=(7, 4.2))
    for seed, colour in ((0, "tab:purple"), (1, "tab:blue"), (2, "tab:cyan")):
        ev = read(f"patchail_cpu_cartpole_swingup_std12500_seed{seed}_eval.csv")
        curve(ax, ev["frame"], ev, f"PatchAIL, seed {seed}, bf16 (AMX)", colour)
    ev = read("patchail_cpu_cartpole_swingup_std12500_fp32_noamx_seed0_eval.csv")
    curve(ax, ev["frame"], ev, "seed 0, fp32 (no AMX)", "tab:purple", marker=".", band=False, linestyle="--")
    ax.axhline(400, color="gray", linestyle=":", linewidth=1, label="400")
    references(ax)
    style(ax)
    ax.set_xlim(0, 204_000)
    ax.set_title("PatchAIL from 10 demos (no reward), cartpole_swingup, cpu preset")
    band_legend(ax, loc="upper left", bbox_to_anchor=(0, 0.75), fontsize=9, ncol=2)
    save(fig, "results_patchail_cpu_cartpole_swingup.png")


def methods() -> None:
    runs = [("patchail", "patchail_cpu_cartpole_swingup_pose_w8_200k_seed1"),
            ("patchail-w", "patchail-w_cpu_cartpole_swingup_seed1"),
            ("patchail-b", "patchail-b_cpu_cartpole_swingup_seed1"),
            ("shared-enc", "shared-enc_cpu_cartpole_swingup_seed1"),
            ("indep-enc", "indep-enc_cpu_cartpole_swingup_seed1")]
    fig, (by_frames, by_time) = plt.subplots(1, 2, figsize=(12, 4.4), sharey=True)
    for method, stem in runs:
        ev, train = read(f"{stem}_eval.csv"), read(f"{stem}_train.csv")
        marker = "s" if method.endswith("-enc") else "o"  # encoder baselines vs patch methods
        curve(by_frames, ev["frame"], ev, method, COLOURS[method], marker, band=False)
        curve(by_time, minutes_at(ev["frame"], train), ev, method, COLOURS[method], marker, band=False)
    for ax in (by_frames, by_time):
        references(ax)
    style(by_frames)
    by_frames.set_xlim(0, 204_000)
    by_frames.set_title("by frames")
    style(by_time, "training wall time (minutes, one thread)", kilo=False)
    by_time.set_ylabel("")
    by_time.set_xlim(0, BUDGET_MIN + 2)
    by_time.axvline(BUDGET_MIN, color="gray", linewidth=1)
    by_time.text(BUDGET_MIN - 1, 700, f"{BUDGET_MIN}-minute budget", ha="right", va="center", color="gray",
                 fontsize=8)
    by_time.set_title("by training time")
    by_frames.legend(loc="upper left", bbox_to_anchor=(0, 0.75), fontsize=8, ncol=2)
    fig.suptitle("Five imitation methods from 10 demos, cartpole_swingup, cpu preset, seed 1")
    save(fig, "results_methods_cpu_cartpole_swingup.png")


def penalty_forms() -> None:
    fig, (curves, loss) = plt.subplots(1, 2, figsize=(12, 4.2))
    for seed, shade in ((1, 0), (2, 1)):
        one = read(f"patchail_cpu_cartpole_swingup_pose_w8_200k_seed{seed}_eval.csv")
        two = read(f"patchail_cpu_cartpole_swingup_gp_two-sided_sum_seed{seed}_eval.csv")
        curve(curves, one["frame"], one, f"one-sided, mean (cpu preset), seed {seed}",
              ("tab:blue", "tab:cyan")[shade], band=False)
        curve(curves, two["frame"], two, f"two-sided, sum, seed {seed}",
              ("tab:red", "tab:pink")[shade], "s", band=False)
        t1 = read(f"patchail_cpu_cartpole_swingup_pose_w8_200k_seed{seed}_train.csv")
        t2 = read(f"patchail_cpu_cartpole_swingup_gp_two-sided_sum_seed{seed}_train.csv")
        loss.plot(t1["frame"], t1["loss"], color=("tab:blue", "tab:cyan")[shade], linewidth=1,
                  label=f"one-sided, mean, seed {seed}")
        loss.plot(t2["frame"], t2["loss"], color=("tab:red", "tab:pink")[shade], linewidth=1,
                  label=f"two-sided, sum, seed {seed}")
    style(curves)
    curves.set_xlim(0, 204_000)
    curves.set_title("eval return")
    curves.legend(loc="upper left", fontsize=8)
    loss.axhline(np.log(4), color="gray", linestyle="--", linewidth=1, label="ln 4 (D = 1/2 everywhere)")
    loss.set_xlabel("frames")
    loss.set_ylabel("discriminator loss (Eq. 4)")
    loss.set_xlim(0, 204_000)
    loss.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v / 1000:.0f}K"))
    loss.grid(alpha=0.3)
    loss.set_title("discriminator loss")
    loss.legend(loc="lower left", fontsize=8)
    fig.suptitle("PatchAIL, cpu preset, cartpole_swingup: the two gradient-penalty forms")
    save(fig, "results_gp_forms_cpu_cartpole_swingup.png")


def episode_returns(train: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(frame, return) of each finished training episode: train.csv repeats an episode's return
    on every row until the next episode ends."""
    ok = ~np.isnan(train["episode_return"])
    frames, episodes, returns = train["frame"][ok], train["episode"][ok], train["episode_return"][ok]
    first = np.r_[True, episodes[1:] != episodes[:-1]]
    return frames[first], returns[first]


def freeway() -> None:
    fig, (evals, training) = plt.subplots(1, 2, figsize=(12, 4.2), sharey=True)
    runs = [("Dueling DQN, true reward, seed 0", "dqn_cpu_freeway_fp32_noamx_seed0", "black", "s")]
    runs += [(f"PatchAIL from 20 demos, seed {seed}", f"patchail_cpu_freeway_fp32_noamx_seed{seed}", colour, "o")
             for seed, colour in ((0, "tab:blue"), (1, "tab:cyan"))]
    for label, stem, colour, marker in runs:
        if not (RESULTS / f"{stem}_eval.csv").exists():
            continue
        ev, train = read(f"{stem}_eval.csv"), read(f"{stem}_train.csv")
        curve(evals, ev["frame"], ev, label, colour, marker, band=False)
        f, r = episode_returns(train)
        training.plot(f, r, color=colour, marker=marker, markersize=3, linewidth=1, label=label)
    for ax in (evals, training):
        ax.axhline(FREEWAY_DEMOS, color="tab:brown", linestyle="--", linewidth=1,
                   label=f"bundled demos ({FREEWAY_DEMOS})")
        ax.axhline(FREEWAY_ALWAYS_UP, color="gray", linestyle=":", linewidth=1,
                   label=f"always UP ({FREEWAY_ALWAYS_UP}, 3-game evaluations)")
        style(ax)
        ax.set_ylim(0, 34)
        ax.set_xlim(0, 404_000)
        ax.set_xlabel("emulator frames (4 per agent step)")
    evals.set_title("evaluation: greedy, mean of 3 games")
    training.set_ylabel("training game return (true reward)")
    training.set_title("training games (epsilon-greedy)")
    evals.legend(loc="upper left", fontsize=8)
    fig.suptitle("Freeway, cpu preset, fp32 (no AMX), one thread")
    save(fig, "results_freeway_cpu.png")


def current_preset() -> None:
    """The current cpu preset without AMX (fp32): DrQ-v2 and PatchAIL, on the 2.0 GHz Xeon and the AMD EPYC."""
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for seed, colour in ((0, "tab:blue"), (1, "tab:orange")):
        name = f"drqv2_cpu_cartpole_swingup_encstrides2211_seed{seed}_eval.csv"
        if (RESULTS / name).exists():
            ev = read(name)
            curve(left, ev["frame"], ev, f"DrQ-v2, seed {seed}", colour)
    left.axhline(500, color="gray", linestyle=":", linewidth=1, label="500")
    references(left, demos=False)
    style(left)
    left.set_xlim(0, 102_000)
    left.set_title("DrQ-v2 on the true reward")
    band_legend(left, loc="upper left", fontsize=9)
    sweep = "comparison/methods/cartpole_swingup/patchail"  # the 3-seed comparison's PatchAIL runs
    runs = ((0, "tab:purple", "patchail_cpu_cartpole_swingup_56px_strides2211_seed0_eval.csv"),
            *((seed, colour, f"{sweep}/seed{seed}/eval.csv")
              for seed, colour in ((1, "tab:blue"), (2, "tab:cyan"), (3, "tab:green"))))
    for seed, colour, name in runs:
        if (RESULTS / name).exists():
            ev = read(name)
            curve(right, ev["frame"], ev, f"PatchAIL, seed {seed}", colour)
    right.axhline(400, color="gray", linestyle=":", linewidth=1, label="400")
    references(right)
    style(right)
    right.set_xlim(0, 204_000)
    right.set_title("PatchAIL from 10 demos (no reward)")
    band_legend(right, loc="upper left", fontsize=9)
    fig.suptitle("cartpole_swingup, cpu preset without AMX (fp32, 2 cores): DrQ-v2 and PatchAIL seeds 0-1 on a "
                 "2.0 GHz Xeon,\nPatchAIL seeds 2-3 on an AMD EPYC (one thread each, two runs at once)", fontsize=10, y=1.04)
    save(fig, "results_cpu_preset_no_amx.png")


def rot_diagnostics() -> None:
    """ROT's eval return, soft Q-filter share and BC term over training, beside PatchAIL + BC and shared-enc + BC."""
    sweep = "comparison/bc-augmented/cartpole_swingup"
    fig, (ret, qf, bc) = plt.subplots(1, 3, figsize=(15, 4.2))
    fig.subplots_adjust(wspace=0.3)
    for seed, colour in ((1, "tab:red"), (2, "tab:orange"), (3, "tab:pink")):
        stem = f"{sweep}/rot+episodes=1/seed{seed}"
        if not (RESULTS / stem / "train.csv").exists():
            continue
        ev, train = read(f"{stem}/eval.csv"), read(f"{stem}/train.csv")
        ret.plot(ev["frame"], ev["return"], color=colour, marker="o", markersize=3, label=f"ROT, seed {seed}")
        ok = ~np.isnan(train["q_filter"])
        qf.plot(train["frame"][ok], train["q_filter"][ok], color=colour, linewidth=1, label=f"seed {seed}")
        bc.plot(train["frame"][ok], train["bc_loss"][ok], color=colour, linewidth=1, label=f"seed {seed}")
    others = (("patchail", "PatchAIL + BC", "s", None, ("tab:blue", "tab:cyan", "tab:green")),
              ("shared-enc", "shared-enc + BC", "^", 1, ("tab:gray", "tab:olive", "black")))
    for method, name, marker, width, colours in others:
        for seed, colour in enumerate(colours, start=1):
            stem = f"{sweep}/{method}+bc_weight=1.0,episodes=1/seed{seed}"
            if (RESULTS / stem / "eval.csv").exists():
                ev = read(f"{stem}/eval.csv")
                ret.plot(ev["frame"], ev["return"], color=colour, marker=marker, markersize=3, linewidth=width,
                         label=f"{name}, seed {seed}")
    ret.axhline(DEMOS_RETURN, color="tab:brown", linestyle="--", linewidth=1, label="bundled demos")
    ret.set_ylabel("eval return (true reward)")
    ret.set_title("eval return, from 1 demo")
    qf.set_ylabel("λ: share of replay states, Q(s, π_BC(s)) > Q(s, π(s))", fontsize=9)
    qf.set_title("soft Q-filter λ (the BC term's weight)")
    bc.set_ylabel("−mean log N(a_E; μ(s_E), 0.1)", fontsize=9)
    bc.set_title("BC term of the actor loss")
    for ax in (ret, qf, bc):
        ax.set_xlabel("frames")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle("ROT on cartpole_swingup, cpu preset: 10 000 BC steps, then OT rewards at a fixed std of 0.1",
                 y=1.02)
    save(fig, "results_rot_diagnostics.png")


if __name__ == "__main__":
    IMAGES.mkdir(exist_ok=True)
    drqv2()
    patchail()
    methods()
    penalty_forms()
    freeway()
    current_preset()
    rot_diagnostics()
