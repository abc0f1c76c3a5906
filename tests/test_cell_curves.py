"""benchmarks/cell_curves.py (cells of several kept directories on one axis) and
benchmarks/explain_side_by_side.py (the patch-reward maps of several runs in one figure)."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = [sys.executable, str(ROOT / "benchmarks" / "cell_curves.py")]
KEPT = ROOT / "docs" / "results" / "comparison"


def test_two_cells_of_two_directories_make_one_figure(tmp_path):
    out = tmp_path / "fig" / "curves.png"
    proc = subprocess.run(SCRIPT + ["--task", "cartpole_swingup", "--out", str(out),
                                    f"{KEPT / 'methods'}=patchail@patches (pose)",
                                    f"{KEPT / 'pair'}=patchail+disc_frames=0,disc_pair=false@patches (stack)"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "patches (pose): 3 runs" in proc.stdout and "patches (stack): 3 runs" in proc.stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    svg = out.with_suffix(".svg").read_text()
    assert "patches (pose) (3 seeds)" in svg and "patches (stack) (3 seeds)" in svg


def test_a_row_that_is_not_there_is_one_line_naming_the_rows_it_has(tmp_path):
    proc = subprocess.run(SCRIPT + ["--task", "cartpole_swingup", "--out", str(tmp_path / "x.png"),
                                    f"{KEPT / 'methods'}=nosuch"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert "no row 'nosuch' on cartpole_swingup" in line and "patchail-w" in line
    assert not (tmp_path / "x.png").exists()
    proc = subprocess.run(SCRIPT + ["--task", "cartpole_swingup", "--out", str(tmp_path / "x.png"), "nolabel"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1 and "DIR=LABEL" in proc.stderr


def _load(name):
    import importlib.util
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_side_by_side_stacks_each_runs_panel_under_its_title(tmp_path):
    """benchmarks/explain_side_by_side.py: panels of different widths, one above the other."""
    import matplotlib.image as mpimg
    import numpy as np

    sbs = _load("explain_side_by_side")
    assert sbs.parse_run("runs/a+disc_pair=false/seed0@patches on the pose") == (
        Path("runs/a+disc_pair=false/seed0"), "patches on the pose")
    assert sbs.parse_run("runs/b+x=1") == (Path("runs/b+x=1"), "b+x=1")
    panels = []
    for i, (h, w) in enumerate([(40, 80), (60, 60)]):
        path = tmp_path / f"p{i}.png"
        mpimg.imsave(path, np.full((h, w, 3), 0.2 + 0.6 * i))
        panels.append((f"run {i}", path))
    sbs.stack(panels, tmp_path / "fig.png")
    fig = mpimg.imread(tmp_path / "fig.png")
    assert fig.shape[0] > fig.shape[1] * 0.8  # two panels stacked: taller than one wide panel
    with pytest.raises(SystemExit, match="patchail explain --run .*nowhere failed: .*not a run directory"):
        sbs.explain(tmp_path / "nowhere", tmp_path / "out", steps=2, seed=0)
