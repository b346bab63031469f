"""How the project compiles its numba kernels (the labeller, the scene social force, the episode
loop's bookkeeping, the planner's LSTM cells): one decorator, so that every kernel caches its
machine code the same way and falls back the same way."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from numba import njit


def jit(func: Callable | None = None, **options: Any) -> Any:
    """``njit(cache=True, nogil=True, **options)``; without the cache where numba has no
    writable cache location (a read-only install). Use as ``@jit`` or ``@jit(fastmath=True)``.

    No fastmath unless asked: the kernels that must equal a numpy reference bit for bit rely on
    LLVM neither contracting multiply-adds nor dropping zero terms."""

    def wrap(f: Callable) -> Any:
        try:
            return njit(cache=True, nogil=True, **options)(f)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return njit(nogil=True, **options)(f)

    return wrap if func is None else wrap(func)
