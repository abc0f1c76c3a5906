"""Replay at the paper's scale: checkpoint size and time with the steps inside the checkpoint
(the buffer in memory) against the steps in the run directory's chunk files, and the resident
memory of a 1M-step replay after 100K steps. Prints a Markdown table.

    .venv/bin/python benchmarks/replay_scaling.py                    # 150K steps, 84 px (about 3 GB on disk)
    .venv/bin/python benchmarks/replay_scaling.py --steps 20000      # a quicker look

Both layouts hold the same steps of random 84x84 frames (a real run's frames compress no
differently here: checkpoints are not compressed). Timings include the fsync of the checkpoint
and, for the chunk files, the flush of the memory-mapped steps written since the last one.
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from patchail.data import ReplayBuffer
from patchail.hardware import cpu_info
from patchail.training.checkpoint import save_checkpoint


def rss_mb() -> float:
    """Resident memory of this process (VmRSS), MiB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def fill(buf: ReplayBuffer, steps: int, size: int, seed: int = 0) -> None:
    """``steps`` steps of random frames in episodes of 500 steps (a DMC episode at repeat 2)."""
    rng = np.random.default_rng(seed)
    pool = rng.integers(0, 256, (64, 9, size, size), dtype=np.uint8)  # random frames, cheap to make
    action = np.zeros(buf.action_dim, np.float32)
    for i in range(steps):
        if i % 501 == 0:
            buf.add_first(pool[i % 64])
        else:
            buf.add(action, 0.0, pool[i % 64], False)


def checkpoint_cost(buf: ReplayBuffer, path: Path) -> tuple[float, float]:
    """``(seconds, MiB)`` of writing a checkpoint holding ``buf.state_dict()``."""
    t = time.perf_counter()
    buf.flush()
    save_checkpoint(path, {"replay": buf.state_dict()})
    buf.committed()
    return time.perf_counter() - t, path.stat().st_size / 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=150_000, help="replay steps at the checkpoint")
    parser.add_argument("--size", type=int, default=84, help="image size")
    parser.add_argument("--rss-steps", type=int, default=100_000, help="steps before the memory reading")
    parser.add_argument("--dir", help="scratch directory (default: a temporary one)")
    args = parser.parse_args()
    root = Path(args.dir or tempfile.mkdtemp(prefix="patchail-replay-"))
    rows = []
    try:
        for layout in ("steps in the checkpoint (in memory)", "steps in chunk files (run directory)"):
            on_disk = "files" in layout
            work = root / ("disk" if on_disk else "mem")
            work.mkdir(parents=True, exist_ok=True)
            buf = ReplayBuffer(1_000_000, (3, args.size, args.size), 6, storage=work / "replay" if on_disk else None)
            fill(buf, args.steps, args.size)
            seconds, mib = checkpoint_cost(buf, work / "checkpoint.pt")
            rows.append((layout, args.steps, mib, seconds))
            del buf
            shutil.rmtree(work)
        before = rss_mb()
        buf = ReplayBuffer(1_000_000, (3, args.size, args.size), 6, storage=root / "rss" / "replay")
        fill(buf, args.rss_steps, args.size, seed=1)
        for _ in range(20):
            buf.sample(256, pairs=True)
        after = rss_mb()
        store = sum(p.stat().st_blocks * 512 for p in (root / "rss" / "replay").iterdir()) / 2**20
    finally:
        shutil.rmtree(root, ignore_errors=True)
    print(f"\nMachine: {cpu_info().describe()}, {os.cpu_count()} cores, torch {torch.__version__}\n")
    print("| replay layout | replay steps | checkpoint MiB | checkpoint s |")
    print("|---|---|---|---|")
    for layout, steps, mib, seconds in rows:
        print(f"| {layout} | {steps:,} | {mib:.3g} | {seconds:.3g} |")
    print(f"| ratio (chunk files / in the checkpoint) | | {rows[1][2] / rows[0][2]:.2g} | {rows[1][3] / rows[0][3]:.2g} |")
    print(f"\n1,000,000-step replay ({args.size} px) after {args.rss_steps:,} steps and 20 batches of 256: resident "
          f"memory +{after - before:,.0f} MiB, chunk files {store:,.0f} MiB on disk "
          f"(the whole capacity would be {1_000_000 * buf.bytes_per_transition() / 2**20:,.0f} MiB)")


if __name__ == "__main__":
    main()
