"""Angles, quaternions and interpolation, vectorised over numpy arrays.

Conventions (docs/conventions.md): angles in radians, yaw in (-pi, pi] counter-clockwise
from world +x; quaternions are w-first ``(w, x, y, z)``, unit norm, ``w >= 0``, and rotate
body coordinates into the world frame.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray

__all__ = [
    "angle_diff",
    "lerp_angle",
    "quat_conjugate",
    "quat_from_matrix",
    "quat_from_yaw",
    "quat_multiply",
    "quat_normalize",
    "quat_to_matrix",
    "quat_to_yaw",
    "slerp",
    "wrap_angle",
]

ArrayLike = npt.ArrayLike


def wrap_angle(a: ArrayLike) -> FloatArray:
    """Wrap angles into (-pi, pi]."""
    a = np.asarray(a, dtype=np.float64)
    w = np.mod(a + np.pi, 2.0 * np.pi) - np.pi  # [-pi, pi)
    return np.where(w == -np.pi, np.pi, w)


def angle_diff(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """The wrapped difference ``a - b`` in (-pi, pi] (shortest signed arc from b to a)."""
    return wrap_angle(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64))


def lerp_angle(a: ArrayLike, b: ArrayLike, t: ArrayLike) -> FloatArray:
    """Interpolate from angle ``a`` to ``b`` along the shortest arc; ``t`` in [0, 1]."""
    a = np.asarray(a, dtype=np.float64)
    return wrap_angle(a + np.asarray(t, dtype=np.float64) * angle_diff(b, a))


def quat_normalize(q: ArrayLike) -> FloatArray:
    """Unit-norm quaternions (..., 4) with ``w >= 0``.

    Raises:
        ValueError: a quaternion has zero or non-finite norm.
    """
    arr = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(arr, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n == 0):
        raise ValueError("quaternion with zero or non-finite norm")
    # In place on one new array: a recording's quaternions are not copied three times.
    unit: FloatArray = arr / n
    np.negative(unit, out=unit, where=unit[..., :1] < 0)
    return unit


def quat_conjugate(q: ArrayLike) -> FloatArray:
    """Conjugate (the inverse of a unit quaternion), keeping ``w >= 0``."""
    arr = np.asarray(q, dtype=np.float64)
    out: FloatArray = arr * np.array([1.0, -1.0, -1.0, -1.0])
    return out


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a * b`` (apply b, then a), w-first."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ],
        axis=-1,
    )


def quat_from_yaw(yaw: ArrayLike) -> FloatArray:
    """Quaternions (..., 4) of a rotation by ``yaw`` about +z."""
    h = 0.5 * wrap_angle(yaw)
    z = np.zeros_like(h)
    return quat_normalize(np.stack([np.cos(h), z, z, np.sin(h)], axis=-1))


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrices (..., 3, 3) of quaternions (..., 4) (normalised first)."""
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        axis=-2,
    )


def quat_from_matrix(m: ArrayLike) -> FloatArray:
    """Quaternions (..., 4) of rotation matrices (..., 3, 3) (Shepperd's method)."""
    m = np.asarray(m, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    tr = m00 + m11 + m22
    cands = np.stack(
        [
            np.stack(
                [
                    1 + tr,
                    m[..., 2, 1] - m[..., 1, 2],
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 1, 0] - m[..., 0, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 2, 1] - m[..., 1, 2],
                    1 + m00 - m11 - m22,
                    m[..., 0, 1] + m[..., 1, 0],
                    m[..., 0, 2] + m[..., 2, 0],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 0, 2] - m[..., 2, 0],
                    m[..., 0, 1] + m[..., 1, 0],
                    1 - m00 + m11 - m22,
                    m[..., 1, 2] + m[..., 2, 1],
                ],
                -1,
            ),
            np.stack(
                [
                    m[..., 1, 0] - m[..., 0, 1],
                    m[..., 0, 2] + m[..., 2, 0],
                    m[..., 1, 2] + m[..., 2, 1],
                    1 - m00 - m11 + m22,
                ],
                -1,
            ),
        ],
        axis=-2,
    )
    choice = np.argmax(np.stack([tr, m00, m11, m22], -1), axis=-1)
    q = np.take_along_axis(cands, choice[..., None, None], axis=-2)[..., 0, :]
    return quat_normalize(q)


def quat_to_yaw(q: ArrayLike) -> FloatArray:
    """Heading of the body +x axis about world z, in (-pi, pi].

    For a pure yaw rotation this is the yaw; in general it is the direction of the
    rotated +x axis projected onto the ground plane.
    """
    w, x, y, z = np.moveaxis(quat_normalize(q), -1, 0)
    return wrap_angle(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)))


def slerp(q0: ArrayLike, q1: ArrayLike, t: ArrayLike) -> FloatArray:
    """Spherical linear interpolation between unit quaternions, shortest path; t in [0, 1]."""
    a = quat_normalize(q0)
    b = quat_normalize(q1)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(a * b, axis=-1, keepdims=True)
    b = np.where(dot < 0, -b, b)
    dot = np.abs(dot)
    close = dot > 0.9995
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    safe = np.where(close, 1.0, sin_t)
    wa = np.where(close, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    wb = np.where(close, t, np.sin(t * theta) / safe)
    return quat_normalize(wa * a + wb * b)
