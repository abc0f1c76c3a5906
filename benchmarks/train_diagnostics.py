"""A method's training diagnostics over frame windows, as the markdown tables of docs/results.md.

For each finished or running seed of a run directory (``.../<method>``, holding ``seed<N>/``), the
mean of the logged ``train.csv`` rows in each frame window of one set of quantities:

* ``rot`` (section 6): the soft Q-filter ``q_filter``, the BC term ``bc_loss``
  (-mean log N(a_E; mu(s_E), 0.1) on demo states) and ``batch_reward`` (the OT reward per step of
  the sampled batches);
* ``discriminator`` (section 7): the discriminator's accuracy on the demo's and on the agent's
  samples (a patch logit > 0 counts as "demo"), their mean logits, and the mean reward it gives the
  agent's sampled transitions (the aggregated reward summed, discounted, over their n steps).

Rows logged before the first update (the set's first quantity empty) are left out.

    python benchmarks/train_diagnostics.py --quantities rot \
        docs/results/comparison/bc-augmented/cartpole_swingup/rot+episodes=1 --windows 0,50000,100000,150000,200000
    python benchmarks/train_diagnostics.py --quantities discriminator \
        docs/results/comparison/methods_walker_stand/walker_stand/patchail
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from patchail.io import read_csv

#: Each set: (column of train.csv, its name in the first seed's rows, its short name after).
QUANTITY_SETS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "rot": (("q_filter", "Q-filter λ (share of replay states where the clone's action has the higher Q)",
             "Q-filter λ"),
            ("bc_loss", "BC term −log N", "BC term −log N"),
            ("batch_reward", "OT reward per step (sampled batches)", "OT reward per step")),
    "discriminator": (("expert_acc", "accuracy on the demo's samples", "demo accuracy"),
                      ("agent_acc", "accuracy on the agent's samples", "agent accuracy"),
                      ("expert_logit", "mean logit, demo", "logit, demo"),
                      ("agent_logit", "mean logit, agent", "logit, agent"),
                      ("reward", "n-step reward per transition (sampled batches)", "n-step reward")),
}


def window_means(rows: list[dict[str, str]], key: str, edges: list[int], updated: str) -> list[float]:
    """Mean of ``key`` over the rows with ``edges[i] < frame <= edges[i + 1]`` and a value of
    ``updated`` (the column that is empty before the first update); NaN where none."""
    means = []
    for lo, hi in zip(edges, edges[1:]):
        values = [float(r[key]) for r in rows
                  if lo < float(r["frame"]) <= hi and r.get(updated) not in (None, "", "nan") and r.get(key)]
        means.append(sum(values) / len(values) if values else math.nan)
    return means


def read_rows(path: Path, quantities: str) -> list[dict[str, str]]:
    """The rows of a ``train.csv`` with the columns of set ``quantities`` (a one-line error otherwise)."""
    try:
        rows = read_csv(path)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise SystemExit(f"train_diagnostics: cannot read {path}: {err}") from None
    if not rows:
        raise SystemExit(f"train_diagnostics: {path} has no rows")
    missing = [k for k in ("frame", *(q for q, _, _ in QUANTITY_SETS[quantities])) if k not in rows[0]]
    if missing:
        raise SystemExit(f"train_diagnostics: {path} has no column {', '.join(missing)} "
                         f"(not a run that logs the {quantities} quantities?)")
    return rows


def table(run: Path, edges: list[int], quantities: str = "rot") -> str:
    """The markdown table of set ``quantities`` for every ``seed<N>/train.csv`` under ``run``."""
    def kilo(f: int) -> str:
        return f"{f / 1000:g}K" if f else "0"

    header = "| seed | quantity | " + " | ".join(f"{kilo(lo)}-{kilo(hi)}" for lo, hi in zip(edges, edges[1:])) + " |"
    lines = [header, "|" + "---|" * (2 + len(edges) - 1)]
    seeds = sorted((p for p in run.glob("seed*/train.csv") if p.parent.name[4:].isdigit()),
                   key=lambda p: int(p.parent.name[4:]))
    if not seeds:
        raise SystemExit(f"train_diagnostics: no seed<N>/train.csv under {run}")
    for n, path in enumerate(seeds):
        rows = read_rows(path, quantities)
        chosen = QUANTITY_SETS[quantities]
        for key, long_name, short_name in chosen:
            try:
                means = window_means(rows, key, edges, updated=chosen[0][0])
            except (ValueError, TypeError) as err:
                raise SystemExit(f"train_diagnostics: {path}: a value of frame or {key} is not a number ({err})") from None
            cells = " | ".join("—" if math.isnan(m) else f"{m:.3f}".replace("-", "−") for m in means)
            lines.append(f"| {path.parent.name[4:]} | {long_name if n == 0 else short_name} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a method's run directory holding seed*/train.csv")
    parser.add_argument("--quantities", choices=sorted(QUANTITY_SETS), default="rot",
                        help="which set of logged quantities to average (default: rot)")
    parser.add_argument("--windows", default="0,50000,100000,150000,200000",
                        help="frame edges of the windows, comma-separated")
    args = parser.parse_args(argv)
    try:
        edges = [int(float(x)) for x in args.windows.split(",")]
    except (ValueError, OverflowError):
        raise SystemExit(f"train_diagnostics: --windows expects comma-separated frame counts, got {args.windows!r}") from None
    if len(edges) < 2 or any(hi <= lo for lo, hi in zip(edges, edges[1:])):
        raise SystemExit(f"train_diagnostics: --windows needs at least two increasing frame counts, got {args.windows!r}")
    print(table(args.run, edges, args.quantities))


if __name__ == "__main__":
    main(sys.argv[1:])
