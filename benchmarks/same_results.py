"""Do two source trees train the same runs? One smoke run per method in each tree, same seed,
then their eval.csv and train.csv compared value by value.

    git worktree add /tmp/before <commit>      # or: mkdir /tmp/before; git archive <commit> | tar -x -C /tmp/before
    .venv/bin/python benchmarks/same_results.py /tmp/before/src src
    .venv/bin/python benchmarks/same_results.py /tmp/before/src src --methods rl patchail --set disc_pair=true

Each run is a fresh process with its tree first on ``PYTHONPATH``, one thread. A refactoring
that changes no result prints ``same`` for every method; the script exits 1 otherwise. Columns
that measure time (``fps``, ``elapsed_s``) are left out of the comparison.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

METHODS = ("rl", "patchail", "patchail-w", "patchail-b", "shared-enc", "indep-enc", "bc", "rot")
TIMING_COLUMNS = {"fps", "elapsed_s"}


def run(src: Path, method: str, out: Path, task: str, seed: int, sets: list[str]) -> None:
    command = (["rl"] if method == "rl" else ["train", "--method", method]) + [
        "--task", task, "--preset", "smoke", "--seed", str(seed), "--out", str(out), "--no-progress"]
    for item in sets:
        command += ["--set", item]
    env = {**os.environ, "PYTHONPATH": str(src.resolve()), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "patchail.cli", *command, "--set", "num_threads=1"], env=env,
                          capture_output=True, text=True, timeout=900)
    if proc.returncode != 0:
        raise SystemExit(f"{src} {method}: exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:]}")


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return [{k: v for k, v in row.items() if k not in TIMING_COLUMNS} for row in csv.DictReader(f)]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="the src/ directory of the first tree")
    parser.add_argument("after", type=Path, help="the src/ directory of the second tree")
    parser.add_argument("--methods", nargs="+", default=list(METHODS))
    parser.add_argument("--task", default="cartpole_swingup")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--set", action="append", default=[], help="config override of every run")
    args = parser.parse_args()
    differ = 0
    with tempfile.TemporaryDirectory() as tmp:
        for method in args.methods:
            outs = [Path(tmp) / f"{method}_{i}" for i in (0, 1)]
            for src, out in zip((args.before, args.after), outs):
                run(src, method, out, args.task, args.seed, args.set)
            verdicts = []
            for name in ("eval.csv", "train.csv"):
                a, b = (rows(out / name) for out in outs)
                verdicts.append(f"{name} {'same' if a == b else 'DIFFERS'} ({len(a)} rows)")
                differ += a != b
            print(f"{method:12s} " + ", ".join(verdicts), flush=True)
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
