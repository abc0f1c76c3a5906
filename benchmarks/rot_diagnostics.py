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

QUANTITIES = (("q_filter", "Q-filter λ (share of replay states where the clone's action has the higher Q)",
               "Q-filter λ"),
              ("bc_loss", "BC term −log N", "BC term −log N"),
              ("batch_reward", "OT reward per step (sampled batches)", "OT reward per step"))


def window_means(rows: list[dict[str, str]], key: str, edges: list[int]) -> list[float]:
    """Mean of ``key`` over the rows with ``edges[i] < frame <= edges[i + 1]`` (NaN where none)."""
    means = []
    for lo, hi in zip(edges, edges[1:]):
        values = [float(r[key]) for r in rows
                  if lo < int(r["frame"]) <= hi and r.get("q_filter", "") not in ("", "nan") and r.get(key, "") != ""]
        means.append(sum(values) / len(values) if values else math.nan)
    return means


def table(run: Path, edges: list[int]) -> str:
    """The markdown table of every ``seed*/train.csv`` under ``run``."""
    def kilo(f: int) -> str:
        return f"{f / 1000:g}K" if f else "0"

    header = "| seed | quantity | " + " | ".join(f"{kilo(lo)}-{kilo(hi)}" for lo, hi in zip(edges, edges[1:])) + " |"
    lines = [header, "|" + "---|" * (2 + len(edges) - 1)]
    seeds = sorted(run.glob("seed*/train.csv"), key=lambda p: int(p.parent.name[4:]))
    if not seeds:
        raise SystemExit(f"rot_diagnostics: no seed*/train.csv under {run}")
    for n, path in enumerate(seeds):
        rows = list(csv.DictReader(open(path)))
        missing = [k for k, _, _ in QUANTITIES if rows and k not in rows[0]]
        if missing:
            raise SystemExit(f"rot_diagnostics: {path} has no column {', '.join(missing)} (not a rot run?)")
        for key, long_name, short_name in QUANTITIES:
            cells = " | ".join("—" if math.isnan(m) else f"{m:.3f}".replace("-", "−") for m in window_means(rows, key, edges))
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
    except ValueError:
        raise SystemExit(f"rot_diagnostics: --windows expects comma-separated frame counts, got {args.windows!r}")
    if len(edges) < 2 or edges != sorted(edges):
        raise SystemExit(f"rot_diagnostics: --windows needs at least two increasing frame counts, got {args.windows!r}")
    print(table(args.run, edges))


if __name__ == "__main__":
    main(sys.argv[1:])
