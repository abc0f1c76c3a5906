"""Return under a visual shift beside the same method's return without it, and the fraction it
keeps: the table of docs/results.md's visual-shift section, from kept runs.

    .venv/bin/python benchmarks/shift_table.py --shift background-medium --compare patches,mean \\
        'patches@docs/results/comparison/same_cpu/cartpole_swingup/patchail@docs/results/comparison/shift_background-medium/cartpole_swingup/patchail' \\
        'mean@docs/results/comparison/equal_input/cartpole_swingup/patchail+disc_output=mean@docs/results/comparison/shift_background-medium/cartpole_swingup/patchail+disc_output=mean'

Each row is ``NAME@UNSHIFTED@SHIFTED``: two directories of ``seed<N>/`` run directories (run
directories of a sweep hold ``=`` and ``,``, so ``@`` parts them). A row's cell is the mean of its
runs' final returns (each the mean of the run's last N evaluations) ± their sample std (ddof = 1);
*kept* is the shifted cell's mean over the unshifted cell's mean. Welch's t is given for each row
(shifted against unshifted: did the shift cost return?) and, with ``--compare A,B``, for row A's
shifted runs against row B's. The CPUs and precisions of the runs are printed under the table; a
row whose runs differ in precision is refused (one precision per table).
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass
from pathlib import Path

from compare_final import finished_runs  # benchmarks/ is on sys.path when this script runs

from patchail.experiments.report import Run
from patchail.stats import format_mean_std, mean_std, welch_t


@dataclass
class Row:
    name: str
    unshifted: dict[str, float]  # seed directory -> final return
    shifted: dict[str, float]

    def kept(self) -> float:
        """The shifted cell's mean over the unshifted cell's mean (NaN where that mean is 0)."""
        base = mean_std(self.unshifted.values())[0]
        return mean_std(self.shifted.values())[0] / base if base else math.nan


def parse_row(text: str) -> tuple[str, Path, Path]:
    """``NAME@UNSHIFTED@SHIFTED`` -> its three parts; a one-line exit where it has not three."""
    parts = text.split("@")
    if len(parts) != 3 or not all(parts):
        raise SystemExit(f"shift_table: a row is NAME@UNSHIFTED_DIR@SHIFTED_DIR, got {text!r}")
    return parts[0], Path(parts[1]), Path(parts[2])


def machines_line(name: str, which: str, runs: list[Run]) -> str:
    cpus = ", ".join(dict.fromkeys(f"{r.machine.cpu} [{r.machine.flags}]" for r in runs))
    precisions = sorted({r.machine.precision for r in runs})
    if len(precisions) > 1:
        raise SystemExit(f"shift_table: row {name!r}, {which}: its runs mix precisions ({', '.join(precisions)}); "
                         "one precision per table")
    return f"{name}, {which}: {len(runs)} run{'' if len(runs) == 1 else 's'}, {precisions[0]}, on {cpus}"


def welch_text(a, b) -> str:
    if min(len(a), len(b)) < 2:
        return "no Welch's t: a cell has a single run"
    t, dof, p = welch_t(a, b)
    return f"t = {t:.2f}, {dof:.1f} dof, p = {p:.3f}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rows", nargs="+", help="NAME@UNSHIFTED_DIR@SHIFTED_DIR")
    p.add_argument("--shift", default="shifted", help="the shift's name, the shifted column's title")
    p.add_argument("--compare", default="", help="A,B: Welch's t of row A's shifted runs against row B's")
    p.add_argument("--last", type=int, default=3, help="evaluations averaged per run (default 3)")
    args = p.parse_args(argv)
    rows, notes = [], []
    for text in args.rows:
        name, unshifted_dir, shifted_dir = parse_row(text)
        cells = {}
        for which, cell in (("unshifted", unshifted_dir), (args.shift, shifted_dir)):
            runs = finished_runs(cell, args.last)
            notes.append(machines_line(name, which, runs))
            cells[which] = {r.name: r.last(args.last) for r in runs}
        rows.append(Row(name, cells["unshifted"], cells[args.shift]))
    by_name = {r.name: r for r in rows}
    compare = [c for c in args.compare.split(",") if c]
    if compare and (len(compare) != 2 or not all(c in by_name for c in compare)):
        raise SystemExit(f"shift_table: --compare wants two row names of {', '.join(by_name)}, got {args.compare!r}")

    print(f"| method | unshifted | {args.shift} | kept | Welch's t, {args.shift} minus unshifted |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r.name} | {format_mean_std(*mean_std(r.unshifted.values()))} "
              f"| {format_mean_std(*mean_std(r.shifted.values()))} | {r.kept():.2f} "
              f"| {welch_text(list(r.shifted.values()), list(r.unshifted.values()))} |")
    print(f"\nfinal return: each run's mean of its last {args.last} evaluations; mean ± sample std (ddof = 1) "
          "over runs; kept: shifted mean / unshifted mean")
    for r in rows:
        print(f"{r.name}: unshifted " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(r.unshifted.items()))
              + f"; {args.shift} " + ", ".join(f"{k} {v:.1f}" for k, v in sorted(r.shifted.items())))
    for line in notes:
        print(line)
    if compare:
        a, b = (by_name[c] for c in compare)
        print(f"\nWelch's t, {a.name} minus {b.name}, {args.shift}: "
              f"{welch_text(list(a.shifted.values()), list(b.shifted.values()))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
