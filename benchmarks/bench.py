"""Speed and memory of the foundation pieces, measured in one run; prints a Markdown table.

    .venv/bin/python benchmarks/bench.py            # full (about 10 minutes on 2 cores)
    .venv/bin/python benchmarks/bench.py --quick    # fewer repetitions and tasks

Columns are medians over repetitions. Ratios compare numbers measured in this same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

import numpy as np
import torch

from patchail.data import ImitationBatch, random_replay_batch


def timeit(fn, reps: int, warmup: int = 2) -> float:
    """Median seconds per call."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def rounds_args(doc: str, rounds_help: str, reps: int) -> argparse.Namespace:
    """The checked ``--threads``, ``--rounds`` and ``--reps`` of a script that times variants in rounds."""
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: every core)")
    parser.add_argument("--rounds", type=int, default=3, help=rounds_help)
    parser.add_argument("--reps", type=int, default=reps, help="timed updates per variant and round")
    args = parser.parse_args()
    if args.threads < 0 or args.rounds < 1 or args.reps < 1:
        parser.error("--threads must be >= 0, --rounds and --reps >= 1")
    return args


def env_fps(task: str, fast: bool, steps: int) -> float:
    from patchail.envs import make_env

    env = make_env(task, seed=0, fast_render=fast)
    env.reset()
    rng = np.random.default_rng(0)
    frames = 0
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, info = env.step(rng.uniform(-1, 1, env.action_space.shape))
        frames += info["frames"]
        if term or trunc:
            env.reset()
    fps = frames / (time.perf_counter() - t)
    env.close()
    return fps


def atari_steps_per_s(task: str, steps: int) -> float:
    """Agent steps per second of an Atari environment (4 emulator frames each, resize included)."""
    from patchail.envs import make_env

    env = make_env(task, seed=0)
    env.reset()
    rng = np.random.default_rng(0)
    t = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(int(rng.integers(env.action_space.n)))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t)


def update_ms(preset: str, bs: int, precision: str, reps: int) -> float:
    from patchail.agents import DrQV2Agent
    from patchail.agents import make_config

    cfg = make_config(preset, batch_size=bs, precision=precision)
    agent = DrQV2Agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 6, cfg)
    batch = random_replay_batch(bs, (3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 6)
    return 1000 * timeit(lambda: agent.update(batch, 10_000), reps)


def state_update_ms(fused: bool, reps: int, task: str = "walker_walk") -> float:
    """One DDPG update of a state expert (``state-expert`` preset) on one thread, with the fused
    Adam the agents use or with torch's default per-tensor loop."""
    from patchail.agents import DrQV2Agent
    from patchail.agents import make_config
    from patchail.experts.policy import state_dim

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        cfg = make_config("state-expert", task=task)
        dim = state_dim(task)
        agent = DrQV2Agent((dim,), 6, cfg)
        if not fused:
            for name in ("critic_opt", "actor_opt"):
                params = getattr(agent, name).param_groups[0]["params"]
                setattr(agent, name, torch.optim.Adam(params, lr=cfg.lr, foreach=False))
        batch = random_replay_batch(cfg.batch_size, (dim,), 6, seed=2)
        return 1000 * timeit(lambda: agent.update(batch, 10_000), reps * 20, warmup=20)
    finally:
        torch.set_num_threads(threads)


def imitation_batches(cfg, bs: int, action_dim: int) -> ImitationBatch:
    """An agent batch with n-step pair sequences and an expert batch of ``disc_batch_size``."""
    shape = (3 * cfg.frame_stack, cfg.image_size, cfg.image_size)
    agent = random_replay_batch(bs, shape, action_dim, nstep=cfg.nstep, gamma=cfg.gamma, pairs=True, seed=1)
    expert = random_replay_batch(cfg.disc_batch_size, shape, action_dim, next_obs_1=True, seed=2)
    return ImitationBatch(agent, expert)


def patchail_update_ms(preset: str, bs: int, precision: str, reps: int, method: str = "patchail",
                       encoder_layout: torch.memory_format = torch.channels_last, **kw) -> float:
    """One full imitation update: discriminator step with gradient penalty, relabelling of the
    batch's n-step pairs by the updated discriminator, critic and actor steps."""
    from patchail.agents import make_agent
    from patchail.agents import make_config

    cfg = make_config(preset, method=method, batch_size=bs, precision=precision, device="cpu", **kw)
    agent = make_agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 6, cfg)
    agent.learner.encoder.use_memory_format(encoder_layout)
    batch = imitation_batches(cfg, bs, 6)
    return 1000 * timeit(lambda: agent.update(batch, 10_000), reps, warmup=1)


def patchail_update_parts_ms(preset: str, precision: str, reps: int) -> dict[str, float]:
    """Where one imitation update's time goes: its three steps timed alone on the same batch."""
    from patchail.agents import make_agent
    from patchail.agents import make_config

    cfg = make_config(preset, method="patchail", precision=precision, device="cpu")
    agent = make_agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 6, cfg)
    batch = imitation_batches(cfg, cfg.batch_size, 6)
    a, e = batch.agent, batch.expert
    expert_pixels = agent.pixel_pairs(e.obs, e.next_obs_1)
    agent_pixels = agent.pixel_pairs(a.obs_seq[:, 0], a.obs_seq[:, 1])[:cfg.disc_batch_size]
    reward = torch.zeros(cfg.batch_size)
    return {"discriminator step (Eq. 4 + penalty)": 1000 * timeit(
                lambda: agent.update_discriminator(expert_pixels, agent_pixels), reps),
            "relabelling": 1000 * timeit(lambda: agent.relabel(a.obs_seq, a.pair_weight, expert_pixels), reps),
            "critic and actor": 1000 * timeit(lambda: agent.learner.update_on_rewards(a, reward, 10_000), reps),
            "whole update": 1000 * timeit(lambda: agent.update(batch, 10_000), reps)}


def disc_forward_ms(fused: bool, reps: int) -> float:
    """The cpu preset's relabelling forward: the patch discriminator (16/32/64) on 384 uint8 pairs
    at 64 px in bf16, through the fused uint8 path or as float pixels (the unfused scaling)."""
    from patchail.rewards import PatchDiscriminator

    disc = PatchDiscriminator(18, channels=(16, 32, 64))
    x = torch.randint(0, 256, (384, 18, 64, 64), generator=torch.Generator().manual_seed(0), dtype=torch.uint8)

    def run():
        with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
            disc(x if fused else x.to(torch.bfloat16))

    return 1000 * timeit(run, reps)


def filled_replay(steps: int, size: int = 84):
    from patchail.data import ReplayBuffer

    buf = ReplayBuffer(150_000, (3, size, size), 6)
    rng = np.random.default_rng(0)
    obs = rng.integers(0, 256, (9, size, size), dtype=np.uint8)
    for i in range(steps):
        if i % 501 == 0:
            buf.add_first(obs)
        else:
            buf.add(rng.uniform(-1, 1, 6), 0.5, obs, False)
    return buf


def import_without_env_vars() -> str:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = "import patchail.envs, os; print(os.environ['MUJOCO_GL'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    return f"ok (chose {out.stdout.strip()})" if out.returncode == 0 else f"FAILED: {out.stderr.strip()[-200:]}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="fewer repetitions and tasks")
    parser.add_argument("--json", help="also write the results to this JSON file")
    parser.add_argument("--only", choices=["all", "foundation", "patchail", "experts", "layout", "atari"], default="all",
                        help="foundation: envs, DrQ-v2, replay; patchail: the imitation update; "
                             "experts: the state DDPG update; layout: the encoder's memory layout")
    args = parser.parse_args()
    from patchail.hardware import keep_freed_memory, resolve_precision

    # as every training run does (config key keep_freed_memory, on by default); glibc only
    args.kept_memory = keep_freed_memory()
    # the cpu-preset rows run in the precision a run picks on this machine (precision: auto)
    auto = resolve_precision("auto", "cpu")
    reps = 3 if args.quick else 10
    env_steps = 100 if args.quick else 500
    rows: list[tuple[str, str]] = []
    results: dict[str, float | str] = {}

    def put(name: str, value: float | str, fmt: str = "{:.1f}") -> None:
        results[name] = value
        rows.append((name, fmt.format(value) if isinstance(value, float) else str(value)))
        print(f"  {name}: {rows[-1][1]}", file=sys.stderr, flush=True)

    from patchail.envs import PAPER_TASKS

    if args.only in ("all", "atari"):
        for task in ("freeway", "boxing", "pong", "krull"):
            put(f"Atari agent steps/s {task} (4 emulator frames, max-pool, 84x84 box resize, 1 thread)",
                atari_steps_per_s(task, 500 if args.quick else 2000), "{:.0f}")
    if args.only == "atari":
        rows_out(rows, args, results)
        return
    if args.only in ("all", "layout"):
        for precision in ("fp32", "bf16"):
            times: dict[str, float] = {}
            for _ in range(3):  # alternate the layouts, keep each one's best: the machine's speed drifts
                for fmt, name in ((torch.contiguous_format, "NCHW"), (torch.channels_last, "channels-last")):
                    ms = patchail_update_ms("cpu", 128, precision, reps, encoder_layout=fmt)
                    times[name] = min(times.get(name, ms), ms)
            for name, ms in times.items():
                put(f"patchail update ms, cpu preset, {precision}, learner encoder {name} (best of 3)", ms)
            put(f"channels-last / NCHW encoder, patchail update time, {precision}",
                times["channels-last"] / times["NCHW"], "{:.2f}x")
        for part, ms in patchail_update_parts_ms("cpu", "fp32", reps).items():
            put(f"patchail update, cpu preset, fp32: {part} ms", ms)
    if args.only == "layout":
        rows_out(rows, args, results)
        return
    if args.only in ("all", "experts"):
        loop, fused = state_update_ms(False, reps), state_update_ms(True, reps)
        put("state expert DDPG update ms (walker_walk, batch 256, hidden 256, 1 thread), per-tensor Adam", loop)
        put("state expert DDPG update ms, fused Adam (what the agents use)", fused)
        put("fused / per-tensor Adam update time", fused / loop, "{:.2f}x")
    if args.only == "experts":
        rows_out(rows, args, results)
        return
    if args.only in ("all", "patchail"):
        pupd = {}
        for bs in (256, 64):
            for precision in ("fp32", "bf16"):
                # the disc batch follows the agent batch, as in the paper (256 expert + 256 agent)
                pupd[bs, precision] = patchail_update_ms("paper", bs, precision, max(2, reps // 3),
                                                         disc_batch_size=bs)
                put(f"PatchAIL update ms, paper nets (84px, disc 32/64/128), batch {bs}, {precision}",
                    pupd[bs, precision])
            put(f"PatchAIL bf16 / fp32 update time, batch {bs}", pupd[bs, "bf16"] / pupd[bs, "fp32"], "{:.2f}x")
        from patchail.agents import make_config

        for method in ("patchail", "patchail-w", "shared-enc", "indep-enc"):
            size = make_config("cpu", method=method).image_size
            put(f"{method} update ms, cpu preset ({size}px, batch 128, disc batch 64, {auto})",
                patchail_update_ms("cpu", 128, auto, reps, method=method))
        put(f"patchail update ms, cpu preset, pair discriminator of whole stacks (--pair), {auto}",
            patchail_update_ms("cpu", 128, auto, reps, disc_pair=True, disc_frames=0))
        plain, fused = disc_forward_ms(False, reps), disc_forward_ms(True, reps)
        put("patch discriminator forward ms, 384 pairs at 64px, bf16, float pixels (unfused scaling)", plain)
        put("patch discriminator forward ms, same, uint8 pixels (fused into the first convolution)", fused)
        put("fused / unfused discriminator forward time", fused / plain, "{:.2f}x")
    if args.only == "patchail":
        rows_out(rows, args, results)
        return

    tasks = PAPER_TASKS[:2] if args.quick else PAPER_TASKS
    for task in tasks:
        for fast in (False, True):
            put(f"env frames/s {task} ({'fast' if fast else 'default'} render, 84px)", env_fps(task, fast, env_steps))

    upd = {}
    for bs in (256, 64):
        for precision in ("fp32", "bf16"):
            upd[bs, precision] = update_ms("paper", bs, precision, reps)
            put(f"DrQ-v2 update ms, paper nets, batch {bs}, {precision}", upd[bs, precision])
        put(f"bf16 / fp32 update time, batch {bs}", upd[bs, "bf16"] / upd[bs, "fp32"], "{:.2f}x")
    cpu_upd = update_ms("cpu", 128, auto, reps)
    put(f"DrQ-v2 update ms, cpu preset (64px, batch 128, hidden 256, {auto})", cpu_upd)

    buf = filled_replay(5_000 if args.quick else 20_000)
    sample = 1000 * timeit(lambda: buf.sample(256), reps * 3)
    sample_pair = 1000 * timeit(lambda: buf.sample(256, next_obs_1=True), reps * 3)
    put("replay sample ms, batch 256, 84px", sample)
    put("replay sample ms, batch 256, with 1-step next obs", sample_pair)
    put("replay sample / bf16 update, batch 256", sample / upd[256, "bf16"], "{:.1%}")
    put("replay sample / fp32 update, batch 256", sample / upd[256, "fp32"], "{:.1%}")
    put("replay bytes per transition, 84px, 6-dim actions", buf.bytes_per_transition(), "{:.0f}")
    put("replay GiB at paper capacity (150K steps)", buf.bytes_per_transition() * 150_000 / 2**30, "{:.2f}")
    put("peak resident memory of this benchmark, MiB",
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "{:.0f}")
    put("import patchail.envs with no environment variables", import_without_env_vars())

    rows_out(rows, args, results)


def rows_out(rows, args, results=None) -> None:
    from patchail.hardware import cpu_info

    print(f"\nMachine: {cpu_info().describe()}, {os.cpu_count()} cores, torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads, python {platform.python_version()}; "
          f"{'freed memory kept (as in training runs)' if args.kept_memory else 'C library default allocator'}\n")
    print("| measure | value |\n|---|---|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results or {k: v for k, v in rows}, fh, indent=2)


if __name__ == "__main__":
    main()
