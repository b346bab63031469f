"""Trajectory: what one episode recorded, and its (atomic) npz storage."""

from __future__ import annotations

import dataclasses
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from scn_mujoco.errors import ScnError
from scn_mujoco.io import save_npz_atomic

__all__ = ["ARRIVAL_RULES", "Trajectory", "save_npz_atomic"]

#: What arrived agents do: ``leave`` the scene (stop colliding, nobody reacts to them) or
#: ``stay`` as parked obstacles (they brake to rest, keep colliding and repelling).
ARRIVAL_RULES = ("leave", "stay")


@dataclasses.dataclass
class Trajectory:
    """One episode.

    Attributes:
        positions: base positions, shape (T + 1, n, 2) [m], world frame; ``positions[k]`` is
            the state after k control steps.
        velocities: planar velocities, shape (T + 1, n, 2) [m/s].
        starts, goals: shape (n, 2) [m].
        dt: control step [s].
        arrival_steps: first step at which each agent was inside its goal region, (n,), -1 never.
        policies: policy name per agent.
        contacts: contact events, shape (C, 4): (step, agent a, agent b or -1 for a wall,
            deepest penetration [m]) for every control step k (1-based: during step k-1 -> k) in
            which the pair touched. One row per pair and step.
        arena: arena name.
        goal_radius: arrival radius [m].
        radii: footprint radius per agent, shape (n,) [m] (NaN for files written before
            trajectories stored them).
        outline: the arena's inner wall outline as a closed polyline, shape (k, 2) [m]
            (empty for older files).
        seed: scenario seed (None: not from a seed).
        robots: robot name per agent.
        arrival_rule: what arrived agents did (:data:`ARRIVAL_RULES`).
        extras: per-step diagnostics of policies (e.g. the SCN agent's chosen action, cost terms
            and entropy), arrays keyed by name.
    """

    positions: np.ndarray
    velocities: np.ndarray
    starts: np.ndarray
    goals: np.ndarray
    dt: float
    arrival_steps: np.ndarray
    policies: list[str]
    contacts: np.ndarray
    arena: str
    goal_radius: float
    radii: np.ndarray
    outline: np.ndarray
    seed: int | None = None
    robots: list[str] = dataclasses.field(default_factory=list)
    arrival_rule: str = "leave"
    extras: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)

    @property
    def n_agents(self) -> int:
        return int(self.positions.shape[1])

    @property
    def n_steps(self) -> int:
        return int(self.positions.shape[0] - 1)

    def robot_robot_contacts(self) -> np.ndarray:
        return self.contacts[self.contacts[:, 2] >= 0]

    def robot_wall_contacts(self) -> np.ndarray:
        return self.contacts[self.contacts[:, 2] < 0]

    def without(self, agent: int) -> Trajectory:
        """The trajectory with one agent's data removed (playback experiments)."""
        keep = [i for i in range(self.n_agents) if i != agent]
        remap = np.full(self.n_agents, -2, dtype=np.int64)
        remap[keep] = np.arange(len(keep))
        c = self.contacts
        mask = (c[:, 1] != agent) & (c[:, 2] != agent)
        c = c[mask].copy()
        if len(c):
            c[:, 1] = remap[c[:, 1].astype(int)]
            c[:, 2] = np.where(c[:, 2] >= 0, remap[np.maximum(c[:, 2], 0).astype(int)], -1)
        return dataclasses.replace(
            self,
            positions=self.positions[:, keep],
            velocities=self.velocities[:, keep],
            starts=self.starts[keep],
            goals=self.goals[keep],
            arrival_steps=self.arrival_steps[keep],
            radii=self.radii[keep],
            policies=[self.policies[i] for i in keep],
            robots=[self.robots[i] for i in keep] if self.robots else [],
            contacts=c,
            extras={},
        )

    def to_arrays(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "positions": self.positions,
            "velocities": self.velocities,
            "starts": self.starts,
            "goals": self.goals,
            "dt": np.float64(self.dt),
            "arrival_steps": self.arrival_steps,
            "policies": np.array(self.policies),
            "robots": np.array(self.robots),
            "contacts": self.contacts,
            "arena": np.array(self.arena),
            "goal_radius": np.float64(self.goal_radius),
            "radii": np.asarray(self.radii, dtype=np.float64),
            "outline": np.asarray(self.outline, dtype=np.float64).reshape(-1, 2),
            "arrival_rule": np.array(self.arrival_rule),
            "seed": np.int64(-1 if self.seed is None else self.seed),
        }
        for key, value in self.extras.items():
            out[f"extra_{key}"] = value
        return out

    def save(self, path: str | Path) -> None:
        """Write an .npz atomically (a temporary file renamed into place)."""
        save_npz_atomic(path, self.to_arrays(), what="trajectory")

    @staticmethod
    def from_arrays(arrays: Mapping[str, np.ndarray], prefix: str = "") -> Trajectory:
        """Inverse of :meth:`to_arrays` for the keys starting with ``prefix``.

        Raises:
            KeyError: a key is missing. ValueError: arrays of the wrong shape, type or range
                (a file this class did not write, or one damaged since).
        """
        z = {k[len(prefix):]: v for k, v in arrays.items() if k.startswith(prefix)}
        try:
            t = Trajectory._from(z)
        except (TypeError, IndexError) as exc:  # 0-d where an array belongs, and the like
            raise ValueError(f"malformed trajectory arrays ({exc})") from None
        t.check()
        return t

    def check(self) -> None:
        """Raise ValueError unless the arrays are of one consistent episode: shapes agree with
        (T + 1, n), positions, velocities and scalars are finite, indices are in range."""
        p = self.positions
        if p.ndim != 3 or p.shape[0] < 1 or p.shape[1] < 1 or p.shape[2] != 2:
            raise ValueError(f"positions have shape {p.shape}, expected (T + 1, n, 2)")
        n, last = p.shape[1], p.shape[0] - 1
        shapes = {"velocities": (self.velocities, p.shape), "starts": (self.starts, (n, 2)),
                  "goals": (self.goals, (n, 2)), "arrival_steps": (self.arrival_steps, (n,)),
                  "radii": (self.radii, (n,))}
        for name, (a, want) in shapes.items():
            if a.shape != want:
                raise ValueError(f"{name} have shape {a.shape}, expected {want}")
        for name in ("positions", "velocities", "starts", "goals"):
            a = getattr(self, name)
            if a.dtype.kind not in "fiu" or not np.isfinite(a).all():
                raise ValueError(f"{name} hold non-finite or non-numeric values")
        if self.arrival_steps.dtype.kind not in "iu" or (
                n and (self.arrival_steps.min() < -1 or self.arrival_steps.max() > last)):
            raise ValueError(f"arrival_steps should be integers in [-1, {last}]")
        if len(self.policies) != n or (self.robots and len(self.robots) != n):
            raise ValueError(f"{len(self.policies)} policies and {len(self.robots)} robots for"
                             f" {n} agents")
        c = self.contacts
        if c.dtype.kind not in "fiu" or not np.isfinite(c).all() or (len(c) and (
                c[:, 0].min() < 0 or c[:, 0].max() > last or c[:, 1].min() < 0
                or c[:, 1].max() >= n or c[:, 2].min() < -1 or c[:, 2].max() >= n)):
            raise ValueError("contacts hold steps or agents out of range")
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt is {self.dt}, expected a positive number of seconds")
        if not (np.isfinite(self.goal_radius) and self.goal_radius >= 0):
            raise ValueError(f"goal_radius is {self.goal_radius}")

    @staticmethod
    def _from(z: Mapping[str, np.ndarray]) -> Trajectory:
        seed = int(z["seed"])
        shape = np.shape(z["positions"])
        n = shape[1] if len(shape) > 1 else 0  # (a bad shape is named by check())
        return Trajectory(
            positions=np.asarray(z["positions"]),
            velocities=np.asarray(z["velocities"]),
            starts=np.asarray(z["starts"]),
            goals=np.asarray(z["goals"]),
            dt=float(z["dt"]),
            arrival_steps=np.asarray(z["arrival_steps"]),
            policies=[str(p) for p in np.atleast_1d(z["policies"])],
            contacts=np.asarray(z["contacts"]).reshape(-1, 4),
            arena=str(z["arena"]),
            goal_radius=float(z["goal_radius"]),
            radii=np.asarray(z["radii"]) if "radii" in z else np.full(n, np.nan),
            outline=np.asarray(z["outline"]).reshape(-1, 2) if "outline" in z
            else np.empty((0, 2)),
            seed=None if seed < 0 else seed,
            robots=[str(r) for r in np.atleast_1d(z["robots"])],
            arrival_rule=str(z["arrival_rule"]) if "arrival_rule" in z else "leave",
            extras={k[6:]: np.asarray(v) for k, v in z.items() if k.startswith("extra_")},
        )

    @staticmethod
    def load(path: str | Path) -> Trajectory:
        try:
            with np.load(path, allow_pickle=False) as z:
                return Trajectory.from_arrays({k: z[k] for k in z.files})
        except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            raise ScnError(f"cannot read trajectory {path}: {exc}") from None
