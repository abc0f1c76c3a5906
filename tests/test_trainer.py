"""Real short runs of the trainer through the command line, in separate processes."""

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from filesystems import small_filesystem

from patchail.agents import make_config
from patchail.training import RunDirError, Trainer, load_checkpoint

PATCHAIL = [sys.executable, "-m", "patchail.cli"]


def rl(out, *extra, check=True):
    cmd = PATCHAIL + ["rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", str(out),
                      "--no-progress", *extra]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    if check:
        assert proc.returncode == 0, proc.stderr
    return proc


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def counters(out):
    state = load_checkpoint(Path(out) / "checkpoint.pt")
    c = state["counters"]
    return {"step": c["step"], "frame": c["frame"], "episode": c["episode"],
            "replay": int(state["replay"]["added"])}


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "a"
    rl(out, "--frames", "2000")
    return out


def test_run_directory_contract(finished_run):
    out = finished_run
    cfg = json.loads((out / "config.json").read_text())
    assert cfg == make_config("smoke", frames=2000, task="cartpole_swingup").resolved().to_dict()
    train = read_csv(out / "train.csv")
    assert {"frame", "fps", "critic_loss", "actor_loss"} <= set(train[0])
    assert all(float(r["fps"]) > 0 for r in train)
    evals = read_csv(out / "eval.csv")
    assert [int(r["frame"]) for r in evals] == [0, 1000, 2000]
    assert all(0.0 <= float(r["return"]) <= 1000.0 for r in evals)
    assert any(p.name.startswith("events.out.tfevents") for p in (out / "tb").iterdir())
    assert counters(out) == {"step": 1000, "frame": 2000, "episode": 2, "replay": 1002}
    # updates happened after the exploration steps: the critic loss is a number
    assert float(train[-1]["critic_loss"]) == float(train[-1]["critic_loss"])


def test_rerun_of_a_finished_run_does_no_work(finished_run):
    before = read_csv(finished_run / "eval.csv")
    proc = rl(finished_run, "--frames", "2000")
    assert "done: 2000 frames" in proc.stdout
    assert read_csv(finished_run / "eval.csv") == before


def test_resume_after_sigkill_matches_uninterrupted(finished_run, tmp_path):
    out = tmp_path / "b"
    cmd = PATCHAIL + ["rl", "--task", "cartpole_swingup", "--preset", "smoke", "--frames", "2000",
                      "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ckpt = out / "checkpoint.pt"
    deadline = time.time() + 300
    # killed past its first checkpoint, with steps after it in the replay and train.csv
    while not ckpt.exists() or counters(out)["frame"] < 1000 or \
            max(int(r["frame"]) for r in read_csv(out / "train.csv")) <= 1000:
        assert proc.poll() is None, "run ended before it could be killed"
        assert time.time() < deadline
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL  # killed mid-run
    assert counters(out)["frame"] == 1000
    rl(out, "--frames", "2000")
    assert counters(out) == counters(finished_run)
    a, b = read_csv(finished_run / "eval.csv"), read_csv(out / "eval.csv")
    assert [r["frame"] for r in a] == [r["frame"] for r in b]  # no duplicated or lost rows
    # the restored networks, replay and RNG states make the continuation exact
    assert [r["return"] for r in a] == [r["return"] for r in b]
    # and train.csv's rows too: the metrics averaged since the last row, the last episode's return
    timing = ("fps", "elapsed_s")
    ta, tb = read_csv(finished_run / "train.csv"), read_csv(out / "train.csv")
    assert [{k: v for k, v in r.items() if k not in timing} for r in ta] == \
        [{k: v for k, v in r.items() if k not in timing} for r in tb]


def test_a_run_killed_before_its_first_checkpoint_starts_over_without_repeated_rows(finished_run, tmp_path):
    out = tmp_path / "c"
    cmd = PATCHAIL + ["rl", "--task", "cartpole_swingup", "--preset", "smoke", "--frames", "2000",
                      "--out", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 300
    # killed once the frame-0 evaluation and a train.csv row are written, before the first checkpoint
    while not ((out / "eval.csv").exists() and (out / "train.csv").exists() and len(read_csv(out / "train.csv")) >= 1):
        assert proc.poll() is None and time.time() < deadline, "run ended before it could be killed"
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait() == -signal.SIGKILL
    assert not (out / "checkpoint.pt").exists() and [r["frame"] for r in read_csv(out / "eval.csv")] == ["0"]
    rl(out, "--frames", "2000")
    a, b = read_csv(finished_run / "eval.csv"), read_csv(out / "eval.csv")
    assert [r["frame"] for r in b] == ["0", "1000", "2000"]  # the frame-0 row once
    assert [r["return"] for r in a] == [r["return"] for r in b]
    ta, tb = read_csv(finished_run / "train.csv"), read_csv(out / "train.csv")
    assert [r["frame"] for r in ta] == [r["frame"] for r in tb]  # no train.csv row twice


def test_other_config_in_same_out_is_refused(finished_run, cli_here):
    code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", finished_run,
                            "--no-progress", "--set", "batch_size=8")
    assert code == 2
    assert "different config" in err and "batch_size: 16 -> 8" in err


def test_training_longer_continues_the_run(finished_run, tmp_path):
    import shutil

    out = tmp_path / "longer"
    shutil.copytree(finished_run, out)
    rl(out, "--frames", "3000")
    assert counters(out)["frame"] == 3000
    assert [int(r["frame"]) for r in read_csv(out / "eval.csv")] == [0, 1000, 2000, 3000]


@pytest.mark.parametrize("args,message", [
    (["--task", "cartpole_swingdown"], "unknown task 'cartpole_swingdown'; known tasks: cartpole_swingup"),
    (["--task", "cartpole_swingup", "--set", "lr=-1"], "config key 'lr' must be > 0"),
    (["--task", "cartpole_swingup", "--set", "nope=1"], "unknown config key 'nope'"),
])
def test_cli_errors_are_one_line(tmp_path, args, message, cli_here):
    code, _, err = cli_here("rl", "--preset", "smoke", "--out", tmp_path / "x", *args)
    assert code == 2
    assert message in err
    assert len(err.strip().splitlines()) == 1


def test_corrupt_checkpoint_is_reported(tmp_path, cli_here):
    out = tmp_path / "c"
    cfg = make_config("smoke", frames=1000)
    Trainer(cfg, out, progress=False).close()
    (out / "checkpoint.pt").write_bytes(b"not a checkpoint")
    code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", out, "--no-progress",
                            "--frames", "1000")
    assert code == 2 and "not a loadable checkpoint" in err and len(err.strip().splitlines()) == 1


def test_a_run_directory_trains_in_one_process_at_a_time(tmp_path, cli_here):
    out = tmp_path / "busy"
    first = Trainer(make_config("smoke", frames=1000), out, progress=False)
    try:
        with pytest.raises(RunDirError, match=rf"another process \(pid {os.getpid()}\) is training"):
            Trainer(make_config("smoke", frames=1000), out, progress=False)
        code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", out,
                                "--no-progress", "--frames", "1000")
        assert code == 2 and "is training in this run directory" in err and len(err.strip().splitlines()) == 1
    finally:
        first.close()
    Trainer(make_config("smoke", frames=1000), out, progress=False).close()  # free again once closed


def test_checkpoint_holds_no_code(finished_run):
    # weights_only loading succeeds, so the file holds only tensors and plain values
    state = torch.load(finished_run / "checkpoint.pt", weights_only=True)
    assert state["format"] == "patchail-checkpoint-1"


def test_large_seeds_evaluate(tmp_path):
    trainer = Trainer(make_config("smoke", seed=5000, frames=1000), tmp_path / "s", progress=False)
    try:
        assert trainer.evaluate()["episodes"] == 1
    finally:
        trainer.close()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the CPU-only error")
def test_cuda_without_gpu_is_one_line_and_writes_nothing(tmp_path, cli_here):
    out = tmp_path / "g"
    code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", out, "--no-progress",
                            "--device", "cuda")
    assert code == 2 and "no CUDA device" in err and len(err.strip().splitlines()) == 1
    assert not (out / "config.json").exists()
    rl(out, "--frames", "500")  # the corrected command is not refused as "a different config"


def test_checkpoint_config_is_checked_on_resume(finished_run, tmp_path, cli_here):
    import shutil

    out = tmp_path / "lost"
    shutil.copytree(finished_run, out)
    (out / "config.json").unlink()
    code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", out, "--no-progress",
                            "--frames", "2000", "--set", "gamma=0.9")
    assert code == 2 and "gamma: 0.99 -> 0.9" in err


def test_stop_return_ends_the_run_at_the_first_evaluation_that_reaches_it(finished_run, tmp_path):
    ref = [(int(r["frame"]), float(r["return"])) for r in read_csv(finished_run / "eval.csv")]
    target = max(ret for frame, ret in ref if frame > 0)
    stop_frame = next(frame for frame, ret in ref if ret >= target)
    out = tmp_path / "stop"
    rl(out, "--frames", "2000", "--set", f"stop_return={target}")
    # the same seed reproduces the reference evaluations up to the one that stops the run
    assert [(int(r["frame"]), float(r["return"])) for r in read_csv(out / "eval.csv")] == \
        [(f, r) for f, r in ref if f <= stop_frame]
    assert counters(out)["frame"] == stop_frame
    written = (out / "checkpoint.pt").stat().st_mtime_ns
    rl(out, "--frames", "2000", "--set", f"stop_return={target}")  # a stopped run stays stopped
    assert counters(out)["frame"] == stop_frame
    assert (out / "checkpoint.pt").stat().st_mtime_ns == written  # and is not rewritten


def test_minutes_budget_stops_the_run_with_a_final_evaluation_and_resumes_with_more(tmp_path):
    out = tmp_path / "timed"
    proc = rl(out, "--frames", "1000000", "--minutes", "0.1")
    assert "stopped by the --minutes wall-time budget" in proc.stdout
    first = counters(out)
    assert 0 < first["frame"] < 1_000_000
    state = load_checkpoint(out / "checkpoint.pt")
    assert 6.0 <= state["counters"]["elapsed"] < 60.0
    evals = read_csv(out / "eval.csv")
    assert int(evals[-1]["frame"]) == first["frame"]  # measured where the budget ended
    assert json.loads((out / "config.json").read_text())["max_minutes"] == 0.1
    written = (out / "checkpoint.pt").stat().st_mtime_ns
    rl(out, "--frames", "1000000", "--minutes", "0.1")  # a spent budget stays spent
    assert counters(out) == first and (out / "checkpoint.pt").stat().st_mtime_ns == written
    # the budget counts every session of the run; 6 s more, since on a loaded machine a resume's
    # own start can spend 3 s of wall time before its first step
    rl(out, "--frames", "1000000", "--minutes", "0.2")
    second = counters(out)
    assert second["frame"] > first["frame"]
    assert 12.0 <= load_checkpoint(out / "checkpoint.pt")["counters"]["elapsed"] < 60.0
    frames = [int(r["frame"]) for r in read_csv(out / "eval.csv")]
    assert frames == sorted(set(frames)) and frames[-1] == second["frame"]


def test_negative_minutes_are_refused():
    from patchail.config import ConfigError

    with pytest.raises(ConfigError, match="'max_minutes' must be >= 0"):
        make_config("smoke", max_minutes=-1.0)


def test_stop_return_is_refused_for_imitation():
    from patchail.config import ConfigError

    with pytest.raises(ConfigError, match="'stop_return' is for rl runs only"):
        make_config("smoke", method="patchail", stop_return=100.0)


# ---------------------------------------------------------------------- the run directory's faults
def test_every_run_writes_its_status(finished_run):
    status = json.loads((finished_run / "status.json").read_text())
    assert (status["state"], status["frame"]) == ("done", 2000)
    from patchail.experiments.sweep import run_status

    assert run_status(finished_run) == "finished"  # a plain `patchail rl` run, not only a sweep's


def test_the_last_two_checkpoints_are_kept_and_a_corrupt_newest_falls_back(finished_run, tmp_path):
    import shutil

    out = tmp_path / "d"
    shutil.copytree(finished_run, out)
    newest, before = load_checkpoint(out / "checkpoint.pt"), load_checkpoint(out / "checkpoint.prev.pt")
    assert (newest["counters"]["frame"], before["counters"]["frame"]) == (2000, 1000)
    (out / "checkpoint.pt").write_bytes(b"not a checkpoint")
    proc = rl(out, "--frames", "2000")
    fallback = [line for line in proc.stderr.splitlines() if "resuming from the checkpoint before it" in line]
    assert len(fallback) == 1 and "checkpoint.prev.pt (frame 1000)" in fallback[0] and "Traceback" not in proc.stderr
    # the run continued from frame 1000, exactly as it had gone on the first time
    assert [r["return"] for r in read_csv(out / "eval.csv")] == [r["return"] for r in read_csv(finished_run / "eval.csv")]
    assert load_checkpoint(out / "checkpoint.pt")["counters"]["frame"] == 2000


def test_a_read_only_out_is_one_line_with_the_path_and_the_errno(tmp_path, cli_here):
    with small_filesystem(tmp_path / "ro", "1M", read_only=True) as ro:
        code, _, err = cli_here("rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", ro / "run",
                                "--no-progress")
    assert code == 2 and len(err.strip().splitlines()) == 1, err
    assert str(ro / "run") in err and "EROFS" in err and "Traceback" not in err


def test_a_full_disk_during_a_checkpoint_is_one_line_and_keeps_the_old_checkpoint(tmp_path):
    from patchail.rundir import RunDir, RunDirError

    with small_filesystem(tmp_path / "full", "2M") as full:
        rundir = RunDir(full / "run")
        rundir.path.mkdir()
        rundir.save_checkpoint({"counters": {"frame": 1000}, "w": torch.zeros(10)})
        (full / "filler").write_bytes(b"\0" * (2 * 1024 * 1024 - 200 * 1024))  # about 200 KB left
        with pytest.raises(RunDirError, match="ENOSPC") as err:
            rundir.save_checkpoint({"counters": {"frame": 2000}, "w": torch.zeros(100_000)})  # 400 KB
        assert "\n" not in str(err.value) and str(rundir.checkpoint) in str(err.value)
        assert load_checkpoint(rundir.checkpoint)["counters"]["frame"] == 1000  # nothing lost
        assert not any(p.name.endswith((".new", ".tmp")) for p in rundir.path.iterdir())


def test_a_run_resumes_when_only_keys_its_method_never_reads_changed():
    from patchail.rundir import RunDirError
    from patchail.training.trainer import check_compatible

    cfg = make_config("cpu", method="patchail")
    old = {**cfg.to_dict(), "rot_alpha": 1.0, "rot_sinkhorn_eps": 0.05}  # rot's values of an earlier version
    for key in ("rot_std_schedule", "rot_q_filter", "rot_actor_loss", "rot_target_every_steps"):
        del old[key]  # keys added since
    check_compatible(cfg, old, "--out x")  # patchail never reads them: no refusal
    check_compatible(make_config("cpu"), {**make_config("cpu").to_dict(), "rot_alpha": 1.0}, "--out x")  # rl either
    rot = make_config("cpu", method="rot")
    with pytest.raises(RunDirError, match="rot_alpha: 1.0 -> 0.03"):
        check_compatible(rot, {**rot.to_dict(), "rot_alpha": 1.0}, "--out x")  # rot does
    with pytest.raises(RunDirError, match="lr"):
        check_compatible(cfg, {**old, "lr": 1.0}, "--out x")
