"""Matching images with poses on arrays: :func:`match_pairs` (ApproximateTime pairs or
interpolation, per :class:`~labeltools.sync.MatchOptions`) and :func:`clean_poses`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Unpack

import numpy as np

from labeltools._typing import BoolArray, FloatArray, IntArray
from labeltools.errors import BagError
from labeltools.sync.approximate import approximate_time
from labeltools.sync.interpolation import interpolate_quat
from labeltools.sync.options import MatchFields, MatchOptions, match_options

__all__ = ["MAX_POSITION_M", "Match", "clean_poses", "match_arrays", "match_pairs"]

#: Poses farther from the origin than this (metres) come from damaged messages: dropped.
MAX_POSITION_M = 1e9


@dataclass(frozen=True)
class Match:
    """Images paired with poses (see :func:`match_pairs`)."""

    image_rows: IntArray
    """Indices into the image stamp array that got a pose."""
    xyz: FloatArray
    q: FloatArray
    pose_stamp_ns: IntArray
    """Matched pose stamp (approx) or the nearest pose stamp (interpolate)."""
    dt_ns: IntArray
    dropped: dict[str, int]
    """Why images were left out: reason -> count."""


def clean_poses(
    stamps: IntArray, xyz: FloatArray, q: FloatArray, *, valid: BoolArray | None = None
) -> tuple[IntArray, FloatArray, FloatArray, dict[str, int]]:
    """Sort by stamp; drop zero stamps, non-finite values, zero quaternions, duplicates.

    Only the poses ``valid`` (default: all) are considered, and those dropped are counted
    among them. The kept poses are gathered once, so no intermediate copies of the arrays
    are made (a recording's poses are held once more, not three times).
    """
    dropped: dict[str, int] = {}
    with np.errstate(over="ignore", invalid="ignore"):
        # A damaged message may hold huge doubles: their norm overflows to inf.
        n = np.linalg.norm(q, axis=1)
        finite = (
            (np.abs(xyz) <= MAX_POSITION_M).all(axis=1)
            & np.isfinite(q).all(axis=1)
            & np.isfinite(n)
            & (n > 1e-9)
        )
    considered = np.ones_like(finite) if valid is None else valid
    if (bad := int((considered & ~finite).sum())) > 0:
        dropped[
            f"invalid pose (non-finite, position beyond {MAX_POSITION_M:.0e} m, or zero quaternion)"
        ] = bad
    idx = np.flatnonzero(considered & finite)
    idx = idx[np.argsort(stamps[idx], kind="stable")]
    sorted_t = stamps[idx]
    first = np.ones(idx.size, dtype=bool)
    first[1:] = np.diff(sorted_t) != 0
    if (dup := int((~first).sum())) > 0:
        dropped["duplicate pose stamp (first kept)"] = dup
    from labeltools.geometry import quat_normalize

    idx = idx[first]
    return sorted_t[first], xyz[idx], quat_normalize(q[idx]), dropped


def match_pairs(
    image_stamp_ns: IntArray,
    pose_stamp_ns: IntArray,
    pose_xyz: FloatArray,
    pose_q: FloatArray,
    *,
    match: MatchOptions | None = None,
    **fields: Unpack[MatchFields],
) -> tuple[IntArray, FloatArray, FloatArray, IntArray, IntArray, dict[str, int]]:
    """Pair image stamps with poses; a kernel over arrays (no I/O).

    ``pose_*`` must be sorted by stamp without duplicates and ``pose_q`` unit, w-first.
    ``approx`` pairs with :func:`labeltools.sync.approximate_time` (each pose used at most
    once); ``interpolate`` interpolates the pose at each image stamp (lerp + slerp, no
    extrapolation, bracketing poses at most ``max_gap_ns`` apart).

    Args:
        match: the options (default :class:`~labeltools.sync.MatchOptions` ``()``).
        **fields: single options by name (``mode="interpolate"``, ``max_gap_ns=...``),
            replacing those of ``match``.

    Returns:
        ``(rows, xyz, q, pose_stamp_ns, dt_ns, dropped)``: indices into ``image_stamp_ns``
        that got a pose (ascending), their poses, the matched (approx) or nearest
        (interpolate) pose stamp, the time distance to it, and the reasons images were left
        out with counts.

    Raises:
        ParameterError: an option is out of range.
    """
    options = match_options(match, **fields)
    m = match_arrays(
        np.asarray(image_stamp_ns, dtype=np.int64),
        np.asarray(pose_stamp_ns, dtype=np.int64),
        np.asarray(pose_xyz, dtype=np.float64),
        np.asarray(pose_q, dtype=np.float64),
        options,
    )
    return m.image_rows, m.xyz, m.q, m.pose_stamp_ns, m.dt_ns, m.dropped


def match_arrays(
    img_t: IntArray, pose_t: IntArray, xyz: FloatArray, q: FloatArray, match: MatchOptions
) -> Match:
    """:func:`match_pairs` on int64 / float64 arrays, as a :class:`Match`."""
    order = np.argsort(img_t, kind="stable")
    ts = img_t[order]
    dropped: dict[str, int] = {}
    if match.mode == "approx":
        sets = approximate_time(
            [ts, pose_t],
            queue_size=match.queue_size,
            age_penalty=match.age_penalty,
            max_interval_ns=match.max_interval_ns,
            flush=match.flush,
        )
        sets = np.asarray(sets, dtype=np.int64).reshape(-1, 2)
        rows = order[sets[:, 0]]
        pi = sets[:, 1]
        by_row = np.argsort(rows, kind="stable")
        rows, pi = rows[by_row], pi[by_row]
        if (left := int(img_t.size - rows.size)) > 0:
            dropped[
                "not paired by ApproximateTime (no pose within max_interval_ns, or "
                "another image took it)"
            ] = left
        ps = pose_t[pi]
        return Match(rows, xyz[pi], q[pi], ps, np.abs(img_t[rows] - ps), dropped)
    if match.mode != "interpolate":
        raise BagError(f"unknown match mode {match.mode!r}; use 'approx' or 'interpolate'")
    res = interpolate_quat(pose_t, q, ts, max_gap_ns=match.max_gap_ns, xyz=xyz)
    for label, n in res.counts().items():
        dropped[_INTERP_REASONS.get(label, label)] = n
    valid = np.asarray(res.valid, dtype=bool)
    rows = order[valid]
    by_row = np.argsort(rows, kind="stable")
    sel = np.flatnonzero(valid)[by_row]
    assert res.xyz is not None
    return Match(
        rows[by_row],
        np.asarray(res.xyz, dtype=np.float64)[sel],
        np.asarray(res.q, dtype=np.float64)[sel],
        pose_t[nearest_stamp_index(pose_t, ts[sel])],
        np.asarray(res.dt_ns, dtype=np.int64)[sel],
        dropped,
    )


_INTERP_REASONS = {
    "before-start": "before the first pose (no extrapolation)",
    "after-end": "after the last pose (no extrapolation)",
    "gap": "poses around the image max_gap_ns or more apart",
    "nan-neighbour": "next to an unusable pose",
    "no-poses": "no poses",
}


def nearest_stamp_index(sorted_t: IntArray, query: IntArray) -> IntArray:
    i = np.searchsorted(sorted_t, query).clip(1, max(1, sorted_t.size - 1))
    if sorted_t.size == 1:
        return np.zeros(query.size, dtype=np.int64)
    left = sorted_t[i - 1]
    right = sorted_t[i]
    return np.where(query - left <= right - query, i - 1, i).astype(np.int64)
