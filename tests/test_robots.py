"""Robot swap: the model contract's refusals, and robots written here driven to their goals."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from scn_mujoco.arenas import make_arena
from scn_mujoco.cli import main
from scn_mujoco.errors import RobotContractError
from scn_mujoco.policies import make_policies
from scn_mujoco.robots import ROBOTS, load_robot
from scn_mujoco.scenarios import scenario_from_seed
from scn_mujoco.sim import Simulator
from scn_mujoco.world import World

PLANAR = """
      <joint name="jx" type="slide" axis="1 0 0"/>
      <joint name="jy" type="slide" axis="0 1 0"/>
      <joint name="jz" type="hinge" axis="0 0 1"/>"""
GEOM = '<geom name="foot" type="cylinder" size="0.2 0.1" mass="10"/>'
MOTORS = """
  <actuator>
    <motor joint="jx"/>
    <motor joint="jy"/>
  </actuator>"""


def robot_xml(body: str, actuators: str = MOTORS, extra_bodies: str = "") -> str:
    return (f'<mujoco model="r"><worldbody>\n    <body name="base" pos="0 0 0.15">{body}\n'
            f"    </body>{extra_bodies}\n  </worldbody>{actuators}\n</mujoco>\n")


BROKEN = {
    "two_bodies": (
        robot_xml(PLANAR + GEOM, extra_bodies=f'<body name="second">{GEOM.replace("foot", "g2")}'
                                               "</body>"),
        r"exactly one top-level body \(the base\), found 2",
    ),
    "no_slide_y": (
        robot_xml(PLANAR.replace('<joint name="jy" type="slide" axis="0 1 0"/>', "") + GEOM,
                  actuators="<actuator><motor joint='jx'/></actuator>"),
        r"base body 'base' has no slide joint along y",
    ),
    "no_slide_actuators": (
        robot_xml(PLANAR + GEOM, actuators="<actuator><motor joint='jz'/></actuator>"),
        r"no <actuator> drives joint\(s\) jx, jy",
    ),
    "actuator_on_a_misspelt_joint": (
        robot_xml(PLANAR + GEOM, actuators="<actuator><motor joint='jx'/><motor joint='jyy'/>"
                                           "</actuator>"),
        r"a <motor> actuator drives joint 'jyy', which the model does not have \(its joints:"
        r" jx, jy, jz\)",
    ),
    "jointinparent": (
        robot_xml(PLANAR + GEOM, actuators="<actuator><velocity jointinparent='jx' kv='600'/>"
                                           "<velocity jointinparent='jy' kv='600'/></actuator>"),
        r"a <velocity> actuator uses jointinparent=; write joint= instead",
    ),
    "two_actuators_on_a_slide": (  # (the first was left at ctrl 0, braking the robot)
        robot_xml(PLANAR + GEOM, actuators="<actuator><motor joint='jx'/><motor joint='jy'/>"
                                           "<velocity joint='jx' kv='60'/></actuator>"),
        r"joint 'jx' is driven by 2 actuators \(<motor> and <velocity>\); the contract needs"
        r" exactly one on each planar joint",
    ),
    "limited_slide": (  # (it stopped 0.5 m from its start, and passed the dry run)
        robot_xml(PLANAR.replace('axis="1 0 0"', 'axis="1 0 0" range="-0.5 0.5"') + GEOM),
        r"planar joint\(s\) 'jx' have a range \(limited\)",
    ),
    "freejoint": (
        robot_xml('\n      <freejoint name="free"/>' + GEOM, actuators=""),
        r"planar joints, not a freejoint",
    ),
    "hinge_about_y": (
        robot_xml(PLANAR.replace('name="jy" type="slide" axis="0 1 0"',
                                 'name="jy" type="hinge" axis="0 1 0"') + GEOM),
        r"has no slide joint along y \(its joints: jx: slide along \(1, 0, 0\), jy: hinge along"
        r" \(0, 1, 0\), jz: hinge along \(0, 0, 1\)\)",
    ),
    "hinge_first": (
        robot_xml('\n      <joint name="jz" type="hinge" axis="0 0 1"/>'
                  + PLANAR.replace('<joint name="jz" type="hinge" axis="0 0 1"/>', "") + GEOM),
        r"the hinge 'jz' must come after both slides",
    ),
    "hinge_between": (
        robot_xml(PLANAR.replace('<joint name="jx" type="slide" axis="1 0 0"/>', "")
                  + '\n      <joint name="jx" type="slide" axis="1 0 0"/>' + GEOM),
        r"the hinge 'jz' must come after both slides",
    ),
    "rotated_base": (
        robot_xml(PLANAR + GEOM).replace('pos="0 0 0.15"', 'pos="0 0 0.15" euler="0 0 45"'),
        r"base body 'base' is rotated \(quat \[0.9239, 0.0, 0.0, 0.3827\]\)",
    ),
    "malformed_xml": (
        robot_xml(PLANAR + GEOM).replace("</worldbody>", "</worldbod>"),
        r"is not valid MJCF",
    ),
    # bounds checked before dm_control reads anything (each was an unbounded read or minutes)
    "include_dev_zero": (
        robot_xml(PLANAR + GEOM).replace("<worldbody>", '<include file="/dev/zero"/><worldbody>'),
        r"MJCF file /dev/zero is not a regular file",
    ),
    "include_itself": (
        robot_xml(PLANAR + GEOM).replace("<worldbody>",
                                         '<include file="./include_itself.xml"/><worldbody>'),
        r"<include file='./include_itself.xml'> includes a file that includes it",
    ),
    "mesh_dev_zero": (
        robot_xml(PLANAR + GEOM).replace(
            "<worldbody>", '<asset><mesh name="m" file="/dev/zero"/></asset><worldbody>'),
        r"<mesh> file /dev/zero is not a regular file",
    ),
    "huge_height_field": (
        robot_xml(PLANAR + GEOM).replace(
            "<worldbody>", '<asset><hfield name="h" nrow="100000" ncol="100000" size="1 1 1 1"/>'
                           "</asset><worldbody>"),
        r"<hfield> h \(nrow 100000, ncol 100000\) asks for 10,000,000,000 cells, more than"
        r" 16,777,216",
    ),
    "huge_cube_texture": (  # MuJoCo makes six faces of width x width; height is not given
        robot_xml(PLANAR + GEOM).replace(
            "<worldbody>", '<asset><texture name="t" type="cube" builtin="flat" width="20000"/>'
                           "</asset><worldbody>"),
        r"<texture> t \(width 20000, height None\) asks for 2,400,000,000 cells",
    ),
    "entities": (  # dm_control expands them: 20 bytes of entity, thousands of elements
        '<?xml version="1.0"?>\n<!DOCTYPE mujoco [<!ENTITY g "<geom size=\'0.01\'/>">]>\n'
        + robot_xml(PLANAR + GEOM + "&g;" * 3),
        r"declares a DTD \(<!DOCTYPE ...>\); MJCF files take no DTD or entities",
    ),
    "many_unnamed_geoms": (
        robot_xml(PLANAR + GEOM + '<geom type="sphere" size="0.01" mass="0.01"/>' * 501),
        r"more than 500 unnamed <geom> elements",
    ),
    "nan_number": (
        robot_xml(PLANAR + GEOM.replace('mass="10"', 'mass="NaN"')),
        r"<geom> foot has mass NaN",
    ),
    # Each of these loaded, then ran wrongly without a word (a new user's trial, round 2):
    "reversed_slides": (  # placed at the mirror image of its start: on its goal
        robot_xml(PLANAR.replace('axis="1 0 0"', 'axis="-1 0 0"') + GEOM),
        r"no slide joint along x .*; reversed axes are not supported \(jx: slide along \(-1, 0,"
        r" 0\)\)",
    ),
    "tilted_slide": (  # drove 2 degrees off every command
        robot_xml(PLANAR.replace('axis="1 0 0"', 'axis="1 0.04 0"') + GEOM),
        r"no slide joint along x .*; jx is 2\.3 degrees off x: the contract's axes are exactly",
    ),
    "slide_ref": (  # started 1 m off its start, outside the atrium's wall
        robot_xml(PLANAR.replace('axis="1 0 0"', 'axis="1 0 0" ref="1"') + GEOM),
        r"planar joint\(s\) 'jx' have a non-zero ref",
    ),
    "slide_spring": (  # pulled back towards the arena's centre once parked
        robot_xml(PLANAR.replace('axis="0 1 0"', 'axis="0 1 0" stiffness="100"') + GEOM),
        r"planar joint\(s\) 'jy' have a stiffness",
    ),
    "z_slide": (  # fell 176 m through the floor in 6 s
        robot_xml(PLANAR + '\n      <joint name="jh" type="slide" axis="0 0 1"/>' + GEOM),
        r"joint\(s\) besides the planar three: jh: slide along \(0, 0, 1\)",
    ),
    "geom_in_worldbody": (  # one fixed post per agent in the arena, its contacts not counted
        robot_xml(PLANAR + GEOM, extra_bodies='<geom name="post" size="0.1" pos="2 0 0.5"/>'),
        r"<worldbody> holds geom\(s\) 'post' outside the base body",
    ),
    "footprint_not_hit_by_robots": (  # two robots drove through each other
        robot_xml(PLANAR + GEOM.replace("/>", ' contype="1" conaffinity="0"/>')),
        r"geom foot has contype 1 and conaffinity 0; a collision geom must have bit 1 in both",
    ),
    "footprint_not_hit_by_walls": (  # drove through the atrium's wall
        robot_xml(PLANAR + GEOM.replace("/>", ' contype="2" conaffinity="2"/>')),
        r"geom foot has contype 2 and conaffinity 2",
    ),
    "hinge_actuator_of_another_kind": (  # a motor's torque sent to it: unstable within 1 s
        robot_xml(PLANAR + GEOM, actuators="<actuator><motor joint='jx'/><motor joint='jy'/>"
                                           "<velocity joint='jz' kv='20'/></actuator>"),
        r"the hinge 'jz' is driven by a <velocity> actuator and the slides by <motor>",
    ),
    "frame_element": (  # MuJoCo compiles it, dm_control's schema does not know it
        robot_xml(PLANAR + GEOM).replace('<body name="base"', '<frame><body name="base"')
        .replace("</body>", "</body></frame>"),
        r"does not know <frame>",
    ),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_contract_violations_are_refused_with_what_is_missing(case: str, tmp_path: Path) -> None:
    text, message = BROKEN[case]
    path = tmp_path / f"{case}.xml"
    path.write_text(text)
    with pytest.raises(RobotContractError, match=message) as info:
        load_robot(path)
    assert str(path) in str(info.value)


def test_mjcf_files_past_the_size_bound_are_refused_before_parsing(tmp_path: Path,
                                                                  monkeypatch) -> None:
    import scn_mujoco.robots as robots

    (tmp_path / "parts.xml").write_text("<mujoco>" + "<!-- padding -->" * 100 + "</mujoco>")
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM).replace("<worldbody>",
                                                     '<include file="parts.xml"/><worldbody>'))
    assert load_robot(path).mass == pytest.approx(10.0)  # within the bound: loads
    size = (tmp_path / "parts.xml").stat().st_size
    monkeypatch.setattr(robots, "MAX_MJCF_BYTES", size - 1)
    with pytest.raises(RobotContractError, match=rf"parts\.xml has more than {size - 1:,} bytes"):
        load_robot(path)


def test_a_robot_is_loaded_once_per_content(tmp_path: Path) -> None:
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM))
    first = load_robot(path)
    assert load_robot(path) is first  # the cache
    path.write_text(robot_xml(PLANAR + GEOM.replace('mass="10"', 'mass="12"')))
    assert load_robot(path).mass == pytest.approx(12.0)  # an edit is another key
    path.write_text(robot_xml(PLANAR + GEOM.replace('mass="10"', 'mass="NaN"')))
    with pytest.raises(RobotContractError, match="mass NaN"):
        load_robot(path)


def _png(width: int, height: int) -> bytes:
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data))
    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IEND", b"")


def test_assets_are_found_where_dm_control_reads_them(tmp_path: Path) -> None:
    """Through an include's link (not its target's folder), meshdir before assetdir, each
    asset once; a PNG's header is its size."""
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "parts.xml").write_text(
        '<mujoco><asset><texture name="t" type="2d" file="t.png"/></asset></mujoco>')
    (tmp_path / "parts.xml").symlink_to(tmp_path / "sub" / "parts.xml")
    (tmp_path / "t.png").symlink_to("/dev/zero")  # read by dm_control: beside the link
    (tmp_path / "sub" / "t.png").write_bytes(_png(4, 4))
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM).replace("<worldbody>",
                                                     '<include file="parts.xml"/><worldbody>'))
    with pytest.raises(RobotContractError, match=r"<texture> file .*/t\.png is not a regular"):
        load_robot(path)
    (tmp_path / "t.png").unlink()
    (tmp_path / "t.png").write_bytes(_png(5000, 5000))
    with pytest.raises(RobotContractError, match=r"is a 5000 x 5000 image, more than 16,777,216"):
        load_robot(path)
    (tmp_path / "t.png").unlink()
    (tmp_path / "m").mkdir()
    (tmp_path / "m" / "t.png").symlink_to("/dev/zero")  # texturedir unset: assetdir m/ is read
    path.write_text(robot_xml(PLANAR + GEOM).replace(
        "<worldbody>", '<compiler assetdir="m" meshdir="m"/><asset><texture name="t" type="2d"'
                       ' file="t.png"/></asset><worldbody>'))
    with pytest.raises(RobotContractError, match=r"m/t\.png is not a regular file"):
        load_robot(path)


def test_includes_go_eight_deep(tmp_path: Path) -> None:
    for depth in range(1, 10):
        inner = f'<include file="p{depth + 1}.xml"/>' if depth < 9 else ""
        (tmp_path / f"p{depth}.xml").write_text(f"<mujoco>{inner}</mujoco>")
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM).replace("<worldbody>",
                                                     '<include file="p2.xml"/><worldbody>'))
    assert load_robot(path).mass == pytest.approx(10.0)  # p2..p9: 8 includes
    path.write_text(robot_xml(PLANAR + GEOM).replace("<worldbody>",
                                                     '<include file="p1.xml"/><worldbody>'))
    with pytest.raises(RobotContractError, match="goes more than 8 includes deep"):
        load_robot(path)


def test_unnamed_elements_that_take_no_name_are_not_counted(tmp_path: Path) -> None:
    bodies = "".join(f'<body name="b{i}"><inertial pos="0 0 0" mass="0.001"'
                     ' diaginertia="1e-6 1e-6 1e-6"/></body>' for i in range(501))
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM + bodies))
    assert load_robot(path, dry_run=False).mass == pytest.approx(10.501)


def test_a_robots_world_settings_are_dropped_not_merged_into_the_world(tmp_path: Path) -> None:
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + GEOM).replace(
        "<worldbody>", '<option timestep="0.05" gravity="0 0 0" integrator="RK4"><flag'
                       ' contact="disable"/></option><size memory="5M"/><visual><global'
                       ' offwidth="1234"/></visual><statistic meansize="3"/><worldbody>'))
    plain = tmp_path / "plain.xml"
    plain.write_text(robot_xml(PLANAR + GEOM))
    spec = load_robot(path)  # (its dry run, too, under the world's settings)
    assert spec.digest == load_robot(plain).digest
    arena = make_arena("atrium")
    # (before: "Conflicting values for attribute `integrator`", or gravity 0 for every agent)
    world = World(arena, [spec, load_robot("disc")], np.array([[-2.0, 0.0], [2.0, 0.0]]),
                  np.array([[2.0, 0.0], [-2.0, 0.0]]))
    opt = world.model.opt
    assert opt.gravity[2] == pytest.approx(-9.81) and opt.disableflags == 0
    assert opt.integrator != 1 and world.model.vis.global_.offwidth != 1234  # (1: RK4)


def test_joint_types_and_axes_from_default_classes_count(tmp_path: Path) -> None:
    """MuJoCo compiles a joint's type and axis from its <default> class: the contract reads
    the compiled joints (these robots were refused as having no slides)."""
    path = tmp_path / "classes.xml"
    path.write_text(robot_xml(
        '\n      <joint name="jx" class="slide" axis="1 0 0"/>'
        '\n      <joint name="jy" class="slide" axis="0 1 0"/>'
        '\n      <joint name="jz" class="turn"/>' + GEOM).replace(
        "<worldbody>", '<default><default class="slide"><joint type="slide"/></default>'
        '<default class="turn"><joint type="hinge" axis="0 0 1"/></default></default>'
        "<worldbody>"))
    assert load_robot(path).joints == ("jx", "jy", "jz")
    top = tmp_path / "top_default.xml"  # a top-level default: every joint a slide unless given
    top.write_text(robot_xml(PLANAR.replace(' type="slide"', "") + GEOM).replace(
        "<worldbody>", '<default><joint type="slide"/></default><worldbody>'))
    assert load_robot(top).joints == ("jx", "jy", "jz")


def test_a_robot_drawn_by_its_collision_geoms_wears_its_agents_colour(tmp_path: Path) -> None:
    """The README's minimal robot has one geom, a collision geom: with no visual geom to
    colour, that one takes the agent's colour (SCN agents red), as the shipped robots do."""
    path = tmp_path / "puck.xml"
    path.write_text(robot_xml(PLANAR + GEOM))
    arena = make_arena("atrium")
    scenario = scenario_from_seed(arena, 2, 0)
    world = World(arena, [load_robot(path)] * 2, scenario.starts, scenario.goals)
    for i in range(2):
        rgba = world.model.geom(f"agent{i}/foot").rgba
        assert np.allclose(rgba, world.colours[i]) and not np.allclose(rgba, world.colours[1 - i])
    mixed = tmp_path / "mixed.xml"  # a visual geom present: the collision geom keeps its own
    mixed.write_text(robot_xml(PLANAR + GEOM.replace("/>", ' rgba="0.1 0.1 0.1 1"/>')
                               + '<geom name="shell" size="0.1" contype="0" conaffinity="0"/>'))
    world = World(arena, [load_robot(mixed)] * 2, scenario.starts, scenario.goals)
    assert np.allclose(world.model.geom("agent0/foot").rgba, [0.1, 0.1, 0.1, 1])
    assert np.allclose(world.model.geom("agent0/shell").rgba, world.colours[0])
    # visual geoms by a <default> class: the dark marker its class colours keeps its colour
    # (it was painted over, and the uncoloured footprint too), as the shipped disc's does
    classes = tmp_path / "classes.xml"
    classes.write_text(robot_xml(
        PLANAR + GEOM + '<geom name="shell" class="viz" size="0.1" rgba="0.8 0.8 0.8 1"/>'
        '<geom name="mark" class="viz" type="box" size="0.05 0.02 0.02"/>').replace(
        "<worldbody>", '<default><default class="viz"><geom contype="0" conaffinity="0"'
        ' rgba="0.1 0.1 0.1 1"/></default></default><worldbody>'))
    world = World(arena, [load_robot(classes)] * 2, scenario.starts, scenario.goals)
    assert np.allclose(world.model.geom("agent0/shell").rgba, world.colours[0])
    assert np.allclose(world.model.geom("agent0/mark").rgba, [0.1, 0.1, 0.1, 1])
    assert np.allclose(world.model.geom("agent0/foot").rgba, [0.5, 0.5, 0.5, 1])


def test_missing_file_and_unknown_name(tmp_path: Path) -> None:
    with pytest.raises(RobotContractError, match=r"robot file .*nothere\.xml does not exist"):
        load_robot(tmp_path / "nothere.xml")
    with pytest.raises(RobotContractError, match="unknown robot 'roomba'") as info:
        load_robot("roomba")
    assert all(name in str(info.value) for name in ROBOTS)


# Robot models written here, not shipped: other shapes, masses and actuator types.
CAPSULE_VELOCITY = """
<mujoco model="capsule_bot">
  <worldbody>
    <body name="torso" pos="0 0 0.3">
      <joint name="tx" type="slide" axis="1 0 0"/>
      <joint name="ty" type="slide" axis="0 1 0"/>
      <joint name="yaw" type="hinge" axis="0 0 1" damping="3"/>
      <geom name="hull" type="capsule" size="0.18 0.12" mass="12" rgba="0.8 0.8 0.8 1"/>
    </body>
  </worldbody>
  <actuator>
    <velocity name="vx" joint="tx" kv="800" forcerange="-1500 1500"/>
    <velocity name="vy" joint="ty" kv="800" forcerange="-1500 1500"/>
  </actuator>
</mujoco>
"""
TRIANGLE_POSITION = """
<mujoco model="tri_bot">
  <asset>
    <mesh name="prism" vertex="0.3 0 -0.1  -0.15 0.26 -0.1  -0.15 -0.26 -0.1
                               0.3 0 0.1  -0.15 0.26 0.1  -0.15 -0.26 0.1"/>
  </asset>
  <worldbody>
    <body name="chassis" pos="0 0 0.12">
      <joint name="px" type="slide" axis="1 0 0"/>
      <joint name="py" type="slide" axis="0 1 0"/>
      <joint name="rz" type="hinge" axis="0 0 1" damping="5"/>
      <geom name="hull" type="mesh" mesh="prism" mass="30" rgba="0.7 0.7 0.7 1"/>
    </body>
  </worldbody>
  <actuator>
    <position name="ax" joint="px" kp="6000" kv="600"/>
    <position name="ay" joint="py" kp="6000" kv="600"/>
  </actuator>
</mujoco>
"""
CUSTOM = {
    "capsule_velocity": (CAPSULE_VELOCITY, "velocity", 12.0, 0.18),
    "triangle_position": (TRIANGLE_POSITION, "position", 30.0, None),
}
START, GOAL = np.array([-4.0, 0.5]), np.array([4.0, -0.5])


def write_custom(case: str, tmp_path: Path):
    text, kind, mass, radius = CUSTOM[case]
    path = tmp_path / f"{case}.xml"
    path.write_text(text)
    robot = load_robot(path)
    assert robot.actuator_kind == kind and robot.mass == pytest.approx(mass)
    if radius is not None:
        assert robot.footprint_radius == pytest.approx(radius)
    return robot


@pytest.mark.parametrize("case", ["capsule_velocity", "triangle_position"])
def test_custom_robot_reaches_goal_with_straight_policy(case: str, tmp_path: Path) -> None:
    robot = write_custom(case, tmp_path)
    arena = make_arena("hallway")
    world = World(arena, [robot], START[None], GOAL[None])
    scenario = dataclasses.replace(scenario_from_seed(arena, 1, 0), starts=START[None],
                                   goals=GOAL[None])
    policies = make_policies(["straight"], scenario, [robot])
    traj = Simulator(world, policies, scenario, max_steps=60).run()
    assert traj.arrival_steps[0] > 0
    assert np.linalg.norm(traj.positions[-1, 0] - GOAL) <= 0.3
    # 8 m at 1.2 m/s is 6.7 s = 34 steps; allow the controller 25 % for acceleration.
    assert traj.arrival_steps[0] <= 42
    speed = np.linalg.norm(np.diff(traj.positions[:, 0], axis=0), axis=1) / traj.dt
    assert speed.max() <= 1.2 * 1.1  # tracks the command, no overshoot


def test_custom_robot_reaches_goal_with_scn_planner(tmp_path: Path) -> None:
    scn = pytest.importorskip("scn_mujoco.controllers.scn")
    model_mod = pytest.importorskip("scn_mujoco.training.model")
    import torch

    robot = write_custom("capsule_velocity", tmp_path)
    disc = load_robot("disc")
    arena = make_arena("hallway")
    base = scenario_from_seed(arena, 2, 0)
    starts = np.array([[-1.4, 0.3], [1.8, -1.0]])  # a short crossing: few planner calls
    goals = np.array([[1.4, -0.3], [-1.8, -1.0]])
    scenario = dataclasses.replace(base, starts=starts, goals=goals)
    robots = [robot, disc]
    torch.manual_seed(0)
    model = model_mod.TopologyPredictor(model_mod.ModelConfig(n=2, hidden=16)).eval()
    planner = scn.SCNPlanner(0, scenario, robots, model)  # untrained: E(a) leads it home
    sf = make_policies(["sf", "sf"], scenario, robots)[1]
    world = World(arena, robots, starts, goals)
    traj = Simulator(world, [planner, sf], scenario, max_steps=40).run()
    assert traj.arrival_steps[0] > 0, traj.positions[-1]
    assert "entropy" in traj.extras  # the planner ran (not only its social-force warm-up)


def test_cli_refuses_contract_breaking_robot(tmp_path: Path, capsys) -> None:
    text, _ = BROKEN["no_slide_actuators"]
    robot = tmp_path / "bad.xml"
    robot.write_text(text)
    out = tmp_path / "out"
    code = main(["run", "--arena", "hallway", "--agents", "2", "--policy", "straight",
                 "--robot", str(robot), "--max-steps", "5", "--out", str(out),
                 "--video", str(out / "v.mp4"), "--rerun", str(out / "r.rrd")])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("scn-mujoco: error:")
    assert "no <actuator> drives joint(s) jx, jy" in lines[0]
    assert not out.exists()


def test_scn_with_a_robot_its_model_was_not_trained_on_gets_a_note(tmp_path: Path,
                                                                   capsys) -> None:
    import json

    from scn_mujoco.training.checkpoint import (
        checkpoint_paths,
        default_checkpoint_path,
        robot_note,
        robots_not_trained_on,
    )

    robot = tmp_path / "boxy.xml"
    robot.write_text(robot_xml(PLANAR + GEOM))
    base = ["run", "--agents", "3", "--policy", "scn,sf,sf", "--max-steps", "2"]
    assert main([*base, "--robot", str(robot), "--out", str(tmp_path / "a")]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [next(x for x in err if x.startswith("scn-mujoco: note:"))], err
    digest = load_robot(robot).digest
    assert (f"the SCN model: scn_n3_action.safetensors was trained on data of 'disc', not of"
            f" 'boxy' ({digest[:12]}, agent #1)" in err[0]), err  # (once, before the run)
    assert "models match only when every agent runs the robot" in err[0]  # (boxy among disc)
    assert main([*base, "--out", str(tmp_path / "b")]) == 0  # the shipped robot: no note
    assert "note" not in capsys.readouterr().err
    # a checkpoint that records its datasets' robot by sha256 is matched by contents, not name
    spec, disc = load_robot(robot), load_robot("disc")
    side = tmp_path / "m.json"
    side.write_text(json.dumps({"datasets": [{"robot": "elsewhere/boxy.xml",
                                              "robot_sha256": spec.digest}]}))
    assert checkpoint_paths(tmp_path / "m.safetensors")[1] == side
    assert robots_not_trained_on([tmp_path / "m.safetensors"], [spec, disc]) == [
        (tmp_path / "m.safetensors", ["boxy"], [disc])]
    edited = tmp_path / "edited" / "boxy.xml"  # same name, other contents
    edited.parent.mkdir()
    edited.write_text(robot_xml(PLANAR + GEOM.replace('mass="10"', 'mass="12"')))
    note = robot_note([side], [load_robot(edited)])
    assert note is not None and "other contents than the file of that name" in note, note
    # each model on its own: one trained on this robot does not hide one trained on disc
    shipped = default_checkpoint_path(3, with_action=True)
    note = robot_note([side, shipped], [spec], what="the models")
    assert note is not None and (f"the models: {shipped.name} was trained on data of 'disc',"
                                 f" not of 'boxy'") in note, note
    assert side.with_suffix(".safetensors").name not in note  # (trained on boxy: not named)
    note = robot_note([side, shipped], [spec, disc], what="the models",
                      roles=("agent #1", "the crowd"))  # each model its own robots
    assert note is not None and "other contents" not in note, note  # (neither was edited)
    assert (f"m.safetensors was trained on data of 'boxy', not of 'disc' ({disc.digest[:12]},"
            " the crowd)") in note, note
    assert (f"{shipped.name} was trained on data of 'disc', not of 'boxy' ({spec.digest[:12]},"
            " agent #1)") in note, note
    # a checkpoint that records no robot (trained from Python without identity): unknown
    side.write_text(json.dumps({"datasets": [{"name": "X_C,3", "n_train": 10}]}))
    assert robot_note([side], [spec]) is None


@pytest.mark.parametrize("geom, radius", [
    # a cylinder lying along x (radius 0.1, half-length 0.3): its far rim at (0.3, 0.1)
    ('<geom type="cylinder" size="0.1 0.3" euler="0 90 0" mass="10"/>', np.hypot(0.3, 0.1)),
    # a capsule along y, offset 0.1 in x: its far end's sphere reaches hypot(0.1, 0.25) + 0.05
    ('<geom type="capsule" size="0.05 0.25" pos="0.1 0 0" euler="90 0 0" mass="10"/>',
     np.hypot(0.1, 0.25) + 0.05),
    # a box tilted 30 degrees about y: the corner (0.2, 0.1, 0.3) reaches 0.2 cos 30 + 0.3 sin 30
    # in x (the old planar half-diagonal ignored the tilt: 0.224)
    ('<geom type="box" size="0.2 0.1 0.3" euler="0 30 0" mass="10"/>',
     np.hypot(0.2 * np.cos(np.pi / 6) + 0.3 * np.sin(np.pi / 6), 0.1)),
    # an octagonal prism mesh of circumradius 0.22 (its bounding sphere is ~0.30)
    ('<geom type="mesh" mesh="oct" mass="10"/>', 0.22),
])
def test_footprint_of_tilted_and_mesh_geoms(geom: str, radius: float, tmp_path: Path) -> None:
    a = np.arange(8) * np.pi / 4
    verts = " ".join(f"{0.22 * np.cos(t):.12f} {0.22 * np.sin(t):.12f} {z}"
                     for z in (-0.2, 0.2) for t in a)
    assets = f'<asset><mesh name="oct" vertex="{verts}"/></asset>'
    path = tmp_path / "r.xml"
    path.write_text(robot_xml(PLANAR + geom).replace('<mujoco model="r">',
                                                     f'<mujoco model="r">{assets}'))
    got = load_robot(path, dry_run=False).footprint_radius
    assert radius - 1e-6 <= got <= radius + 1e-4  # (mesh vertices are float32; a ring sampled)


def _stl_prism(radius: float, half_height: float) -> bytes:
    """A binary STL of an octagonal prism's side walls (16 triangles)."""
    import struct

    a = np.arange(9) * np.pi / 4
    ring = np.stack([radius * np.cos(a), radius * np.sin(a)], axis=1)
    tris = []
    for (x0, y0), (x1, y1) in zip(ring[:-1], ring[1:], strict=True):
        lo0, lo1 = (x0, y0, -half_height), (x1, y1, -half_height)
        hi0, hi1 = (x0, y0, half_height), (x1, y1, half_height)
        tris += [(lo0, lo1, hi1), (lo0, hi1, hi0)]
    out = bytearray(bytes(80) + struct.pack("<I", len(tris)))
    for tri in tris:
        out += struct.pack("<12fH", 0.0, 0.0, 0.0, *np.ravel(tri), 0)
    return bytes(out)


def _png_rgb(width: int, height: int) -> bytes:
    """A real (decodable) PNG of a grey image."""
    import struct
    import zlib

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data)))
    rows = b"".join(b"\x00" + b"\x80" * (3 * width) for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2,
                                                             0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


def test_a_menagerie_style_robot_with_mesh_and_texture_files_loads(tmp_path: Path) -> None:
    """meshdir and texturedir naming one folder (as Menagerie models do): nothing refused, the
    footprint read from the STL file's vertices, each asset read once."""
    from scn_mujoco.robots import _Prescan

    (tmp_path / "assets").mkdir()
    (tmp_path / "assets" / "body.stl").write_bytes(_stl_prism(0.22, 0.1))
    (tmp_path / "assets" / "skin.png").write_bytes(_png_rgb(16, 16))
    path = tmp_path / "robot.xml"
    path.write_text(robot_xml(
        PLANAR + GEOM.replace('size="0.2 0.1"', 'size="0.1 0.1"')
        + '<geom type="mesh" mesh="body" mass="1" material="skin"/>').replace(
        '<mujoco model="r">',
        '<mujoco model="r"><compiler meshdir="assets" texturedir="assets"/><asset>'
        '<mesh name="body" file="body.stl"/><texture name="skin" type="2d" file="skin.png"/>'
        '<material name="skin" texture="skin"/></asset>'))
    spec = load_robot(path)
    assert 0.22 - 1e-6 <= spec.footprint_radius <= 0.22 + 1e-6  # the mesh, not the 0.1 disc
    scan = _Prescan("x")
    scan.file(str(path), (str(path),))
    assert sorted(scan.assets) == [str(tmp_path / "assets" / "body.stl"),
                                   str(tmp_path / "assets" / "skin.png")]


def test_a_robot_its_actuators_cap_below_the_asked_speed_gets_a_note(tmp_path: Path,
                                                                     capsys) -> None:
    from scn_mujoco.robots import SPEED_CHECK_TARGET

    capped = tmp_path / "capped.xml"  # a velocity actuator cannot ask for more than 0.3 m/s
    capped.write_text(robot_xml(PLANAR + GEOM, actuators="".join(
        f"<velocity joint='{j}' kv='500' ctrllimited='true' ctrlrange='-0.3 0.3'/>"
        for j in ("jx", "jy")).join(("<actuator>", "</actuator>"))))
    assert load_robot(capped).top_speed == pytest.approx(0.3, abs=2e-3)
    # 5 N against damping 20 on 10 kg: v = 0.25 (1 - e^(-2 t)), whose mean over the speed
    # check's last 0.5 s (t = 1.5 .. 2 s) is 0.25 (1 - (e^-3 - e^-4))
    weak = tmp_path / "weak.xml"
    damped = PLANAR.replace('axis="1 0 0"/>', 'axis="1 0 0" damping="20"/>')
    damped = damped.replace('axis="0 1 0"/>', 'axis="0 1 0" damping="20"/>')
    weak.write_text(robot_xml(damped + GEOM, actuators="".join(
        f"<motor joint='{j}' forcelimited='true' forcerange='-5 5'/>"
        for j in ("jx", "jy")).join(("<actuator>", "</actuator>"))))
    assert load_robot(weak).top_speed == pytest.approx(0.25 * (1 - (np.exp(-3) - np.exp(-4))),
                                                       abs=2e-3)
    assert load_robot(weak).speed_swing == pytest.approx(0.25 * (np.exp(-3) - np.exp(-4)),
                                                         abs=2e-3)  # (still accelerating)
    for name in ROBOTS:  # the shipped robots reach the crowd's cap, steadily
        assert load_robot(name).top_speed == pytest.approx(SPEED_CHECK_TARGET, abs=1e-3)
        assert load_robot(name).speed_swing < 1e-3
    servo = tmp_path / "servo.xml"  # position actuators without kv: kp / m = 300 s^-2, undamped
    servo.write_text(robot_xml(PLANAR + GEOM, actuators="".join(
        f"<position joint='{j}' kp='3000'/>" for j in ("jx", "jy")).join(
            ("<actuator>", "</actuator>"))))
    assert load_robot(servo).speed_swing > 1.0
    unjudged = load_robot(capped, dry_run=False)
    assert unjudged.top_speed is None and unjudged == load_robot(capped)  # (not its identity)

    base = ["run", "--agents", "3", "--max-steps", "2"]
    assert main([*base, "--policy", "straight,sf,sf", "--robot", str(capped),
                 "--out", str(tmp_path / "a")]) == 0
    err = [x for x in capsys.readouterr().err.splitlines() if "note" in x]
    assert len(err) == 1 and "robot 'capped' reaches only 0.30 m/s" in err[0], err
    assert "asked for up to 1.20 m/s" in err[0], err  # the planner's speed
    assert main([*base, "--robot", str(weak), "--out", str(tmp_path / "b")]) == 0
    err = [x for x in capsys.readouterr().err.splitlines() if "note" in x]
    sf_speed = max(min(p.v0, p.v_max) for p in scenario_from_seed(make_arena("atrium"), 3,
                                                                   seed=0).sf_params)
    assert len(err) == 1 and f"asked for up to {sf_speed:.2f} m/s" in err[0], err  # sf's v0
    assert main([*base, "--out", str(tmp_path / "c")]) == 0  # the shipped robot: no note
    assert "note" not in capsys.readouterr().err
    assert main(["dataset", "generate", "--arena", "hallway", "--agents", "2", "--experiments",
                 "2", "--robot", str(capped), "--workers", "1", "--no-progress",
                 "--out", str(tmp_path / "d.h5")]) == 0  # every agent its robot, on social force
    err = [x for x in capsys.readouterr().err.splitlines() if "note" in x]
    assert len(err) == 1 and "robot 'capped' reaches only 0.30 m/s" in err[0], err
    assert main([*base, "--robot", str(servo), "--out", str(tmp_path / "d")]) == 0
    err = [x for x in capsys.readouterr().err.splitlines() if "note" in x]
    assert len(err) == 1 and "robot 'servo' does not hold a steady speed" in err[0], err


GEARED = {  # (gear g, gains) pairs that are one robot: the joint sees g^2 x the gains
    "velocity": ("<velocity joint='{j}' kv='200'/>", "<velocity joint='{j}' kv='50' gear='2'/>"),
    "position": ("<position joint='{j}' kp='1500' kv='200'/>",
                 "<position joint='{j}' kp='375' kv='50' gear='2'/>"),
    "motor": ("<motor joint='{j}'/>", "<motor joint='{j}' gear='10'/>"),
}


@pytest.mark.parametrize("kind", sorted(GEARED))
def test_a_geared_actuator_drives_its_robot_as_the_same_robot_without_gear(
        kind: str, tmp_path: Path) -> None:
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import run_episode

    runs = []
    for k, act in enumerate(GEARED[kind]):
        path = tmp_path / f"r{k}.xml"
        path.write_text(robot_xml(PLANAR + GEOM, actuators="".join(
            act.format(j=j) for j in ("jx", "jy")).join(("<actuator>", "</actuator>"))))
        assert load_robot(path).top_speed == pytest.approx(1.7, abs=1e-3)
        runs.append(run_episode(RunConfig(n_agents=3, policies="straight,sf,sf", seed=1,
                                          robot=str(path), crowd_robot=str(path),
                                          max_steps=30)))
    plain, geared = runs
    np.testing.assert_allclose(geared.positions, plain.positions, atol=1e-6)
    speed = np.linalg.norm(np.diff(plain.positions[:12, 0], axis=0), axis=1) / 0.2
    assert np.median(speed[2:]) == pytest.approx(1.2, abs=0.01)  # the straight agent's speed
    if kind == "position":  # (the dataset generator drives motors and velocity actuators)
        return
    from scn_mujoco.batch import run_social_force_batch

    scenario = scenario_from_seed(make_arena("atrium"), 3, seed=2)
    plain, geared = (run_social_force_batch([scenario], load_robot(tmp_path / f"r{k}.xml"),
                                            max_steps=30)[0] for k in range(2))
    np.testing.assert_allclose(geared.positions, plain.positions, atol=1e-6)


def test_a_robot_that_cannot_push_one_way_is_refused_and_damping_is_driven_through(
        tmp_path: Path) -> None:
    one_sided = tmp_path / "one_sided.xml"  # a motor range of 0..2000 N: no push towards -x
    one_sided.write_text(robot_xml(PLANAR + GEOM, actuators="".join(
        f"<motor joint='{j}' ctrlrange='0 2000'/>" for j in ("jx", "jy")).join(
            ("<actuator>", "</actuator>"))))
    with pytest.raises(RobotContractError, match=r"push along -x .* moved it 0 m"):
        load_robot(one_sided)
    damped = tmp_path / "damped.xml"  # the controllers feed the damping forward: 1.2 m/s
    body = PLANAR.replace('axis="1 0 0"/>', 'axis="1 0 0" damping="300"/>')
    damped.write_text(robot_xml(body.replace('axis="0 1 0"/>', 'axis="0 1 0" damping="300"/>')
                                + GEOM))
    assert load_robot(damped).top_speed == pytest.approx(1.7, abs=1e-3)


def test_a_robot_pushed_through_a_wall_is_reported_as_having_left_the_arena(
        tmp_path: Path) -> None:
    from scn_mujoco import PlanarVelocity
    from scn_mujoco.config import RunConfig
    from scn_mujoco.episode import build_episode
    from scn_mujoco.metrics import episode_metrics, left_arena_steps

    soft = tmp_path / "soft.xml"  # contacts so soft that a 2 m/s push goes through the wall
    soft.write_text(robot_xml(PLANAR + GEOM.replace(
        "/>", ' solref="0.5 1" solimp="0.0001 0.001 0.5" priority="5"/>'), actuators="".join(
            f"<velocity joint='{j}' kv='600'/>" for j in ("jx", "jy")).join(
                ("<actuator>", "</actuator>"))))
    found = {}
    for name, robot in (("soft", str(soft)), ("disc", "disc")):
        episode = build_episode(RunConfig(n_agents=3, policies="straight,sf,sf", seed=1,
                                          robot=robot, max_steps=40))
        episode.reset()
        ram = PlanarVelocity(np.array([[2.0, 0.0, 0.0]]))  # +x in the world, into the wall
        while not (episode.done or episode.truncated):
            episode.step({0: ram})
        traj = episode.trajectory()
        found[name] = left_arena_steps(traj)
        outside = np.linalg.norm(traj.positions[:, 0], axis=1) > 4.0  # the atrium's wall
        first = int(np.argmax(outside)) if outside.any() else -1
        assert found[name][0] == first  # (the atrium's outline is a polygon of 128 sides)
        assert episode_metrics(traj)["left_arena_step"] == found[name].tolist()
    assert found["soft"][0] > 0 and found["disc"][0] == -1
    assert (found["soft"][1:] == -1).all()
