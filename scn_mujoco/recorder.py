"""What the episode and batch loops record besides positions: MuJoCo warnings (for now).

MuJoCo reports numerical trouble twice: as counters in ``data.warning`` (read here by index; the
``mujoco.mjtWarning`` enum type is not iterable on MuJoCo 4.0.1) and as a message through the
``mju_user_warning`` callback, which dm_control points at ``absl.logging`` (a stray
``WARNING:absl:...`` line on stderr). :func:`install_warning_handler` replaces that callback by
one that keeps the last message, so a failed run reports it in its one error line instead.
"""

from __future__ import annotations

import collections

import mujoco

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
    return f"{names} ({msg})" if msg else names


install_warning_handler()
