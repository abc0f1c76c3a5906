"""docs/results.md claims only what the kept runs rebuild: every final-return cell of its tables
is recomputed here from the files under docs/results/comparison/ (each run's mean of its last 3
evaluations, then the mean ± sample std over seeds) and must appear on the page as printed."""

from pathlib import Path

import pytest

from patchail.experiments.report import collect_runs, group_runs
from patchail.stats import format_mean_std, mean_std

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "results.md").read_text()
KEPT = ROOT / "docs" / "results" / "comparison"

#: (kept directory, row label) of every cell the page tabulates
CELLS = [
    ("methods", "patchail"), ("methods", "patchail-w"), ("methods", "patchail-b"), ("methods", "shared-enc"),
    ("methods", "indep-enc"), ("methods", "bc"),
    ("pair", "patchail+disc_frames=0,disc_pair=false"), ("pair", "patchail+disc_frames=0,disc_pair=true"),
    ("bc-augmented", "patchail+bc_weight=1.0,episodes=1"), ("bc-augmented", "shared-enc+bc_weight=1.0,episodes=1"),
    ("bc-augmented", "rot+episodes=1"),
    ("methods_walker_stand", "shared-enc"), ("methods_walker_stand", "bc"),
    ("methods_walker_stand", "rl+image_size=56,update_every_steps=2"),
    ("pair_walker_stand", "patchail+disc_frames=0,disc_pair=true"), ("long_walker_stand", "patchail+frames=400000"),
    ("methods_finger_spin", "patchail"), ("methods_finger_spin", "shared-enc"), ("methods_finger_spin", "bc"),
    ("methods_finger_spin", "rl+image_size=56,update_every_steps=2"),
    ("pair_finger_spin", "patchail+disc_frames=0,disc_pair=true"), ("long_finger_spin", "patchail+frames=400000"),
    ("methods_freeway", "patchail"), ("methods_freeway", "patchail+frames=1000000"),
    ("aggregation_freeway", "patchail+aggregation=min"), ("disclr_freeway", "patchail+disc_lr=0.0005"),
    ("disclr_freeway", "patchail+disc_lr=0.0005,frames=700000"),
    ("rl_freeway", "rl"),
    ("reward_timing", "patchail+reward_timing=episode-end"), ("bf16_cartpole", "patchail"), ("main_job", "patchail"),
    ("equal_input", "patchail+disc_output=mean"), ("equal_input", "indep-enc+disc_frames=1,disc_pair=false"),
    ("equal_input", "patchail+disc_frames=0,disc_output=mean,disc_pair=true"),
    ("same_cpu", "patchail"),
    ("shift_background-medium", "patchail+visual_shift=background-medium"),
    ("shift_background-medium", "patchail+disc_output=mean,visual_shift=background-medium"),
    ("shift_background-medium", "bc+visual_shift=background-medium"),
    ("shift_background-medium", "indep-enc+disc_frames=1,disc_pair=false,visual_shift=background-medium"),
]


def final_cell(directory: str, label: str) -> str:
    groups = group_runs(collect_runs(KEPT / directory))
    (group,) = [g for (task, lab), g in groups.items() if lab == label]
    values = group.last(3)
    assert len(values) == len(group.runs) >= 1, f"{directory}/{label}: unfinished runs"
    return format_mean_std(*mean_std(values))


@pytest.mark.parametrize("directory,label", CELLS)
def test_every_final_return_on_the_results_page_is_rebuilt_from_the_kept_runs(directory, label):
    cell = final_cell(directory, label)
    assert cell in PAGE, f"{directory}/{label}: {cell} is not on docs/results.md"


def test_walker_stands_mixed_patchail_cell_is_shown_by_precision_not_averaged():
    groups = group_runs(collect_runs(KEPT / "methods_walker_stand"))
    (g,) = [g for (task, lab), g in groups.items() if lab == "patchail"]
    by_precision = {}
    for run in g.runs:
        by_precision.setdefault(run.machine.precision, []).append(run.last(3))
    assert sorted(by_precision) == ["bf16", "fp32"]
    assert format_mean_std(*mean_std(by_precision["fp32"])) in PAGE
    assert format_mean_std(*mean_std(by_precision["bf16"])) in PAGE
    assert format_mean_std(*mean_std(g.last(3))) not in PAGE  # the mixed mean is not claimed


def test_the_drqv2_cells_kept_as_bare_csvs_are_rebuilt_by_final_return(capsys):
    import runpy
    import sys

    files = sorted(str(p) for p in (ROOT / "docs" / "results").glob("drqv2_cpu_cartpole_swingup_encstrides2211_seed*_eval.csv"))
    argv = sys.argv
    sys.argv = ["final_return.py", *files]
    try:
        with pytest.raises(SystemExit) as done:
            runpy.run_path(str(ROOT / "benchmarks" / "final_return.py"), run_name="__main__")
    finally:
        sys.argv = argv
    assert done.value.code == 0
    summary = capsys.readouterr().out.strip().splitlines()[-1]
    cell = summary.split(": ", 1)[1].split(" (")[0]
    assert len(files) == 2 and f"{cell} (2 seeds" in PAGE


def test_the_freeway_reference_levels_come_from_the_kept_reference_file():
    from patchail.experiments.report import reference_groups

    groups = reference_groups([ROOT / "docs" / "results" / "reference" / "freeway.csv"])
    levels = {label: format_mean_std(*mean_std(g.last(3))) for (task, label), g in groups.items()}
    assert levels == {"reference always-up": "21.0", "reference random": "0.0"}
    assert "| always UP (`docs/results/reference/freeway.csv`, 30 games) | 21.0 |" in PAGE


def test_the_visual_shift_table_is_what_shift_table_prints_from_the_kept_runs():
    import subprocess
    import sys

    shifted = KEPT / "shift_background-medium" / "cartpole_swingup"
    rows = [f"patches@{KEPT / 'same_cpu' / 'cartpole_swingup' / 'patchail'}@{shifted / 'patchail+visual_shift=background-medium'}",
            f"mean@{KEPT / 'equal_input' / 'cartpole_swingup' / 'patchail+disc_output=mean'}"
            f"@{shifted / 'patchail+disc_output=mean,visual_shift=background-medium'}",
            f"indep-enc@{KEPT / 'equal_input' / 'cartpole_swingup' / 'indep-enc+disc_frames=1,disc_pair=false'}"
            f"@{shifted / 'indep-enc+disc_frames=1,disc_pair=false,visual_shift=background-medium'}",
            f"BC@{KEPT / 'methods' / 'cartpole_swingup' / 'bc'}@{shifted / 'bc+visual_shift=background-medium'}"]
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "shift_table.py"), "--shift", "background-medium",
                           "--compare", "patches,mean", *rows], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    table = [line for line in proc.stdout.splitlines() if line.startswith("| ")]
    assert len(table) == 1 + 4  # the header and a row per method
    (welch,) = [line for line in proc.stdout.splitlines() if line.startswith("Welch's t, patches minus mean")]
    for line in table + [welch]:
        assert line in PAGE, f"not on docs/results.md: {line}"
