"""What a tracking run is told (:class:`TrackConfig`) and what it reports (:class:`TrackReport`)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from labeltools.errors import ParameterError
from labeltools.tracking.frames import MAX_MS

__all__ = ["RobotTrack", "TrackConfig", "TrackReport"]

#: Default of ``calib_max_frames``, raised to ``calib_frames`` when that is longer.
_CALIB_MAX_FRAMES = 600
#: Most frames decoded ahead: a few are enough to keep the decoder busy; each costs a frame
#: of memory (6 MB at 1080p BGR).
_MAX_PREFETCH = 64


@dataclass(frozen=True)
class TrackConfig:
    """Tuning of :func:`~labeltools.tracking.track_video`. The defaults suit a Botball-style
    rig; ``labeltools aruco-track`` takes its option defaults from here."""

    max_gap_ms: float = 250.0
    """Longest gap (between two tracked frames) that is filled by interpolation."""
    max_speed_m_s: float = 3.0
    """Detections implying a faster robot are rejected as outliers."""
    max_yaw_rate_deg_s: float = 720.0
    """Detections implying a faster turn are rejected as outliers."""
    size_tol: float = 0.25
    """Reject a robot detection whose mapped side differs from the arena's by more."""
    calib_frames: int = 100
    """Frames of anchor observations for the camera fit (at least)."""
    calib_max_frames: int | None = None
    """Keep collecting (up to this many frames) while an anchor has been seen too rarely
    [default: 600, or ``calib_frames`` when that is more]."""
    min_tilt_deg: float = 10.0
    """Below this camera tilt the focal length cannot be self-calibrated."""
    anchor_outlier_px: float | None = None
    """An anchor reprojecting worse than this (and than the others) is left out [default:
    tied to the measured corner noise, see :mod:`labeltools.tracking.selfcheck`]."""
    roi: bool = True
    """Search the robot near its predicted position first (much faster)."""
    roi_margin: float = 1.0
    """ROI half size beyond the marker, in marker sides."""
    naive_floor: bool = False
    """Map the robot through the floor homography (the published method; for comparison)."""
    camera_motion_px: float | None = None
    """An anchor found this far from where the fitted camera puts it has moved; when most
    anchors have, the camera moved and is fitted again [default: tied to the measured
    corner noise and the anchor's fit residual]."""
    estimate_height: bool = False
    """Measure the robot marker's height from its apparent size and map it through that
    plane instead of the arena's ``[robot] height``."""
    refine_camera: bool = False
    """Refine focal length, radial distortion (k1) and camera pose jointly over the anchors
    and the robot detections (known side and height), and use the refined camera. Without
    it the refinement still runs, as a check that warns."""
    edge_refine: bool = True
    """Refine marker corners by fitting their sides (see :mod:`labeltools.tracking.aruco`)."""
    prefetch: int = 3
    """Frames decoded ahead in a background thread, so that decoding the next frames
    overlaps the detection in this one (OpenCV releases the GIL in both); memory is
    bounded by this many frames. 0 decodes in the calling thread (the serial path, with
    the same poses)."""

    def __post_init__(self) -> None:
        if self.calib_max_frames is None:
            object.__setattr__(self, "calib_max_frames", max(self.calib_frames, _CALIB_MAX_FRAMES))
        checks = {
            "max_gap_ms": 0 <= self.max_gap_ms <= MAX_MS,
            "max_speed_m_s": 0 < self.max_speed_m_s < math.inf,
            "max_yaw_rate_deg_s": 0 < self.max_yaw_rate_deg_s < math.inf,
            "size_tol": 0 < self.size_tol < math.inf,
            "calib_frames": self.calib_frames >= 1,
            "calib_max_frames": self.calib_limit >= self.calib_frames,
            "roi_margin": 0 <= self.roi_margin < math.inf,
            "anchor_outlier_px": self.anchor_outlier_px is None
            or 0 < self.anchor_outlier_px < math.inf,
            "camera_motion_px": self.camera_motion_px is None
            or 0 < self.camera_motion_px < math.inf,
            "prefetch": type(self.prefetch) is int and 0 <= self.prefetch <= _MAX_PREFETCH,
        }
        # Comparisons with NaN are false, so NaN fails every check above.
        bad = [f"{k}={getattr(self, k)!r}" for k, ok in checks.items() if not ok]
        if bad:
            raise ParameterError(
                f"invalid TrackConfig value(s): {', '.join(bad)} (finite numbers; gaps "
                f"0..{MAX_MS:g} ms, limits > 0, prefetch an integer 0..{_MAX_PREFETCH})"
            )

    @property
    def calib_limit(self) -> int:
        """``calib_max_frames`` as resolved: the longest the camera fit may collect."""
        assert self.calib_max_frames is not None  # set in __post_init__
        return self.calib_max_frames


@dataclass(frozen=True)
class RobotTrack:
    """One robot's share of a tracking run of several robots (:attr:`TrackReport.robots`)."""

    id: int
    name: str | None
    n_tracked: int
    n_interpolated: int
    n_lost: int
    n_not_detected: int
    rejected: Mapping[str, int]
    median_reproj_err_px: float
    marker_height: float
    """Height of the plane its marker was mapped through."""
    marker_height_measured: float = math.nan
    marker_height_resolution: float = math.nan

    @property
    def label(self) -> str:
        return f"robot {self.id}" + (f" ({self.name})" if self.name else "")

    def summary(self, n_frames: int) -> str:
        """One line: its counts, reprojection error and measured marker height."""
        rej = ", ".join(f"{n} {k}" for k, n in sorted(self.rejected.items()) if n) or "none"
        share = 100 * self.n_tracked / n_frames if n_frames else 0.0
        line = (
            f"{self.label.capitalize()}: {self.n_tracked} tracked ({share:.1f} %), "
            f"{self.n_interpolated} interpolated, {self.n_lost} lost (not detected in "
            f"{self.n_not_detected}; rejected: {rej}); median marker reprojection error "
            f"{self.median_reproj_err_px:.2f} px"
        )
        if math.isfinite(self.marker_height_measured):
            line += (
                f"; marker height from its apparent size {self.marker_height_measured:.1f} "
                f"(resolves {self.marker_height_resolution:.1f}), mapped at "
                f"{self.marker_height:g}"
            )
        return line + "."


@dataclass(frozen=True)
class TrackReport:
    """What :func:`~labeltools.tracking.track_video` did: counts, the camera, what was
    rejected and why (a :class:`~labeltools._typing.StepReport`)."""

    source: str
    units: str
    n_frames: int
    n_tracked: int
    n_interpolated: int
    n_lost: int
    rejected: Mapping[str, int]
    """Robot detections rejected by a gate: reason -> count."""
    n_not_detected: int
    """Frames where the robot marker was not detected at all."""
    focal_px: float
    focal_estimated: bool
    tilt_deg: float
    camera_reproj_err_px: float
    """RMS reprojection error of the time-averaged anchor corners under the fitted camera."""
    median_reproj_err_px: float
    """Median over tracked frames of the robot marker's reprojection error."""
    anchors_used: tuple[int, ...]
    anchors_dropped: tuple[int, ...]
    anchors_unseen: tuple[int, ...]
    calib_frames: int
    n_roi_hits: int
    n_full_searches: int
    naive_floor: bool
    elapsed_s: float
    warnings: tuple[str, ...] = ()
    camera: Mapping[str, Any] = field(default_factory=dict)
    arena: Mapping[str, Any] = field(default_factory=dict)
    """The arena the poses are in (:func:`~labeltools.tracking.poses.arena_json`): markers
    and extent, for plots."""
    marker_height: float = math.nan
    """Height of the plane the robot marker was mapped through (arena units)."""
    marker_height_measured: float = math.nan
    """The marker height its apparent size gives (NaN without a camera model)."""
    marker_height_resolution: float = math.nan
    """Smallest error of the declared height the apparent size resolves."""
    height_estimated: bool = False
    """Whether :attr:`marker_height` is the measured one (``estimate_height``)."""
    corner_noise_px: float = math.nan
    """Per-frame scatter of the anchor corners the thresholds are tied to."""
    fit_warn_px: float = math.nan
    """Anchor-fit RMS error beyond which the run warns (from :attr:`corner_noise_px`)."""
    camera_moves: tuple[int, ...] = ()
    """Frames from which the camera was fitted again, after it moved."""
    refinement: Mapping[str, Any] = field(default_factory=dict)
    """The joint refinement of the camera over anchors and robot detections (a check, or
    used with ``refine_camera``; over the first robot's detections)."""
    robots: tuple[RobotTrack, ...] = ()
    """Per robot, with several robots (empty with one). The run's counts (``n_tracked``,
    ``n_lost``, ``rejected``, ...) are then summed over the robots (poses rows), the
    marker-height fields are the first robot's, and ``n_frames`` counts video frames."""

    @property
    def n_rows(self) -> int:
        """Rows of the poses table: frames times robots."""
        return self.n_frames * max(1, len(self.robots))

    @property
    def tracked_fraction(self) -> float:
        return self.n_tracked / self.n_rows if self.n_rows else 0.0

    def to_json(self) -> dict[str, Any]:
        """The report as JSON (stored in the poses file's metadata, copied into cards)."""
        from labeltools.tracking.poses import jsonable

        d = asdict(self)
        d["rejected"] = dict(self.rejected)
        if not self.robots:
            del d["robots"]  # one robot: the report of old, key for key
        d["tracked_fraction"] = self.tracked_fraction
        out: dict[str, Any] = jsonable(d)
        return out

    def summary(self) -> str:
        """A one-paragraph human summary (without :attr:`warnings`)."""
        rej = ", ".join(f"{n} {k}" for k, n in sorted(self.rejected.items()) if n) or "none"
        if not math.isfinite(self.focal_px):
            focal = "floor homography of the anchors (no focal length needed)"
        elif self.focal_estimated:
            focal = f"focal {self.focal_px:.1f} px (estimated from the anchors; no lens distortion)"
        else:
            focal = f"focal {self.focal_px:.1f} px (camera file)"
        tilt = f", tilt {self.tilt_deg:.1f} deg" if math.isfinite(self.tilt_deg) else ""
        fps = self.n_frames / self.elapsed_s if self.elapsed_s > 0 else math.nan
        counts = (
            f"{self.n_frames} frames from {self.source}: {self.n_tracked} tracked "
            f"({100 * self.tracked_fraction:.1f} %), {self.n_interpolated} interpolated, "
            f"{self.n_lost} lost (robot not detected in {self.n_not_detected}; rejected: {rej})."
        )
        if self.robots:
            counts = f"{self.n_frames} frames from {self.source}, {len(self.robots)} robots:\n" + (
                "\n".join(r.summary(self.n_frames) for r in self.robots)
            )
        lines = [
            counts,
            f"Camera: {focal}{tilt}, anchors {list(self.anchors_used)} "
            f"fitted over {self.calib_frames} frames with RMS reprojection error "
            f"{self.camera_reproj_err_px:.2f} px"
            + (f"; dropped {list(self.anchors_dropped)}" if self.anchors_dropped else "")
            + (f"; never seen {list(self.anchors_unseen)}" if self.anchors_unseen else "")
            + ".",
            *self._checks(),
            f"Median robot-marker reprojection error {self.median_reproj_err_px:.2f} px; "
            f"{self.n_roi_hits} ROI hits, {self.n_full_searches} full-frame searches, "
            f"{fps:.0f} frames/s."
            + (" NAIVE floor homography (marker height ignored)." if self.naive_floor else ""),
        ]
        return "\n".join(lines)

    def _checks(self) -> list[str]:
        """Summary lines of the self-checks: noise, marker height, refinement, moves."""
        out = []
        if math.isfinite(self.corner_noise_px):
            out.append(
                f"Anchor corners scatter {self.corner_noise_px:.3f} px a frame; the anchor fit "
                f"would warn beyond {self.fit_warn_px:.2f} px."
            )
        if math.isfinite(self.marker_height_measured) and not self.robots:
            used = (
                "used (estimate_height=True)"
                if self.height_estimated
                else f"the arena says {self.marker_height:g}"
            )
            out.append(
                f"Robot marker height from its apparent size: {self.marker_height_measured:.1f} "
                f"{self.units} (resolves {self.marker_height_resolution:.1f}); {used}."
            )
        r = self.refinement
        if r:
            how = "used (refine_camera=True)" if r.get("used") else "a check, not used"
            out.append(
                f"Joint refinement over anchors and robot: focal {r['focal_px']:.1f} px, k1 "
                f"{r['k1']:.3f}, moves the robot by {r['shift_median']:.3g} {self.units} "
                f"(median); {how}."
            )
        if self.camera_moves:
            out.append(f"Camera moved: fitted again from frame(s) {list(self.camera_moves)}.")
        return out
