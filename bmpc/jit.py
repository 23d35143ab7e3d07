"""The compiled kernels of the hot path: numba's ``njit``, with its on-disk cache.

A few small loops run at every control step (the Euler rollout of a plan, ...). In the
interpreter each costs more in dispatch than in arithmetic; ``kernel`` compiles them with numba on
first use and caches the machine code beside the source (``__pycache__``; numba falls back to its
user cache where that is not writable), so a simulation's workers load them instead of compiling.

The kernels do the same floating-point operations in the same order as the Python they replace
(no ``fastmath``: no reassociation, no fused multiply-add), and numpy's error model (a division by
zero gives inf or NaN, as in numpy, instead of raising). ``NUMBA_DISABLE_JIT=1`` (numba's own
switch) runs them as plain Python, for a debugger.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TypeVar

import numba
import numpy as np

F = TypeVar("F", bound=Callable)


def kernel(fn: F) -> F:
    """``fn`` compiled by numba (nopython mode, cached on disk, numpy's error model)."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(fn)  # type: ignore[return-value]


@kernel
def all_finite(a: np.ndarray) -> bool:
    """Is every value of the float array ``a`` finite (``np.isfinite(a).all()`` in one pass)?"""
    for v in a.flat:  # noqa: SIM110 - a loop numba compiles
        if not np.isfinite(v):
            return False
    return True
