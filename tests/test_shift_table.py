"""benchmarks/shift_table.py: shifted against unshifted cells, the fraction kept, Welch's t."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from patchail.agents import make_config
from patchail.io import atomic_write_json, write_csv

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = [sys.executable, str(ROOT / "benchmarks" / "shift_table.py")]


def fake_cell(root: Path, finals: dict[int, list[float]], precision: str = "fp32") -> Path:
    """A cell of finished runs, seed -> its evaluations (the last 3 are what counts)."""
    for seed, returns in finals.items():
        run = root / f"seed{seed}"
        cfg = make_config("smoke", task="cartpole_swingup", method="patchail", seed=seed, frames=1000 * len(returns))
        atomic_write_json(run / "config.json", cfg.to_dict())
        write_csv(run / "eval.csv", ["frame", "return"],
                  [{"frame": 1000 * (i + 1), "return": r} for i, r in enumerate(returns)])
        record = {"cpu": "AMD EPYC", "cpu_family": "26", "cpu_model_number": "2", "precision": precision,
                  "cpu_flags": {"AVX-512": True, "AMX-BF16": False, "AVX512-BF16": True}, "device": "cpu"}
        (run / "status.json").write_text(json.dumps({"state": "done", "machines": [record]}))
    return root


def run(*args):
    return subprocess.run(SCRIPT + [str(a) for a in args], capture_output=True, text=True, timeout=120)


def test_the_table_holds_the_hand_computed_cells_fraction_and_welch(tmp_path):
    # final returns (last 3 evaluations): patches 600, 700, 650 unshifted; 300, 360, 330 shifted
    pu = fake_cell(tmp_path / "pu", {1: [0, 600, 600, 600], 2: [0, 650, 700, 750], 3: [650, 650, 650]})
    ps = fake_cell(tmp_path / "ps", {1: [0, 290, 300, 310], 2: [360, 360, 360], 3: [330, 330, 330]})
    mu = fake_cell(tmp_path / "mu", {1: [400, 400, 400], 2: [500, 500, 500], 3: [450, 450, 450]})
    ms = fake_cell(tmp_path / "ms", {1: [100, 100, 100], 2: [140, 140, 140], 3: [120, 120, 120]})
    proc = run("--shift", "background-medium", "--compare", "patches,mean",
               f"patches@{pu}@{ps}", f"mean@{mu}@{ms}")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    t_patches = stats.ttest_ind([300, 360, 330], [600, 700, 650], equal_var=False)
    assert (f"| patches | 650.0 ± 50.0 | 330.0 ± 30.0 | {330 / 650:.2f} | t = {t_patches.statistic:.2f}"
            in out)
    assert f"| mean | 450.0 ± 50.0 | 120.0 ± 20.0 | {120 / 450:.2f} |" in out
    t = stats.ttest_ind([300, 360, 330], [100, 140, 120], equal_var=False)
    assert f"patches minus mean, background-medium: t = {t.statistic:.2f}" in out and f"p = {t.pvalue:.3f}" in out
    assert np.isclose(t.statistic, 210 / np.sqrt(900 / 3 + 400 / 3))  # by hand
    assert "patches, unshifted: 3 runs, fp32, on AMD EPYC (family 26, model 2) [AVX-512, AVX512-BF16]" in out


def test_bad_rows_and_mixed_precisions_are_one_line(tmp_path):
    a = fake_cell(tmp_path / "a", {1: [1, 2, 3], 2: [1, 2, 3]})
    b = fake_cell(tmp_path / "b", {1: [1, 2, 3]})
    fake_cell(b, {2: [1, 2, 3]}, precision="bf16")
    for args, words in (([f"x@{a}"], "NAME@UNSHIFTED_DIR@SHIFTED_DIR"),
                        ([f"x@{a}@{b}"], "mix precisions (bf16, fp32)"),
                        ([f"x@{a}@{tmp_path / 'none'}"], "no runs"),
                        (["--compare", "x,y", f"x@{a}@{a}"], "--compare wants two row names of x")):
        proc = run(*args)
        assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
        (line,) = proc.stderr.strip().splitlines()
        assert words in line
