"""Sweeps: tasks x methods x seeds (x an ablation grid), one resumable run directory each.

Every run is the ordinary command line in its own process (``patchail train`` or, for method
``rl``, ``patchail rl``) with its log in ``RUN/log.txt``; running it again resumes it, so a
sweep re-run skips finished runs and resumes the others. ``RUN/status.json`` records the
outcome of the last attempt. A failed run is reported with its log path and never stops the
others. Backends: ``local`` (a process pool sized to the machine) and ``ray`` (Ray tasks).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from patchail.training.checkpoint import atomic_write_bytes

#: Ablation grids of the paper, by name: each is a list of config overrides (one run set each).
GRIDS: dict[str, list[dict[str, Any]]] = {
    "aggregation": [{"aggregation": a} for a in ("mean", "max", "min", "median")],
    "kernel-size": [{"disc_kernel_size": k} for k in (1, 2, 3, 4, 5, 8)],
    # disc_frames=0: whole frame stacks, the paper's pair ablation on every preset (cpu defaults to 1)
    "pair": [{"disc_pair": True, "disc_frames": 0}, {"disc_pair": False, "disc_frames": 0}],
    "demos": [{"episodes": k} for k in (10, 5, 1)],
    "disc-aug": [{"disc_aug": a} for a in ("shift", "cutout", "crop_resize", "randaugment", "none")],
    "similarity": [{"similarity": s} for s in ("mean", "nearest")],
    "reward": [{"reward_kind": r} for r in ("airl", "gail", "logd")],
}


class SweepError(ValueError):
    """A sweep specification that cannot run; one line naming the problem."""


def parse_seeds(spec: str) -> list[int]:
    """``"1-5"``, ``"1,3,7"`` or ``"0"`` -> a sorted list of distinct seeds."""
    seeds: set[int] = set()
    try:
        for part in str(spec).split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                if hi < lo:
                    raise ValueError
                seeds.update(range(lo, hi + 1))
            elif part:
                seeds.add(int(part))
    except ValueError:
        raise SweepError(f"--seeds {spec!r}: use a range like 1-5 or a list like 1,3,7") from None
    if not seeds or min(seeds) < 0:
        raise SweepError(f"--seeds {spec!r}: give at least one seed >= 0")
    return sorted(seeds)


def _fmt(value: Any) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep."""

    task: str
    method: str
    seed: int
    preset: str = "cpu"
    frames: int | None = None
    overrides: tuple[tuple[str, Any], ...] = ()
    demos: str | None = None

    @property
    def variant(self) -> str:
        """``key=value`` overrides joined by ``,`` (empty for the plain method)."""
        return ",".join(f"{k}={_fmt(v)}" for k, v in self.overrides)

    @property
    def name(self) -> str:
        """Relative run directory: ``task/method[+variant]/seedS``, readable by a person."""
        method = self.method + (f"+{self.variant}" if self.variant else "")
        return f"{self.task}/{method}/seed{self.seed}"

    def command(self, out: Path) -> list[str]:
        cmd = [sys.executable, "-m", "patchail.cli"]
        if self.method == "rl":
            cmd += ["rl"]
        else:
            cmd += ["train", "--method", self.method]
            if self.demos:
                cmd += ["--demos", self.demos]
        cmd += ["--task", self.task, "--preset", self.preset, "--seed", str(self.seed), "--out", str(out),
                "--no-progress"]
        if self.frames is not None:
            cmd += ["--frames", str(self.frames)]
        for k, v in self.overrides:
            cmd += ["--set", f"{k}={_fmt(v)}"]
        return cmd


def plan_sweep(tasks: list[str], methods: list[str], seeds: list[int], preset: str = "cpu",
               frames: int | None = None, sets: dict[str, Any] | None = None, grid: str | None = None,
               demos_dir: str | None = None) -> list[RunSpec]:
    """Every (task, method, seed, grid point) run, with the config of each validated up front."""
    from patchail.config import IMITATION_METHODS, make_config

    if not tasks or not methods:
        raise SweepError("give at least one task (--tasks) and one method (--methods)")
    for m in methods:
        if m not in ("rl", *IMITATION_METHODS):
            raise SweepError(f"unknown method {m!r}; use rl or one of {', '.join(IMITATION_METHODS)}")
    if grid is not None and grid not in GRIDS:
        raise SweepError(f"unknown grid {grid!r}; known grids: {', '.join(GRIDS)}")
    from patchail.envs import split_task

    for task in tasks:
        split_task(task)  # an unknown task: one line listing the known ones, before anything runs
    points = GRIDS[grid] if grid else [{}]
    runs = []
    for task in tasks:
        demos = None
        if demos_dir is not None and (Path(demos_dir) / f"{task}.npz").is_file():
            demos = str((Path(demos_dir) / f"{task}.npz").resolve())
        for method in methods:
            for point in points:
                overrides = {**(sets or {}), **point}
                method_overrides = dict(overrides)
                if method != "rl":
                    method_overrides["method"] = method
                make_config(preset, task=task, seed=seeds[0], frames=frames, **method_overrides)  # fails early
                for seed in seeds:
                    runs.append(RunSpec(task, method, seed, preset, frames, tuple(sorted(overrides.items())),
                                        demos if method != "rl" else None))
    return runs


# ---------------------------------------------------------------------- status of a run
def run_status(run_dir: Path) -> str:
    """``finished`` / ``failed`` / ``running`` / ``partial`` (a checkpoint, no live process) / ``new``."""
    status = run_dir / "status.json"
    if status.is_file():
        try:
            state = json.loads(status.read_text()).get("state", "new")
        except json.JSONDecodeError:
            state = "new"
        if state == "running":
            pid = json.loads(status.read_text()).get("pid")
            return "running" if pid and _alive(pid) else ("partial" if (run_dir / "checkpoint.pt").exists() else "new")
        return state
    return "partial" if (run_dir / "checkpoint.pt").exists() else "new"


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a live (not zombie) patchail process; a reused pid does not count."""
    try:
        os.kill(pid, 0)
    except OSError:
        return False
    proc = Path(f"/proc/{pid}")
    if proc.is_dir():
        try:
            state = (proc / "stat").read_text().rsplit(")", 1)[1].split()[0]
            cmdline = (proc / "cmdline").read_bytes()
        except OSError:
            return False
        return state != "Z" and b"patchail" in cmdline
    return True


def _write_status(run_dir: Path, **fields: Any) -> None:
    text = json.dumps(fields, indent=2).encode()
    atomic_write_bytes(run_dir / "status.json", lambda fh: fh.write(text))


def execute(spec: RunSpec, results: Path, threads: int, gpu: str | None = None) -> dict[str, Any]:
    """Run (or resume) one run to completion in a child process; returns its outcome."""
    out = results / spec.name
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "OMP_WAIT_POLICY": "PASSIVE"}
    if gpu is not None:
        env["CUDA_VISIBLE_DEVICES"] = gpu
    t0 = time.time()
    with open(out / "log.txt", "ab") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(spec.command(out))}\n".encode())
        log.flush()
        proc = subprocess.Popen(spec.command(out), stdout=log, stderr=subprocess.STDOUT, env=env)
        _write_status(out, state="running", pid=proc.pid, started=t0)
        rc = proc.wait()
    state = "finished" if rc == 0 else "failed"
    _write_status(out, state=state, returncode=rc, wall_s=time.time() - t0)
    return {"name": spec.name, "state": state, "returncode": rc, "log": str(out / "log.txt"),
            "wall_s": time.time() - t0}


# ---------------------------------------------------------------------- backends
def default_workers() -> tuple[int, int, list[str | None]]:
    """``(workers, threads per run, gpu per worker)``: one run per GPU, else one per 2 cores."""
    try:
        import torch

        gpus = torch.cuda.device_count()
    except Exception:  # noqa: BLE001 - no torch CUDA: CPU sweep
        gpus = 0
    cores = os.cpu_count() or 1
    if gpus:
        return gpus, max(1, cores // gpus), [str(i) for i in range(gpus)]
    workers = max(1, cores // 2)
    return workers, max(1, cores // workers), [None] * workers


@dataclass
class SweepResult:
    done: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[dict[str, Any]]:
        return [d for d in self.done if d["state"] != "finished"]


def run_sweep(runs: list[RunSpec], results: str | Path, backend: str = "local", workers: int | None = None,
              address: str | None = None, log: Callable[[str], None] = print) -> SweepResult:
    """Run every unfinished run of ``runs`` under ``results``; finished ones are skipped."""
    results = Path(results)
    results.mkdir(parents=True, exist_ok=True)
    manifest = json.dumps({"runs": [{"name": r.name, "command": r.command(results / r.name)} for r in runs]},
                          indent=2).encode()
    atomic_write_bytes(results / "sweep.json", lambda fh: fh.write(manifest))
    outcome = SweepResult()
    todo = []
    for r in runs:
        state = run_status(results / r.name)
        if state == "finished":
            outcome.skipped.append(r.name)
        elif state == "running":
            log(f"skip {r.name}: running in another process")
            outcome.skipped.append(r.name)
        else:
            todo.append(r)
    log(f"sweep: {len(runs)} runs, {len(outcome.skipped)} finished or running, {len(todo)} to run "
        f"({backend} backend) -> {results}")
    if not todo:
        return outcome
    if backend == "local":
        n, threads, gpus = default_workers()
        n = workers or n
        threads = max(1, (os.cpu_count() or 1) // n) if workers else threads
        # threads only wait on child processes; run i uses GPU i mod n (one run per GPU at a time
        # only when workers == GPUs, the default)
        with ThreadPoolExecutor(max_workers=n) as pool:
            futures = [pool.submit(execute, spec, results, threads, gpus[i % len(gpus)] if gpus else None)
                       for i, spec in enumerate(todo)]
            for fut in as_completed(futures):
                _report(fut.result(), outcome, log)
    elif backend == "ray":
        for res in _run_ray(todo, results, address, workers):
            _report(res, outcome, log)
    else:
        raise SweepError(f"unknown backend {backend!r}; use local or ray")
    return outcome


def _report(res: dict[str, Any], outcome: SweepResult, log) -> None:
    outcome.done.append(res)
    if res["state"] == "finished":
        log(f"finished {res['name']} in {res['wall_s'] / 60:.1f} min")
    else:
        log(f"FAILED {res['name']} (exit {res['returncode']}); log: {res['log']}")


def ray_resources(spec: RunSpec) -> dict[str, float]:
    """CPUs and GPUs one run asks Ray for, from its preset's device."""
    from patchail.config import make_config

    cfg = make_config(spec.preset, task=spec.task)
    if cfg.device.startswith("cuda"):
        return {"num_cpus": 4, "num_gpus": 1}
    return {"num_cpus": 2 if spec.preset in ("cpu", "paper") else 1, "num_gpus": 0}


def _run_ray(todo: list[RunSpec], results: Path, address: str | None, workers: int | None):
    try:
        import ray
    except ImportError:
        raise SweepError("the ray backend needs Ray: pip install 'patchail[ray]'") from None
    started_here = not ray.is_initialized()
    if started_here:
        kwargs: dict[str, Any] = {"address": address} if address else {"num_cpus": workers or os.cpu_count()}
        ray.init(ignore_reinit_error=True, log_to_driver=False, include_dashboard=False, **kwargs)

    @ray.remote
    def _remote(spec: RunSpec, results: str, threads: int) -> dict[str, Any]:
        return execute(spec, Path(results), threads)

    try:
        pending = {}
        for spec in todo:
            res = ray_resources(spec)
            threads = max(1, int(res["num_cpus"]))
            pending[_remote.options(**res).remote(spec, str(results.resolve()), threads)] = spec
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                pending.pop(ref)
                yield ray.get(ref)
    finally:
        if started_here:
            ray.shutdown()
