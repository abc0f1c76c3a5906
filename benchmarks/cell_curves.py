"""Learning curves of chosen cells from several kept result directories, on one axis.

`patchail report DIR` plots the rows of one directory. A comparison across tables (the patch
discriminator of one directory against a variant kept in another) names each cell as
``DIR=LABEL`` (the row label `patchail report` gives it) and, after ``@``, the name the legend
shows:

    python benchmarks/cell_curves.py --task cartpole_swingup --out docs/images/equal_input_pose.png \
        'docs/results/comparison/methods=patchail@patches (pose)' \
        'docs/results/comparison/equal_input=patchail+disc_output=mean@mean (pose)'

Writes OUT (PNG) and the same figure as SVG beside it; the mean over seeds, shaded ± the sample
std (ddof = 1), as `patchail report` draws it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from patchail.experiments.report import ReportError, collect_runs, group_runs, plot_task


def parse_cell(text: str) -> tuple[Path, str, str]:
    """``DIR=LABEL[@NAME]`` -> ``(DIR, LABEL, NAME)``; NAME defaults to LABEL."""
    directory, sep, rest = text.partition("=")
    if not sep or not rest:
        raise SystemExit(f"cell_curves: a cell is DIR=LABEL[@NAME], got {text!r}")
    label, _, name = rest.partition("@")
    return Path(directory), label, name or label


def cell_group(directory: Path, label: str, name: str, task: str):
    """The group of ``label`` on ``task`` among the runs under ``directory``, renamed ``name``."""
    groups = group_runs(collect_runs(directory))
    if (task, label) not in groups:
        have = sorted(lab for t, lab in groups if t == task)
        raise SystemExit(f"cell_curves: {directory} has no row {label!r} on {task} (rows: {', '.join(have) or 'none'})")
    return dataclasses.replace(groups[task, label], label=name)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cells", nargs="+", help="DIR=LABEL[@NAME]: a row of the runs kept under DIR")
    parser.add_argument("--task", required=True, help="the task of every cell")
    parser.add_argument("--out", type=Path, required=True, help="PNG to write (an SVG is written beside it)")
    args = parser.parse_args(argv)
    try:
        groups = [cell_group(*parse_cell(c), args.task) for c in args.cells]
        png, svg = plot_task(args.task, groups)
    except ReportError as err:
        raise SystemExit(f"cell_curves: {err}") from None
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_bytes(png)
    args.out.with_suffix(".svg").write_bytes(svg)
    for g in groups:
        print(f"{g.label}: {len(g.runs)} runs")
    print(f"wrote {args.out} and {args.out.with_suffix('.svg')}")


if __name__ == "__main__":
    main(sys.argv[1:])
