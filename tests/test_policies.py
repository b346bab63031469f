"""The policy registry: built-ins, import-path and entry-point plug-ins, metadata, refusals."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.config import RunConfig
from scn_mujoco.controllers.base import PlanarVelocity, PolicySpec
from scn_mujoco.episode import build_episode
from scn_mujoco.errors import ConfigError
from scn_mujoco.policies import (
    BUILTINS,
    agent_colours,
    parse_policies,
    policy_names,
    policy_spec,
    register,
)

PLUGIN = '''
"""A tiny plug-in: agents that hold still (zero velocity)."""
import numpy as np
from scn_mujoco.controllers.base import PlanarVelocity, PolicySpec

CALLS = []


class Hold:
    name = "hold"

    def act(self, obs, agents):
        return PlanarVelocity(np.zeros((len(agents), 3)))


def make(scenario, agents, robots, options):
    """Hold still."""
    CALLS.append(list(agents))
    return Hold()


SPEC = PolicySpec("hold", make, colour=(0.0, 0.0, 0.0, 1.0), shared_instance=True,
                  help="hold still")


def not_a_policy(scenario, agents, robots, options):
    return 42


def explodes(scenario, agents, robots, options):
    raise RuntimeError("boom")


def exits(scenario, agents, robots, options):
    raise SystemExit(5)
'''


def _write_plugin(root: Path) -> None:
    pkg = root / "holdplug"
    pkg.mkdir()
    (pkg / "__init__.py").write_text(PLUGIN)
    (root / "broken_plug.py").write_text("import numpy\nraise ImportError('missing thing')\n")
    (root / "exiting_plug.py").write_text("import sys\nsys.exit(4)\n")
    dist = root / "holdplug-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: holdplug\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[scn_mujoco.policies]\nhold = holdplug:SPEC\nbad-hold = holdplug:nowhere\n")


@pytest.fixture
def plugin_dir(tmp_path: Path) -> Path:
    root = tmp_path / "plugins"
    root.mkdir()
    _write_plugin(root)
    return root


def _cli(args: list[str], cwd: Path, pythonpath: Path | None = None):
    import os

    env = dict(os.environ)
    env["MUJOCO_GL"] = env.get("MUJOCO_GL", "egl")
    if pythonpath is not None:
        env["PYTHONPATH"] = str(pythonpath)
    return subprocess.run([sys.executable, "-m", "scn_mujoco.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


def _one_line_exit_2(proc, needle: str) -> None:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert needle in lines[0], lines[0]


@pytest.mark.parametrize(("policy", "needle"), [
    ("nope", "unknown policy 'nope'; choose from: sf, "),
    ("no_such_module_xyz:make", "cannot import policy plug-in"),
    ("broken_plug:make", "ImportError: missing thing"),
    ("holdplug:missing", "has no attribute 'missing'"),
    ("holdplug:not_a_policy", "returned a int, not a Policy"),
    ("holdplug:explodes", "failed to build: RuntimeError: boom"),
    # sys.exit at import or in the factory: refused set-up (exit 2), as any exception there
    ("holdplug:exits", "failed to build: SystemExit: 5"),
    ("exiting_plug:make", "cannot import policy plug-in 'exiting_plug:make': SystemExit: 4"),
    ("holdplug:CALLS", "is a list, not a factory"),
    ("bad-hold", "cannot load policy plug-in 'bad-hold'"),
])
def test_bad_policies_one_line_exit_2_nothing_written(plugin_dir: Path, tmp_path: Path,
                                                      policy: str, needle: str) -> None:
    out = tmp_path / "out"
    proc = _cli(["run", "--agents", "2", "--policy", f"{policy},sf", "--max-steps", "3",
                 "--out", str(out)], cwd=plugin_dir, pythonpath=plugin_dir)
    _one_line_exit_2(proc, needle)
    assert not out.exists()


def test_import_path_relative_to_cwd_and_entry_point_by_name(plugin_dir: Path,
                                                             tmp_path: Path) -> None:
    # Import path, found through the current folder (no PYTHONPATH).
    out = tmp_path / "a"
    proc = _cli(["run", "--agents", "2", "--policy", "holdplug:make,sf", "--max-steps", "5",
                 "--out", str(out)], cwd=plugin_dir)
    assert proc.returncode == 0, proc.stderr
    # Entry point declared by an installed distribution: listed in --help, usable by name.
    proc = _cli(["run", "--help"], cwd=tmp_path, pythonpath=plugin_dir)
    assert proc.returncode == 0 and "hold" in proc.stdout.replace("\n", " ")
    out = tmp_path / "b"
    proc = _cli(["run", "--agents", "3", "--policy", "hold,sf,hold", "--max-steps", "5",
                 "--out", str(out)], cwd=tmp_path, pythonpath=plugin_dir)
    assert proc.returncode == 0, proc.stderr
    from scn_mujoco.trajectory import Trajectory

    traj = Trajectory.load(out / "trajectory.npz")
    assert traj.policies == ["hold", "sf", "hold"]
    # The held agents did not move; the social-force agent did.
    moved = np.linalg.norm(traj.positions[-1] - traj.positions[0], axis=1)
    assert moved[0] < 0.01 and moved[2] < 0.01 and moved[1] > 0.3


def test_entry_point_spec_metadata_in_process(plugin_dir: Path, monkeypatch) -> None:
    import importlib

    monkeypatch.syspath_prepend(str(plugin_dir))
    importlib.invalidate_caches()
    assert "hold" in policy_names()
    spec = policy_spec("hold")
    assert spec.shared_instance and spec.colour == (0.0, 0.0, 0.0, 1.0)
    ep = build_episode(RunConfig(n_agents=3, policies=("hold", "sf", "hold"), max_steps=2))
    assert ep.policies[0] is ep.policies[2] and ep.policies[0] is not ep.policies[1]
    import holdplug

    assert holdplug.CALLS[-1] == [0, 2]  # one instance built for both agents
    colours = agent_colours(["hold", "sf", "scn"])
    assert colours[0].tolist() == [0.0, 0.0, 0.0, 1.0]
    assert colours[2].tolist() == list(BUILTINS["scn"].colour)


def test_builtins_metadata_and_sharing() -> None:
    assert {"sf", "straight", "scn"} <= set(policy_names()[: len(BUILTINS)])
    assert policy_names()[: len(BUILTINS)] == tuple(BUILTINS)
    assert BUILTINS["sf"].role == "crowd" and BUILTINS["sf"].shared_instance
    assert BUILTINS["scn"].needs_checkpoint and not BUILTINS["scn"].shared_instance
    assert parse_policies("SF", 3) == ["sf", "sf", "sf"]
    ep = build_episode(RunConfig(n_agents=4, policies=("straight", "sf", "straight", "sf")))
    p = ep.policies
    assert p[1] is p[3] and p[0] is not p[2]
    # Planner agents get the planner robot, crowd agents the crowd robot.
    ep = build_episode(RunConfig(n_agents=2, policies=("straight", "sf"), robot="square"))
    assert [r.name for r in ep.robots] == ["square", "disc"]


def test_register_a_policy_and_pass_options() -> None:
    seen = {}

    class Slow:
        name = "slow"

        def __init__(self, speed: float) -> None:
            self.speed = speed

        def act(self, obs, agents):
            d = obs.goals[agents] - obs.positions[agents]
            v = d / np.linalg.norm(d, axis=1, keepdims=True) * self.speed
            return PlanarVelocity(np.c_[v, np.zeros(len(agents))])

    def make(scenario, agents, robots, options):
        seen.update(options)
        return Slow(options.get("speed", 0.5))

    register(PolicySpec("slow-test", make, help="slow"), replace=True)
    cfg = RunConfig(n_agents=2, policies=("slow-test", "sf"), max_steps=10,
                    options={"slow-test": {"speed": 0.3}}, dt=0.2)
    traj = build_episode(cfg).run()
    assert seen == {"speed": 0.3, "dt": 0.2}
    speed = np.linalg.norm(traj.velocities[-1, 0])
    assert speed == pytest.approx(0.3, abs=0.03)
    for replace in (False, True):  # (replace=True made every "sf" crowd this planner)
        with pytest.raises(ConfigError, match="'sf' is a built-in policy and cannot be"):
            register(PolicySpec("sf", make), replace=replace)
    assert policy_spec("sf") is BUILTINS["sf"]
    with pytest.raises(ConfigError, match="exists already"):
        register(PolicySpec("slow-test", make))
    with pytest.raises(ConfigError, match="unknown option"):
        build_episode(RunConfig(n_agents=2, policies=("scn", "sf"),
                                options={"scn": {"lambda": 0.2}}))


def test_study_records_plugin_source_and_refuses_edited_code(plugin_dir: Path, tmp_path: Path,
                                                             monkeypatch) -> None:
    import hashlib
    import importlib
    import json

    import scn_mujoco.policies
    from scn_mujoco.policies import policy_source
    from scn_mujoco.study.config import (
        StudyConfig,
        config_record,
        policy_sources,
        prepare_out_dir,
    )
    from scn_mujoco.study.experiments import PlannerSpec

    monkeypatch.syspath_prepend(str(plugin_dir))
    monkeypatch.delitem(sys.modules, "holdplug", raising=False)  # another test's copy
    monkeypatch.setattr(scn_mujoco.policies, "_RESOLVED", {})
    importlib.invalidate_caches()
    module_file = plugin_dir / "holdplug" / "__init__.py"
    assert policy_source("straight") is None and policy_source("sf") is None
    digest = hashlib.sha256(module_file.read_bytes()).hexdigest()
    assert policy_source("holdplug:make") == {"module": "holdplug", "sha256": digest}
    assert policy_source("hold") == {"module": "holdplug", "sha256": digest}  # entry point
    cfg = StudyConfig("atrium", (3,), 1, 0, planners=(PlannerSpec("holdplug:make"),
                                                     PlannerSpec("straight")))
    assert policy_sources(cfg) == {"holdplug:make": {"module": "holdplug", "sha256": digest}}
    no_models = {"scn_checkpoints": {}, "context_checkpoints": {}}
    out = tmp_path / "study"
    assert prepare_out_dir(out, config_record(cfg, no_models)) is False
    assert prepare_out_dir(out, config_record(cfg, no_models)) is True  # same code: resumes
    module_file.write_text(module_file.read_text() + "\n# edited\n")
    with pytest.raises(ConfigError, match=r"other code of the plug-in holdplug:make \(holdplug:"
                       rf" sha256 {digest[:12]} there, [0-9a-f]{{12}} now\)"):
        prepare_out_dir(out, config_record(cfg, no_models))
    # a config.json written before plug-in sources were recorded still resumes
    old = json.loads((out / "config.json").read_text())
    del old["policy_sources"]
    (out / "config.json").write_text(json.dumps(old))
    assert prepare_out_dir(out, config_record(cfg, no_models)) is True


def test_a_plugin_drawing_from_the_global_generators_gives_the_same_episode_every_time() -> None:
    """A study runs many scenarios per worker: numpy's, Python's and torch's global draws
    carried over from one scenario into the next (results changed with --workers). Building
    a run with a plug-in seeds them from the scenario's seed; the environments do not."""
    import random

    import torch

    class Noisy:
        name = "noisy"

        def __init__(self) -> None:
            self.bias = torch.randn(2).numpy() * 0.1  # weights drawn when the factory runs

        def act(self, obs, agents):
            d = obs.goals[agents] - obs.positions[agents]
            v = d / np.linalg.norm(d, axis=1, keepdims=True) + self.bias
            v += np.random.normal(0.0, 0.3, v.shape) + random.gauss(0.0, 0.1)
            return PlanarVelocity(np.c_[v, np.zeros(len(agents))])

    register(PolicySpec("noisy-test", lambda s, a, r, o: Noisy()), replace=True)
    cfg = RunConfig(policies=("noisy-test", "sf"), max_steps=12, seed=4)
    first = build_episode(cfg).run()
    np.random.normal(size=7), random.random(), torch.randn(3)  # another scenario's draws
    again = build_episode(cfg).run()
    assert first.positions.tobytes() == again.positions.tobytes()
    other = build_episode(cfg.replace(seed=5)).run()
    assert other.positions.shape != first.positions.shape or \
        not np.array_equal(other.positions, first.positions)
    np.random.seed(123)
    expected = np.random.random()
    np.random.seed(123)
    build_episode(cfg, seed_globals=False)  # (the environments' way: the state is left alone)
    assert np.random.random() == expected
