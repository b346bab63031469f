"""The project's error hierarchy: every expected failure is a subclass of :class:`ScnError`.

The CLI turns any :class:`ScnError` into one line on stderr and exit code 2.
"""

from __future__ import annotations


class ScnError(Exception):
    """Base class of every error scn-mujoco raises on bad input or a failed run."""


class ConfigError(ScnError, ValueError):
    """An argument or option has an invalid value (unknown arena, n <= 0, ...)."""


class ScenarioError(ScnError, ValueError):
    """A scenario cannot be built (e.g. more agents than the arena can place)."""


class RobotContractError(ScnError, ValueError):
    """A robot MJCF file is missing, malformed, or breaks the robot-model contract."""


class SimulationError(ScnError, RuntimeError):
    """The physics diverged (NaN) or MuJoCo raised a warning during a run."""


class DatasetError(ScnError, ValueError):
    """A dataset file is missing, truncated, corrupt, or of an unexpected layout."""


class CheckpointError(ScnError, ValueError):
    """A model checkpoint is missing, tampered with, or made for another agent count."""


class RenderError(ScnError, RuntimeError):
    """Offscreen rendering is unavailable (no GL platform) or failed."""


class OutputError(ScnError, OSError):
    """An output file or folder cannot be written (full disk, read-only, not a folder, ...)."""


class TrainingError(ScnError, RuntimeError):
    """Training diverged (non-finite loss or weights); no checkpoint of the bad state is written."""
