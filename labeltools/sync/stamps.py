"""Stamps as arguments: int64 nanoseconds checked exactly, and the clock offset.

Shared by the ApproximateTime and interpolation kernels, whose errors follow one rule: an
argument of the wrong type raises ``TypeError``, like any Python API misused; a value out
of range raises :class:`~labeltools.errors.ParameterError` (also a ``ValueError``); a
problem in the data (stamps out of order, duplicate pose times) raises
:class:`~labeltools.errors.InputError`, which the CLI reports as a one-line error.
"""

from __future__ import annotations

from typing import Final

import numpy as np
import numpy.typing as npt

from labeltools._typing import IntArray
from labeltools.errors import ParameterError

__all__ = [
    "INT64_MAX",
    "INT64_MIN",
    "apply_offset",
    "check_duration",
    "check_int",
    "first_unsorted",
    "stamp_array",
]

INT64_MIN: Final = -(1 << 63)
INT64_MAX: Final = (1 << 63) - 1


def check_int(value: object, what: str, unit: str = " (nanoseconds)") -> int:
    """``value`` as a Python int; bools, floats and other types are rejected (``TypeError``)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise TypeError(f"{what} must be an integer{unit}; got {value!r}")
    return int(value)


def check_duration(value: object, what: str) -> int:
    """``value`` as a duration in ``[0, 2**63)`` ns."""
    d = check_int(value, what)
    if d < 0 or d > INT64_MAX:
        raise ParameterError(f"{what} must be a duration in [0, 2**63) ns; got {d}")
    return d


def stamp_array(values: npt.ArrayLike, what: str, *, any_shape: bool = False) -> IntArray:
    """``values`` as an int64 array of stamps (integer dtypes only; no float seconds).

    1-D unless ``any_shape`` (a TF lookup takes a scalar stamp or an array of any shape).
    """
    arr = np.asarray(values)
    if arr.ndim != 1 and not any_shape:
        raise ParameterError(f"{what} must be 1-D; got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(arr.shape, dtype=np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(
            f"{what} must be integer nanoseconds; got dtype {arr.dtype} "
            "(convert seconds with np.round(t * 1e9).astype(np.int64))"
        )
    if arr.dtype == np.uint64 and int(arr.max()) > INT64_MAX:
        raise ParameterError(f"{what} has stamps beyond the int64 range")
    return arr.astype(np.int64, copy=False)


def first_unsorted(t: IntArray, *, strict: bool = False) -> int | None:
    """Index of the first stamp lower than the one before it (``strict``: not higher than
    it), or None when ``t`` is in order."""
    d = np.diff(t)
    bad = np.flatnonzero(d <= 0 if strict else d < 0)
    return int(bad[0]) + 1 if bad.size else None


def apply_offset(onboard_t_ns: npt.ArrayLike, offset_ns: int) -> IntArray:
    """Onboard stamps on the overhead clock: ``onboard_t_ns - offset_ns``.

    Sign convention: ``offset_ns = D`` means the onboard clock is ahead of the overhead
    clock by D, so an onboard stamp corresponds to overhead time ``stamp - D``.

    Args:
        onboard_t_ns: int64 stamps from the onboard clock (any shape).
        offset_ns: D, in nanoseconds (may be negative).

    Returns:
        int64 stamps on the overhead clock, same shape.

    Raises:
        TypeError: non-integer stamps or offset.
        ParameterError: the result would overflow int64.
    """
    d = check_int(offset_ns, "offset_ns")
    arr = np.asarray(onboard_t_ns)
    if arr.size and not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"onboard_t_ns must be integer nanoseconds; got dtype {arr.dtype}")
    t = arr.astype(np.int64)
    if t.size and (int(t.min()) - d < INT64_MIN or int(t.max()) - d > INT64_MAX):
        raise ParameterError(f"applying offset {d} ns overflows int64")
    if not INT64_MIN <= -d <= INT64_MAX:
        raise ParameterError(f"offset_ns {d} does not fit in int64")
    return t - np.int64(d)
