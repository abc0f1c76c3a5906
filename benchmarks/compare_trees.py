"""One imitation update of the `cpu` preset, timed part by part in two source trees, alternating.

    git worktree add /tmp/before <commit>      # or: mkdir /tmp/before; git archive <commit> | tar -x -C /tmp/before
    .venv/bin/python benchmarks/compare_trees.py /tmp/before/src src --precision fp32
    ONEDNN_MAX_CPU_ISA=AVX512_CORE .venv/bin/python benchmarks/compare_trees.py ...   # a CPU without AMX

Each round runs one fresh process per tree (``benchmarks/bench.py``'s
``patchail_update_parts_ms`` with that tree on ``PYTHONPATH``), the trees' order swapped every
other round; the table keeps each part's fastest time per tree over the rounds, because the
machine's speed drifts, and gives the ratio after / before measured in this run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
CHILD = ("import json, sys, torch; import bench; torch.set_num_threads({threads}); "
         "print(json.dumps(bench.patchail_update_parts_ms('cpu', {precision!r}, {reps})))")


def measure(src: Path, precision: str, threads: int, reps: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(src), str(HERE)]), "OMP_NUM_THREADS": str(threads)}
    code = CHILD.format(threads=threads, precision=precision, reps=reps)
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"compare_trees: the run with {src} failed:\n{out.stderr.strip()[-2000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path, help="the older tree's src directory")
    parser.add_argument("after", type=Path, help="the newer tree's src directory")
    parser.add_argument("--precision", choices=["fp32", "bf16"], default="fp32")
    parser.add_argument("--threads", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--rounds", type=int, default=3, help="alternations; each tree keeps its best")
    parser.add_argument("--reps", type=int, default=5, help="timed calls per part and process (median)")
    args = parser.parse_args()
    for src in (args.before, args.after):
        if not (src / "patchail" / "__init__.py").is_file():
            parser.error(f"{src} is not a source directory with a patchail package")
    best: dict[str, dict[str, float]] = {"before": {}, "after": {}}
    for r in range(args.rounds):
        for name in (("before", "after") if r % 2 == 0 else ("after", "before")):
            parts = measure(getattr(args, name), args.precision, args.threads, args.reps)
            for part, ms in parts.items():
                best[name][part] = min(best[name].get(part, ms), ms)
            print(f"  round {r + 1}, {name}: " + ", ".join(f"{k} {v:.1f}" for k, v in parts.items()), file=sys.stderr)

    from patchail.hardware import cpu_info

    print(f"\nMachine: {cpu_info().describe()}, {os.cpu_count()} cores, {args.threads} threads, "
          f"{args.precision}, python {platform.python_version()}; fastest of {args.rounds} alternating rounds\n")
    print(f"| part of one update | before ({args.before}) ms | after ({args.after}) ms | after / before |")
    print("|---|---|---|---|")
    for part, before in best["before"].items():
        after = best["after"][part]
        print(f"| {part} | {before:.1f} | {after:.1f} | {after / before:.2f}x |")


if __name__ == "__main__":
    main()
