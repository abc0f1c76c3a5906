"""``auto`` values decided by the hardware, the default preset, and GPU sweeps that pack runs."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import patchail.hardware as hw
from patchail.cli import default_preset, run_header
from patchail.agents import make_config
from patchail.experiments.sweep import SweepError, default_workers, plan_lines, plan_sweep, resources, run_sweep

PATCHAIL = [sys.executable, "-m", "patchail.cli"]


def cpuinfo(tmp_path, flags):
    path = tmp_path / "cpuinfo"
    path.write_text(f"processor\t: 0\nmodel name\t: Test CPU @ 2.00GHz\nflags\t\t: fpu sse2 {flags}\n\n"
                    "processor\t: 1\nmodel name\t: other\nflags\t\t: nothing\n")
    return hw.cpu_info(path)


@pytest.mark.parametrize("flags,fast_bf16", [("avx512f", False), ("avx512f amx_bf16 amx_tile", True),
                                             ("avx512f avx512_bf16", True), ("", False)])
def test_auto_precision_is_fp32_on_every_cpu_whatever_its_flags(tmp_path, flags, fast_bf16, monkeypatch):
    """The main job is one algorithm on every CPU: auto never picks bf16 there (docs/results.md),
    though the flags still say where bf16 would run natively."""
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    cpu = cpuinfo(tmp_path, flags)
    assert cpu.model == "Test CPU @ 2.00GHz" and ("avx512f" in cpu.flags) == ("avx512f" in flags)
    assert cpu.fast_bf16 == fast_bf16
    monkeypatch.setattr(hw, "cpu_info", lambda path=None: cpu)
    assert hw.resolve_precision("auto", "cpu") == "fp32"
    assert hw.resolve_precision("fp32", "cpu") == "fp32"  # an explicit value always wins
    assert hw.resolve_precision("bf16", "cpu") == "bf16"


def test_a_onednn_cap_below_bf16_hides_the_native_bf16(tmp_path, monkeypatch):
    cpu = cpuinfo(tmp_path, "avx512f amx_bf16 avx512_bf16")
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX512_CORE")  # AMX and AVX512-BF16 out of oneDNN's reach
    assert not cpu.fast_bf16
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX512_CORE_AMX")
    assert cpu.fast_bf16


def test_cpu_description_names_the_flags_benchmarks_need(tmp_path, monkeypatch):
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    assert cpuinfo(tmp_path, "avx512f amx_bf16").describe() == \
        "Test CPU @ 2.00GHz (AVX-512 yes, AMX-BF16 yes, AVX512-BF16 no)"
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "avx512_core")  # a measurement that hides AMX says so
    assert cpuinfo(tmp_path, "avx512f amx_bf16").describe() == \
        "Test CPU @ 2.00GHz (AVX-512 yes, AMX-BF16 yes, AVX512-BF16 no, oneDNN capped at AVX512_CORE)"


def test_auto_device_and_threads(monkeypatch):
    monkeypatch.setattr(hw, "cuda_available", lambda: False)
    assert hw.resolve_device("auto") == "cpu" and hw.resolve_device("cuda:1") == "cuda:1"
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    cfg = make_config("cpu").resolved()
    assert cfg.device == "cpu" and cfg.precision in ("fp32", "bf16") and cfg.num_threads == len(os.sched_getaffinity(0))
    assert make_config("cpu", num_threads=1).resolved().num_threads == 1
    monkeypatch.setenv("OMP_NUM_THREADS", "3")  # a sweep's share of the cores
    assert make_config("cpu").resolved().num_threads == 3
    monkeypatch.setattr(hw, "cuda_available", lambda: True)
    assert hw.resolve_device("auto") == "cuda"


def test_default_preset_follows_cuda(monkeypatch):
    assert (make_config("cpu").precision, make_config("paper").precision) == ("auto", "auto")
    monkeypatch.setattr(hw, "cuda_available", lambda: True)
    assert default_preset() == "paper"
    monkeypatch.setattr(hw, "cuda_available", lambda: False)
    assert default_preset() == "cpu"
    lines = run_header("cpu", make_config("cpu").resolved())
    assert lines[0].startswith("patchail: preset cpu, device cpu, precision ") and "AVX-512" in lines[0]
    assert "changes the method" in lines[1] and "docs/presets.md" in lines[1]
    # the note names what this run's method gets: the pose discriminator only where there is one
    note = run_header("cpu", make_config("cpu", method="patchail").resolved())[1]
    assert "the pose discriminator" in note and "56 px images, action repeat 8" in note
    assert "64 px images" in lines[1]  # rl keeps 64 px
    assert "pose" not in run_header("cpu", make_config("cpu", method="shared-enc").resolved())[1]
    assert "pose" not in lines[1]  # rl
    atari = run_header("cpu", make_config("cpu", task="freeway").resolved())[1]
    assert "batch 32" in atari and "px" not in atari
    assert len(run_header("paper", make_config("paper").resolved())) == 1


@pytest.mark.skipif(hw.cuda_available(), reason="the default preset and device differ where torch sees a GPU")
def test_a_run_stores_and_shows_its_resolved_values(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(PATCHAIL + ["rl", "--task", "cartpole_swingup", "--frames", "8", "--out", str(out),
                                      "--no-progress", "--set", "eval_episodes=1"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    cfg = json.loads((out / "config.json").read_text())
    expected = hw.resolve_precision("auto", "cpu")
    assert (cfg["device"], cfg["precision"]) == ("cpu", expected) and cfg["num_threads"] >= 1
    first, second = proc.stdout.splitlines()[:2]  # no GPU here: the default preset is cpu
    assert first.startswith(f"patchail: preset cpu, device cpu, precision {expected}, {cfg['num_threads']} threads")
    assert "changes the method" in second
    again = subprocess.run(PATCHAIL + ["rl", "--task", "cartpole_swingup", "--frames", "8", "--out",
                                       str(tmp_path / "fp32"), "--no-progress", "--set", "eval_episodes=1",
                                       "--precision", "fp32"], capture_output=True, text=True, timeout=300)
    assert again.returncode == 0, again.stderr
    assert json.loads((tmp_path / "fp32" / "config.json").read_text())["precision"] == "fp32"


# ---------------------------------------------------------------------- sweeps on GPUs
def test_resources_for_cpu_cuda_and_packed_runs(monkeypatch):
    monkeypatch.setattr(hw, "cuda_available", lambda: False)
    cpu = plan_sweep(["cartpole_swingup"], ["patchail"], [1], preset="cpu")[0]
    assert resources(cpu) == {"num_cpus": 2, "num_gpus": 0}
    smoke = plan_sweep(["cartpole_swingup"], ["rl"], [1], preset="smoke")[0]
    assert resources(smoke) == {"num_cpus": 1, "num_gpus": 0}
    one_thread = plan_sweep(["cartpole_swingup"], ["patchail"], [1], preset="cpu", sets={"num_threads": 1})[0]
    assert resources(one_thread) == {"num_cpus": 1, "num_gpus": 0}  # two such runs share 2 cores
    # --set device=cuda and --device cuda reach the resources (not only the preset's device)
    by_set = plan_sweep(["cartpole_swingup"], ["patchail"], [1], preset="cpu", sets={"device": "cuda"})[0]
    by_flag = plan_sweep(["cartpole_swingup"], ["patchail"], [1], preset="cpu", device="cuda")[0]
    assert resources(by_set) == resources(by_flag) == {"num_cpus": 4, "num_gpus": 1.0}
    assert resources(by_flag, runs_per_gpu=4) == {"num_cpus": 1, "num_gpus": 0.25}
    assert "device=cuda" in by_flag.command(Path("x"))  # the run's own config gets it too
    assert by_flag.name == cpu.name  # where a run executes does not name its directory
    monkeypatch.setattr(hw, "cuda_available", lambda: True)  # auto: the GPU a machine has
    assert resources(cpu, runs_per_gpu=2)["num_gpus"] == 0.5
    with pytest.raises(SweepError, match="--runs-per-gpu must be >= 1, got 0"):
        resources(cpu, runs_per_gpu=0)


def test_local_backend_packs_k_workers_per_gpu():
    assert default_workers(runs_per_gpu=2, gpus=2)[0] == 4
    assert default_workers(runs_per_gpu=2, gpus=2)[2] == ["0", "0", "1", "1"]
    workers, threads, slots = default_workers(gpus=0)
    assert slots == [None] * workers and threads >= 1


def test_dry_run_plans_and_starts_nothing(tmp_path, cli_here):
    out = tmp_path / "results"
    code, stdout, err = cli_here("sweep", "--tasks", "cartpole_swingup", "--methods", "patchail", "rl", "--seeds", "1-2",
                                 "--out", out, "--dry-run", "--runs-per-gpu", "2", "--device", "cuda")
    assert code == 0, err
    rows = [json.loads(line) for line in stdout.splitlines()]
    assert [(r["method"], r["seed"]) for r in rows] == [("patchail", 1), ("patchail", 2), ("rl", 1), ("rl", 2)]
    assert all(set(r) == {"task", "method", "seed", "preset", "out", "resources"} for r in rows)
    assert rows[0]["resources"] == {"num_cpus": 2, "num_gpus": 0.5}
    assert rows[0]["out"] == str(out / "cartpole_swingup" / "patchail" / "seed1")
    assert not out.exists()
    assert plan_lines([], out) == []


@pytest.mark.parametrize("args,message", [(["--runs-per-gpu", "0"], "--runs-per-gpu must be >= 1, got 0"),
                                          (["--device", "cuda"], "ask for a CUDA device but torch sees none")])
def test_bad_sweep_resources_are_one_line(tmp_path, args, message, cli_here):
    code, _, err = cli_here("sweep", "--tasks", "cartpole_swingup", "--methods", "rl", "--seeds", "1",
                            "--preset", "smoke", "--out", tmp_path / "r", *args)
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1
    with pytest.raises(SweepError):
        run_sweep(plan_sweep(["cartpole_swingup"], ["rl"], [1], preset="smoke"), tmp_path / "r2", backend="slurm")


def test_an_agent_built_from_an_unresolved_config_decides_auto(monkeypatch):
    # the Python API: make_agent on a preset's config with device/precision "auto" gets what the
    # hardware decides (a concrete device and precision), not a torch error or "auto" itself
    from patchail.agents import make_agent

    monkeypatch.setattr(hw, "cuda_available", lambda: False)
    for flags, want in (("avx512f amx_bf16", "fp32"), ("avx512f", "fp32")):  # fp32 on every CPU
        monkeypatch.setattr(hw, "cpu_info", lambda flags=flags: hw.CPUInfo("Test CPU", frozenset(flags.split())))
        monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
        cfg = make_config("smoke", device="auto", precision="auto")
        agent = make_agent((9, 32, 32), 1, cfg)
        assert agent.device.type == "cpu" and agent.cfg.precision == want
        assert make_agent((9, 32, 32), 1, make_config("smoke", method="patchail", device="auto",
                                                      precision="auto")).learner.cfg.precision == want


_FREED_MEMORY_PROBE = """
import ctypes, sys
import torch
from patchail.hardware import keep_freed_memory

class MallInfo2(ctypes.Structure):  # glibc's struct mallinfo2: ten size_t fields
    _fields_ = [(name, ctypes.c_size_t) for name in
                ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks",
                 "keepcost")]

libc = ctypes.CDLL("libc.so.6")
libc.mallinfo2.restype = MallInfo2
if sys.argv[1] == "keep":
    assert keep_freed_memory()
MiB48 = 48 << 20
before = libc.mallinfo2()
x = torch.ones(MiB48 // 4)  # float32: above glibc's largest default mapping threshold (32 MiB)
mapped = libc.mallinfo2().hblkhd - before.hblkhd
del x
free_in_heap = libc.mallinfo2().fordblks - before.fordblks
print(mapped >= MiB48, free_in_heap >= MiB48 - (1 << 20))  # give or take small chunks reused meanwhile
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator")
def test_keep_freed_memory_serves_large_buffers_from_the_heap_and_keeps_them():
    # a fresh process each: the setting is process-wide and must not leak into the test process
    def probe(mode):
        out = subprocess.run([sys.executable, "-c", _FREED_MEMORY_PROBE, mode], capture_output=True, text=True,
                             check=True)
        return out.stdout.split()

    # the C library's default: a fresh mapping for the buffer, returned to the kernel when freed
    assert probe("default") == ["True", "False"]
    # kept: the buffer came from the heap, and once freed it stays there for the next one
    assert probe("keep") == ["False", "True"]


def test_machine_record_names_cpu_flags_precision_and_torch(monkeypatch):
    import torch
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
    monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
    cpu = hw.CPUInfo("Some EPYC", frozenset({"avx2", "avx512f", "avx512_bf16"}))
    record = hw.machine_record("bf16", "cpu", 4000, cpu=cpu)
    assert record["cpu"] == "Some EPYC" and record["frame"] == 4000
    assert record["cpu_flags"] == {"AVX-512": True, "AMX-BF16": False, "AVX512-BF16": True}
    assert (record["precision"], record["device"], record["torch"]) == ("bf16", "cpu", torch.__version__)
    # the line every benchmark prints parses back to the same model and flags
    assert hw.parse_description(cpu.describe()) == ("Some EPYC", record["cpu_flags"], "")
    assert hw.parse_description("not a cpu line") is None


def test_cpu_info_and_the_machine_record_keep_family_and_model_number(tmp_path):
    path = tmp_path / "cpuinfo"
    path.write_text("processor\t: 0\ncpu family\t: 26\nmodel\t\t: 2\nmodel name\t: AMD EPYC\nflags\t\t: avx2\n\n"
                    "processor\t: 1\ncpu family\t: 99\nmodel\t\t: 98\nmodel name\t: other\n")
    cpu = hw.cpu_info(path)
    assert (cpu.model, cpu.family, cpu.model_number) == ("AMD EPYC", "26", "2")
    record = hw.machine_record("fp32", "cpu", 0, cpu=cpu)
    assert (record["cpu"], record["cpu_family"], record["cpu_model_number"]) == ("AMD EPYC", "26", "2")


def test_a_resume_replaces_the_sessions_it_starts_over(tmp_path):
    from patchail.rundir import RunDir
    rundir = RunDir(tmp_path / "run")
    rundir.path.mkdir()
    for frame, cpu in ((0, "A"), (6000, "B"), (4000, "C")):
        rundir.record_machine({"frame": frame, "cpu": cpu})
    # the resume from frame 4000 starts over the session that began at 6000
    assert [m["cpu"] for m in rundir.read_status()["machines"]] == ["A", "C"]
