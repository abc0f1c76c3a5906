"""Two rows of kept runs compared by their final returns (each run's mean of its last N
evaluations): each run's value, each row's mean ± sample std (ddof = 1), and Welch's t-test.

    .venv/bin/python benchmarks/compare_final.py \
        docs/results/comparison/methods/cartpole_swingup/patchail \
        docs/results/comparison/bf16_cartpole/cartpole_swingup/patchail
Each argument is a row: a directory holding ``seed<N>/`` run directories (or one run).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from patchail.experiments.report import Run, collect_runs
from patchail.stats import format_mean_std, mean_std, welch_t


def finished_runs(row: Path, last: int) -> list[Run]:
    """The runs under ``row``, each finished with ``last`` evaluations; a one-line exit otherwise."""
    runs = collect_runs(row)
    if not runs:
        raise SystemExit(f"{row}: no runs")
    for run in runs:
        if run.state != "finished" or run.last(last) is None:
            raise SystemExit(f"{row / run.name}: not finished ({run.state}), so it has no final return")
    return runs


def final_returns(row: Path, last: int) -> dict[str, float]:
    """``{seed directory: final return}`` of the finished runs under ``row``."""
    return {run.name: run.last(last) for run in finished_runs(row, last)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("a", type=Path)
    p.add_argument("b", type=Path)
    p.add_argument("--last", type=int, default=3, help="evaluations averaged per run (default 3)")
    args = p.parse_args(argv)
    rows = {row: final_returns(row, args.last) for row in (args.a, args.b)}
    print(f"| row | runs (final return: mean of the last {args.last} evaluations) | mean ± sample std |")
    print("|---|---|---|")
    for row, values in rows.items():
        runs = ", ".join(f"{name} {v:.1f}" for name, v in sorted(values.items()))
        print(f"| {row} | {runs} | {format_mean_std(*mean_std(values.values()))} |")
    if min(len(v) for v in rows.values()) < 2:
        print("\nno Welch's t: a row has a single run, so no spread")
        return 0
    t, dof, p_value = welch_t(rows[args.a].values(), rows[args.b].values())
    print(f"\nWelch's t (first row minus second): t = {t:.2f}, {dof:.1f} degrees of freedom, two-sided p = {p_value:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
