"""Robot models: the shipped registry and the robot-model contract for user MJCF files.

The contract (README, "Robot model contract"):

* the file's ``<worldbody>`` holds exactly one top-level body, the **base**;
* the base (not rotated) has a slide joint along x, a slide joint along y and, after both, a
  hinge about z (names free);
* ``<actuator>`` entries drive the two slides (``motor``, ``velocity`` or ``position``
  types); a hinge actuator is optional;
* geoms with non-zero contype/conaffinity form the footprint.

:func:`load_robot` checks all of this on the MJCF (with dm_control.mjcf) and on the robot
compiled alone, and raises :class:`RobotContractError` naming what is missing. It then gives the
robot a **dry run** (:func:`_dry_run`): one copy, alone and free (no floor, no walls), is pushed
along +x, -x, +y and -y for ``DRY_RUN_TIME`` the way the controllers drive its actuator kind;
a robot whose physics diverges or warns, or that travels less than ``DRY_RUN_MIN_TRAVEL`` that
way (zero gear, a huge mass for its force range, a one-sided range, a tiny kv), is refused with
the reason. Then it is driven towards ``SPEED_CHECK_TARGET`` the same way, and the lowest speed
reached is ``RobotSpec.top_speed`` (:func:`speed_note`). Whether a robot
fits an arena (footprint versus start spacing, wall clearance of the starts and the corridor
width) is :func:`check_fits`, called where the arena is known.

Before dm_control reads a file (its reader has no bounds), :func:`_prescan` checks its size, the
files it names (every ``<include>`` and every ``file*`` attribute of meshes, textures, height
fields and skins must be a regular file of bounded size: ``/dev/zero`` would be read forever),
its element count (dm_control's writer names unnamed elements by searching their siblings, so
thousands of unnamed geoms take minutes) and the grids it asks MuJoCo to allocate.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import re
import stat
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np
from dm_control import mjcf
from lxml import etree

from scn_mujoco.constants import PHYSICS_TIMESTEP
from scn_mujoco.errors import RobotContractError
from scn_mujoco.recorder import last_warning_message, name_dofs, warning_names

ROBOTS: dict[str, str] = {"disc": "disc.xml", "square": "square.xml"}

ACTUATOR_MOTOR = "motor"
ACTUATOR_VELOCITY = "velocity"
ACTUATOR_POSITION = "position"


@dataclasses.dataclass(frozen=True)
class RobotSpec:
    """What the world builder and the controllers need to know about a robot model.

    Attributes:
        name: registry name or file stem.
        path: the MJCF file.
        base: name of the base body (unprefixed).
        joints: names of the (slide x, slide y, hinge z) joints; the hinge may be None.
        actuator_kind: "motor", "velocity" or "position", for the slide actuators.
        mass: total mass of the robot [kg].
        footprint_radius: radius of the smallest disc about the base origin holding every
            collision geom in the plane [m].
        footprint_geoms: names of the collision geoms.
        digest: sha256 (hex) of the model as dm_control.mjcf writes it, assets included: two
            paths to one file share it, an edited file gets another (datasets record it).
        top_speed: the least, over +x, -x, +y and -y, of the speed [m/s] one copy alone holds
            at the end of ``SPEED_CHECK_TIME`` of a ``SPEED_CHECK_TARGET`` command driven the
            way the controllers drive its actuator kind (:func:`_top_speed`; at most the
            target); None where the dry run was skipped. Not part of the robot's identity.
        speed_swing: the largest peak-to-peak swing of that speed [m/s] (an undamped servo
            oscillates); None where the dry run was skipped. Not part of the identity.
    """

    name: str
    path: Path
    base: str
    joints: tuple[str, str, str | None]
    actuator_kind: str
    mass: float
    footprint_radius: float
    footprint_geoms: tuple[str, ...]
    digest: str = ""
    top_speed: float | None = dataclasses.field(default=None, compare=False)
    speed_swing: float | None = dataclasses.field(default=None, compare=False)

    def mjcf_model(self) -> mjcf.RootElement:
        """A fresh MJCF element tree of the robot (one per attached copy), without world-wide
        settings (see :func:`drop_world_settings`)."""
        return drop_world_settings(mjcf.from_path(str(self.path)))


@functools.lru_cache(maxsize=32)
def compiled_alone(robot: RobotSpec) -> mujoco.MjModel:
    """The robot compiled alone, once per robot model and process (parsing its MJCF costs tens
    of milliseconds, more than an episode of a few dozen steps); callers only read it."""
    root = robot.mjcf_model()
    return mujoco.MjModel.from_xml_string(root.to_xml_string(), root.get_assets())


#: A robot file's elements that set the whole world, not the robot: the world's own govern.
WORLD_SETTINGS = ("option", "size", "visual", "statistic")


def drop_world_settings(root: mjcf.RootElement) -> mjcf.RootElement:
    """``root`` with its ``<option>``, ``<size>``, ``<visual>`` and ``<statistic>`` cleared.

    dm_control merges them into the world it is attached to, so a robot's ``gravity="0 0 0"``
    or its own ``integrator`` would change every agent's physics, or make the world refuse to
    compose ("conflicting values"); the robot's dry run, too, runs under the world's settings.
    """
    def clear(element: mjcf.Element) -> None:
        for key in list(element.get_attributes()):
            element.set_attributes(**{key: None})
        for child in element.all_children():
            clear(child)

    for tag in WORLD_SETTINGS:
        clear(getattr(root, tag))
    return root


def robot_path(name_or_path: str | Path) -> Path:
    """Resolve a registry name or an MJCF path; raises RobotContractError if neither."""
    key = str(name_or_path)
    if not key.strip():
        raise RobotContractError(f"the robot name is empty; give a shipped name"
                                 f" ({', '.join(ROBOTS)}) or an MJCF file path")
    if key in ROBOTS:
        return Path(str(resources.files("scn_mujoco.assets") / "robots" / ROBOTS[key]))
    path = Path(key)
    if path.suffix.lower() != ".xml" and not path.exists():
        raise RobotContractError(
            f"unknown robot {key!r}: give a shipped name ({', '.join(ROBOTS)}) or an MJCF file path"
        )
    if not path.exists():
        raise RobotContractError(f"robot file {key} does not exist")
    if not path.is_file():
        raise RobotContractError(f"robot file {key} is not a regular file (a folder, device or"
                                 " pipe); give an MJCF file")
    return path


#: Bounds of :func:`_prescan`: the largest MJCF file (each, includes too) and asset file [bytes],
#: all of a robot's assets together [bytes], the most elements (includes counted in), the most
#: unnamed elements of one tag, the deepest include chain, and the most cells of a height field
#: (nrow x ncol) or texture (width x height). Menagerie's largest robots hold a few hundred
#: elements and meshes of a few MiB.
MAX_MJCF_BYTES = 16 * 2**20
MAX_ASSET_BYTES = 128 * 2**20
MAX_ASSETS_TOTAL_BYTES = 512 * 2**20
MAX_ELEMENTS = 5_000
MAX_UNNAMED_PER_TAG = 500
MAX_INCLUDE_DEPTH = 8
MAX_GRID_CELLS = 2**24

#: Asset folders of ``<compiler>``, where dm_control looks for ``file`` attributes.
_ASSET_DIRS = ("meshdir", "texturedir", "assetdir")


def _read_bounded(path: str, limit: int, what: str, where: str) -> bytes | None:
    """The bytes of ``path``, or None where it is absent or unreadable (dm_control's own error
    names it then); RobotContractError unless it is a regular file of at most ``limit`` bytes."""
    try:
        info = os.stat(path)
    except OSError:
        return None
    if not stat.S_ISREG(info.st_mode):
        raise RobotContractError(f"{where}: {what} {path} is not a regular file (a folder, device"
                                 " or pipe)")
    too_big = RobotContractError(f"{where}: {what} {path} has more than {limit:,} bytes, the most"
                                 " a robot's file may have")
    if info.st_size > limit:
        raise too_big
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)  # /proc files say 0 bytes and hold more
    except OSError:
        return None
    if len(data) > limit:
        raise too_big
    return data


def _whole(text: str | None) -> int:
    try:
        return max(0, int(float(text))) if text is not None else 0
    except (ValueError, OverflowError):
        return 0  # not a number: the schema refuses it


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Where dm_control looks for a ``file`` attribute of each tag: its ``<compiler>`` folder
#: (meshes, height fields and skins: meshdir; textures: texturedir), else assetdir.
_ASSET_DIR_OF = {"mesh": "meshdir", "hfield": "meshdir", "skin": "meshdir",
                 "texture": "texturedir"}


def _asset_path(folder: str, tag: str, value: str, dirs: dict[str, str | None]) -> str:
    """The path dm_control reads for ``<tag file=value>`` in a file in ``folder``."""
    own = _ASSET_DIR_OF.get(tag)
    base = (dirs.get(own) or dirs.get("assetdir")) if own else None
    rel = os.path.normpath(os.path.join(base, value)) if base else value
    return os.path.join(folder, rel) if folder else rel


@functools.cache
def _nameable_tags() -> frozenset[str]:
    """Tags that take a name in dm_control's schema (only those get searched-for names)."""
    from dm_control.mjcf import schema

    tags, seen, stack = set(), set(), [schema.MUJOCO]
    while stack:
        spec = stack.pop()
        if id(spec) in seen:
            continue
        seen.add(id(spec))
        if spec.identifier is not None:
            tags.add(spec.name)
        stack.extend(spec.children.values())
    return frozenset(tags)


def _check_cells(element: etree._Element, tag: str, where: str) -> None:
    """RobotContractError if a height field or texture asks MuJoCo for more than
    :data:`MAX_GRID_CELLS` cells (cube and skybox textures: six faces of width x width)."""
    if tag == "hfield":
        keys = ("nrow", "ncol")
        cells = _whole(element.get("nrow")) * _whole(element.get("ncol"))
    elif tag == "texture":
        keys = ("width", "height")
        width = _whole(element.get("width"))
        cells = width * _whole(element.get("height"))
        if element.get("type") in ("cube", "skybox"):
            cells = max(cells, 6 * width * width)
    else:
        return
    if cells > MAX_GRID_CELLS:
        raise RobotContractError(
            f"{where}: <{tag}> {element.get('name') or '(unnamed)'} ({keys[0]}"
            f" {element.get(keys[0])}, {keys[1]} {element.get(keys[1])}) asks for {cells:,}"
            f" cells, more than {MAX_GRID_CELLS:,}")


def _prescan(path: Path) -> str:
    """Check ``path`` and the files it names are bounded before dm_control reads them.

    Returns:
        sha256 (hex) of the names and bytes of every file read (the key of :func:`load_robot`'s
        cache: an edit of any of them is another key).

    Raises:
        RobotContractError naming the file and the bound. A file that is not XML passes (the
        MJCF reader that follows says why, with the bounds on its size already checked).
    """
    scan = _Prescan(f"robot file {path}")
    scan.file(str(path), (os.path.realpath(path),))
    return scan.digest.hexdigest()


class _Prescan:
    """The state of one :func:`_prescan`: counts, the files read and their digest."""

    def __init__(self, where: str) -> None:
        self.where = where
        self.parser = etree.XMLParser(resolve_entities=False, no_network=True, load_dtd=False)
        self.elements = 0
        self.asset_bytes = 0
        self.unnamed: dict[str, int] = {}
        self.assets: set[str] = set()
        self.digest = hashlib.sha256()
        self.nameable = _nameable_tags()

    def read(self, file: str, limit: int, what: str) -> bytes | None:
        data = _read_bounded(file, limit, what, self.where)
        self.digest.update(f"{file}\0{-1 if data is None else len(data)}\0".encode())
        self.digest.update(data or b"")
        return data

    def file(self, file: str, chain: tuple[str, ...]) -> None:
        """One MJCF file; ``chain``: the real paths of the files including it, itself last."""
        text = self.read(file, MAX_MJCF_BYTES, "MJCF file")
        try:
            root = etree.fromstring(text, self.parser) if text else None
        except (etree.LxmlError, ValueError):
            return
        if root is None:
            return
        if root.getroottree().docinfo.doctype:
            # dm_control's reader expands internal entities: a few hundred bytes of nested
            # entities are 20,000 elements past every count below (MuJoCo's own takes none)
            raise RobotContractError(f"{self.where}: {file} declares a DTD (<!DOCTYPE ...>);"
                                     " MJCF files take no DTD or entities")
        folder = os.path.dirname(file)  # as written: dm_control resolves from it, not the link
        compiler = root.find("compiler")
        dirs = {d: compiler.get(d) if compiler is not None else None for d in _ASSET_DIRS}
        for element in root.iter(tag=etree.Element):
            tag = str(element.tag)
            self.count(element, tag)
            _check_cells(element, tag, self.where)
            for key, value in element.attrib.items():
                if not str(key).startswith("file") or not value:
                    continue
                if tag == "include":
                    self.include(os.path.join(folder, value), value, chain)
                else:
                    self.asset(_asset_path(folder, tag, value, dirs), tag)

    def count(self, element: etree._Element, tag: str) -> None:
        self.elements += 1
        if self.elements > MAX_ELEMENTS:
            raise RobotContractError(f"{self.where}: more than {MAX_ELEMENTS:,} MJCF elements"
                                     " (includes counted in): too big for a robot")
        if element.get("name") is not None or tag not in self.nameable \
                or any(a.tag == "default" for a in element.iterancestors()):
            return
        self.unnamed[tag] = self.unnamed.get(tag, 0) + 1
        if self.unnamed[tag] > MAX_UNNAMED_PER_TAG:
            raise RobotContractError(
                f"{self.where}: more than {MAX_UNNAMED_PER_TAG} unnamed <{tag}> elements"
                " (writing the model names each by a search of its siblings, which is"
                " quadratic); name them or merge them")

    def include(self, target: str, value: str, chain: tuple[str, ...]) -> None:
        real = os.path.realpath(target)  # for the cycle only
        if real in chain or len(chain) > MAX_INCLUDE_DEPTH:
            raise RobotContractError(
                f"{self.where}: <include file={value!r}> "
                + ("includes a file that includes it" if real in chain else
                   f"goes more than {MAX_INCLUDE_DEPTH} includes deep"))
        self.file(target, (*chain, real))

    def asset(self, asset: str, tag: str) -> None:
        if asset in self.assets:
            return
        self.assets.add(asset)
        data = self.read(asset, MAX_ASSET_BYTES, f"<{tag}> file")
        self.asset_bytes += len(data or b"")
        if self.asset_bytes > MAX_ASSETS_TOTAL_BYTES:
            raise RobotContractError(f"{self.where}: its asset files hold more than"
                                     f" {MAX_ASSETS_TOTAL_BYTES // 2**20} MiB")
        if data and data.startswith(_PNG_SIGNATURE) and len(data) >= 24:
            width, height = (int.from_bytes(data[i:i + 4], "big") for i in (16, 20))
            if width * height > MAX_GRID_CELLS:
                raise RobotContractError(
                    f"{self.where}: <{tag}> file {asset} is a {width} x {height} image, more"
                    f" than {MAX_GRID_CELLS:,} cells")


def _check_numbers(root: mjcf.RootElement, where: str) -> None:
    """RobotContractError if a numeric attribute holds a NaN: MuJoCo reads some as "not given"
    (``mass="nan"`` compiles to the density's mass), a robot its author did not write."""
    stack: list[mjcf.Element] = [root]
    while stack:
        element = stack.pop()
        stack.extend(element.all_children())
        for key, value in element.get_attributes().items():
            if isinstance(value, (float, np.floating, np.ndarray)):
                numbers = np.asarray(value)
                if numbers.dtype.kind == "f" and np.isnan(numbers).any():
                    name = getattr(element, "name", None) or "(unnamed)"
                    raise RobotContractError(f"{where}: <{element.tag}> {name} has {key} NaN")


#: Largest off-axis component of a planar joint's (unit) axis: the contract's axes are the
#: world's x, y and z, and a slide 2 degrees off x drives the robot 2 degrees off its command.
AXIS_TOLERANCE = 1e-6
#: The collision bit of the arena's walls and the shipped robots (MuJoCo's default contype and
#: conaffinity): every collision geom of a robot has it in both.
COLLISION_BIT = 1

_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_JOINT_TYPES = {int(t): name[6:].lower() for name, t in mujoco.mjtJoint.__members__.items()}


def _planar_role(jtype: int, axis: np.ndarray) -> str | None:
    """"x", "y" or "z" for a slide along +x, a slide along +y or a hinge about +z (as compiled:
    the axis is a unit vector), "-x", "-y", "-z" for the reversed ones, else None."""
    for k, label in enumerate("xyz"):
        off = np.delete(axis, k)
        if (jtype == (_HINGE if k == 2 else _SLIDE)) and float(np.abs(off).max()) < AXIS_TOLERANCE:
            return label if axis[k] > 0 else f"-{label}"
    return None


def load_robot(name_or_path: str | Path, *, dry_run: bool = True) -> RobotSpec:
    """Load a shipped robot by name or a user MJCF file and check it follows the contract.

    ``dry_run=False`` skips :func:`_dry_run` (tests of the simulation's own fault detection).
    """
    path = robot_path(name_or_path)
    key = (str(name_or_path), str(path), dry_run, _prescan(path))
    if key in _LOADED:
        return _LOADED[key]
    spec = _load_checked(name_or_path, path, dry_run)
    if len(_LOADED) >= _LOADED_MAX:
        del _LOADED[next(iter(_LOADED))]
    _LOADED[key] = spec
    return spec


#: Robots loaded by this process, by (name, path, dry_run, sha256 of every file read): a study
#: checks its robots once per cell and scenario, and each full load with its dry run takes
#: ~40 ms. RobotSpec is frozen, so one spec can be shared.
_LOADED: dict[tuple[str, str, bool, str], RobotSpec] = {}
_LOADED_MAX = 64


def _load_checked(name_or_path: str | Path, path: Path, dry_run: bool) -> RobotSpec:
    """:func:`load_robot` past its bounds check and cache."""
    try:
        root = drop_world_settings(mjcf.from_path(str(path)))
    except Exception as exc:  # lxml / mjcf schema errors of many types
        reason = str(exc) or type(exc).__name__
        unknown = re.search(r"error while parsing element <([^>]+)>: '([^']+)'", reason)
        if unknown and unknown.group(1) == unknown.group(2):  # a KeyError of dm_control's schema
            reason += (f" (dm_control.mjcf, which composes the world, does not know"
                       f" <{unknown.group(1)}>: write the file without it)")
        raise RobotContractError(f"robot file {path} is not valid MJCF: {reason}") from None
    where = f"robot file {path}"
    _check_numbers(root, where)
    bodies = root.worldbody.get_children("body")
    if len(bodies) != 1:
        raise RobotContractError(
            f"{where}: <worldbody> must hold exactly one top-level body (the base), found"
            f" {len(bodies)}"
        )
    base = bodies[0]
    if base.name is None:
        raise RobotContractError(f"{where}: the base body needs a name")
    if base.get_children("freejoint"):
        raise RobotContractError(f"{where}: the base must use planar joints, not a freejoint")
    loose = root.worldbody.get_children("geom")
    if loose:  # (attached once per agent, each copy a fixed obstacle nothing counts)
        names = ", ".join(repr(g.name) if g.name else "(unnamed)" for g in loose)
        raise RobotContractError(
            f"{where}: <worldbody> holds geom(s) {names} outside the base body; a robot's geoms"
            " belong in its base body (or bodies under it): in <worldbody> each copy would stay"
            " behind as a fixed obstacle in the arena")
    tags: dict[str, list[str]] = {}  # joint -> the kinds of the actuators on it, in order
    joint_names = [j.name for j in root.find_all("joint") if j.name]
    for act in root.actuator.all_children():
        if getattr(act, "jointinparent", None) is not None:  # (the controllers read joint=)
            raise RobotContractError(
                f"{where}: a <{act.tag}> actuator uses jointinparent=; write joint= instead"
                " (for slides and hinges the two are the same transmission)")
        joint = act.joint
        jname = joint.name if isinstance(joint, mjcf.Element) else joint
        if jname is not None and jname not in joint_names:
            raise RobotContractError(
                f"{where}: a <{act.tag}> actuator drives joint {jname!r}, which the model does"
                f" not have (its joints: {', '.join(joint_names)})")
        tags.setdefault(jname, []).append(act.tag)
    kinds = {jname: kinds_of[0] for jname, kinds_of in tags.items()}
    xml, assets = root.to_xml_string(), root.get_assets()
    try:
        model = mujoco.MjModel.from_xml_string(xml, assets)
    except Exception as exc:
        raise RobotContractError(f"{where}: does not compile: {exc}") from None
    body_id = model.body(base.name).id
    # The planar joints as MuJoCo compiled them: types and axes from <default> classes count.
    first = int(model.body_jntadr[body_id])
    base_joints = range(first, first + int(model.body_jntnum[body_id]))
    role_of = {j: _planar_role(int(model.jnt_type[j]), model.jnt_axis[j]) for j in base_joints}
    roles: dict[str, int] = {}
    others: list[int] = []
    for j, role in role_of.items():
        if role is None or role.startswith("-") or role in roles:
            others.append(j)
        else:
            roles[role] = j

    def described(j: int) -> str:
        axis = ", ".join(f"{a:.3g}" for a in model.jnt_axis[j] + 0.0)
        return (f"{model.joint(j).name or '(unnamed)'}: {_JOINT_TYPES[int(model.jnt_type[j])]}"
                f" along ({axis})")

    missing = [label for label, role in (("slide joint along x", "x"),
                                         ("slide joint along y", "y"),
                                         ("hinge joint about z", "z")) if role not in roles]
    if missing:
        found = ", ".join(described(j) for j in base_joints)
        reversed_ = [described(j) for j in others if (role_of[j] or "").startswith("-")]
        hint = (f"; reversed axes are not supported ({', '.join(reversed_)}): use axis=\"1 0 0\","
                " \"0 1 0\" and \"0 0 1\"" if reversed_ else "")
        tilted = [f"{model.joint(j).name or '(unnamed)'} is"
                  f" {np.degrees(np.arccos(min(1.0, abs(float(model.jnt_axis[j, k]))))):.2g}"
                  f" degrees off {'xyz'[k]}" for j in others for k in range(3)
                  if int(model.jnt_type[j]) == (_HINGE if k == 2 else _SLIDE)
                  and abs(float(model.jnt_axis[j, k])) > np.cos(np.radians(10.0))]
        hint += (f"; {', '.join(tilted)}: the contract's axes are exactly the world's x, y and z"
                 if tilted else "")
        raise RobotContractError(f"{where}: base body {base.name!r} has no {', no '.join(missing)}"
                                 f" (its joints: {found or 'none'}){hint}")
    if others:  # (a z slide let the robot fall through the floor; a ball joint tips it over)
        raise RobotContractError(
            f"{where}: base body {base.name!r} has joint(s) besides the planar three:"
            f" {', '.join(described(j) for j in others)}; the base moves only along x, y and"
            " about z (joints of bodies under the base are fine)")
    slide_x, slide_y, hinge = (model.joint(roles[r]).name for r in "xyz")
    if not (slide_x and slide_y and hinge):
        raise RobotContractError(f"{where}: planar joints need names")
    if roles["z"] < max(roles["x"], roles["y"]):
        # MuJoCo composes a body's joints in order: a slide after the hinge slides along the
        # turned heading, not along world x or y.
        raise RobotContractError(
            f"{where}: the hinge {hinge!r} must come after both slides in base body "
            f"{base.name!r} (a slide after the hinge moves along the robot's heading, not the "
            "world's x or y)")
    planar = (slide_x, slide_y, hinge)
    for jname in planar:
        on_it = tags.get(jname, [])
        if len(on_it) > 1:  # (the controllers would drive one and leave the other at ctrl 0)
            raise RobotContractError(
                f"{where}: joint {jname!r} is driven by {len(on_it)} actuators"
                f" ({' and '.join(f'<{t}>' for t in on_it)}); the contract needs exactly one on"
                " each planar joint")
    missing_act = [j for j in (slide_x, slide_y) if j not in kinds]
    if missing_act:
        raise RobotContractError(
            f"{where}: no <actuator> drives joint(s) {', '.join(missing_act)}; the contract needs"
            " actuators (motor, velocity or position) on both slides"
        )
    kind = kinds[slide_x]
    if kinds[slide_y] != kind or kind not in (
        ACTUATOR_MOTOR, ACTUATOR_VELOCITY, ACTUATOR_POSITION
    ):
        raise RobotContractError(
            f"{where}: slide actuators must both be motor, velocity or position, got"
            f" {kinds[slide_x]} and {kinds[slide_y]}"
        )
    if hinge in kinds and kinds[hinge] != kind:
        # (the controllers write one kind's commands: a motor's torque sent to a velocity
        # actuator on the hinge made the physics unstable within a second)
        raise RobotContractError(
            f"{where}: the hinge {hinge!r} is driven by a <{kinds[hinge]}> actuator and the slides"
            f" by <{kind}>; a hinge actuator must be of the slides' kind (or left out)")
    digest = hashlib.sha256(xml.encode())
    for name in sorted(assets):
        digest.update(name.encode() + b"\0" + assets[name])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if abs(abs(float(model.body_quat[body_id, 0])) - 1.0) > 1e-9:
        # its joint axes are in its own frame: a turned base slides off world x and y
        raise RobotContractError(
            f"{where}: base body {base.name!r} is rotated (quat "
            f"{np.round(model.body_quat[body_id], 4).tolist()}); its slide axes would point off "
            "the world's x and y: leave the base unrotated and rotate its geoms instead")
    limited = [j for j in planar if model.jnt_limited[model.joint(j).id]]
    if limited:  # (a slide range stops the robot short of its goal, and passes the dry run)
        raise RobotContractError(
            f"{where}: planar joint(s) {', '.join(map(repr, limited))} have a range (limited);"
            " the robot must move freely over the floor: remove range= or set limited=\"false\"")
    shifted = [j for j in planar if model.qpos0[model.jnt_qposadr[model.joint(j).id]] != 0.0]
    if shifted:  # (the robots are placed by their joints' positions from the base's own)
        raise RobotContractError(
            f"{where}: planar joint(s) {', '.join(map(repr, shifted))} have a non-zero ref; the"
            " base's pos is where the joints read 0 (agents are placed by it): remove ref=")
    sprung = [j for j in planar if model.jnt_stiffness[model.joint(j).id] != 0.0]
    if sprung:  # (a slide spring pulls every copy towards the world's origin)
        raise RobotContractError(
            f"{where}: planar joint(s) {', '.join(map(repr, sprung))} have a stiffness; a spring"
            " on the base pulls the robot towards the arena's centre: remove stiffness=")
    collide = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    geoms = np.flatnonzero(collide & (model.geom_bodyid != 0))
    if geoms.size == 0:
        raise RobotContractError(f"{where}: no collision geom (non-zero contype/conaffinity)")
    for g in geoms:  # (contype 1 / conaffinity 0 passed through other robots; 2 / 2 the walls)
        contype, conaffinity = int(model.geom_contype[g]), int(model.geom_conaffinity[g])
        if not contype & conaffinity & COLLISION_BIT:
            name = model.geom(int(g)).name
            raise RobotContractError(
                f"{where}: geom {name or f'#{int(g)}'} has contype {contype} and conaffinity"
                f" {conaffinity}; a collision geom must have bit {COLLISION_BIT} in both (the"
                " arena's walls and other robots collide on it) or contype=conaffinity=0 (drawn"
                " only), else robots pass through it or it through the walls")
    centre = data.xpos[body_id, :2]
    reach = [_planar_reach(model, data, int(g), centre) for g in geoms]
    spec = RobotSpec(
        name=str(name_or_path) if str(name_or_path) in ROBOTS else path.stem,
        path=path,
        base=base.name,
        joints=(slide_x, slide_y, hinge),
        actuator_kind=kind,
        mass=float(model.body_subtreemass[body_id]),
        footprint_radius=float(max(reach)),
        footprint_geoms=tuple(model.geom(int(g)).name for g in geoms),
        digest=digest.hexdigest(),
    )
    if dry_run:
        _dry_run(model, spec, where)
        top, swing = _top_speed(model, spec, where)
        spec = dataclasses.replace(spec, top_speed=top, speed_swing=swing)
    return spec


#: Length of each push of the dry run [s], its target speed [m/s] (driven as the controllers
#: drive the actuator kind, :func:`_push`) and the least travel accepted per push [m].
DRY_RUN_TIME = 1.0
DRY_RUN_SPEED = 1.0
DRY_RUN_MIN_TRAVEL = 0.1
#: Travel above which a push counts as unstable [m] (a 1 m/s push cannot honestly go this far).
DRY_RUN_MAX_TRAVEL = 50.0


#: Angles at which a cylinder's end circles are sampled by :func:`_planar_reach`; the result is
#: raised by the largest shortfall of that sampling, r (1 - cos(pi / n)), so it never falls short.
_CIRCLE_SAMPLES = 128


def _planar_reach(model: mujoco.MjModel, data: mujoco.MjData, g: int, centre: np.ndarray
                  ) -> float:
    """Largest horizontal distance from ``centre`` (the base origin, xy) of a point of geom
    ``g``, in the pose of ``data``: exact for spheres, capsules, boxes, upright cylinders and
    meshes (their vertices), at most 0.03 % of the radius above it for tilted cylinders, the
    bounding sphere for other shapes."""
    pos, rot = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
    size = model.geom_size[g]
    gtype = int(model.geom_type[g])

    def farthest(local: np.ndarray) -> float:  # points (k, 3) in the geom's frame
        world = pos + local @ rot.T
        return float(np.linalg.norm(world[:, :2] - centre, axis=1).max())

    if gtype == int(mujoco.mjtGeom.mjGEOM_SPHERE):
        return float(np.linalg.norm(pos[:2] - centre)) + float(size[0])
    if gtype == int(mujoco.mjtGeom.mjGEOM_CAPSULE):  # a segment swept by a sphere
        return farthest(np.array([[0.0, 0.0, size[1]], [0.0, 0.0, -size[1]]])) + float(size[0])
    if gtype == int(mujoco.mjtGeom.mjGEOM_BOX):
        corners = np.array(np.meshgrid(*([[-1.0, 1.0]] * 3), indexing="ij")).reshape(3, -1).T
        return farthest(corners * size)
    if gtype == int(mujoco.mjtGeom.mjGEOM_CYLINDER) and abs(rot[2, 2]) > 1.0 - 1e-12:
        return float(np.linalg.norm(pos[:2] - centre)) + float(size[0])  # upright: a disc
    if gtype == int(mujoco.mjtGeom.mjGEOM_CYLINDER):  # tilted: its two end circles
        a = np.linspace(0.0, 2.0 * np.pi, _CIRCLE_SAMPLES, endpoint=False)
        ring = np.stack([size[0] * np.cos(a), size[0] * np.sin(a), np.zeros_like(a)], axis=1)
        ends = np.concatenate([ring + [0.0, 0.0, size[1]], ring - [0.0, 0.0, size[1]]])
        return farthest(ends) + float(size[0]) * (1.0 - np.cos(np.pi / _CIRCLE_SAMPLES))
    if gtype == int(mujoco.mjtGeom.mjGEOM_MESH) and model.geom_dataid[g] >= 0:
        mesh = int(model.geom_dataid[g])
        start, count = int(model.mesh_vertadr[mesh]), int(model.mesh_vertnum[mesh])
        return farthest(np.asarray(model.mesh_vert[start:start + count], dtype=float))
    return float(np.linalg.norm(pos[:2] - centre)) + float(model.geom_rbound[g])


#: Physics steps between the dry run's checks for warnings and non-finite states.
_CHECK_EVERY = 10
#: The controllers' tracking period for motors and position actuators [s]
#: (:class:`controllers.actuation.ActuatorDriver`).
TRACKING_PERIOD = 0.02


def _push(model: mujoco.MjModel, spec: RobotSpec, jname: str, target: float, seconds: float,
          where: str, what: str) -> tuple[float, np.ndarray]:
    """Drive one copy alone along slide ``jname`` towards ``target`` [m/s] for ``seconds``, the
    way the controllers drive its actuator kind; return its travel [m] and its speed [m/s]
    after every physics step.

    Velocity actuators get the target (times the gear: they act on the actuator's length,
    gear x the joint's coordinate), position actuators a reference advancing at it (offset by
    kv / kp times it, so their damping pulls towards it), motors the deadbeat force
    M (v* - v) / h plus the joint's damping times v*, every h = ``TRACKING_PERIOD`` (over the
    gear). Control and force ranges apply as in every episode.

    Raises:
        RobotContractError: the physics warned or diverged (``what`` names the push).
    """
    jid = model.joint(jname).id
    qadr, vadr = int(model.jnt_qposadr[jid]), int(model.jnt_dofadr[jid])
    act = int(np.flatnonzero((model.actuator_trnid[:, 0] == jid)
                             & (model.actuator_trntype == int(mujoco.mjtTrn.mjTRN_JOINT)))[0])
    gear = float(model.actuator_gear[act, 0])
    gear = gear if abs(gear) > 1e-12 else 1.0  # as the controllers do: gear 0 stays 0
    kp = float(model.actuator_gainprm[act, 0])
    kv = -float(model.actuator_biasprm[act, 2])
    period = max(1, round(TRACKING_PERIOD / PHYSICS_TIMESTEP))
    h = period * PHYSICS_TIMESTEP
    inertia = spec.mass + float(model.dof_armature[vadr])
    damping = float(model.dof_damping[vadr])
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    q0 = float(data.qpos[qadr])
    ref = q0 + (kv / kp * target if abs(kp) > 1e-12 else 0.0)
    speeds = np.empty(max(1, round(seconds / PHYSICS_TIMESTEP)))
    ctrl, qpos, qvel = data.ctrl, data.qpos, data.qvel  # (views: each access builds a new one)
    kind = spec.actuator_kind
    for k in range(len(speeds)):
        if kind == ACTUATOR_VELOCITY:
            ctrl[act] = target * gear
        elif kind == ACTUATOR_POSITION:
            ref += target * PHYSICS_TIMESTEP
            ctrl[act] = ref * gear
        elif k % period == 0:
            ctrl[act] = (inertia * (target - qvel[vadr]) / h + damping * target) / gear
        mujoco.mj_step(model, data)
        speeds[k] = qvel[vadr]
        if k % _CHECK_EVERY == _CHECK_EVERY - 1 or k == len(speeds) - 1:
            # (a bad state makes MuJoCo reset the data and count a warning, which stays until
            # the next reset: checking every few steps finds it, though the name and time
            # shown may be a later warning's within those steps)
            warned = warning_names(data)
            if warned or not (np.isfinite(qpos).all() and np.isfinite(qvel).all()):
                shown = ", ".join(warned) if warned else "a non-finite state"
                message = last_warning_message()
                shown += f" ({name_dofs(data, message)})" if message else ""
                raise RobotContractError(
                    f"{where}: fails the dry run: {what} gave {shown} within"
                    f" {(k + 1) * PHYSICS_TIMESTEP:.2f} s (unstable physics: check gear,"
                    " kv/kp, damping, masses)")
    return float(data.qpos[qadr] - q0), speeds


def _dry_run(model: mujoco.MjModel, spec: RobotSpec, where: str) -> None:
    """Push the robot compiled alone along +x, -x, +y and -y; raise RobotContractError if it
    is unstable or cannot move that way.

    Args:
        model: the robot compiled alone (its timestep is set to the project's physics timestep).
        spec: what :func:`load_robot` found (joints, actuator kind, mass).
        where: "robot file PATH", the start of every message.
    """
    for dof in np.flatnonzero(model.dof_damping < 0):  # energy fed in, whatever the size
        jname = model.joint(int(model.dof_jntid[dof])).name or f"#{int(model.dof_jntid[dof])}"
        raise RobotContractError(f"{where}: joint {jname} has negative damping "
                                 f"{float(model.dof_damping[dof]):g} (it feeds energy into the "
                                 "motion)")
    model.opt.timestep = PHYSICS_TIMESTEP
    for axis, jname in zip("xy", spec.joints[:2], strict=True):
        for sign in (1.0, -1.0):
            way = f"{'+' if sign > 0 else '-'}{axis}"
            what = f"pushing it along {way}"
            travel, speeds = _push(model, spec, jname, sign * DRY_RUN_SPEED, DRY_RUN_TIME,
                                   where, what)
            speed = float(speeds[-1])
            if abs(travel) > DRY_RUN_MAX_TRAVEL or abs(speed) > DRY_RUN_MAX_TRAVEL:
                raise RobotContractError(
                    f"{where}: fails the dry run: a {DRY_RUN_SPEED:g} m/s push along {way} sent"
                    f" it {travel:.3g} m at {speed:.3g} m/s in {DRY_RUN_TIME:g} s (unstable"
                    " actuation: check gear, kv/kp, damping, masses)")
            if sign * travel < DRY_RUN_MIN_TRAVEL:
                raise RobotContractError(
                    f"{where}: fails the dry run: it cannot move: a {DRY_RUN_TIME:g} s push"
                    f" along {way} ({spec.actuator_kind} actuator, target {DRY_RUN_SPEED:g} m/s)"
                    f" moved it {travel:.3g} m (at least {DRY_RUN_MIN_TRAVEL:g} m that way"
                    " needed); check the actuator's gear and its force/ctrl range (both signs)"
                    f" against the mass {spec.mass:.4g} kg and the joint's damping and"
                    " frictionloss")


#: The speed check: how long a copy is driven [s] and at what target [m/s] (the social-force
#: crowd's cap, above its desired speed of 1.6 and the planners' 1.2).
SPEED_CHECK_TIME = 2.0
SPEED_CHECK_TARGET = 1.7
#: The end of each speed check over which the speed is averaged and its swing measured [s].
SPEED_SETTLE_TIME = 0.5
#: Scenarios (the first ones) whose desired speeds a study's or a generation's speed note reads.
SPEED_NOTE_SCENARIOS = 50
#: A swing above this share of the target speed gets a note (an undamped servo, say).
SPEED_SWING_NOTE = 0.25


def _top_speed(model: mujoco.MjModel, spec: RobotSpec, where: str) -> tuple[float, float]:
    """How fast and how steadily one copy alone moves under a ``SPEED_CHECK_TARGET`` command
    along +x, -x, +y and -y (:func:`_push`, ``SPEED_CHECK_TIME`` each): the least of the four
    mean speeds over the last ``SPEED_SETTLE_TIME`` (at most the target), and the largest
    peak-to-peak swing of the speed there [m/s]. Control and force ranges apply as in every
    episode, so a robot whose ranges cap it shows it here.

    Args:
        model: the robot compiled alone, after :func:`_dry_run` (timestep set).
        spec: what :func:`load_robot` found.
        where: "robot file PATH", the start of every message.
    """
    reached, swing = [], 0.0
    tail = max(1, round(SPEED_SETTLE_TIME / PHYSICS_TIMESTEP))
    for axis, jname in zip("xy", spec.joints[:2], strict=True):
        for sign in (1.0, -1.0):
            what = f"the speed check along {'+' if sign > 0 else '-'}{axis}"
            _, speeds = _push(model, spec, jname, sign * SPEED_CHECK_TARGET, SPEED_CHECK_TIME,
                              where, what)
            settled = sign * speeds[-tail:]
            reached.append(float(settled.mean()))
            swing = max(swing, float(settled.max() - settled.min()))
    top = min(max(min(reached), 0.0), SPEED_CHECK_TARGET)
    return float(top), swing


def speed_note(robots, wanted) -> str | None:
    """A one-line note when a robot's actuators cap it below the speed the run asks of it, or
    it does not hold a steady speed, else None; robots loaded without the dry run are not
    judged.

    Args:
        robots: RobotSpecs, one per agent (repeats allowed).
        wanted: the speed [m/s] each agent's policy asks for, parallel to ``robots``.
    """
    asked: dict[str, float] = {}
    named: dict[str, RobotSpec] = {}
    for robot, speed in zip(robots, wanted, strict=True):
        if robot.top_speed is not None:
            asked[robot.digest] = max(asked.get(robot.digest, 0.0), float(speed))
            named[robot.digest] = robot
    parts = []
    for digest, v in asked.items():
        r = named[digest]
        if r.top_speed < 0.95 * min(v, SPEED_CHECK_TARGET):  # (measured up to the target)
            parts.append(f"robot {r.name!r} reaches only {r.top_speed:.2f} m/s (its actuators'"
                         f" ranges or gains), and its agents are asked for up to {v:.2f} m/s")
        if r.speed_swing is not None and r.speed_swing > SPEED_SWING_NOTE * SPEED_CHECK_TARGET:
            parts.append(f"robot {r.name!r} does not hold a steady speed: it swings by"
                         f" {r.speed_swing:.2f} m/s (an undamped or unstable servo: a position"
                         " actuator needs kv; a velocity actuator's gain on the joint is kv x"
                         " gear^2, which the 0.01 s physics step may not hold)")
    if not parts:
        return None
    return (f"scn-mujoco: note: {'; '.join(parts)} ({SPEED_CHECK_TIME:g} s of a"
            f" {SPEED_CHECK_TARGET:g} m/s command, alone): its agents will not move as their"
            " policies ask (check the actuators' ctrlrange, forcerange, gains and damping)")


def check_fits(robot: RobotSpec, arena, min_separation: float) -> None:
    """Raise RobotContractError if copies of ``robot`` cannot work in ``arena``.

    Three conditions, each naming itself when broken: the footprint radius is below the
    clearance between the start curve and the walls (else copies start inside a wall), below
    half the start spacing ``min_separation`` [m] (else copies start overlapping), and below a
    quarter of the workspace's narrowest width (else two copies cannot pass each other).

    Args:
        robot: a loaded robot.
        arena: a :class:`scn_mujoco.arenas.Arena`.
        min_separation: the least distance between two starts [m].
    """
    r = robot.footprint_radius
    u = np.linspace(0.0, 1.0, 256, endpoint=False)
    starts = arena.start_perimeter(u)
    clearance = float(arena.wall_distance(starts)[0].min())
    width = 2.0 * float(arena.wall_distance(np.zeros((1, 2)))[0].min())
    head = f"robot {robot.name} ({robot.path}) does not fit the {arena.name}: footprint radius" \
           f" {r:.3g} m"
    if r >= clearance:
        raise RobotContractError(f"{head}, but the starts lie {clearance:.3g} m from the walls")
    if 2.0 * r >= min_separation:
        raise RobotContractError(f"{head}, but the starts are {min_separation:.3g} m apart")
    if 4.0 * r >= width:
        raise RobotContractError(f"{head}, but the {arena.name} is {width:.3g} m wide: two robots"
                                 " cannot pass each other")
