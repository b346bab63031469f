"""Arenas: the atrium (circular workspace) and the hallway (walled rectangle).

An arena owns its wall geometry. The same numbers build the MJCF wall geoms (collision geoms in
MuJoCo) and answer the social-force model's wall queries (distance and outward normal from the
nearest wall point), so the force field and the physics see the same walls.
"""

from __future__ import annotations

import abc
import dataclasses
from importlib import resources

import numpy as np
from dm_control import mjcf

from scn_mujoco.errors import ConfigError

WALL_THICKNESS = 0.1  # [m]
WALL_HEIGHT = 0.5  # [m]
ATRIUM_SEGMENTS = 64  # box segments approximating the circular wall


def _arena_xml(name: str) -> str:
    return str(resources.files("scn_mujoco.assets") / "arenas" / f"{name}.xml")


class Arena(abc.ABC):
    """A workspace with walls. Subclasses are frozen dataclasses of their sizes [m]."""

    name: str

    @abc.abstractmethod
    def wall_distance(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Distance to each wall and the unit normal pointing from the wall into the arena.

        Args:
            xy: points of shape (n, 2) [m].

        Returns:
            ``d`` of shape (n, W) [m] (distance from the point to wall w's inner surface) and
            ``normal`` of shape (n, W, 2) (unit vectors from the nearest wall point to the point).
        """

    def wall_distance_complex(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`wall_distance` for points given as complex numbers x + iy, shape (n,).

        Accepts any leading shape: z (..., n) gives ``d`` (..., n, W) and the normals as
        complex numbers (..., n, W).
        """
        flat = z.reshape(-1)
        d, normal = self.wall_distance(np.stack([flat.real, flat.imag], axis=1))
        W = d.shape[1]
        return d.reshape(*z.shape, W), (normal[..., 0] + 1j * normal[..., 1]).reshape(*z.shape, W)

    @abc.abstractmethod
    def start_perimeter(self, u: np.ndarray) -> np.ndarray:
        """Map u in [0, 1) to points on the start curve, shape (..., 2) [m]."""

    @property
    @abc.abstractmethod
    def start_perimeter_length(self) -> float:
        """Length of the start curve [m]."""

    @abc.abstractmethod
    def inside(self, xy: np.ndarray, clearance: float) -> np.ndarray:
        """Whether points (n, 2) lie inside the walls with at least ``clearance`` [m] to spare."""

    @abc.abstractmethod
    def _add_walls(self, root: mjcf.RootElement) -> None: ...

    @property
    @abc.abstractmethod
    def wall_names(self) -> tuple[str, ...]:
        """Names of the wall geoms :meth:`build_mjcf` adds to the worldbody (the one place
        walls are identified: the world's contact scan and the planner's collision probe)."""

    @abc.abstractmethod
    def outline(self, offset: float = 0.0) -> np.ndarray:
        """The walls' inner surface as a closed polyline, shape (k, 2) [m] (first point
        repeated last), pushed ``offset`` [m] outwards (``WALL_THICKNESS``: the outer edge)."""

    @property
    @abc.abstractmethod
    def extent(self) -> tuple[float, float]:
        """Half sizes (x, y) of the walled region's bounding box [m] (for cameras and plots)."""

    def build_mjcf(self) -> mjcf.RootElement:
        """The arena as an MJCF model: floor, light, cameras and collision walls."""
        root = mjcf.from_path(_arena_xml(self.name))
        self._add_walls(root)
        return root

    def opposite(self, xy: np.ndarray) -> np.ndarray:
        """The point diametrically opposite through the arena centre (the paper's destinations)."""
        return -np.asarray(xy, dtype=float)


#: The largest arena size accepted [m] (a kilometre: far past any crowd the project runs).
MAX_ARENA_SIZE = 1000.0


def _check_sizes(arena: Arena) -> None:
    """ConfigError unless every size field of ``arena`` is a finite number of at most
    :data:`MAX_ARENA_SIZE` metres (NaN and infinity slip through the order checks below)."""
    for f in dataclasses.fields(arena):  # type: ignore[arg-type]
        if f.name == "name":
            continue
        v = getattr(arena, f.name)
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or not np.isfinite(v) or abs(v) > MAX_ARENA_SIZE:
            raise ConfigError(f"{arena.name} {f.name} must be a finite size of at most"
                              f" {MAX_ARENA_SIZE:.0f} m, got {v!r}")


@dataclasses.dataclass(frozen=True)
class Atrium(Arena):
    """Circular workspace: a wall ring of inner ``radius``; agents start on ``start_radius``."""

    radius: float = 4.0
    start_radius: float = 3.5
    name: str = dataclasses.field(default="atrium", init=False)

    def __post_init__(self) -> None:
        _check_sizes(self)
        if not 0 < self.start_radius < self.radius:
            raise ConfigError(
                f"atrium needs 0 < start_radius < radius, got {self.start_radius} and {self.radius}"
            )

    @property
    def extent(self) -> tuple[float, float]:
        return (self.radius + WALL_THICKNESS, self.radius + WALL_THICKNESS)

    def wall_distance(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=float)
        r = np.linalg.norm(xy, axis=-1)
        safe = np.where(r > 1e-12, r, 1.0)[:, None]
        normal = np.where(r[:, None] > 1e-12, -xy / safe, 0.0)
        return (self.radius - r)[:, None], normal[:, None, :]

    def wall_distance_complex(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = np.abs(z) + 1e-12
        return (self.radius - r)[..., None], (-z / r)[..., None]

    def start_perimeter(self, u: np.ndarray) -> np.ndarray:
        a = 2.0 * np.pi * np.asarray(u, dtype=float)
        return self.start_radius * np.stack([np.cos(a), np.sin(a)], axis=-1)

    @property
    def start_perimeter_length(self) -> float:
        return 2.0 * np.pi * self.start_radius

    def inside(self, xy: np.ndarray, clearance: float) -> np.ndarray:
        return np.linalg.norm(np.asarray(xy, dtype=float), axis=-1) <= self.radius - clearance

    @property
    def wall_names(self) -> tuple[str, ...]:
        return tuple(f"wall{k}" for k in range(ATRIUM_SEGMENTS))

    def outline(self, offset: float = 0.0) -> np.ndarray:
        a = np.linspace(0.0, 2.0 * np.pi, 2 * ATRIUM_SEGMENTS + 1)
        return (self.radius + offset) * np.stack([np.cos(a), np.sin(a)], axis=1)

    def _add_walls(self, root: mjcf.RootElement) -> None:
        rc = self.radius + WALL_THICKNESS / 2
        # Segments slightly longer than the chord so that neighbours overlap (no gaps).
        half_len = rc * np.tan(np.pi / ATRIUM_SEGMENTS) * 1.05
        for k, name in enumerate(self.wall_names):
            a = 2 * np.pi * k / ATRIUM_SEGMENTS
            root.worldbody.add(
                "geom",
                name=name,
                type="box",
                size=[WALL_THICKNESS / 2, half_len, WALL_HEIGHT / 2],
                pos=[rc * np.cos(a), rc * np.sin(a), WALL_HEIGHT / 2],
                euler=[0, 0, np.degrees(a)],  # MJCF angles are in degrees
                material="wall",
            )


@dataclasses.dataclass(frozen=True)
class Hallway(Arena):
    """Walled rectangle ``length`` (x) by ``width`` (y); starts lie ``margin`` inside the walls."""

    length: float = 12.0
    width: float = 4.0
    margin: float = 0.5
    name: str = dataclasses.field(default="hallway", init=False)

    def __post_init__(self) -> None:
        _check_sizes(self)
        if self.length <= 2 * self.margin or self.width <= 2 * self.margin or self.margin <= 0:
            raise ConfigError(
                f"hallway needs length, width > 2 * margin > 0, got {self.length} x {self.width}"
                f" with margin {self.margin}"
            )

    @property
    def extent(self) -> tuple[float, float]:
        return (self.length / 2 + WALL_THICKNESS, self.width / 2 + WALL_THICKNESS)

    def _walls(self) -> tuple[np.ndarray, np.ndarray]:
        """Inner-surface offsets c (W,) and inward normals n (W, 2): wall w is {p : n.p = -c}."""
        hx, hy = self.length / 2, self.width / 2
        normals = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        offsets = np.array([hx, hx, hy, hy])
        return offsets, normals

    def wall_distance(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.asarray(xy, dtype=float)
        offsets, normals = self._walls()
        d = xy @ normals.T + offsets[None, :]
        return d, np.broadcast_to(normals, (xy.shape[0], 4, 2)).copy()

    def wall_distance_complex(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        hx, hy = self.length / 2, self.width / 2
        d = np.stack([z.real + hx, hx - z.real, z.imag + hy, hy - z.imag], axis=-1)
        return d, HALLWAY_NORMALS

    def _inner(self) -> tuple[float, float]:
        return self.length / 2 - self.margin, self.width / 2 - self.margin

    @property
    def start_perimeter_length(self) -> float:
        ax, ay = self._inner()
        return 4 * (ax + ay)

    def start_perimeter(self, u: np.ndarray) -> np.ndarray:
        ax, ay = self._inner()
        s = np.mod(np.asarray(u, dtype=float), 1.0) * self.start_perimeter_length
        # Walk the inset rectangle counter-clockwise from (ax, -ay).
        edges = np.array([2 * ay, 2 * ax, 2 * ay, 2 * ax])
        bounds = np.concatenate([[0.0], np.cumsum(edges)])
        corners = np.array([[ax, -ay], [ax, ay], [-ax, ay], [-ax, -ay], [ax, -ay]])
        k = np.clip(np.searchsorted(bounds, s, side="right") - 1, 0, 3)
        t = (s - bounds[k]) / edges[k]
        return corners[k] + t[..., None] * (corners[k + 1] - corners[k])

    def inside(self, xy: np.ndarray, clearance: float) -> np.ndarray:
        xy = np.asarray(xy, dtype=float)
        return (np.abs(xy[..., 0]) <= self.length / 2 - clearance) & (
            np.abs(xy[..., 1]) <= self.width / 2 - clearance
        )

    @property
    def wall_names(self) -> tuple[str, ...]:
        return ("wall_east", "wall_west", "wall_south", "wall_north")

    def outline(self, offset: float = 0.0) -> np.ndarray:
        hx, hy = self.length / 2 + offset, self.width / 2 + offset
        return np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy], [-hx, -hy]])

    def _add_walls(self, root: mjcf.RootElement) -> None:
        hx, hy, t = self.length / 2, self.width / 2, WALL_THICKNESS
        boxes = (
            ([hx + t / 2, 0], [t / 2, hy + t]),
            ([-hx - t / 2, 0], [t / 2, hy + t]),
            ([0, -hy - t / 2], [hx + t, t / 2]),
            ([0, hy + t / 2], [hx + t, t / 2]),
        )
        for name, (pos, size) in zip(self.wall_names, boxes, strict=True):
            root.worldbody.add(
                "geom",
                name=name,
                type="box",
                size=[size[0], size[1], WALL_HEIGHT / 2],
                pos=[pos[0], pos[1], WALL_HEIGHT / 2],
                material="wall",
            )


#: Unit normals of the hallway's walls into the arena (east, west, south, north), complex x + iy.
HALLWAY_NORMALS = np.array([1.0, -1.0, 1j, -1j])

ARENAS: dict[str, type[Arena]] = {"atrium": Atrium, "hallway": Hallway}


def make_arena(name: str, **sizes: float) -> Arena:
    """An arena by name with optional sizes; raises ConfigError listing the known names."""
    try:
        cls = ARENAS[name]
    except KeyError:
        raise ConfigError(f"unknown arena {name!r}; choose one of: {', '.join(ARENAS)}") from None
    try:
        return cls(**sizes)
    except TypeError as exc:
        raise ConfigError(f"bad size for arena {name!r}: {exc}") from None
