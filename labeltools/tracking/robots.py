"""Steps 3 and 4 of tracking for each robot, and the poses and counts of several robots.

Every robot of the arena is measured, gated and gap-filled on its own (:func:`run_robot`):
its marker's corners mapped through the plane of its own height, its own speed and yaw
rate gates, its own gaps. The camera is shared: fitted once to the anchors, and refined
(``refine_camera``) over the first robot's detections only; the marker-height check runs
for every robot (:func:`~labeltools.tracking.segments.marker_height` on the camera fits
moved to the robot's plane).

With several robots the poses table has a ``robot`` column (the robot's marker id) and one
row per robot per frame, frame by frame in the arena's robot order
(:func:`multi_poses_table`); with one robot it has neither, as before.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from labeltools._typing import BoolArray, FloatArray, IntArray
from labeltools.arena import ArenaSpec, RobotSpec, marker_corners
from labeltools.tracking.aruco import marker_side_px
from labeltools.tracking.config import RobotTrack, TrackConfig
from labeltools.tracking.homography import PlaneMap
from labeltools.tracking.kernels import fill_gaps, gate_motion, marker_pose
from labeltools.tracking.poses import arena_json
from labeltools.tracking.segments import (
    Segments,
    in_segment,
    plane_height,
)
from labeltools.tracking.selfcheck import HeightEstimate

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "Measured",
    "RobotRun",
    "gate",
    "measure_segments",
    "multi_poses_table",
    "robot_track",
    "run_robot",
    "summed_rejections",
]

_UNIT_PER_M = {"m": 1.0, "mm": 1000.0}
_STATUSES = ["tracked", "interpolated", "lost"]


@dataclass(frozen=True)
class Measured:
    """Per-frame robot measurements from the mapped corners (NaN where not detected)."""

    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    reproj: FloatArray
    """Robot-marker reprojection error (px)."""
    mpx: FloatArray
    """Robot-marker side in the image (px)."""
    size_ratio: FloatArray
    """Mapped marker side / the arena's."""


def _measure(corners: FloatArray, have: BoolArray, geom: PlaneMap, robot: RobotSpec) -> Measured:
    """Step 3: the robot corners (n, 4, 2) mapped to the marker plane, where ``have``."""
    n = len(corners)
    wc = geom.to_plane(corners[have].reshape(-1, 2)).reshape(-1, 4, 2)
    px_, py_, yaw_, myaw, side = marker_pose(
        wc, yaw_offset=robot.yaw_offset, offset_x=robot.offset_x, offset_y=robot.offset_y
    )
    # Reprojection error: the ideal square of the declared size where we put the marker.
    centres = wc.mean(axis=1)
    ideal = np.stack(
        [
            marker_corners(float(cx), float(cy), robot.size, float(a))[:, :2]
            for (cx, cy), a in zip(centres, myaw, strict=True)
        ]
    )
    reproj_px = geom.to_image(ideal.reshape(-1, 2)).reshape(-1, 4, 2)
    err = np.sqrt(np.mean(np.sum((reproj_px - corners[have]) ** 2, axis=2), axis=1))
    m = Measured(*(np.full(n, np.nan) for _ in range(6)))
    m.x[have], m.y[have], m.yaw[have] = px_, py_, yaw_
    m.reproj[have] = err
    m.mpx[have] = [marker_side_px(c) for c in corners[have]]
    m.size_ratio[have] = side / robot.size
    return m


def gate(
    ts: IntArray, m: Measured, have: BoolArray, cfg: TrackConfig, units: str
) -> tuple[BoolArray, dict[str, int]]:
    """Step 4's gates: the kept detections, and the rejected ones counted by reason."""
    size_bad = have & (np.abs(m.size_ratio - 1.0) > cfg.size_tol)
    ok0 = have & ~size_bad
    per_m = _UNIT_PER_M[units]
    keep, speed_bad = gate_motion(
        ts,
        m.x,
        m.y,
        m.yaw,
        ok0,
        max_speed=cfg.max_speed_m_s * per_m,
        max_yaw_rate=math.radians(cfg.max_yaw_rate_deg_s),
        pos_tol=0.01 * per_m,
    )
    motion_bad = ok0 & ~keep
    rejected = {
        "size": int(size_bad.sum()),
        "speed": int((motion_bad & speed_bad).sum()),
        "yaw_rate": int((motion_bad & ~speed_bad).sum()),
    }
    return keep, rejected


def measure_segments(
    corners: FloatArray,
    have: BoolArray,
    segments: list[tuple[int, PlaneMap | None]],
    robot: RobotSpec,
) -> tuple[Measured, BoolArray]:
    """:func:`_measure` with each segment's camera; also which frames were mapped (a
    segment whose camera could not be fitted again maps none)."""
    n = len(corners)
    out = Measured(*(np.full(n, np.nan) for _ in range(6)))
    mapped = np.zeros(n, dtype=bool)
    for k, (_, g) in enumerate(segments):
        sel = have & in_segment(n, segments, k)
        if g is None or not sel.any():
            continue
        m = _measure(corners, sel, g, robot)
        for f in dataclasses.fields(Measured):
            getattr(out, f.name)[sel] = getattr(m, f.name)[sel]
        mapped |= sel
    return out, mapped


@dataclass(frozen=True)
class RobotRun:
    """One robot's poses of a run (steps 3 and 4) and what they were measured through."""

    robot: RobotSpec
    have: BoolArray
    """Frames where its marker was detected."""
    mapped: BoolArray
    """Frames where a camera fit mapped the detection."""
    m: Measured
    keep: BoolArray
    """Detections that passed the gates (``tracked``)."""
    filled: BoolArray
    """Frames filled by interpolation (``interpolated``)."""
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    status: npt.NDArray[np.str_]
    rejected: dict[str, int]
    segments: Segments
    """The camera fits its marker was mapped through (at its plane)."""
    height: HeightEstimate | None
    """Its marker height as its apparent size says."""

    @property
    def n_lost(self) -> int:
        return int(len(self.keep) - self.keep.sum() - self.filled.sum())


def run_robot(
    ts: IntArray,
    corners: FloatArray,
    have: BoolArray,
    segments: Segments,
    robot: RobotSpec,
    height: HeightEstimate | None,
    cfg: TrackConfig,
    units: str,
) -> RobotRun:
    """Steps 3 and 4 for one robot: map its corners (n, 4, 2) where ``have``, gate the
    detections, fill the short gaps."""
    m, mapped = measure_segments(corners, have, segments, robot)
    keep, rejected = gate(ts, m, mapped, cfg, units)
    if (have & ~mapped).any():
        rejected["camera"] = int((have & ~mapped).sum())
    xf, yf, yawf, filled = fill_gaps(
        ts, m.x, m.y, m.yaw, keep, max_gap_ns=round(cfg.max_gap_ms * 1e6)
    )
    status = np.where(keep, "tracked", np.where(filled, "interpolated", "lost"))
    m.reproj[~keep] = np.nan
    m.mpx[~keep] = np.nan
    return RobotRun(
        robot, have, mapped, m, keep, filled, xf, yf, yawf, status, rejected, segments, height
    )


def robot_track(run: RobotRun) -> RobotTrack:
    """One robot's counts for the tracking report."""
    h = run.height
    return RobotTrack(
        id=run.robot.id,
        name=run.robot.name,
        n_tracked=int(run.keep.sum()),
        n_interpolated=int(run.filled.sum()),
        n_lost=run.n_lost,
        n_not_detected=int((~run.have).sum()),
        rejected=dict(run.rejected),
        median_reproj_err_px=_nanmedian(run.m.reproj),
        marker_height=plane_height(run.segments),
        marker_height_measured=math.nan if h is None else h.height,
        marker_height_resolution=math.nan if h is None else h.resolution,
    )


def _nanmedian(a: FloatArray) -> float:
    a = a[np.isfinite(a)]
    return float(np.median(a)) if len(a) else math.nan


def multi_poses_table(
    ts: IntArray, runs: list[RobotRun], n_anchors: IntArray, arena: ArenaSpec
) -> pd.DataFrame:
    """The poses of several robots: one row per robot per frame (frame by frame, robots in
    the arena's order), with a ``robot`` column (the marker id); units and arena in
    ``attrs``."""
    import pandas as pd

    n, k = len(ts), len(runs)

    def rows(values: list[npt.NDArray[np.generic]]) -> npt.NDArray[np.generic]:
        """Per-robot arrays (n each) interleaved frame by frame."""
        return np.stack(values, axis=1).reshape(n * k)

    status = rows([r.status for r in runs])
    df = pd.DataFrame(
        {
            "frame_index": np.repeat(np.arange(n, dtype=np.int64), k),
            "timestamp_ns": np.repeat(ts, k),
            "robot": np.tile(np.array([r.robot.id for r in runs], dtype=np.int64), n),
            "x": rows([r.x for r in runs]),
            "y": rows([r.y for r in runs]),
            "yaw": rows([r.yaw for r in runs]),
            "status": pd.Categorical(status, categories=_STATUSES),
            "reproj_err_px": rows([r.m.reproj for r in runs]),
            "marker_px": rows([r.m.mpx for r in runs]),
            "n_anchors": np.repeat(n_anchors.astype(np.int64), k),
        }
    )
    df.attrs["units"] = arena.units
    df.attrs["arena"] = arena_json(arena)
    return df


def summed_rejections(runs: list[RobotRun]) -> dict[str, int]:
    """Rejections summed over the robots (reasons in the first robot's order)."""
    out: dict[str, int] = {}
    for r in runs:
        for key, v in r.rejected.items():
            out[key] = out.get(key, 0) + v
    return out
