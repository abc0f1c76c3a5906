"""`patchail report` knows each run's machine, refuses cells that mix setups, and shows reference files."""

import json
import subprocess
import sys

import pytest

from patchail.experiments.reference import ReferenceResult, read_reference, reference_protocol, write_reference
from patchail.experiments.report import ReportError, collect_runs, write_report
from patchail.rundir import RunDir

PATCHAIL = [sys.executable, "-m", "patchail.cli"]
XEON = {"cpu": "Intel Xeon", "cpu_flags": {"AVX-512": True, "AMX-BF16": False, "AVX512-BF16": False}}
EPYC = {"cpu": "AMD EPYC", "cpu_flags": {"AVX-512": True, "AMX-BF16": False, "AVX512-BF16": True}}


def _run(root, seed, precision, cpu=XEON, method="patchail", offset=0.0):
    """A finished run of ``root`` by hand, whose status.json says it ran on ``cpu`` in ``precision``."""
    from patchail.agents import make_config
    from patchail.io import atomic_write_json, write_csv

    run = root / "cartpole_swingup" / method / f"seed{seed}"
    cfg = make_config("smoke", task="cartpole_swingup", method=method, seed=seed, frames=2000)
    atomic_write_json(run / "config.json", cfg.to_dict())
    write_csv(run / "eval.csv", ["frame", "return"], [{"frame": f, "return": offset + seed + f / 100}
                                                      for f in (0, 1000, 2000)])
    write_csv(run / "train.csv", ["frame", "elapsed_s"], [{"frame": 2000, "elapsed_s": 20.0}])
    rundir = RunDir(run)
    rundir.write_status("done", 2000)
    rundir.record_machine({"frame": 0, **cpu, "onednn_cap": "", "precision": precision, "device": "cpu",
                           "torch": "2.13.0"})
    return run


def _cells(md: str, task: str = "cartpole_swingup") -> list[str]:
    row = next(ln for ln in md.splitlines() if ln.startswith(f"| {task} |"))
    return [c.strip() for c in row.strip("|").split("|")][1:]


def test_a_row_of_fp32_and_bf16_runs_is_refused_naming_them(tmp_path):
    _run(tmp_path, 1, "fp32")
    _run(tmp_path, 2, "bf16", cpu=EPYC)
    with pytest.raises(ReportError) as err:
        write_report(tmp_path, out=tmp_path / "rep")
    text = str(err.value)
    assert "precision fp32 (cartpole_swingup/patchail/seed1), bf16 (cartpole_swingup/patchail/seed2)" in text
    assert "--allow-mixed" in text and not (tmp_path / "rep" / "table.md").exists()
    proc = subprocess.run(PATCHAIL + ["report", str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert "seed1" in proc.stderr and "seed2" in proc.stderr


def test_with_allow_mixed_the_cell_is_marked_and_a_note_names_the_mix(tmp_path):
    _run(tmp_path, 1, "fp32")
    _run(tmp_path, 2, "bf16", cpu=EPYC)
    proc = subprocess.run(PATCHAIL + ["report", str(tmp_path), "--allow-mixed"], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    md = (tmp_path / "report" / "table.md").read_text()
    # seeds 1 and 2 end at 21 and 22 at 2000 frames
    assert _cells(md) == ["**21.5 ± 0.7** †1 (mixed)"]
    note = next(ln for ln in md.splitlines() if ln.startswith("- †1:"))
    assert "precision fp32 (seed 1), bf16 (seed 2)" in note
    runs = (tmp_path / "report" / "runs.md").read_text().splitlines()
    head = [c.strip() for c in runs[2].strip("|").split("|")]
    rows = {ln.split("|")[1].strip(): dict(zip(head, [c.strip() for c in ln.strip("|").split("|")]))
            for ln in runs[4:] if ln.startswith("|")}
    seed2 = rows["cartpole_swingup/patchail/seed2"]
    assert (seed2["cpu"], seed2["cpu flags"], seed2["precision"], seed2["device"], seed2["torch"]) == (
        "AMD EPYC", "AVX-512, AVX512-BF16", "bf16", "cpu", "2.13.0")
    assert rows["cartpole_swingup/patchail/seed1"]["cpu flags"] == "AVX-512"
    assert "bf16" in (tmp_path / "report" / "table.csv").read_text()


def test_runs_on_two_cpus_in_one_precision_get_a_footnote_not_a_refusal(tmp_path):
    _run(tmp_path, 1, "fp32")
    _run(tmp_path, 2, "fp32", cpu=EPYC)
    rep = write_report(tmp_path, out=tmp_path / "rep")
    md = (tmp_path / "rep" / "table.md").read_text()
    assert _cells(md) == ["**21.5 ± 0.7** ‡1"]
    assert "- ‡1: cartpole_swingup patchail ran on different CPUs" in md and "AMD EPYC (seed 2)" in md
    assert {r["precision"] for r in rep["rows"]} == {"fp32"}


def test_two_epycs_of_one_model_name_are_told_apart_by_family_and_model(tmp_path):
    """Two CPUs both named "AMD EPYC", one Zen 3 (family 25) and one Zen 5 (family 26), with the
    same named flags: the footnote names each with its numbers."""
    _run(tmp_path, 1, "fp32", cpu={**EPYC, "cpu_family": "25", "cpu_model_number": "17"})
    _run(tmp_path, 2, "fp32", cpu={**EPYC, "cpu_family": "26", "cpu_model_number": "2"})
    md = (write_report(tmp_path, out=tmp_path / "rep"), (tmp_path / "rep" / "table.md").read_text())[1]
    assert _cells(md) == ["**21.5 ± 0.7** ‡1"]
    note = next(ln for ln in md.splitlines() if ln.startswith("- ‡1:"))
    assert "AMD EPYC (family 25, model 17) (seed 1)" in note and "AMD EPYC (family 26, model 2) (seed 2)" in note


def test_an_old_run_reads_its_machine_from_the_run_header_of_its_log(tmp_path):
    from patchail.io import atomic_write_json, write_csv
    from patchail.agents import make_config

    run = tmp_path / "old"
    atomic_write_json(run / "config.json", make_config("smoke", task="cartpole_swingup", method="bc").to_dict())
    write_csv(run / "eval.csv", ["frame", "return"], [{"frame": 0, "return": 1.0}])
    (run / "log.txt").write_text("patchail: preset cpu, device cpu, precision bf16, 1 thread on AMD EPYC "
                                 "(AVX-512 yes, AMX-BF16 no, AVX512-BF16 yes)\nframe 0\n")
    (r,) = collect_runs(tmp_path)
    assert (r.machine.cpu, r.machine.flags, r.machine.precision, r.machine.source) == (
        "AMD EPYC", "AVX-512, AVX512-BF16", "bf16", "log.txt")
    assert r.machine.torch == "unknown"


@pytest.mark.parametrize("suffix", [".csv", ".json"])
def test_a_reference_file_reads_back_and_shows_as_a_row(tmp_path, suffix):
    from patchail.agents import make_config
    from patchail.config import RL

    cfg = make_config("smoke", task="cartpole_swingup", method=RL, seed=1)
    results = [ReferenceResult("cartpole_swingup", "zero", 1, [0, 1000], [[3.0, 5.0], [7.0, 9.0]]),
               ReferenceResult("cartpole_swingup", "random", 1, [0, 1000], [[1.0, 2.0], [2.0, 3.0]])]
    path = tmp_path / f"ref{suffix}"
    write_reference(path, results, reference_protocol(cfg, "smoke", 2))
    back = read_reference(path)
    assert back.protocol["task"] == "cartpole_swingup" and back.protocol["evaluations"] == 2
    assert [(r.policy, r.frames, r.evaluations) for r in back.results] == [
        (r.policy, r.frames, r.evaluations) for r in results]
    _run(tmp_path / "runs", 1, "fp32")
    rep = write_report(tmp_path / "runs", out=tmp_path / "rep", references=[path])
    zero = next(r for r in rep["rows"] if r["method"] == "reference zero")
    assert zero["mean"] == pytest.approx(6.0) and zero["seeds"] == 1  # the mean of its 4 games
    md = (tmp_path / "rep" / "table.md").read_text()
    assert "fixed policy scored by `patchail reference`" in md


def test_reference_out_writes_a_file_and_refuses_a_bad_suffix_first(tmp_path):
    sets = ["--set", "max_episode_steps=20", "--set", "eval_episodes=2"]
    base = PATCHAIL + ["reference", "--task", "cartpole_swingup", "--policy", "zero", "--preset", "smoke", *sets]
    proc = subprocess.run(base + ["--out", str(tmp_path / "ref.txt")], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr and ".csv or .json" in proc.stderr
    proc = subprocess.run(base + ["--out", str(tmp_path / "ref.json")], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads((tmp_path / "ref.json").read_text())
    assert data["protocol"]["task"] == "cartpole_swingup" and data["protocol"]["eval_episodes"] == 2
    assert [p["policy"] for p in data["policies"]] == ["zero"] and len(data["policies"][0]["returns"][0]) == 2
