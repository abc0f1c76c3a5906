"""Keep the small files of a sweep's finished runs, so `patchail report` can be run on them later.

    python benchmarks/archive_runs.py SWEEP_DIR ARCHIVE_DIR   # keep the finished runs
    python benchmarks/archive_runs.py ARCHIVE_DIR SWEEP_DIR   # put them back before resuming a sweep

A finished run's results are its `config.json`, `status.json`, `eval.csv` and `train.csv` (a few
tens of KB); its checkpoint and replay (hundreds of MB) are not needed to report it. The archive
keeps the sweep's layout (`task/method[+variant]/seedS`), so `patchail report ARCHIVE_DIR` gives
the same table as the sweep directory, and copying them back lets `patchail sweep` skip them.
Unfinished runs are never copied: their files would be half a run.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

from patchail.experiments.sweep import run_status

FILES = ("config.json", "status.json", "eval.csv", "train.csv")


def finished_runs(root: Path) -> list[Path]:
    """Run directories under ``root`` whose ``status.json`` says finished, sorted."""
    return sorted(p.parent for p in root.rglob("config.json") if run_status(p.parent) == "finished")


def copy_runs(src: Path, dst: Path) -> list[str]:
    """Copy each finished run's :data:`FILES` from ``src`` to the same place under ``dst``."""
    copied = []
    for run in finished_runs(src):
        target = dst / run.relative_to(src)
        if all((target / n).is_file() and (target / n).read_bytes() == (run / n).read_bytes()
               for n in ("status.json", "eval.csv")):
            continue  # already kept; a run trained further since (a raised --frames) is copied again
        target.mkdir(parents=True, exist_ok=True)
        # status.json last: a copy cut short is not taken for a finished run
        for name in sorted(FILES, key=lambda n: n == "status.json"):
            if (run / name).is_file():
                shutil.copy2(run / name, target / name)
        copied.append(str(run.relative_to(src)))
    return copied


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("src", type=Path)
    p.add_argument("dst", type=Path)
    args = p.parse_args(argv)
    if not args.src.is_dir():
        print(f"archive_runs: {args.src}: not a directory", file=sys.stderr)
        return 2
    copied = copy_runs(args.src, args.dst)
    print(f"copied {len(copied)} finished runs from {args.src} to {args.dst}")
    for name in copied:
        print(f"  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
