"""``patchail report``: learning curves, a Table-1-style table beside the paper's, a run summary.

Works on partial results: a cell counts only the seeds whose ``eval.csv`` has a row at exactly
the requested frame (``n=k/K`` marks missing seeds; ``—`` marks a cell no seed reached), and a
curve point averages the seeds that reached it. Nothing is interpolated or invented. An
evaluation counts at the frame of its schedule it stands for (:func:`scheduled_frame`): on Atari
it falls on the first agent step at or past that frame (40 003 for 40 000), a few frames apart
from seed to seed.

Runs are named by their directory. A sweep's run ``[PREFIX/]TASK/LABEL/seedS`` is seed S of the row
``[PREFIX/]LABEL``; any other run directory is a row of its own, named by its path under the results
directory. Two runs that would be the same seed of the same row are refused, and two rows that hold
the same experiment (the same config, seed included) are named in a warning. Every ``±`` is the
sample std over seeds (ddof = 1, :mod:`patchail.stats`).

Each run's machine (:class:`Machine`: CPU model and flags, precision, device, torch) comes from its
``status.json`` (``machines``, one record a session), else from the run header lines of its
``log.txt``, else from its config (precision and device; the rest ``unknown``). A row whose runs
differ in precision or device is refused (:func:`check_machines`) unless ``allow_mixed``: then its
cells are marked and a note names the mix; a row whose runs differ only in CPU model gets a note.
A reference file (``patchail reference --out``) joins the table as a row of its own
(:func:`read_reference`).
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from patchail.config import RL
from patchail.errors import PatchailError
from patchail.experiments.paper_table import PAPER, SOURCE, paper_value
from patchail.experiments.sweep import run_status
from patchail.io import atomic_write_bytes, read_csv
from patchail.hardware import NAMED_CPU_FLAGS, parse_description
from patchail.rundir import CONFIG_NAME, RunDir
from patchail.stats import SPREAD, format_mean_std, mean_std


class ReportError(PatchailError, ValueError):
    """Nothing to report; one line naming the directory."""


#: config keys that do not change what a run computes: two runs differing only in these are one experiment
_NOT_THE_EXPERIMENT = ("num_threads", "device", "max_minutes", "frames", "stop_return")


def scheduled_frame(frame: int, every: int, step_frames: int) -> int:
    """The frame of the evaluation schedule (0, ``every``, 2 ``every``, ...) that an evaluation
    logged at ``frame`` stands for: the schedule point below it when it lies less than one agent
    step (``step_frames`` frames) past it, else ``frame`` itself (a run stopped between points)."""
    past = frame % every if every > 0 else 0
    return frame - past if past < step_frames else frame


#: what a run's machine shows where no file of the run says it
UNKNOWN = "unknown"
#: a run header line of a run's ``log.txt`` (``patchail.cli.run_header``), old runs' only record of their CPU
_HEADER = re.compile(r"^patchail: preset \S+, device (?P<device>\S+), precision (?P<precision>\S+), "
                     r"\d+ threads? on (?P<cpu>.+)$")


@dataclass(frozen=True)
class Machine:
    """What a run ran on: each field one value, or ``A + B`` for a run resumed elsewhere."""

    cpu: str = UNKNOWN  # model name, with its family and model number where recorded
    flags: str = UNKNOWN  # the NAMED_CPU_FLAGS it has ("AVX-512, AVX512-BF16"; "none"), any oneDNN cap
    precision: str = UNKNOWN
    device: str = UNKNOWN
    torch: str = UNKNOWN
    source: str = ""  # the file it was read from: status.json, log.txt or config.json


def _flags_text(flags: dict[str, bool], cap: str = "") -> str:
    """``AVX-512, AVX512-BF16`` (the named flags present), ``none``; ``(oneDNN capped at CAP)`` after."""
    text = ", ".join(name for name in NAMED_CPU_FLAGS.values() if flags.get(name)) or "none"
    return f"{text} (oneDNN capped at {cap})" if cap else text


def _joined(values: list[str]) -> str:
    """The distinct ``values`` in order, joined by `` + ``: one value for a run that stayed on one machine."""
    return " + ".join(dict.fromkeys(v or UNKNOWN for v in values)) or UNKNOWN


def _cpu_text(record: dict) -> str:
    """``AMD EPYC (family 26, model 2)``; the model name alone for a record without the numbers."""
    numbers = ", ".join(f"{name} {record[key]}" for name, key in (("family", "cpu_family"), ("model", "cpu_model_number"))
                        if record.get(key))
    return f"{record.get('cpu', '')} ({numbers})" if numbers and record.get("cpu") else record.get("cpu", "")


def _machine_from_records(records: list[dict], source: str) -> Machine:
    return Machine(cpu=_joined([_cpu_text(r) for r in records]),
                   flags=_joined([_flags_text(r["cpu_flags"], r.get("onednn_cap", "")) if "cpu_flags" in r else ""
                                  for r in records]),
                   precision=_joined([r.get("precision", "") for r in records]),
                   device=_joined([f"{r['device']} ({r['gpu']})" if r.get("gpu") else r.get("device", "")
                                   for r in records]),
                   torch=_joined([r.get("torch", "") for r in records]), source=source)


def run_machine(run: Path, cfg: dict) -> Machine:
    """The machine of the run in ``run`` (see the module doc for where it is read from)."""
    records = [m for m in RunDir(run).read_status().get("machines", []) if isinstance(m, dict)]
    if records:
        return _machine_from_records(records, "status.json")
    try:
        lines = (run / "log.txt").read_text(errors="replace").splitlines()
    except OSError:
        lines = []
    for line in lines:
        if (m := _HEADER.match(line.strip())) and (cpu := parse_description(m["cpu"])):
            model, flags, cap = cpu
            records.append({"cpu": model, "cpu_flags": flags, "onednn_cap": cap, "precision": m["precision"],
                            "device": m["device"]})
    if records:
        return _machine_from_records(records, "log.txt")
    resolved = lambda key: cfg.get(key) if cfg.get(key) not in (None, "", "auto") else UNKNOWN  # noqa: E731
    return Machine(precision=resolved("precision"), device=resolved("device"), source="config.json")


@dataclass
class Run:
    path: Path
    name: str  # the run's directory under the results directory ("." for the results directory itself)
    task: str
    method: str
    label: str  # its row: the sweep's method[+variant] part with any folders above the task, or its directory
    seed: int
    frames_target: int
    evals: dict[int, float]  # frame -> mean eval return
    frame: int  # furthest frame reached (eval or train log)
    elapsed_s: float
    state: str
    similarity: dict[int, float] = field(default_factory=dict)  # frame -> mean Sim (PatchAIL-W/-B only)
    config: dict = field(default_factory=dict, repr=False)
    machine: Machine = field(default_factory=Machine)

    def last(self, n: int) -> float | None:
        """The mean of the run's last ``n`` evaluations, or None where it has fewer."""
        frames = sorted(self.evals)[-n:]
        return float(np.mean([self.evals[f] for f in frames])) if n > 0 and len(frames) == n else None


@dataclass
class Group:
    task: str
    label: str
    method: str
    runs: list[Run] = field(default_factory=list)
    #: a reference row's (:func:`reference_groups`): each seed's mean return over all its games
    reference: dict[int, float] = field(default_factory=dict)
    reference_note: str = ""

    def at(self, frame: int) -> list[float]:
        if self.reference:  # a fixed policy: the same value at every frame
            return list(self.reference.values())
        return [r.evals[frame] for r in self.runs if frame in r.evals]

    def last(self, n: int) -> list[float]:
        """Each finished run's mean of its last ``n`` evaluations (the runs' final return)."""
        if self.reference:
            return list(self.reference.values())
        return [v for r in self.runs if r.state == "finished" and (v := r.last(n)) is not None]

    @property
    def size(self) -> int:
        """Its seeds: runs, or a reference row's seeds."""
        return len(self.reference) or len(self.runs)


def file_name(task: str) -> str:
    """A task as part of a file name: ``atari/Breakout`` -> ``atari_Breakout``."""
    return task.replace("/", "_")


#: What a ``config.json`` must hold to be a run's: the keys the report reads, and their types.
_RUN_CONFIG_KEYS = {"task": str, "seed": int, "frames": int}


def _run_config(run: Path) -> dict:
    """``run``'s config; a :class:`~patchail.rundir.RunDirError` naming the file if it is
    unreadable or not a run's (another program's ``config.json`` in the results tree)."""
    from patchail.rundir import RunDirError

    cfg = RunDir(run).read_config()
    bad = [k for k, kind in _RUN_CONFIG_KEYS.items()
           if not isinstance(cfg.get(k), kind) or isinstance(cfg.get(k), bool)]
    if bad:
        raise RunDirError(f"{RunDir(run).config}: not a run's config (no {', '.join(map(repr, bad))})")
    return cfg


def collect_runs(results: str | Path, warn=None) -> list[Run]:
    """Every run directory (a ``config.json``) under ``results``. A directory whose metadata is
    unreadable or not a run's is left out, and ``warn`` (default: stderr) names the file."""
    from patchail.rundir import RunDirError

    warn = warn or (lambda line: print(line, file=sys.stderr))
    runs = []
    for cfg_path in sorted(Path(results).rglob(CONFIG_NAME)):
        run = cfg_path.parent
        try:
            cfg = _run_config(run)
            state, machine = run_status(run), run_machine(run, cfg)
        except RunDirError as exc:
            warn(f"warning: left out of the report: {exc}")
            continue
        method = cfg.get("method", RL)
        parts = run.relative_to(results).parts
        label = run_label(parts, cfg["task"], int(cfg["seed"]), method)
        evals = {}
        every, step_frames = _int(cfg.get("eval_every_frames"), 0), _int(cfg.get("action_repeat"), 1)
        for row in read_csv(RunDir(run).eval_log):
            try:
                evals[scheduled_frame(int(row["frame"]), every, step_frames)] = float(row["return"])
            except (KeyError, TypeError, ValueError):
                continue
        train = read_csv(RunDir(run).train_log)
        try:
            elapsed = float(train[-1]["elapsed_s"]) if train and train[-1].get("elapsed_s") else float("nan")
        except ValueError:
            elapsed = float("nan")
        frame = max([*evals, *(f for r in train if (f := _int(r.get("frame"), None)) is not None)], default=0)
        runs.append(Run(run, "/".join(parts) or ".", cfg["task"], method, label, int(cfg["seed"]),
                        int(cfg["frames"]), evals, frame, elapsed, state, _similarity(method, train), cfg, machine))
    return runs


def _int(value, default):
    """``value`` as an int (``"1000"``, ``1000``), or ``default`` for anything else."""
    try:
        return int(float(value))
    except (TypeError, ValueError, OverflowError):
        return default


def run_label(parts: tuple[str, ...], task: str, seed: int, method: str) -> str:
    """The row of a run at ``parts`` (its directory under the results directory).

    A sweep's layout is ``[prefix/]task/method[+variant]/seedS`` (RunSpec.name): the row is
    ``[prefix/]method[+variant]``, so sweeps kept side by side under one directory stay apart. Any
    other run is a row of its own, named by its directory (its method if it is the results
    directory itself)."""
    task_parts = tuple(task.split("/"))  # an Atari game by ROM name, atari/<Game>, is two parts
    k = len(task_parts)
    if len(parts) >= k + 2 and parts[-2 - k:-2] == task_parts and parts[-1] == f"seed{seed}":
        return "/".join((*parts[:-2 - k], parts[-2]))
    return "/".join(parts) or method


def check_duplicates(runs: list[Run], warn=None) -> None:
    """Refuse two runs that would be the same seed of one row; warn about two rows holding the same
    experiment (equal configs but for :data:`_NOT_THE_EXPERIMENT`), which a reader would take for
    two settings."""
    seen: dict[tuple[str, str, int], Run] = {}
    for r in runs:
        other = seen.setdefault((r.task, r.label, r.seed), r)
        if other is not r:
            raise ReportError(f"{other.path} and {r.path} are both seed {r.seed} of {r.task} {r.label}: "
                              "move one of them out of the results directory, or report each directory alone")
    warn = warn or (lambda line: print(line, file=sys.stderr))
    by_experiment: dict[str, list[Run]] = {}
    for r in runs:
        key = json.dumps({k: v for k, v in r.config.items() if k not in _NOT_THE_EXPERIMENT}, sort_keys=True)
        by_experiment.setdefault(key, []).append(r)
    for same in by_experiment.values():
        if len({r.label for r in same}) > 1:
            names = ", ".join(r.name for r in same)
            warn(f"warning: {names} are the same experiment ({same[0].task} {same[0].method} seed {same[0].seed}, "
                 "equal configs) in different rows; the table shows each row apart")


def _similarity(method: str, train: list[dict[str, str]]) -> dict[int, float]:
    """``frame -> similarity`` of the ``train.csv`` rows of a method whose reward uses it."""
    from patchail.agents.registry import is_imitation, method_class

    if not (is_imitation(method) and method_class(method).uses_similarity):
        return {}
    out = {}
    for row in train:
        try:
            value = float(row.get("similarity", "nan"))
        except ValueError:
            continue
        if math.isfinite(value):
            out[int(row["frame"])] = value
    return out


def group_runs(runs: list[Run]) -> dict[tuple[str, str], Group]:
    groups: dict[tuple[str, str], Group] = {}
    for r in runs:
        groups.setdefault((r.task, r.label), Group(r.task, r.label, r.method)).runs.append(r)
    for g in groups.values():
        g.runs.sort(key=lambda r: r.seed)
    return groups


#: the ``method`` of a reference row, and the start of its label (``reference always-up``)
REFERENCE = "reference"


def reference_groups(paths: list[str | Path]) -> dict[tuple[str, str], Group]:
    """One row per (task, policy) of the reference files at ``paths`` (``patchail reference
    --out``): per seed, the policy's mean return over every game of the file. Two files holding
    the same seed of one policy are refused."""
    from patchail.experiments.reference import ReferenceError, read_reference

    groups: dict[tuple[str, str], Group] = {}
    seen: dict[tuple[str, str, int], Path] = {}
    for path in paths:
        try:
            ref = read_reference(path)
        except ReferenceError as exc:
            raise ReportError(str(exc)) from None
        proto = ref.protocol
        for res in ref.results:
            label = f"{REFERENCE} {res.policy}"
            other = seen.setdefault((res.task, label, res.seed), ref.path)
            if other != ref.path:
                raise ReportError(f"{other} and {ref.path} both hold seed {res.seed} of {res.task} {label}: "
                                  "pass one of them")
            g = groups.setdefault((res.task, label), Group(res.task, label, REFERENCE))
            g.reference[res.seed] = float(np.mean(res.episodes)) if res.episodes else math.nan
            per = {len(ev) for ev in res.evaluations}
            note = (f"{res.task} {label}: a fixed policy scored by `patchail reference` ({ref.path}: preset "
                    f"{proto['preset']}, {len(res.evaluations)} evaluation(s) of {'/'.join(map(str, sorted(per)))} "
                    f"game(s) from seed {res.seed}); its value, the same in every section, is each seed's mean "
                    "over all its games")
            g.reference_note = "; ".join(filter(None, [g.reference_note, note]))
    return groups


def _seed_names(runs: list[Run]) -> str:
    return ", ".join(f"seed {r.seed}" for r in runs)


def _by(runs: list[Run], attr: str) -> dict[str, list[Run]]:
    """The runs of each value of their machine's ``attr``, in the order the values come."""
    out: dict[str, list[Run]] = {}
    for r in runs:
        out.setdefault(getattr(r.machine, attr), []).append(r)
    return out


def machine_mix(g: Group, names=_seed_names) -> tuple[str, str] | None:
    """``("mixed", text)`` where the runs of ``g`` differ in precision or device, ``("cpu",
    text)`` where they differ only in CPU model, else None; ``text`` names which run has which
    (``names`` writes a list of runs)."""
    parts = [f"{attr} " + ", ".join(f"{v} ({names(rs)})" for v, rs in by.items())
             for attr in ("precision", "device") if len(by := _by(g.runs, attr)) > 1]
    if parts:
        return "mixed", f"{g.task} {g.label} mixes " + "; ".join(parts)
    if len(cpus := _by(g.runs, "cpu")) > 1:
        return "cpu", (f"{g.task} {g.label} ran on different CPUs, in one precision and on one device: "
                       + "; ".join(f"{v} ({names(rs)})" for v, rs in cpus.items()))
    return None


def check_machines(groups: dict[tuple[str, str], Group], allow_mixed: bool = False) -> None:
    """Refuse a row whose runs differ in precision or device (one line naming the runs), unless
    ``allow_mixed``: one cell over two setups would read as one setup's seeds."""
    if allow_mixed:
        return
    names = lambda runs: ", ".join(r.name for r in runs)  # noqa: E731
    mixed = [mix[1] for g in groups.values() if (mix := machine_mix(g, names)) and mix[0] == "mixed"]
    if mixed:
        raise ReportError("; ".join(mixed) + ": one cell would average runs of different setups; report them "
                          "apart, or pass --allow-mixed to tabulate the row marked, its mix in a note")


# ---------------------------------------------------------------------- table
def last_label(n: int) -> str:
    """The ``frames`` of a table cell that holds each finished run's mean of its last ``n`` evaluations."""
    return f"last{n}"


def table_columns(at: list[int], last: int = 0) -> list[int | str]:
    """The table's sections: each ``at`` frame, then with ``last`` the :func:`last_label` one."""
    return [*at, *([last_label(last)] if last > 0 else [])]


def table_rows(groups: dict[tuple[str, str], Group], at: list[int], last: int = 0) -> list[dict]:
    """Long-format cells: one per (task, label, frames), then, with ``last``, one per (task, label)
    of each finished run's mean of its last ``last`` evaluations (``frames`` = ``last<n>``)."""
    rows = []
    for (task, label), g in sorted(groups.items()):
        mix = machine_mix(g)
        for frames in table_columns(at, last):
            values = g.at(frames) if isinstance(frames, int) else g.last(last)
            mean, std = mean_std(values)  # NaN std for one seed, NaN both for none
            # the method at the paper's settings (no paper value for a last-n cell)
            paper = paper_value(task, g.method, frames) if isinstance(frames, int) else None
            rows.append({"task": task, "method": label, "base_method": g.method, "frames": frames,
                         "mean": mean, "std": std, "seeds": len(values), "seeds_total": g.size,
                         "paper_mean": paper[0] if paper else math.nan,
                         "paper_std": paper[1] if paper else math.nan,
                         "paper_source": SOURCE if paper else "",
                         "precision": _joined([r.machine.precision for r in g.runs]) if g.runs else "",
                         "device": _joined([r.machine.device for r in g.runs]) if g.runs else "",
                         "reference": bool(g.reference),
                         "mix": mix[0] if mix else "", "note": mix[1] if mix else g.reference_note})
    return rows


def table_header(rows: list[dict], at: list[int], runs: str = "") -> str:
    """What the table holds, in one paragraph: the statistic, the spread, the marks it uses."""
    brackets = any(not math.isnan(r["paper_mean"]) for r in rows)
    paper_after = bool(sorted({f for (_, _, f) in PAPER} - set(at)))
    text = ((f"{runs}. " if runs else "")
            + "Eval return (the true reward) at each frame count below: per row, the mean over seeds of each "
            f"run's evaluation at exactly that frame, ± the {SPREAD} over seeds. A row is a method, or a "
            "sweep's method+variant, named by its directory. Best of ours per task in bold; `n=k/K`: only k of "
            "K seeds reached that frame; a single seed's value has no ±; `—`: no seed reached it.")
    last = next((r["frames"] for r in rows if isinstance(r["frames"], str)), None)
    if last:
        text += (f" The final section averages each finished run's last {last.removeprefix('last')} "
                 "evaluations first; its `n=k/K` counts the finished runs.")
    if brackets:
        text += f" In brackets: the paper's value at that frame for the method at its default settings ({SOURCE})."
    if paper_after:
        text += " The paper's own rows at its budgets follow, with the ± it prints."
    if any(r.get("reference") for r in rows):
        text += (" A `reference` row is a fixed policy scored by `patchail reference` (its note says how): "
                 "not bold, the same value in every section.")
    if any(r.get("mix") == "mixed" for r in rows):
        text += " `†n (mixed)`: the row's runs differ in precision or device (note n names which)."
    if any(r.get("mix") == "cpu" for r in rows):
        text += " `‡n`: the row's runs ran on different CPUs (note n)."
    return text


#: the mark of a row's note in its cells, by :func:`machine_mix`'s kind ("" for a reference row)
_MARKS = {"mixed": "†", "cpu": "‡", "": ""}


def table_notes(rows: list[dict]) -> dict[tuple[str, str], tuple[str, str]]:
    """``(task, row) -> (mark, text)`` of the rows with a note: ``†n`` or ``‡n`` (numbered in
    order) for a machine note, ``""`` for a reference row's."""
    notes: dict[tuple[str, str], tuple[str, str]] = {}
    for r in rows:
        if r.get("note") and (r["task"], r["method"]) not in notes:
            mark = _MARKS[r.get("mix", "")]
            n = sum(1 for m, _ in notes.values() if m) + 1
            notes[r["task"], r["method"]] = (f"{mark}{n}" if mark else "", r["note"])
    return notes


def markdown_table(rows: list[dict], at: list[int], runs: str = "", last: int = 0) -> str:
    """The table of :func:`table_rows`; ``runs`` (say ``"6 runs under results/"``) opens its header."""
    labels = sorted({r["method"] for r in rows})
    tasks = sorted({r["task"] for r in rows})
    cell = {(r["task"], r["method"], r["frames"]): r for r in rows}
    notes = table_notes(rows)
    lines = [table_header(rows, at, runs), ""]
    for frames in table_columns(at, last):
        title = (f"### {frames:,} frames" if isinstance(frames, int) else
                 f"### Final: each finished run's mean of its last {last} evaluations")
        lines += [title, "", "| task | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for task in tasks:
            present = [cell[task, m, frames] for m in labels if (task, m, frames) in cell]
            best = max((c["mean"] for c in present if c["seeds"] and not c.get("reference")), default=None)
            parts = []
            for m in labels:
                c = cell.get((task, m, frames))
                if c is None:
                    parts.append("")
                    continue
                # one seed's std is NaN: its value stands alone, as a "± 0.0" would read as a spread
                text = format_mean_std(c["mean"], c["std"]) if c["seeds"] else "—"
                if c["seeds"] and c["mean"] == best and not c.get("reference"):
                    text = f"**{text}**"
                if c["seeds"] and c["seeds"] < c["seeds_total"]:
                    text += f" (n={c['seeds']}/{c['seeds_total']})"
                elif c["seeds"] and c["seeds_total"] == 1:
                    text += f" ({_seeds_label(1)})"
                if not math.isnan(c["paper_mean"]):
                    text += f" [{c['paper_mean']:.0f} ± {c['paper_std']:.0f}]"
                if (mark := notes.get((task, m), ("", ""))[0]):
                    text += f" {mark}" + (" (mixed)" if c["mix"] == "mixed" else "")
                parts.append(text)
            lines.append(f"| {task} | " + " | ".join(parts) + " |")
        lines.append("")
    if notes:
        lines += [f"- {mark}: {text}" if mark else f"- {text}" for mark, text in notes.values()] + [""]
    lines += paper_rows(rows, labels, tasks, at)
    return "\n".join(lines)


def paper_rows(rows: list[dict], labels: list[str], tasks: list[str], at: list[int]) -> list[str]:
    """The paper's rows at its own frame counts (500K and 1M), for the frame counts not asked for,
    so a table at a smaller budget still has the paper's numbers beside it."""
    method_of = {r["method"]: r["base_method"] for r in rows}
    lines = []
    for frames in sorted({f for (_, _, f) in PAPER} - set(at)):
        cells = {(t, m): paper_value(t, method_of[m], frames) for t in tasks for m in labels}
        if not any(cells.values()):
            continue
        lines += [f"### The paper at {frames:,} frames ({SOURCE}; a variant gets its method's value)", "",
                  "| task | " + " | ".join(labels) + " |", "|---|" + "---|" * len(labels)]
        for task in tasks:
            parts = [f"{c[0]:.0f} ± {c[1]:.0f}" if (c := cells[task, m]) else "" for m in labels]
            lines.append(f"| {task} | " + " | ".join(parts) + " |")
        lines.append("")
    return lines


def csv_table(rows: list[dict]) -> str:
    buf = io.StringIO()
    keys = ["task", "method", "frames", "mean", "std", "seeds", "seeds_total", "paper_mean", "paper_std",
            "paper_source", "precision", "device", "note"]
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    for r in rows:
        w.writerow({k: ("" if isinstance(r[k], float) and math.isnan(r[k]) else r[k]) for k in keys})
    return buf.getvalue()


# ---------------------------------------------------------------------- curves
def curve(g: Group, series: str = "evals") -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(frames, mean, std, n)`` over the seeds that reached each frame of ``series`` (``evals``,
    or ``similarity``); ``std`` is the sample std (ddof = 1)."""
    frames = sorted({f for r in g.runs for f in getattr(r, series)})
    vals = [[getattr(r, series)[f] for r in g.runs if f in getattr(r, series)] for f in frames]
    stats = [mean_std(v) for v in vals]  # the sample std; NaN (no band) where one seed got there
    return (np.array(frames), np.array([m for m, _ in stats]), np.array([sd for _, sd in stats]),
            np.array([len(v) for v in vals]))


def task_figure(task: str, groups: list[Group], series: str = "evals"):
    """One task's curves, one colour per row: the mean over seeds, ± the sample std shaded. Eval
    returns with the paper's expert return dashed, or the similarity of PatchAIL-W/-B (App. B.4)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from patchail.experiments.paper_table import EXPERT

    fig = Figure(figsize=(6.4, 4.2))
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for i, g in enumerate(sorted(groups, key=lambda g: g.label)):
        x, mean, std, n = curve(g, series)
        if len(x) == 0:
            continue
        color = f"C{i % 10}"
        ax.plot(x, mean, color=color, label=f"{g.label} ({_seeds_label(len(g.runs))})")
        ax.fill_between(x, mean - std, mean + std, color=color, alpha=0.2, linewidth=0)
    if series == "evals" and task in EXPERT:
        ax.axhline(EXPERT[task][0], color="black", linestyle="--", linewidth=1, label="expert (paper)")
    ax.set_xlabel("frames")
    ax.set_ylabel("eval return (true reward)" if series == "evals" else "similarity to the expert (Sim)")
    ax.set_title(task if series == "evals" else f"{task}: similarity over training")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, title=f"mean over seeds, shaded ± {SPREAD}", title_fontsize=8)
    return fig


def plot_task(task: str, groups: list[Group], series: str = "evals") -> tuple[bytes, bytes]:
    """PNG and SVG of :func:`task_figure`."""
    fig = task_figure(task, groups, series)
    png, svg = io.BytesIO(), io.BytesIO()
    fig.savefig(png, format="png", dpi=120, bbox_inches="tight")
    fig.savefig(svg, format="svg", bbox_inches="tight")
    return png.getvalue(), svg.getvalue()


# ---------------------------------------------------------------------- summary
def runs_summary(runs: list[Run], at: list[int] | None = None, last: int = 0) -> str:
    """One row per run: state, frames, wall time, frames/s, its eval return at each ``at`` frame
    (``–`` where it has no eval row there), its best eval with the frame, its last eval, with
    ``last`` the mean of its last ``last`` evaluations, and its :class:`Machine` (CPU model, CPU
    flags, precision, device, torch; ``A + B`` for a run resumed on another machine)."""
    at = list(at or [])
    counts: dict[str, int] = {}
    for r in runs:
        counts[r.state] = counts.get(r.state, 0) + 1
    head = ["run", "state", "frames", "target", "wall min", "frames/s", *(_frames_label(f) for f in at),
            "best", "last eval", *([f"mean of last {last}"] if last > 0 else []),
            "cpu", "cpu flags", "precision", "device", "torch"]
    lines = ["Runs: " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())), "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in sorted(runs, key=lambda r: r.name):
        fps = r.frame / r.elapsed_s if r.elapsed_s and r.elapsed_s == r.elapsed_s and r.elapsed_s > 0 else math.nan
        last_eval = f"{r.evals[max(r.evals)]:.1f}" if r.evals else "–"
        # the earliest frame wins a tie, so "best (frame)" says when the run first got there
        best_frame = max(sorted(r.evals), key=lambda f: r.evals[f]) if r.evals else None
        best = f"{r.evals[best_frame]:.1f} ({_frames_label(best_frame)})" if r.evals else "–"
        cells = [r.name, r.state, str(r.frame), str(r.frames_target),
                 f"{r.elapsed_s / 60:.1f}", f"{fps:.0f}", *(f"{r.evals[f]:.1f}" if f in r.evals else "–" for f in at),
                 best, last_eval]
        if last > 0:
            cells.append(f"{v:.1f}" if (v := r.last(last)) is not None else "–")
        m = r.machine
        cells += [m.cpu, m.flags, m.precision, m.device, m.torch]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def _seeds_label(n: int) -> str:
    """``1`` -> ``1 seed``, ``3`` -> ``3 seeds``: the count a table cell or a legend names."""
    return f"{n} seed{'' if n == 1 else 's'}"


def _frames_label(frame: int) -> str:
    """``150000`` -> ``150K``; frames that are not whole thousands stay as they are."""
    return f"{frame // 1000}K" if frame and frame % 1000 == 0 else str(frame)


def write_report(results: str | Path, out: str | Path | None = None, at: list[int] | None = None,
                 last: int = 0, allow_mixed: bool = False, references: list[str | Path] | None = None) -> dict:
    """Write curves, tables and the run summary for ``results``; returns what was written. With
    ``last``, the tables also hold each finished run's mean of its last ``last`` evaluations. A row
    whose runs differ in precision or device is refused unless ``allow_mixed`` (then marked, with a
    note); each file of ``references`` (``patchail reference --out``) adds its policies as rows."""
    results = Path(results)
    runs = collect_runs(results)
    if not runs:
        raise ReportError(f"{results}: no run directories (config.json) found")
    out = Path(out) if out else results / "report"
    out.mkdir(parents=True, exist_ok=True)
    if not at:
        at = sorted({max(r.frames_target for r in runs)})
    check_duplicates(runs)
    groups = group_runs(runs)
    check_machines(groups, allow_mixed)
    ref_groups = reference_groups(references or [])
    if clash := sorted(set(ref_groups) & set(groups)):
        raise ReportError(f"a reference row and a run row are both named {clash[0][1]!r} on {clash[0][0]}")
    written = []

    def put(name: str, data: bytes) -> None:
        atomic_write_bytes(out / name, data)
        written.append(name)

    for task in sorted({r.task for r in runs}):
        task_groups = [g for g in groups.values() if g.task == task]
        stem = file_name(task)
        png, svg = plot_task(task, task_groups)
        put(f"curves_{stem}.png", png)
        put(f"curves_{stem}.svg", svg)
        similar = [g for g in task_groups if any(r.similarity for r in g.runs)]
        if similar:
            png, svg = plot_task(task, similar, series="similarity")
            put(f"similarity_{stem}.png", png)
            put(f"similarity_{stem}.svg", svg)
    rows = table_rows({**groups, **ref_groups}, at, last)
    put("table.md", markdown_table(rows, at, runs=f"{len(runs)} runs under {results}", last=last).encode())
    put("table.csv", csv_table(rows).encode())
    put("runs.md", runs_summary(runs, at, last).encode())
    return {"out": str(out), "files": written, "runs": len(runs), "rows": rows}
