import json
import re
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from patchail.demos import (DemoFormatError, Demos, RendererMismatchWarning, check_renderer, demo_replay,
                            load_demos, record_demos, save_demos)
from patchail.demos.bundled import bundled_demos_path
from patchail.envs import make_env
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
    np.testing.assert_array_equal(buf._frames[:buf.num_steps], seen)
    batch = buf.sample(16, next_obs_1=True)
    assert batch["obs"].shape == batch["next_obs_1"].shape == (16, 9, 32, 32)
    assert float(batch["reward"].abs().sum()) == 0.0  # the learner never sees expert rewards


def test_cache_is_used_and_survives_damage(recorded, tmp_path):
    demos = load_demos(recorded)
    a = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    (entry,) = (tmp_path / "demo-frames").iterdir()
    b = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    np.testing.assert_array_equal(a._frames, b._frames)
    entry.write_bytes(b"garbage")
    c = demo_replay(demos, image_size=24, action_repeat=4, fast_render=True, cache_dir=tmp_path, check=False)
    np.testing.assert_array_equal(a._frames, c._frames)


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
    for line in table.splitlines():
        m = re.match(r"\|\s*`(\w+)`\s*\|\s*(\d+)\s*\|\s*([\d.]+) ± ([\d.]+)\s*\|", line)
        if not m:
            continue
        task, episodes, mean, std = m.group(1), int(m.group(2)), float(m.group(3)), float(m.group(4))
        demos = load_demos(bundled_demos_path(task), task=task)
        s = demos.summary()
        assert s["episodes"] == episodes
        assert s["return_mean"] == pytest.approx(mean, abs=0.05)
        assert s["return_std"] == pytest.approx(std, abs=0.05)
        assert s["frames_per_episode"] == [1000] * episodes
        break
    else:
        pytest.fail("docs/demos.md has no row of bundled demos")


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
