"""benchmarks/cell_curves.py: cells of several kept directories on one axis, and one-line errors."""

import subprocess
import sys
from pathlib import Path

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
