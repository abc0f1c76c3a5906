"""The imitation core's structure: the method registry, one source for each option list, the I/O
layer, one error base class, the import layering, and a run that diverges."""

import ast
import dataclasses
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

import patchail
from patchail.agents import IMITATION_METHODS, METHODS, ImitationAgent, PatchAIL, make_agent, methods_where
from patchail.cli import build_parser
from patchail.agents import make_config
from patchail.config import Config, ConfigError, grids, literal_choices, train_flags
from patchail.data import ImitationBatch, random_replay_batch
from patchail.errors import PatchailError
from patchail.io import CSVLog, atomic_write_bytes, atomic_write_json, read_csv
from patchail.training import DivergenceError, Trainer, load_checkpoint
from patchail.training.trainer import next_due

SRC = Path(patchail.__file__).parent
PATCHAIL = [sys.executable, "-m", "patchail.cli"]
OBS = (9, 32, 32)


# ---------------------------------------------------------------------- the registry
def test_every_method_list_comes_from_the_registry():
    assert IMITATION_METHODS == tuple(METHODS) == ("patchail", "patchail-w", "patchail-b", "shared-enc",
                                                   "indep-enc", "bc", "rot")
    assert methods_where(has_patches=True) == ("patchail", "patchail-w", "patchail-b")
    assert methods_where(has_discriminator=True) == IMITATION_METHODS[:5]
    assert methods_where(uses_similarity=True) == ("patchail-w", "patchail-b")
    assert methods_where(learns_online=False) == ("bc",)
    train = next(a for a in build_parser()._subparsers._group_actions[0].choices["train"]._actions
                 if a.dest == "method")
    assert tuple(train.choices) == IMITATION_METHODS
    for name, cls in METHODS.items():
        assert cls.name == name and cls.summary and issubclass(cls, ImitationAgent)


def test_no_module_outside_the_registry_compares_method_names():
    offenders = []
    for path in SRC.rglob("*.py"):
        if path.name == "registry.py":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Compare) and any(isinstance(op, (ast.Eq, ast.NotEq)) for op in node.ops):
                names = [n for n in (node.left, *node.comparators) if isinstance(n, (ast.Attribute, ast.Name))]
                if any(getattr(n, "attr", getattr(n, "id", None)) == "method" for n in names):
                    offenders.append(f"{path.relative_to(SRC)}:{node.lineno}")
    assert not offenders, offenders


class MaxPatchAIL(PatchAIL):
    """A new method is one class: PatchAIL whose reward is the best patch's, whatever the config says."""

    name = "patchail-max"

    def pair_reward(self, logits, expert_logits):
        reward = logits.flatten(1).amax(1)
        return reward, torch.ones_like(reward)


def test_a_new_method_is_one_subclass_that_the_shared_steps_serve():
    cfg = make_config("smoke", method="patchail", disc_aug="none")
    agent = MaxPatchAIL(OBS, 1, cfg)
    batch = ImitationBatch(random_replay_batch(8, OBS, 1, pairs=True), random_replay_batch(8, OBS, 1, next_obs_1=True))
    metrics = agent.update(batch, step=10)
    assert set(metrics) <= set(agent.metric_keys) and torch.isfinite(metrics["disc/loss"])
    seq, w = batch.agent.obs_seq, batch.agent.pair_weight
    reward, _ = agent.relabel(seq, w, agent.pixel_pairs(batch.expert.obs, batch.expert.next_obs_1))
    by_hand = sum(w[:, j] * agent.logits(torch.cat([seq[:, j], seq[:, j + 1]], 1)).flatten(1).amax(1)
                  for j in range(3))
    torch.testing.assert_close(reward, by_hand, rtol=1e-4, atol=1e-5)


def test_method_config_defaults_layer_from_general_to_specific():
    cpu_b = make_config("cpu", method="patchail-b")
    assert (cpu_b.update_every_steps, cpu_b.frames, cpu_b.disc_pair, cpu_b.disc_frames) == (2, 200_000, False, 1)
    assert (cpu_b.sim_lambda, cpu_b.reward_scale) == (0.5, 0.5)
    cpu_bc = make_config("cpu", method="bc")
    assert (cpu_bc.update_every_steps, cpu_bc.frames, cpu_bc.disc_pair) == (2, 200_000, True)
    # every imitation method shares the cpu budget; ROT's config keeps DrQ-v2's std_schedule (its
    # learner explores with rot_std_schedule instead)
    cpu_rot = make_config("cpu", method="rot")
    assert (cpu_rot.frames, cpu_rot.std_schedule, cpu_rot.exploration_steps) == (200_000, "linear(1.0,0.1,5000)", 0)
    assert make_config("paper", method="shared-enc").frames == 1_000_000  # only the cpu preset changes it


def test_bc_builds_no_critic_and_no_discriminator():
    agent = make_agent(OBS, 2, make_config("smoke", method="bc"))
    assert set(agent.modules()) == {"encoder", "actor"} and agent.disc is None
    assert not {"critic", "critic_target", "critic_opt", "disc"} & set(agent.state_dict())


# ---------------------------------------------------------------------- options from Config
def test_train_flags_and_grids_come_from_config_fields():
    train = build_parser()._subparsers._group_actions[0].choices["train"]
    by_dest = {a.dest: a for a in train._actions}
    docs = {f.name: f.metadata["doc"] for f in dataclasses.fields(Config)}
    for flag, key in train_flags().items():
        action = by_dest[key]
        assert f"--{flag}" in action.option_strings
        if key in literal_choices():
            assert tuple(action.choices) == literal_choices()[key]
        if key != "method":
            assert action.help == docs[key]
    assert literal_choices()["aggregation"] == ("mean", "max", "min", "median")
    assert grids()["aggregation"] == [{"aggregation": a} for a in ("mean", "max", "min", "median")]
    assert grids()["pair"] == [{"disc_pair": True, "disc_frames": 0}, {"disc_pair": False, "disc_frames": 0}]
    sweep = build_parser()._subparsers._group_actions[0].choices["sweep"]
    grid = next(a for a in sweep._actions if a.dest == "grid")
    assert sorted(grid.choices) == sorted(grids())
    args = train.parse_args(["--task", "t", "--method", "patchail", "--kernel-size", "3", "--reward", "gail"])
    assert (args.disc_kernel_size, args.reward_kind) == (3, "gail")


def test_a_literal_field_rejects_other_values_naming_the_key():
    with pytest.raises(ConfigError, match="'similarity' must be one of mean, nearest, got 'far'"):
        make_config("smoke", similarity="far")
    with pytest.raises(ConfigError, match="'precision' must be one of auto, fp32, bf16"):
        make_config("smoke", precision="fp8")


# ---------------------------------------------------------------------- io
def test_atomic_write_keeps_the_old_file_when_the_writer_fails(tmp_path):
    path = tmp_path / "sub" / "f.json"
    atomic_write_json(path, {"a": 1})
    assert json.loads(path.read_text()) == {"a": 1}

    def broken(fh):
        fh.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(path, broken)
    assert json.loads(path.read_text()) == {"a": 1}
    assert sorted(p.name for p in path.parent.iterdir()) == ["f.json"]  # no temporary file left


def test_csv_log_appends_and_truncates(tmp_path):
    log = CSVLog(tmp_path / "t.csv")
    for frame in (0, 10, 20):
        log.write({"frame": frame, "x": frame / 3})
    log.truncate_after(10)
    assert [r["frame"] for r in read_csv(tmp_path / "t.csv")] == ["0", "10"]
    again = CSVLog(tmp_path / "t.csv")  # a resumed run keeps the columns of the first row
    again.write({"x": 1.0, "frame": 30, "extra": 5})
    assert read_csv(tmp_path / "t.csv")[-1] == {"frame": "30", "x": "1"}
    assert read_csv(tmp_path / "missing.csv") == []


# ---------------------------------------------------------------------- errors
def test_every_user_facing_error_derives_from_patchail_error():
    found = {}
    for path in SRC.rglob("*.py"):
        module = "patchail." + ".".join(path.relative_to(SRC).with_suffix("").parts)
        module = module.removesuffix(".__init__")
        for node in ast.parse(path.read_text()).body:
            if isinstance(node, ast.ClassDef) and node.name.endswith("Error"):
                found[node.name] = getattr(importlib.import_module(module), node.name)
    assert len(found) >= 12, sorted(found)
    for name, cls in found.items():
        assert issubclass(cls, PatchailError), name


# ---------------------------------------------------------------------- import layering
def _module_imports(path: Path) -> set[str]:
    """The patchail subpackages (or top modules) a file imports at module level."""
    out = set()
    for node in ast.parse(path.read_text()).body:
        if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("patchail."):
            out.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            out.update(a.name.split(".")[1] for a in node.names if a.name.startswith("patchail."))
    return out


def test_no_package_imports_one_that_imports_it_back():
    graph: dict[str, set[str]] = {}
    for path in SRC.rglob("*.py"):
        rel = path.relative_to(SRC).parts
        unit = rel[0].removesuffix(".py")
        graph.setdefault(unit, set()).update(_module_imports(path) - {unit})

    def reaches(a, b, seen=()):
        return any(n == b or (n not in seen and reaches(n, b, (*seen, n))) for n in graph.get(a, ()))

    cycles = sorted(f"{a} <-> {b}" for a in graph for b in graph[a] if reaches(b, a))
    assert not cycles, cycles
    assert _module_imports(SRC / "io.py") == _module_imports(SRC / "errors.py") == set()


def _import_graph() -> dict[str, set[str]]:
    """Module -> the patchail modules it imports, every ``import`` statement counted (inside
    functions too); ``from a.b import c`` counts module ``a.b.c`` where it is one, else ``a.b``."""
    modules = {}
    for path in SRC.rglob("*.py"):
        parts = ("patchail", *path.relative_to(SRC).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path

    def owner(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for name, path in modules.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps |= {owner(a.name) for a in node.names if a.name.startswith("patchail")}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").startswith("patchail"):
                deps |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else owner(node.module)
                         for a in node.names}
        graph[name] = deps - {None, name}
    return graph


def test_no_import_circle_among_modules_counting_imports_inside_functions():
    graph = _import_graph()
    assert {"patchail.config", "patchail.domains", "patchail.agents.registry"} <= set(graph)

    def path_back(start: str) -> list[str] | None:
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    return path + [start]
                if nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, path + [nxt]))
        return None

    circles = [" -> ".join(p) for m in sorted(graph) if (p := path_back(m))]
    assert not circles, circles[0]
    # the configuration layer reaches nothing above it
    assert graph["patchail.config"] <= {"patchail.domains", "patchail.errors", "patchail.options", "patchail.hardware"}
    assert graph["patchail.domains"] <= {"patchail.errors", "patchail.tasks", "patchail.envs.dmc", "patchail.envs.atari"}


def test_only_the_domain_registry_tells_atari_tasks_apart():
    users = [path for path in SRC.rglob("*.py") if "is_atari_task" in path.read_text()]
    assert users == [SRC / "domains.py"]


NO_GL = """
import ctypes, sys
real = ctypes.CDLL
def fake(name, *args, **kwargs):
    if name and ("EGL" in str(name) or "OSMesa" in str(name)):
        raise OSError(f"{name}: cannot open shared object file")
    return real(name, *args, **kwargs)
ctypes.CDLL = fake
from patchail.cli import main
code = main(sys.argv[1:])
print("IMPORTED", "mujoco" in sys.modules, "dm_control" in sys.modules)
sys.exit(code)
"""


def test_without_opengl_demos_info_works_and_train_fails_in_one_line(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    info = subprocess.run([sys.executable, "-c", NO_GL, "demos", "info", "--task", "cartpole_swingup", "--json"],
                          capture_output=True, text=True, timeout=120, env=env)
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout[:info.stdout.rindex("}") + 1])["episodes"] == 10
    assert "IMPORTED False False" in info.stdout  # a demo file needs no simulator
    train = subprocess.run([sys.executable, "-c", NO_GL, "train", "--method", "patchail", "--task", "cartpole_swingup",
                            "--preset", "smoke", "--out", str(tmp_path / "run")], capture_output=True, text=True,
                           timeout=120, env=env)
    assert train.returncode == 2
    lines = train.stderr.strip().splitlines()
    assert len(lines) == 1 and "no headless OpenGL backend" in lines[0] and "libosmesa6" in lines[0], train.stderr


def test_demo_format_imports_no_simulator():
    code = "import sys, patchail.demos.format; print('mujoco' in sys.modules, 'dm_control' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.stdout.split() == ["False", "False"], out.stderr


# ---------------------------------------------------------------------- the loop's rules
def test_one_rule_for_every_n_frames():
    assert [next_due(f, 1000) for f in (0, 1, 999, 1000, 1998, 2000)] == [1000, 1000, 1000, 2000, 2000, 3000]


def test_divergence_stops_cleanly_and_keeps_the_last_good_checkpoint(tmp_path):
    # the first episode (500 agent steps) ends inside exploration: its checkpoint is good;
    # the first updates at lr 1e8 then blow the weights up
    out = tmp_path / "run"
    proc = subprocess.run(PATCHAIL + ["rl", "--task", "cartpole_swingup", "--preset", "smoke", "--out", str(out),
                                      "--no-progress", "--set", "lr=1e8", "--set", "exploration_steps=600",
                                      "--set", "checkpoint_every_frames=1000"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "training diverged at frame" in lines[0] and "non-finite" in lines[0]
    assert f"kept the last good checkpoint {out / 'checkpoint.pt'} (frame 1000)" in lines[0]
    state = load_checkpoint(out / "checkpoint.pt")
    assert state["counters"]["frame"] == 1000
    assert all(torch.isfinite(t).all() for net in ("encoder", "actor", "critic")
               for t in state["agent"][net].values())


def test_a_checkpoint_is_never_written_with_non_finite_weights(tmp_path):
    trainer = Trainer(make_config("smoke", task="cartpole_swingup"), tmp_path, progress=False)
    try:
        with torch.no_grad():
            next(trainer.agent.critic.parameters())[0].fill_(float("nan"))
        with pytest.raises(DivergenceError, match="the critic weights became non-finite; no checkpoint was written"):
            trainer.save()
        assert not (tmp_path / "checkpoint.pt").exists()
    finally:
        trainer.close()
