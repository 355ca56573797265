"""The compiled kernels' array arguments in one form each, so that each kernel compiles once.

numba compiles a kernel once per type signature of its arguments, and an array's type
holds its dtype, layout and whether it is writable. Scans arrive read-only from the log
readers and writable from user code, and the vote counters' width could follow a scan's
size: each combination would be another compilation of the same kernel (tens of seconds
for the tracking kernel), at ``fusion warmup`` or, worse, in the middle of a run. So the
points a kernel reads pass through :func:`kernel_input` (C-contiguous, writable
``float64``: the arrays a kernel makes inside are so, and a kernel that passes either its
input or a part of it on to another would otherwise compile that one twice) and the vote
counters are :data:`COUNTER_DTYPE` up to :data:`COUNTER_MAX_POINTS` points. No kernel
writes into its inputs.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from fusion.types import FloatArray

__all__ = [
    "COUNTER_DTYPE", "COUNTER_MAX_POINTS", "check_shape", "counter_dtype", "kernel_input",
]

COUNTER_DTYPE = np.uint16
"""The vote counters' type: a cell gets at most one vote per point."""

COUNTER_MAX_POINTS = int(np.iinfo(COUNTER_DTYPE).max)
"""The most points :data:`COUNTER_DTYPE` counts; larger point sets vote into ``uint32``."""


def counter_dtype(n_points: int) -> type[np.unsignedinteger[Any]]:
    """The vote counters' type for ``n_points`` points: :data:`COUNTER_DTYPE`, or
    ``uint32`` beyond :data:`COUNTER_MAX_POINTS`."""
    return COUNTER_DTYPE if n_points <= COUNTER_MAX_POINTS else np.uint32


def kernel_input(a: ArrayLike) -> FloatArray:
    """``a`` as a C-contiguous, writable ``float64`` array, its shape kept.

    ``a`` itself when it is already so; a copy otherwise (a read-only scan from a log
    reader: a few kilobytes).
    """
    out = np.ascontiguousarray(a, dtype=np.float64)
    return out if out.flags.writeable else out.copy()


def check_shape(name: str, a: NDArray[np.generic], shape: tuple[int, ...]) -> None:
    """The compiled kernels do not check bounds: refuse a wrong shape before calling one."""
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {a.shape}")
