"""ROT's diagnostics over training, as the markdown table of docs/results.md section 6.

For each finished or running seed of a ROT run directory (``.../rot+episodes=1``), the mean of the
logged ``train.csv`` rows in each frame window of the soft Q-filter ``q_filter``, the BC term
``bc_loss`` (-mean log N(a_E; mu(s_E), 0.1) on demo states) and ``batch_reward`` (the OT reward per
step of the sampled batches). Rows logged before the first update (empty ``q_filter``) are left out.

    python benchmarks/rot_diagnostics.py docs/results/comparison/bc-augmented/cartpole_swingup/rot+episodes=1 \
        --windows 0,50000,100000,150000,200000
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

from patchail.io import read_csv

QUANTITIES = (("q_filter", "Q-filter λ (share of replay states where the clone's action has the higher Q)",
               "Q-filter λ"),
              ("bc_loss", "BC term −log N", "BC term −log N"),
              ("batch_reward", "OT reward per step (sampled batches)", "OT reward per step"))


def window_means(rows: list[dict[str, str]], key: str, edges: list[int]) -> list[float]:
    """Mean of ``key`` over the rows with ``edges[i] < frame <= edges[i + 1]`` (NaN where none)."""
    means = []
    for lo, hi in zip(edges, edges[1:]):
        values = [float(r[key]) for r in rows
                  if lo < float(r["frame"]) <= hi and r.get("q_filter") not in (None, "", "nan") and r.get(key)]
        means.append(sum(values) / len(values) if values else math.nan)
    return means


def read_rows(path: Path) -> list[dict[str, str]]:
    """The rows of a ``train.csv`` with the columns this table needs (a one-line error otherwise)."""
    try:
        rows = read_csv(path)
    except (OSError, UnicodeDecodeError, csv.Error) as err:
        raise SystemExit(f"rot_diagnostics: cannot read {path}: {err}") from None
    if not rows:
        raise SystemExit(f"rot_diagnostics: {path} has no rows")
    missing = [k for k in ("frame", *(q for q, _, _ in QUANTITIES)) if k not in rows[0]]
    if missing:
        raise SystemExit(f"rot_diagnostics: {path} has no column {', '.join(missing)} (not a rot run?)")
    return rows


def table(run: Path, edges: list[int]) -> str:
    """The markdown table of every ``seed<N>/train.csv`` under ``run``."""
    def kilo(f: int) -> str:
        return f"{f / 1000:g}K" if f else "0"

    header = "| seed | quantity | " + " | ".join(f"{kilo(lo)}-{kilo(hi)}" for lo, hi in zip(edges, edges[1:])) + " |"
    lines = [header, "|" + "---|" * (2 + len(edges) - 1)]
    seeds = sorted((p for p in run.glob("seed*/train.csv") if p.parent.name[4:].isdigit()),
                   key=lambda p: int(p.parent.name[4:]))
    if not seeds:
        raise SystemExit(f"rot_diagnostics: no seed<N>/train.csv under {run}")
    for n, path in enumerate(seeds):
        rows = read_rows(path)
        for key, long_name, short_name in QUANTITIES:
            try:
                means = window_means(rows, key, edges)
            except (ValueError, TypeError) as err:
                raise SystemExit(f"rot_diagnostics: {path}: a value of frame or {key} is not a number ({err})") from None
            cells = " | ".join("—" if math.isnan(m) else f"{m:.3f}".replace("-", "−") for m in means)
            lines.append(f"| {path.parent.name[4:]} | {long_name if n == 0 else short_name} | {cells} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("run", type=Path, help="a ROT run directory holding seed*/train.csv")
    parser.add_argument("--windows", default="0,50000,100000,150000,200000",
                        help="frame edges of the windows, comma-separated")
    args = parser.parse_args(argv)
    try:
        edges = [int(float(x)) for x in args.windows.split(",")]
    except (ValueError, OverflowError):
        raise SystemExit(f"rot_diagnostics: --windows expects comma-separated frame counts, got {args.windows!r}") from None
    if len(edges) < 2 or any(hi <= lo for lo, hi in zip(edges, edges[1:])):
        raise SystemExit(f"rot_diagnostics: --windows needs at least two increasing frame counts, got {args.windows!r}")
    print(table(args.run, edges))


if __name__ == "__main__":
    main(sys.argv[1:])
