"""Three exact speed-ups of a CPU update, each against its absence, measured in one run.

    .venv/bin/python benchmarks/cpu_speedups.py              # 3 rounds on every core
    .venv/bin/python benchmarks/cpu_speedups.py --rounds 5 --threads 1

* ``keep_freed_memory`` (config key, on by default): glibc serves large tensor buffers from the
  heap and keeps them for reuse, instead of mapping fresh pages for every activation. The
  allocator's state belongs to a process, so each round starts one process per setting.
* The encoder's in-place ReLUs, against out-of-place ones (the same process, toggled).
* A replay batch with pairs takes ``obs`` and ``next_obs`` as views of its n-step sequence,
  instead of gathering those two stacks again from the frame files.

The update is one PatchAIL and one DrQ-v2 update of the ``cpu`` preset in fp32, on random
batches. None of these changes a single number of a run (tests/test_agent.py, tests/test_replay.py).
"""

from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from bench import rounds_args, timeit

HERE = Path(__file__).resolve().parent

_CHILD = r"""
import json, sys, time
import torch
sys.path.insert(0, {here!r})
from bench import imitation_batches, random_replay_batch, timeit
from patchail.agents import DrQV2Agent, make_agent
from patchail.agents import make_config
from patchail.hardware import keep_freed_memory
if {keep}:
    assert keep_freed_memory()
torch.set_num_threads({threads})
cfg = make_config("cpu", method="patchail", precision="fp32", device="cpu")
agent = make_agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 1, cfg)
batch = imitation_batches(cfg, cfg.batch_size, 1)
rl_cfg = make_config("cpu", precision="fp32", device="cpu")
shape = (3 * rl_cfg.frame_stack, rl_cfg.image_size, rl_cfg.image_size)
rl = DrQV2Agent(shape, 1, rl_cfg)
rl_batch = random_replay_batch(rl_cfg.batch_size, shape, 1)
relus = [m for a in (agent.learner, rl) for m in a.encoder.modules() if isinstance(m, torch.nn.ReLU)]
out = {{}}
for inplace in (True, False):
    for m in relus:
        m.inplace = inplace
    out[f"patchail inplace={{inplace}}"] = 1000 * timeit(lambda: agent.update(batch, 10_000), {reps}, warmup=1)
    out[f"drqv2 inplace={{inplace}}"] = 1000 * timeit(lambda: rl.update(rl_batch, 10_000), {reps}, warmup=1)
print(json.dumps(out))
"""


def update_times(keep: bool, threads: int, reps: int) -> dict[str, float]:
    """One child process: update times (ms) with the allocator setting ``keep``, ReLUs both ways."""
    code = _CHILD.format(here=str(HERE), keep=keep, threads=threads, reps=reps)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def replay_sample_ms(reps: int) -> tuple[float, float, int]:
    """A cpu-preset PatchAIL replay batch (128 transitions with pairs): ms to assemble it, ms of
    the two stack gathers the views replace, and the image size."""
    from patchail.agents import make_config
    from patchail.data import ReplayBuffer

    cfg = make_config("cpu", method="patchail")
    size = cfg.image_size
    buf = ReplayBuffer(20_000, (3, size, size), 1, frame_stack=cfg.frame_stack, nstep=cfg.nstep, seed=0)
    rng = np.random.default_rng(0)
    frame = rng.integers(0, 256, (3 * cfg.frame_stack, size, size), dtype=np.uint8)
    for i in range(20_000):
        if i % 125 == 0:
            buf.add_first(frame)
        else:
            buf.add(rng.uniform(-1, 1, 1), 0.5, frame, False)
    idx = buf.sample_indices(cfg.batch_size)
    _, _, last = buf.nstep_targets(idx)
    return (1000 * timeit(lambda: buf.gather(idx, pairs=True), reps),
            1000 * timeit(lambda: (buf._stacks(idx), buf._stacks(last)), reps), size)


def main() -> None:
    args = rounds_args(__doc__, "rounds; each starts one process per allocator setting", reps=6)
    threads = args.threads or os.cpu_count() or 1

    times: dict[tuple[bool, str], list[float]] = {}
    for r in range(args.rounds):
        for keep in (True, False):
            for key, ms in update_times(keep, threads, args.reps).items():
                times.setdefault((keep, key), []).append(ms)
        print(f"round {r + 1}/{args.rounds} done", flush=True)
    sample_ms, extra_ms, size = replay_sample_ms(20 * args.reps)

    from patchail.hardware import cpu_info

    print(f"\nMachine: {cpu_info().describe()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{threads} threads, python {platform.python_version()}; fp32, cpu preset, "
          f"median of {args.rounds} rounds x {args.reps} updates\n")
    print("| learner | allocator | encoder ReLU | ms per update | x of neither speed-up |")
    print("|---|---|---|---|---|")
    for learner in ("patchail", "drqv2"):
        base = statistics.median(times[(False, f"{learner} inplace=False")])
        for keep in (True, False):
            for inplace in (True, False):
                ms = statistics.median(times[(keep, f"{learner} inplace={inplace}")])
                print(f"| {learner} | {'keep_freed_memory' if keep else 'glibc default'} | "
                      f"{'in place' if inplace else 'out of place'} | {ms:.0f} | {ms / base:.2f}x |")
    print(f"\nReplay batch with pairs (128 transitions, {size} px, numpy): {sample_ms:.1f} ms; the two stack "
          f"gathers that views of the sequence replace: {extra_ms:.1f} ms "
          f"({(sample_ms + extra_ms) / sample_ms:.2f}x as long before)")


if __name__ == "__main__":
    main()
