"""An unstable robot ends the run with one SimulationError line (MuJoCo 4.0.1 warnings)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.batch import run_social_force_batch
from scn_mujoco.errors import SimulationError
from scn_mujoco.robots import load_robot
from scn_mujoco.scenarios import scenario_from_seed

#: The shipped disc with velocity actuators of an absurd gain: the integrator blows up.
UNSTABLE_XML = """
<mujoco model="unstable">
  <worldbody>
    <body name="base" pos="0 0 0.16">
      <joint name="slide_x" type="slide" axis="1 0 0"/>
      <joint name="slide_y" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="2"/>
      <geom name="footprint" type="cylinder" size="0.25 0.15" mass="20"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="vx" joint="slide_x" kv="1e12"/>
    <velocity name="vy" joint="slide_y" kv="1e12"/>
    <velocity name="wz" joint="yaw" kv="1e12"/>
  </actuator>
</mujoco>
"""


@pytest.fixture
def unstable_robot(tmp_path: Path) -> Path:
    path = tmp_path / "unstable.xml"
    path.write_text(UNSTABLE_XML)
    return path


def test_cli_run_unstable_robot_one_line_exit_2(tmp_path: Path, unstable_robot: Path) -> None:
    out = tmp_path / "out"
    proc = subprocess.run(
        [sys.executable, "-m", "scn_mujoco.cli", "run", "--robot", str(unstable_robot),
         "--agents", "2", "--max-steps", "20", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "unstable" in lines[0]  # refused by the robot's dry run at load (robots.py)
    assert "mjWARN_BAD" in lines[0]
    assert "at DOF 0 (joint slide_x)" in lines[0]  # the joint named, not only its index
    assert not out.exists()


def test_batch_loop_unstable_robot_raises(unstable_robot: Path) -> None:
    arena = make_arena("atrium")
    scenarios = [scenario_from_seed(arena, 2, 0)]
    with pytest.raises(SimulationError, match=r"mjWARN_BAD.* DOF \d+ \(joint agent\d/\w+\)"):
        # dry_run=False: the batch loop's own detection (the dry run would refuse the robot)
        run_social_force_batch(scenarios, load_robot(str(unstable_robot), dry_run=False),
                               max_steps=20)
