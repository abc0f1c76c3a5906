"""Experiments: sweeps over tasks x methods x seeds (local or Ray) and paper-style reports."""

from patchail.experiments.paper_table import PAPER, SOURCE, paper_value
from patchail.experiments.report import ReportError, collect_runs, write_report
from patchail.experiments.sweep import GRIDS, RunSpec, SweepError, parse_seeds, plan_sweep, run_sweep

__all__ = ["GRIDS", "PAPER", "ReportError", "RunSpec", "SOURCE", "SweepError", "collect_runs", "paper_value",
           "parse_seeds", "plan_sweep", "run_sweep", "write_report"]
