"""What one update of the `cpu` preset costs on this CPU, and what cheaper variants would cost.

    .venv/bin/python benchmarks/preset_cost.py                  # every core, 3 rounds
    .venv/bin/python benchmarks/preset_cost.py --threads 1 --rounds 5

The variants (config overrides of the `cpu` preset) are timed in turns, round after round, so
that a drift of the machine hits them alike; each cell is the median over the rounds. The last
columns multiply the update time by the number of updates in the preset's frame budget: the
updates alone, without acting, rendering and evaluation, which add about 10-20 % on 2 cores.
"""

from __future__ import annotations

import os
import platform
import statistics

import torch

from bench import imitation_batches, rounds_args, timeit
from patchail.data import random_replay_batch

#: (label, overrides of the cpu preset); the first is the preset itself.
VARIANTS = [
    ("cpu preset", {}),
    ("the preset before: 64 px, encoder_strides=2,1,1,1 disc_strides=2,1,1,1",
     {"image_size": 64, "encoder_strides": "2,1,1,1", "disc_strides": "2,1,1,1"}),
    ("image_size=64", {"image_size": 64}),
    ("image_size=48", {"image_size": 48}),
    ("encoder_strides=2,1,1,1", {"encoder_strides": "2,1,1,1"}),
    ("disc_strides=2,1,1,1", {"disc_strides": "2,1,1,1"}),
    ("disc_batch_size=32", {"disc_batch_size": 32}),
    ("batch_size=96", {"batch_size": 96}),
]


def imitation_update(overrides: dict):
    """A timed closure: one PatchAIL update of the cpu preset (pose discriminator), in fp32."""
    from patchail.agents import make_agent
    from patchail.agents import make_config

    cfg = make_config("cpu", method="patchail", precision="fp32", device="cpu", **overrides)
    agent = make_agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 1, cfg)
    batch = imitation_batches(cfg, cfg.batch_size, 1)
    return (lambda: agent.update(batch, 10_000)), updates_in_budget(cfg)


def updates_in_budget(cfg) -> int:
    """Updates of a whole run: one every ``update_every_steps`` agent steps after the exploration."""
    return (cfg.frames // cfg.action_repeat - cfg.exploration_steps) // cfg.update_every_steps


def drqv2_update(overrides: dict):
    """A timed closure: one DrQ-v2 update of the cpu preset, in fp32."""
    from patchail.agents import DrQV2Agent
    from patchail.agents import make_config

    cfg = make_config("cpu", precision="fp32", device="cpu", **overrides)
    shape = (3 * cfg.frame_stack, cfg.image_size, cfg.image_size)
    agent = DrQV2Agent(shape, 1, cfg)
    batch = random_replay_batch(cfg.batch_size, shape, 1)
    return (lambda: agent.update(batch, 10_000)), updates_in_budget(cfg)


def main() -> None:
    args = rounds_args(__doc__, "rounds over all variants", reps=4)
    torch.set_num_threads(args.threads or os.cpu_count() or 1)

    jobs = []
    for label, overrides in VARIANTS:
        jobs.append(("patchail", label, *imitation_update(overrides)))
        if not overrides or any(not key.startswith("disc_") for key in overrides):  # DrQ-v2 has no discriminator
            jobs.append(("drqv2 (patchail rl)", label, *drqv2_update(overrides)))
    times: dict[int, list[float]] = {i: [] for i in range(len(jobs))}
    for r in range(args.rounds):
        for i, (learner, label, fn, _) in enumerate(jobs):
            times[i].append(1000 * timeit(fn, args.reps, warmup=1))
        print(f"round {r + 1}/{args.rounds} done", flush=True)

    from patchail.hardware import cpu_info

    print(f"\nMachine: {cpu_info().describe()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, python {platform.python_version()}; fp32, "
          f"median of {args.rounds} rounds x {args.reps} updates\n")
    print("| learner | variant | ms per update | x of the cpu preset | updates in the budget | "
          "minutes of updates |")
    print("|---|---|---|---|---|---|")
    base = {}
    for i, (learner, label, _, updates) in enumerate(jobs):
        ms = statistics.median(times[i])
        base.setdefault(learner, ms)
        print(f"| {learner} | {label} | {ms:.0f} | {ms / base[learner]:.2f}x | {updates} | "
              f"{ms * updates / 60_000:.0f} |")


if __name__ == "__main__":
    main()
