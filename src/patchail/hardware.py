"""What the machine runs fast, read from the hardware, and the ``auto`` config values it decides.

bf16 autocast pays only where the hardware has bf16 matrix units: a CUDA GPU with bf16 support,
or a CPU with AMX-BF16 or AVX512-BF16 (:attr:`CPUInfo.fast_bf16`). ``precision: auto`` picks bf16
on such a GPU only: on a CPU it picks fp32 everywhere, so that the main job is the same algorithm
on every CPU (PatchAIL on cartpole_swingup in bf16 ended below every fp32 seed on 3 seeds of 3,
docs/results.md). ``--precision bf16`` still runs bf16 on a CPU.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

#: CPU flags (as in /proc/cpuinfo) of native bf16 matrix instructions.
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")
#: ``ONEDNN_MAX_CPU_ISA`` caps under which oneDNN has no native bf16 (it then emulates it).
NO_BF16_ISA_CAPS = ("SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI")
#: The CPU flags that decide a run's speed and its ``precision: auto`` (``/proc/cpuinfo`` name ->
#: the name every benchmark, run header and report shows), in the order they are shown.
NAMED_CPU_FLAGS = {"avx512f": "AVX-512", "amx_bf16": "AMX-BF16", "avx512_bf16": "AVX512-BF16"}


@dataclass(frozen=True)
class CPUInfo:
    model: str
    flags: frozenset[str]
    family: str = ""  # /proc/cpuinfo "cpu family": tells apart CPUs of one model name ("AMD EPYC")
    model_number: str = ""  # /proc/cpuinfo "model"

    @property
    def fast_bf16(self) -> bool:
        """Native bf16 matrix units that oneDNN may use: the flags, unless ``ONEDNN_MAX_CPU_ISA``
        (or ``DNNL_MAX_CPU_ISA``) caps it below them, as when measuring a CPU without them."""
        return onednn_isa_cap() not in NO_BF16_ISA_CAPS and any(f in self.flags for f in BF16_CPU_FLAGS)

    def describe(self) -> str:
        """``model (AVX-512 yes, AMX-BF16 no, AVX512-BF16 no)``: what every benchmark names, plus
        ``, oneDNN capped at AVX512_CORE`` while ``ONEDNN_MAX_CPU_ISA`` hides instructions."""
        cap = onednn_isa_cap()
        named = ", ".join(f"{name} {'yes' if have else 'no'}" for name, have in self.named_flags().items())
        return f"{self.model} ({named}{f', oneDNN capped at {cap}' if cap else ''})"

    def named_flags(self) -> dict[str, bool]:
        """``{"AVX-512": True, "AMX-BF16": False, "AVX512-BF16": False}``: :data:`NAMED_CPU_FLAGS`."""
        return {name: flag in self.flags for flag, name in NAMED_CPU_FLAGS.items()}


def machine_record(precision: str, device: str, frame: int, cpu: CPUInfo | None = None) -> dict:
    """What a run records of the machine of one session (its start or a resume at ``frame``):
    the CPU model and its :data:`NAMED_CPU_FLAGS`, a oneDNN cap, the precision and device the run
    uses (its resolved config's), the GPU's name on CUDA, and the torch version. Kept in the run's
    ``status.json`` (``machines``) for ``patchail report``."""
    import time

    import torch

    cpu = cpu or cpu_info()
    record = {"frame": int(frame), "time": time.time(), "cpu": cpu.model, "cpu_family": cpu.family,
              "cpu_model_number": cpu.model_number, "cpu_flags": cpu.named_flags(),
              "onednn_cap": onednn_isa_cap(), "precision": precision, "device": device, "torch": torch.__version__}
    if device.startswith("cuda") and torch.cuda.is_available():
        record["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return record


def parse_description(text: str) -> tuple[str, dict[str, bool], str] | None:
    """``(model, named flags, oneDNN cap)`` of a :meth:`CPUInfo.describe` line, or None where
    ``text`` is not one (what an old run's log holds of its CPU)."""
    model, sep, inside = text.strip().rpartition(" (")
    if not sep or not inside.endswith(")"):
        return None
    flags, cap = {}, ""
    for part in inside[:-1].split(", "):
        name, _, value = part.rpartition(" ")
        if name in NAMED_CPU_FLAGS.values() and value in ("yes", "no"):
            flags[name] = value == "yes"
        elif part.startswith("oneDNN capped at "):
            cap = part.removeprefix("oneDNN capped at ")
        else:
            return None
    return (model, flags, cap) if set(flags) == set(NAMED_CPU_FLAGS.values()) else None


def onednn_isa_cap() -> str:
    """The instruction-set cap oneDNN runs under (``ONEDNN_MAX_CPU_ISA``, upper case), or ``""``
    where there is none (``ALL`` caps nothing)."""
    cap = (os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or "").upper()
    return "" if cap == "ALL" else cap


def cpu_info(cpuinfo: str | Path = "/proc/cpuinfo") -> CPUInfo:
    """Model name, family, model number and flags of the first CPU; empty flags where
    ``/proc/cpuinfo`` is missing."""
    model, flags, numbers = "unknown CPU", frozenset(), {}
    try:
        text = Path(cpuinfo).read_text()
    except OSError:
        import platform

        return CPUInfo(platform.processor() or platform.machine() or model, flags)
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model == "unknown CPU":
            model = value.strip()
        elif key == "flags" and not flags:
            flags = frozenset(value.split())
        elif key in ("cpu family", "model") and key not in numbers:
            numbers[key] = value.strip()
    return CPUInfo(model, flags, numbers.get("cpu family", ""), numbers.get("model", ""))


#: glibc ``mallopt`` parameters (``<malloc.h>``).
_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3


def keep_freed_memory(max_buffer_bytes: int = 1 << 30) -> bool:
    """Serve buffers up to ``max_buffer_bytes`` from the process heap and keep freed heap memory
    for reuse (glibc ``mallopt``); returns whether the C library took the setting.

    By default glibc maps each large buffer (above 128 KiB to 32 MiB, adapting) freshly from the
    kernel and unmaps it when freed, so every update's activations are faulted in again page by
    page; under a hypervisor that is a large share of a CPU update (docs/benchmarks.md). With
    this, a freed activation buffer is reused by the next update. The cost: the process keeps its
    peak heap instead of returning it. Process-wide; numerics are unchanged. ``False`` (nothing
    done) where the C library is not glibc.
    """
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    return bool(mallopt(_M_MMAP_THRESHOLD, max_buffer_bytes) and mallopt(_M_TRIM_THRESHOLD, max_buffer_bytes))


def cuda_available() -> bool:
    import torch

    return torch.cuda.is_available()


def resolve_device(device: str) -> str:
    """``auto`` -> ``cuda`` when torch sees a GPU, else ``cpu``; anything else unchanged."""
    if device != "auto":
        return device
    return "cuda" if cuda_available() else "cpu"


def resolve_precision(precision: str, device: str) -> str:
    """``auto`` -> ``bf16`` on a CUDA device that runs it natively, else ``fp32`` (on every CPU: see
    the module doc); an explicit precision is returned as it is."""
    if precision != "auto":
        return precision
    if device.startswith("cuda"):
        import torch

        return "bf16" if torch.cuda.is_available() and torch.cuda.is_bf16_supported() else "fp32"
    return "fp32"


def resolve_threads(num_threads: int) -> int:
    """``0`` -> ``OMP_NUM_THREADS`` where set (a sweep gives each run its share that way), else every
    core this process may use; anything else unchanged."""
    if num_threads > 0:
        return num_threads
    if os.environ.get("OMP_NUM_THREADS", "").isdigit() and int(os.environ["OMP_NUM_THREADS"]) > 0:
        return int(os.environ["OMP_NUM_THREADS"])
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1
