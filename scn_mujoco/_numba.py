"""How the project compiles its numba kernels (the labeller, the scene social force, the episode
loop's bookkeeping, the planner's LSTM cells) and prepares their array arguments: one decorator,
so that every kernel caches its machine code the same way and falls back the same way.

Importing this module does not load numba (dataset workers import the social force, which
uses :func:`f64` but compiles nothing); :func:`jit` loads it when a kernel is decorated."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def jit(func: Callable | None = None, **options: Any) -> Any:
    """``njit(cache=True, nogil=True, **options)``; without the cache where numba has no
    writable cache location (a read-only install). Use as ``@jit`` or ``@jit(fastmath=True)``.

    No fastmath unless asked: the kernels that must equal a numpy reference bit for bit rely on
    LLVM neither contracting multiply-adds nor dropping zero terms."""
    from numba import njit

    def wrap(f: Callable) -> Any:
        try:
            return njit(cache=True, nogil=True, **options)(f)
        except RuntimeError:  # "cannot cache function ...: no locator available"
            return njit(nogil=True, **options)(f)

    return wrap if func is None else wrap(func)


def f64(a: np.ndarray) -> np.ndarray:
    """``a`` as a C-contiguous float64 array, the layout the kernels are compiled for (``a``
    itself when it already is one)."""
    a = np.asarray(a)
    if a.dtype == np.float64 and a.flags.c_contiguous:
        return a
    return np.ascontiguousarray(a, dtype=np.float64)
