"""What the episode and batch loops record and check, in one place (both loops use it).

* :func:`arrived_within`: the arrival rule's geometry (inside the goal disc, boundary included);
* :func:`scan_contacts` / :func:`has_robot_contact`: robot-robot and robot-wall pairs in
  MuJoCo's contact list;
* :class:`PhysicsMonitor`: NaN states and MuJoCo warnings, raised as one-line
  :class:`~scn_mujoco.errors.SimulationError`;
* :class:`Recorder`: one episode's positions, velocities, arrivals, contacts and policy
  diagnostics, turned into a :class:`~scn_mujoco.trajectory.Trajectory`.

MuJoCo reports numerical trouble twice: as counters in ``data.warning`` (read here by index; the
``mujoco.mjtWarning`` enum type is not iterable on MuJoCo 4.0.1) and as a message through the
``mju_user_warning`` callback, which dm_control points at ``absl.logging`` (a stray
``WARNING:absl:...`` line on stderr). :func:`install_warning_handler` replaces that callback by
one that keeps the last message, so a failed run reports it in its one error line instead.
"""

from __future__ import annotations

import collections
import re
from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from scn_mujoco.errors import SimulationError
from scn_mujoco.trajectory import Trajectory

_LAST_MESSAGE: collections.deque[str] = collections.deque(maxlen=1)


def _keep_message(message: str | bytes) -> None:
    if isinstance(message, bytes):
        message = message.decode("utf-8", "replace")
    _LAST_MESSAGE.append(str(message).strip())


def install_warning_handler() -> None:
    """Route MuJoCo's warning messages to :func:`last_warning_message` (idempotent).

    Call after dm_control is imported (it installs its own callback at import).
    """
    import dm_control.mujoco.wrapper.core  # noqa: F401  (its callback first, then ours)

    mujoco.set_mju_user_warning(_keep_message)


def last_warning_message(clear: bool = True) -> str | None:
    """The last MuJoCo warning message since the previous call (``None`` when none)."""
    msg = _LAST_MESSAGE[-1] if _LAST_MESSAGE else None
    if clear:
        _LAST_MESSAGE.clear()
    return msg


def warning_names(d: mujoco.MjData) -> list[str]:
    """Names of the MuJoCo warnings raised so far in ``d`` (e.g. ``mjWARN_BADQACC``).

    ``data.warning`` is read by index and each index named with ``mujoco.mjtWarning(i)``.
    """
    hits = []
    for i in range(len(d.warning)):
        if d.warning[i].number:
            try:
                hits.append(mujoco.mjtWarning(i).name)
            except ValueError:  # an index this binding does not name
                hits.append(f"warning {i}")
    return hits


def warning_text(d: mujoco.MjData) -> str:
    """The warnings of ``d`` and MuJoCo's last message, for one error line."""
    names = ", ".join(warning_names(d)) or "non-finite state"
    msg = last_warning_message()
    return f"{names} ({name_dofs(d, msg)})" if msg else names


def name_dofs(d: mujoco.MjData, msg: str) -> str:
    """MuJoCo's message with the joint of the DOF it names (``DOF 2`` -> ``DOF 2 (joint
    agent0/yaw)``): a user reads joint names, not indices."""
    def named(match: re.Match) -> str:
        dof = int(match.group(1))
        model = d.model
        if not 0 <= dof < model.nv:
            return match.group(0)
        name = model.joint(int(model.dof_jntid[dof])).name
        return f"{match.group(0)} (joint {name})" if name else match.group(0)

    return re.sub(r"\bDOF (\d+)", named, msg)


def arrived_within(positions: np.ndarray, goals: np.ndarray, radius: float | np.ndarray
                   ) -> np.ndarray:
    """Whether each position lies in its goal disc: shape (..., n) from (..., n, 2) arrays.

    ``radius`` [m] is a scalar or broadcasts against the (..., n) result.
    """
    gap = positions - goals
    return gap[..., 0] ** 2 + gap[..., 1] ** 2 <= np.square(radius)


def scan_contacts(d: mujoco.MjData, geom_agent: np.ndarray, is_wall: np.ndarray,
                  out: dict[tuple[int, int], float]) -> None:
    """Add this state's robot-robot ``(a, b)`` (a < b) and robot-wall ``(a, -1)`` pairs to
    ``out``, keeping each pair's deepest penetration [m]."""
    con = d.contact
    g = np.asarray(con.geom).reshape(-1, 2)
    depth = -np.asarray(con.dist).reshape(-1)
    a = geom_agent[g]
    for (a0, a1), (g0, g1), pen in zip(a, g, depth, strict=True):
        if a0 >= 0 and a1 >= 0 and a0 != a1:
            key = (int(min(a0, a1)), int(max(a0, a1)))
        elif a0 >= 0 and is_wall[g1]:
            key = (int(a0), -1)
        elif a1 >= 0 and is_wall[g0]:
            key = (int(a1), -1)
        else:
            continue
        if pen > out.get(key, -np.inf):
            out[key] = float(pen)


def has_robot_contact(d: mujoco.MjData, geom_agent: np.ndarray) -> bool:
    """Whether two different robots touch in this state."""
    g = np.asarray(d.contact.geom).reshape(-1, 2)
    a = geom_agent[g]
    return bool(np.any((a[:, 0] >= 0) & (a[:, 1] >= 0) & (a[:, 0] != a[:, 1])))


class PhysicsMonitor:
    """Watches one ``MjData`` for MuJoCo warnings and non-finite states.

    Args:
        data: the simulation state; its warning counters are read through views.
        label: prefix of the error message (e.g. ``"scenario seed 3: "``).
    """

    def __init__(self, data: mujoco.MjData, label: str = "") -> None:
        self.data = data
        self.label = label
        self._views = [data.warning[i] for i in range(len(data.warning))]
        self._base = self.count()

    def count(self) -> int:
        """Total warnings raised so far (MuJoCo's counters accumulate)."""
        return sum(w.number for w in self._views)

    def rebase(self) -> None:
        """Accept the warnings so far (after a reset)."""
        self._base = self.count()
        last_warning_message()

    def warned(self) -> bool:
        return self.count() != self._base

    @property
    def baseline(self) -> int:
        """The warning total accepted so far (:meth:`rebase`)."""
        return self._base

    def check(self, step: int, dt: float, finite: bool | None = None) -> None:
        """Raise SimulationError if MuJoCo warned or the state is not finite.

        Args:
            step: the control step just completed (1-based), for the message.
            dt: control step [s].
            finite: whether the caller's state is finite (default: all of ``qpos``).
        """
        if finite is None:
            finite = bool(np.isfinite(self.data.qpos).all())
        if self.warned() or not finite:
            raise SimulationError(
                f"{self.label}MuJoCo reported an unstable state at control step {step}"
                f" (t = {step * dt:.1f} s): {warning_text(self.data)}"
            )


class Recorder:
    """One episode's record: states at every control step, arrivals, contacts, diagnostics.

    Args:
        n: agents.
        max_steps: T, the time limit [control steps]; buffers hold T + 1 states.
        goals: destinations, shape (n, 2) [m].
        goal_radius: arrival radius [m].
    """

    def __init__(self, n: int, max_steps: int, goals: np.ndarray, goal_radius: float) -> None:
        self.n = n
        self.max_steps = max_steps
        self.goals = goals
        self.goal_radius = float(goal_radius)
        self.positions = np.empty((max_steps + 1, n, 2))
        self.velocities = np.empty((max_steps + 1, n, 2))
        self.contacts: list[tuple[int, int, int, float]] = []
        self.infos: dict[str, list] = {}
        self._info_owner: int | None = None
        self.arrived = np.zeros(n, dtype=bool)
        self.arrival = np.full(n, -1)
        self.steps = 0

    def start(self, positions: np.ndarray, velocities: np.ndarray) -> None:
        """Record the initial state (agents starting inside their goal have arrived at 0)."""
        self.positions[0] = positions
        self.velocities[0] = velocities
        self.arrived = arrived_within(self.positions[0], self.goals, self.goal_radius)
        self.arrival = np.where(self.arrived, 0, -1)
        self.contacts = []
        self.infos = {}
        self._info_owner = None
        self.steps = 0

    def record(self, step: int, positions: np.ndarray, velocities: np.ndarray,
               contacts: Mapping[tuple[int, int], float]) -> np.ndarray:
        """Record the state after control step ``step`` (1-based); returns the newly arrived
        agents' mask, shape (n,)."""
        self.positions[step] = positions
        self.velocities[step] = velocities
        now = arrived_within(self.positions[step], self.goals, self.goal_radius)
        newly = now & ~self.arrived
        self.commit(step, newly, contacts)
        return newly

    def commit(self, step: int, newly: np.ndarray | None,
               contacts: Mapping[tuple[int, int], float]) -> None:
        """Finish control step ``step`` (1-based) whose state the caller has written into
        ``positions[step]`` and ``velocities[step]`` in place (the episode loop's fast path of
        :meth:`record`); ``newly``: the mask (n,) of agents that arrived in it, or None."""
        for (a, b), depth in contacts.items():
            self.contacts.append((step, a, b, depth))
        if newly is not None:
            self.arrival[newly] = step
            self.arrived = self.arrived | newly
        self.steps = step

    def log_info(self, step: int, owner: int, info: Mapping[str, Any]) -> None:
        """Keep a policy's per-step diagnostics; the first reporting agent keeps plain names,
        any other gets the prefix ``agent{owner}.``."""
        if self._info_owner is None:
            self._info_owner = owner
        prefix = "" if owner == self._info_owner else f"agent{owner}."
        for key, value in info.items():
            self.infos.setdefault(prefix + key, [None] * self.max_steps)[step] = value

    def trajectory(self, **meta: Any) -> Trajectory:
        """The record so far as a Trajectory; ``meta`` gives its other fields."""
        k = self.steps
        return Trajectory(
            positions=self.positions[: k + 1].copy(),
            velocities=self.velocities[: k + 1].copy(),
            goals=self.goals.copy(),
            arrival_steps=self.arrival.astype(np.int64),
            contacts=np.array(self.contacts, dtype=float).reshape(-1, 4),
            goal_radius=self.goal_radius,
            extras=collect_infos(self.infos, k),
            **meta,
        )


def collect_infos(infos: dict[str, list], n_steps: int) -> dict[str, np.ndarray]:
    """Per-step policy diagnostics as arrays (steps without a value are NaN-filled)."""
    out: dict[str, np.ndarray] = {}
    for key, values in infos.items():
        values = values[:n_steps]
        sample = next((v for v in values if v is not None), None)
        if sample is None:
            continue
        shape = np.shape(sample)
        arr = np.full((n_steps, *shape), np.nan)
        for t, v in enumerate(values):
            if v is not None:
                arr[t] = v
        out[key] = arr
    return out


install_warning_handler()
