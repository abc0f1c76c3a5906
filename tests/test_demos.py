import json
import re
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from patchail.demos import (DemoFormatError, Demos, RendererMismatchWarning, check_renderer, demo_replay,
                            load_demos, record_demos, save_demos)
from patchail.domains import is_atari_task
from patchail.demos.bundled import bundled_demos_path
from patchail.envs import make_env
from patchail.envs.dmc import DEFAULT_CAMERA, PAPER_TASKS, split_task
from patchail.experts import CartpoleSwingUpExpert

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    demos = record_demos("cartpole_swingup", CartpoleSwingUpExpert, episodes=2, seed=3,
                         reference_image_size=32, reference_fast_render=True)
    path = tmp_path_factory.mktemp("demos") / "cp.npz"
    save_demos(demos, path)
    return path


def test_record_load_render_round_trip(recorded, tmp_path):
    demos = load_demos(recorded, task="cartpole_swingup")
    assert demos.num_episodes == 2 and list(demos.episode_steps) == [1000, 1000]
    assert demos.episode_returns() == pytest.approx(demos.meta["returns"])
    buf = demo_replay(demos, image_size=32, action_repeat=2, frame_stack=3, fast_render=True,
                      cache_dir=tmp_path)
    # Replay the recorded actions in a fresh environment with the same seed, watching every
    # second physics step as a learner with action repeat 2 does.
    env = make_env("cartpole_swingup", seed=3, action_repeat=1, image_size=32, fast_render=True)
    seen = []
    for ep, sl in enumerate(demos.episode_slices()):
        obs, _ = env.reset()
        frames = [obs[-3:]]
        for t, action in enumerate(demos.actions[sl]):
            obs, *_ = env.step(action)
            if (t + 1) % 2 == 0:
                frames.append(obs[-3:])
        seen.append(np.stack(frames))
    seen = np.concatenate(seen)
    assert buf.num_steps == len(seen) == 2 * 501
    np.testing.assert_array_equal(buf.frames(np.arange(buf.num_steps)), seen)
    batch = buf.sample(16, next_obs_1=True)
    assert batch.obs.shape == batch.next_obs_1.shape == (16, 9, 32, 32)
    assert float(batch.reward.abs().sum()) == 0.0  # the learner never sees expert rewards


def test_cache_is_used_and_survives_damage(recorded, tmp_path):
    demos = load_demos(recorded)
    a = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    (entry,) = (tmp_path / "demo-frames").iterdir()
    b = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    every = np.arange(a.num_steps)
    np.testing.assert_array_equal(a.frames(every), b.frames(every))
    entry.write_bytes(b"garbage")
    c = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    np.testing.assert_array_equal(a.frames(every), c.frames(every))


def test_renderer_difference_is_warned_with_numbers(recorded):
    demos = load_demos(recorded)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert check_renderer(demos) == 0.0  # same machine: identical
    tampered = Demos(**{**{k: getattr(demos, k) for k in ("meta", "episode_steps", "states", "actions",
                                                           "rewards", "ref_index")},
                        "ref_frames": np.clip(demos.ref_frames.astype(int) + 3, 0, 255).astype(np.uint8)})
    with pytest.warns(RendererMismatchWarning, match=r"mean \|difference\| [0-9.]+ / 255, max 3"):
        check_renderer(tampered)


def test_select_fewer_episodes(recorded):
    demos = load_demos(recorded).select(1)
    assert demos.num_episodes == 1 and len(demos.states) == 1001 and len(demos.actions) == 1000


def _rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    meta = json.loads(str(arrays["meta"]))
    meta.update(changes.pop("meta", {}))
    arrays["meta"] = np.array(json.dumps(meta))
    for k, v in changes.items():
        if v is None:
            arrays.pop(k)
        else:
            arrays[k] = v
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("case,message", [
    ("not_zip", "not a patchail demo file"),
    ("foreign_npz", "not a patchail demo file (no metadata)"),
    ("truncated", "truncated or corrupt"),
    ("version", "format version 99 is not supported"),
    ("lengths", "actions has 1999 rows, episode_steps implies 2000"),
    ("states", "states has 2001 rows, episode_steps implies 2002"),
    ("task", "demos are of task 'cartpole_swingup', not 'walker_walk'"),
    ("missing", "no such demo file"),
])
def test_validation_errors_name_file_and_problem(recorded, tmp_path, case, message):
    bad = tmp_path / "bad.npz"
    task = None
    if case == "not_zip":
        bad.write_text("hello")
    elif case == "foreign_npz":
        np.savez(bad, x=np.zeros(3))
    elif case == "truncated":
        data = recorded.read_bytes()
        bad.write_bytes(data[: len(data) // 2])
    elif case == "version":
        _rewrite(recorded, bad, meta={"format_version": 99})
    elif case == "lengths":
        with np.load(recorded) as npz:
            _rewrite(recorded, bad, actions=npz["actions"][:-1])
    elif case == "states":
        with np.load(recorded) as npz:
            _rewrite(recorded, bad, states=npz["states"][:-1])
    elif case == "task":
        bad = recorded
        task = "walker_walk"
    elif case == "missing":
        bad = tmp_path / "nope.npz"
    with pytest.raises(DemoFormatError) as err:
        load_demos(bad, task=task)
    text = str(err.value)
    assert text.startswith(str(bad)) and message in text and "\n" not in text


def test_no_pickle_is_ever_loaded(tmp_path):
    bad = tmp_path / "pickled.npz"
    np.savez(bad, meta=np.array([{"format": "patchail-demos"}], dtype=object))
    with pytest.raises(DemoFormatError, match="not a patchail demo file|truncated"):
        load_demos(bad)


def test_bundled_demos_match_docs():
    table = (ROOT / "docs" / "demos.md").read_text()
    documented = set()
    for line in table.splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|\s*(\d+)\s*\|\s*([\d.]+) ± ([\d.]+)\s*\|", line)
        if not m:
            continue
        task, episodes, mean, std = m.group(1), int(m.group(2)), float(m.group(3)), float(m.group(4))
        documented.add(task)
        demos = load_demos(bundled_demos_path(task), task=task)
        s = demos.summary()
        assert s["episodes"] == episodes, task
        assert s["return_mean"] == pytest.approx(mean, abs=0.05), task
        assert s["return_std"] == pytest.approx(std, abs=0.05), task
        assert s["return_std"] == pytest.approx(np.std(s["returns"], ddof=1), rel=1e-9), task  # the sample std
        if is_atari_task(task):  # 4 emulator frames per agent step, games of their own length
            assert s["kind"] == "atari" and all(f % 4 == 0 for f in s["frames_per_episode"]), task
            continue
        assert s["frames_per_episode"] == [1000] * episodes, task
        assert s["camera"] == DEFAULT_CAMERA.get(split_task(task)[0], 0), task  # the camera the learner renders
    shipped = {p.stem for p in (ROOT / "src" / "patchail" / "assets" / "demos").glob("*.npz")}
    assert "cartpole_swingup" in documented
    assert documented == shipped, "every bundled demo file has exactly one row in docs/demos.md"
    assert {t for t in shipped if not is_atari_task(t)} == set(PAPER_TASKS), \
        "the package ships demos for each of the paper's 7 DMC tasks"


def test_cli_info_json_and_view(tmp_path):
    cli = [sys.executable, "-m", "patchail.cli", "demos"]
    out = subprocess.run(cli + ["info", "--task", "cartpole_swingup", "--json"], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    info = json.loads(out.stdout)
    assert {"task", "episodes", "return_mean", "return_std", "frames_per_episode"} <= set(info)
    png = tmp_path / "v.png"
    out = subprocess.run(cli + ["view", "--task", "cartpole_swingup", "--out", str(png), "--image-size", "48"],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = subprocess.run(cli + ["info", str(tmp_path / "none.npz")], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and "no such demo file" in out.stderr and "Traceback" not in out.stderr


def test_cli_expert_and_record(tmp_path):
    cli = [sys.executable, "-m", "patchail.cli"]
    out = subprocess.run(cli + ["expert", "--task", "cartpole_swingup", "--out", str(tmp_path / "e")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    demo = tmp_path / "d.npz"
    out = subprocess.run(cli + ["demos", "record", "--task", "cartpole_swingup", "--expert", str(tmp_path / "e"),
                                "--episodes", "1", "--out", str(demo)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    demos = load_demos(demo)
    assert demos.meta["expert"]["kind"] == "scripted-cartpole"
    assert demos.episode_returns()[0] > 0.9 * 859  # the paper's expert column for cartpole_swingup
    # one episode has no spread: the line gives the return alone, the JSON a null std (strict JSON, no NaN)
    assert "nan" not in out.stdout and f"return {demos.episode_returns()[0]:.1f}\n" in out.stdout
    info = subprocess.run(cli + ["demos", "info", str(demo), "--json"], capture_output=True, text=True, timeout=120)

    def no_constants(name):
        raise AssertionError(f"{name} in the JSON")

    parsed = json.loads(info.stdout, parse_constant=no_constants)
    assert parsed["return_std"] is None and parsed["episodes"] == 1


def test_a_pixel_drqv2_run_is_an_expert(tmp_path, cli_here):
    """`patchail demos record --expert` takes a `patchail rl` run directory: the paper's kind of expert."""
    import json

    import torch

    from patchail.agents import DrQV2Agent
    from patchail.agents import config_from_dict
    from patchail.envs import make_env

    cli = [sys.executable, "-m", "patchail.cli"]
    run = tmp_path / "rl"
    out = subprocess.run(cli + ["rl", "--task", "cartpole_swingup", "--preset", "smoke", "--frames", "1000",
                                "--out", str(run), "--no-progress"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    demo = tmp_path / "d.npz"
    out = subprocess.run(cli + ["demos", "record", "--task", "cartpole_swingup", "--expert", str(run),
                                "--episodes", "1", "--out", str(demo)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    demos = load_demos(demo)
    assert demos.meta["expert"]["kind"] == "drqv2-pixels" and demos.meta["expert"]["trained_frames"] == 1000
    cfg = config_from_dict(json.loads((run / "config.json").read_text()))
    repeat = cfg.action_repeat
    actions = demos.actions
    assert np.array_equal(actions[1::repeat], actions[0::repeat][:len(actions[1::repeat])])  # held for a repeat
    # the first action is the policy's on the first frame, repeated to a full stack (as after reset)
    agent = DrQV2Agent((3 * cfg.frame_stack, cfg.image_size, cfg.image_size), 1, cfg)
    agent.load_state_dict(torch.load(run / "checkpoint.pt", weights_only=True)["agent"])
    view = make_env("cartpole_swingup", action_repeat=1, frame_stack=1, image_size=cfg.image_size,
                    fast_render=cfg.fast_render)
    first = view.render_state(demos.states[0])
    np.testing.assert_allclose(actions[0], agent.act(np.concatenate([first] * 3), 0, eval_mode=True), atol=1e-6)
    code, _, err = cli_here("demos", "record", "--task", "walker_walk", "--expert", run, "--episodes", "1",
                            "--out", tmp_path / "w.npz")
    assert code == 2 and "is of task 'cartpole_swingup', not 'walker_walk'" in err


def _legacy_pickle(path, episodes=2, length=6, size=16, stack=3, with_trailing_action=True):
    import pickle

    rng = np.random.default_rng(0)
    observations, states, actions, rewards = [], [], [], []
    for _ in range(episodes):
        frames = rng.integers(0, 256, (length + 1, 3, size, size), dtype=np.uint8)
        stacks = [np.concatenate([frames[max(0, t - j)] for j in range(stack - 1, -1, -1)]) for t in range(length + 1)]
        observations.append(np.stack(stacks))
        n = length + 1 if with_trailing_action else length
        states.append(rng.normal(size=(n, 5)))
        actions.append(rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        rewards.append(rng.uniform(0, 1, n))
    with open(path, "wb") as fh:
        pickle.dump([observations, states, actions, rewards], fh)
    return observations, actions, rewards


def test_legacy_import_round_trip(tmp_path):
    src = tmp_path / "expert_demos.pkl"
    observations, actions, rewards = _legacy_pickle(src)
    out = tmp_path / "imported.npz"
    proc = subprocess.run([sys.executable, "-m", "patchail.cli", "demos", "import", str(src), "--task",
                           "walker_walk", "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    demos = load_demos(out, task="walker_walk")
    assert demos.kind == "pixels" and demos.num_episodes == 2 and list(demos.episode_steps) == [6, 6]
    np.testing.assert_array_equal(demos.actions[:6], actions[0][:6])
    buf = demo_replay(demos, image_size=16, action_repeat=2, frame_stack=3)
    batch = buf.gather(np.arange(0, 6), next_obs_1=True)
    np.testing.assert_array_equal(batch.obs.numpy(), observations[0][:6])  # stacks rebuilt exactly
    np.testing.assert_array_equal(batch.next_obs_1.numpy(), observations[0][1:7])
    with pytest.raises(DemoFormatError, match="recorded at 16px, action repeat 2; the learner asks for 32px"):
        demo_replay(demos, image_size=32, action_repeat=2)


def test_legacy_import_refuses_code(tmp_path):
    import pickle

    from patchail.demos.legacy import import_legacy_pickle

    class Boom:
        def __reduce__(self):
            return (print, ("this must never run",))

    bad = tmp_path / "evil.pkl"
    bad.write_bytes(pickle.dumps([Boom(), [], [], []]))
    with pytest.raises(DemoFormatError, match="refusing to load builtins.print"):
        import_legacy_pickle(bad, "walker_walk")


def test_state_expert_trains_resumes_and_records(tmp_path):
    cli = [sys.executable, "-m", "patchail.cli"]
    expert = tmp_path / "expert"
    args = cli + ["expert", "--task", "walker_walk", "--kind", "state", "--frames", "1000", "--out", str(expert),
                  "--set", "exploration_steps=300", "--set", "eval_every_frames=1000", "--set", "eval_episodes=1",
                  "--set", "checkpoint_every_frames=1000", "--no-progress"]
    out = subprocess.run(args, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert json.loads((expert / "expert.json").read_text())["kind"] == "state-ddpg"
    again = subprocess.run(args, capture_output=True, text=True, timeout=600)  # finished: resumes, no work
    assert again.returncode == 0 and "trained for 1000 frames" in again.stdout
    demo = tmp_path / "ww.npz"
    out = subprocess.run(cli + ["demos", "record", "--task", "walker_walk", "--expert", str(expert),
                                "--episodes", "1", "--out", str(demo)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    demos = load_demos(demo, task="walker_walk")
    assert demos.meta["expert"]["trained_frames"] == 1000 and demos.actions.shape == (1000, 6)


def test_interrupted_state_expert_records_from_its_latest_checkpoint(tmp_path):
    """Expert training runs for hours: a killed one is still an expert, at its last checkpoint."""
    import time

    cli = [sys.executable, "-m", "patchail.cli"]
    expert = tmp_path / "expert"
    proc = subprocess.Popen(cli + ["expert", "--task", "walker_stand", "--frames", "1000000", "--out", str(expert),
                                   "--set", "exploration_steps=300", "--set", "checkpoint_every_frames=1000",
                                   "--set", "eval_every_frames=100000", "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 300
        while not (expert / "checkpoint.pt").is_file():
            assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint from the expert run"
            time.sleep(0.5)
    finally:
        proc.kill()
        proc.wait()
    demo = tmp_path / "ws.npz"
    out = subprocess.run(cli + ["demos", "record", "--task", "walker_stand", "--expert", str(expert),
                                "--episodes", "1", "--out", str(demo)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert 1000 <= load_demos(demo, task="walker_stand").meta["expert"]["trained_frames"] < 1_000_000


def test_record_from_state_expert_without_checkpoint_is_one_line(tmp_path, cli_here):
    (tmp_path / "expert.json").write_text(json.dumps({"task": "walker_stand", "kind": "state-ddpg", "run": "."}))
    code, _, err = cli_here("demos", "record", "--task", "walker_stand", "--expert", tmp_path,
                            "--out", tmp_path / "d.npz")
    assert code == 2 and "has no checkpoint.pt yet" in err and len(err.strip().splitlines()) == 1


def test_view_errors_are_one_line(tmp_path, cli_here):
    for extra, message in ((["--out", tmp_path / "a.jpg"], "must end in .png, .mp4 or .gif"),
                           (["--out", tmp_path / "a.png", "--episode", "99"], "episode 99 out of range")):
        code, _, err = cli_here("demos", "view", "--task", "cartpole_swingup", *extra)
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1


def test_cli_json_into_a_closed_pipe_stops_quietly():
    """`patchail demos info --json | head -c 10`: the reader leaves early, no traceback."""
    cli = [sys.executable, "-m", "patchail.cli", "demos", "info", "--task", "freeway", "--json"]
    proc = subprocess.Popen(cli, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # the reader goes away before the JSON is written out
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) in (0, 141), err
    assert "Traceback" not in err and "BrokenPipe" not in err, err
