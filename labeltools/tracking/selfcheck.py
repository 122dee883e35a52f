"""The tracker checking its own inputs: noise-tied thresholds, marker height, camera moves.

A wrong camera file, a missing distortion model or a misplaced anchor leave the anchors
fitting the camera a few tenths of a pixel to a few pixels off, against a few hundredths
on a correct rig. Fixed pixel thresholds cannot tell the two apart on every rig, so the
thresholds here are multiples of the noise measured in the video itself:
:func:`measure_noise` takes the per-frame scatter of every anchor corner around its
median (what averaging over frames reduces) and adds :data:`CORNER_BIAS_PX` (what it does
not: edge blur, print and detector bias).

:func:`estimate_height` recovers the robot marker's height from its apparent size: a
pinhole camera at height ``C`` maps the marker through the plane ``z = h`` at
``(C - h) / C`` times its floor-mapped size, so one known side gives ``h``.

:class:`MotionMonitor` checks every anchor in every frame against where the fitted camera
puts it: one anchor off is a moved anchor (a warning); most of them off is a moved camera
(the tracker fits the camera again from that frame on).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from labeltools._typing import FloatArray
from labeltools.arena import ArenaSpec
from labeltools.errors import TrackingError
from labeltools.tracking.aruco import ArucoDetector
from labeltools.tracking.config import TrackConfig
from labeltools.tracking.homography import CameraModel, PlaneMap
from labeltools.tracking.kernels import marker_pose
from labeltools.tracking.refine import Refinement

__all__ = [
    "CORNER_BIAS_PX",
    "FitNoise",
    "HeightEstimate",
    "MotionMonitor",
    "SelfCheck",
    "estimate_height",
    "measure_noise",
    "robot_not_found",
]

#: Corner error averaging over frames does not remove (px). Rendered sessions with correct
#: inputs leave the anchor fit 0.04-0.12 px RMS; wrong ones 0.5-2 px.
CORNER_BIAS_PX = 0.05
#: The anchor fit is suspect beyond this many times :attr:`FitNoise.fit_px` (0.3 px at the
#: bias floor, against 0.12 px for the worst correct fit measured).
FIT_WARN_K = 6.0
#: An anchor is an outlier of the fit beyond this many times :attr:`FitNoise.fit_px`.
OUTLIER_K = 20.0
#: With one anchor left out, the others must fit within this many times the noise.
REST_K = 3.0
#: An anchor has moved beyond this many times :attr:`FitNoise.single_px` (plus twice its
#: fit residual, and at least :data:`MIN_DRIFT_PX`).
DRIFT_K = 10.0
#: The smallest drift (px) taken as a move: the anchors are counted by a quicker detector
#: (no corner refinement), whose centres lie up to 0.4 px from the fitted camera's on
#: correct rendered sessions; a 0.5 deg tip of a 560 px camera moves them 5 px.
MIN_DRIFT_PX = 1.0
#: Consecutive frames an anchor (or most of them) must be off before it counts as moved.
MOVE_FRAMES = 3
#: The refinement check warns when it moves the robot by more than this (metres).
REFINE_WARN_M = 0.001
#: Relative marker-size error the corner bias alone explains (fraction of the side in px).
_SIDE_BIAS_K = 1.0
#: Height errors below this many standard errors are not reported.
_HEIGHT_K = 3.0


@dataclass(frozen=True)
class FitNoise:
    """Corner noise measured in the calibration frames, and the thresholds it implies."""

    frame_px: float
    """Robust per-frame scatter of an anchor corner around its median (px)."""
    n_samples: int
    """Median number of frames per anchor the medians are taken over."""

    @property
    def fit_px(self) -> float:
        """Expected RMS error of a median corner under a correct camera (px)."""
        med = 1.2533 * self.frame_px / math.sqrt(max(self.n_samples, 1))
        return math.hypot(CORNER_BIAS_PX, med)

    @property
    def single_px(self) -> float:
        """Expected error of one frame's corner (px)."""
        return math.hypot(CORNER_BIAS_PX, self.frame_px)

    @property
    def warn_px(self) -> float:
        """Anchor-fit RMS error (px) beyond which the camera or the anchors are suspect."""
        return FIT_WARN_K * self.fit_px

    @property
    def rest_px(self) -> float:
        """How well (RMS px) the other anchors must fit for one to be left out: a wrong
        focal length fits three anchors better than four, but not this well."""
        return REST_K * self.fit_px

    @property
    def outlier_px(self) -> float:
        """Per-anchor error (px) beyond which an anchor is tried as the misplaced one."""
        return OUTLIER_K * self.fit_px

    def drift_px(self, anchor_err_px: float) -> float:
        """How far (px) an anchor with this fit residual may be found from its projection."""
        return max(MIN_DRIFT_PX, DRIFT_K * self.single_px + 2.0 * anchor_err_px)

    def describe(self) -> str:
        return (
            f"corner noise {self.frame_px:.3f} px a frame over {self.n_samples} frames: a "
            f"correct camera fits the anchors to about {self.fit_px:.2f} px"
        )


def measure_noise(samples: Mapping[int, Sequence[FloatArray]]) -> FitNoise:
    """The corner noise of per-anchor (4, 2) corner samples (at least 3 of an anchor)."""
    scatter: list[FloatArray] = []
    counts = [len(v) for v in samples.values() if len(v)]
    for v in samples.values():
        if len(v) >= 3:
            a = np.stack([np.asarray(c, dtype=np.float64).reshape(4, 2) for c in v])
            scatter.append(np.median(np.abs(a - np.median(a, axis=0)), axis=0).ravel())
    frame = 1.4826 * float(np.median(np.concatenate(scatter))) if scatter else 0.0
    return FitNoise(frame_px=frame, n_samples=int(np.median(counts)) if counts else 1)


@dataclass(frozen=True)
class HeightEstimate:
    """The robot marker's height as its apparent size says (units of the arena)."""

    height: float
    resolution: float
    """Smallest height error the data resolves (``_HEIGHT_K`` standard errors, bias
    included)."""
    n: int
    """Detections it was measured from."""

    def disagrees(self, declared: float) -> bool:
        return abs(self.height - declared) > self.resolution


def estimate_height(
    corners: FloatArray, camera: CameraModel, *, size: float, noise: FitNoise
) -> HeightEstimate | None:
    """The marker plane's height from robot corners (n, 4, 2), side ``size`` known.

    Returns None without detections, or with a camera not above the floor.
    """
    c = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    cam_z = float(camera.position[2])
    if not len(c) or not cam_z > 0:
        return None
    floor = camera.image_to_plane(c.reshape(-1, 2), 0.0).reshape(-1, 4, 2)
    side0 = marker_pose(floor, yaw_offset=0.0, offset_x=0.0, offset_y=0.0)[4]
    h = cam_z * (1.0 - size / side0)
    h = h[np.isfinite(h)]
    if not len(h):
        return None
    est = float(np.median(h))
    stat = 1.2533 * 1.4826 * float(np.median(np.abs(h - est))) / math.sqrt(len(h))
    edges = np.roll(c, -1, axis=1) - c
    side_px = float(np.median(np.hypot(edges[..., 0], edges[..., 1])))
    bias = (cam_z - est) * _SIDE_BIAS_K * noise.fit_px / max(side_px, 1.0)
    return HeightEstimate(height=est, resolution=_HEIGHT_K * math.hypot(stat, bias), n=len(h))


@dataclass
class _AnchorTrack:
    run: int = 0
    """Consecutive checks off."""
    moved_at: int | None = None
    max_px: float = 0.0


@dataclass
class MotionMonitor:
    """Every anchor against where the fitted camera puts it, frame by frame."""

    expected: Mapping[int, FloatArray]
    """Expected image centre per anchor."""
    limit_px: Mapping[int, float]
    checked: int = 0
    off_frames: int = 0
    camera_run: int = 0
    camera_run_start: int = 0
    anchors: dict[int, _AnchorTrack] = field(default_factory=dict)

    def add(self, i: int, centres: Mapping[int, FloatArray]) -> int | None:
        """Check frame ``i``'s anchor centres; the frame the camera moved at, once sure."""
        off: list[int] = []
        seen = 0
        for aid, c in centres.items():
            if aid not in self.expected:
                continue
            seen += 1
            d = float(np.hypot(*(np.asarray(c) - self.expected[aid])))
            t = self.anchors.setdefault(aid, _AnchorTrack())
            if d > self.limit_px[aid]:
                off.append(aid)
                t.run += 1
                t.max_px = max(t.max_px, d)
                if t.run == MOVE_FRAMES and t.moved_at is None:
                    t.moved_at = i - MOVE_FRAMES + 1
            else:
                t.run = 0
        if not seen:
            return None
        self.checked += 1
        self.off_frames += bool(off)
        # The camera moved when most of the visible anchors (at least 2) moved together.
        if len(off) >= 2 and 2 * len(off) > seen:
            if self.camera_run == 0:
                self.camera_run_start = i
            self.camera_run += 1
            if self.camera_run >= MOVE_FRAMES:
                return self.camera_run_start
        else:
            self.camera_run = 0
        return None

    def moved_anchors(self) -> dict[int, tuple[int, float]]:
        """Anchors that moved on their own: id -> (first frame off, largest offset px)."""
        return {
            aid: (t.moved_at, t.max_px)
            for aid, t in sorted(self.anchors.items())
            if t.moved_at is not None
        }


# ----------------------------------------------------------------------------- messages


@dataclass(frozen=True)
class SelfCheck:
    """What a finished tracking run knows about its inputs, as warnings."""

    arena: ArenaSpec
    camera_file: bool
    cfg: TrackConfig
    source: str
    geom: PlaneMap
    """The first camera fit."""
    noise: FitNoise
    height: HeightEstimate | None
    unseen: tuple[int, ...]
    image_size: tuple[int, int]
    moves: list[tuple[int, bool]]
    """(frame, fitted again) per camera move."""
    refit_errors: tuple[str, ...] = ()
    anchor_moves: Mapping[int, tuple[int, float]] = field(default_factory=dict)
    refinement: Refinement | None = None
    label: str = ""
    """Which robot ``arena.robot`` is, with several (``robot 8``): starts its messages."""

    def warnings(self, size_ratio: FloatArray, rejected: Mapping[str, int]) -> list[str]:
        """The warnings, from the kept detections' size ratios (mapped / declared side).

        Raises:
            TrackingError: every detection of the robot marker was rejected.
        """
        arena = self.arena
        size = self.size_warning(size_ratio, rejected)
        fit = self._fit()
        if size and fit:
            size += " (or it follows from the poor camera fit below)"
        out = [w for w in (size, fit) if w]
        out += self._unseen()
        if self.geom.dropped_anchors:
            out.append(
                f"anchor(s) {list(self.geom.dropped_anchors)} left out of the camera fit: "
                f"their corners are off by more than {self._outlier_px():.2f} px where the "
                "others fit; check their positions in "
                f"{arena.source or 'the arena file'}"
            )
        out += self._moves()
        refine = self._refinement()
        if refine:
            out.append(refine)
        return out

    def size_warning(self, size_ratio: FloatArray, rejected: Mapping[str, int]) -> str | None:
        """The robot marker's own check: its mapped size against the declared size and
        height (``arena.robot``'s).

        Raises:
            TrackingError: every detection of the robot marker was rejected.
        """
        cfg = self.cfg
        who = f"{self.label}: " if self.label else ""
        if not len(size_ratio):
            raise TrackingError(
                f"{who}every detection of the robot marker in {self.source} was rejected "
                f"({dict(rejected)}); check [robot] size and height in the arena file, or "
                f"relax max_speed_m_s={cfg.max_speed_m_s:g} or max_yaw_rate_deg_s="
                f"{cfg.max_yaw_rate_deg_s:g}"
            )
        size = self._size(size_ratio)
        return f"{who}{size}" if size else None

    def _refinement(self) -> str | None:
        r = self.refinement
        per_m = {"m": 1.0, "mm": 1000.0}[self.arena.units]
        if r is None:
            return None
        units = self.arena.units
        if not self.refinement_fits(r):
            if not self.cfg.refine_camera:
                return None  # the robot, not the camera, disagrees: the size check says so
            return (
                "the camera refined over the anchors and the robot marker fits the anchors "
                f"to {r.anchor_rms_after:.2f} px only (beyond {self.noise.warn_px:.2f} px), "
                "so it was not used: the robot marker's size or height is more likely wrong "
                "than the camera"
            )
        if self.cfg.refine_camera or not r.shift_median > REFINE_WARN_M * per_m:
            return None
        return (
            "refining the camera over the anchors and the robot marker (known side and "
            f"height) moves the robot by {r.shift_median:.3g} {units} (median): focal "
            f"{r.focal_before:.1f} -> {r.focal:.1f} px, k1 {r.k1_before:.3f} -> {r.k1:.3f}, "
            f"anchor RMS {r.anchor_rms_before:.2f} -> {r.anchor_rms_after:.2f} px, marker RMS "
            f"{r.robot_rms_before:.2f} -> {r.robot_rms_after:.2f} px; the camera "
            + ("file" if self.camera_file else "model (no camera file)")
            + " is likely off: check it, or pass refine_camera=True to use the refined camera"
        )

    def refinement_fits(self, r: Refinement) -> bool:
        """Whether the refined camera still fits the anchors (else it is not used)."""
        return r.anchor_rms_after <= self.noise.warn_px

    def _outlier_px(self) -> float:
        return self.cfg.anchor_outlier_px or self.noise.outlier_px

    def _size(self, size_ratio: FloatArray) -> str | None:
        robot, units = self.arena.robot, self.arena.units
        h = self.height
        if self.cfg.naive_floor:
            return None
        if h is None:
            ratio = float(np.median(size_ratio))
            if abs(ratio - 1.0) <= 0.05:
                return None
            return (
                f"the robot marker measures {ratio * robot.size:.1f} {units} across but the "
                f"arena says {robot.size:g}; check [robot] size and height"
            )
        if self.cfg.estimate_height or not h.disagrees(robot.height):
            return None
        return (
            f"the robot marker's apparent size puts it {h.height:.1f} {units} above the "
            f"floor, not the {robot.height:g} of [robot] height (the size resolves "
            f"{h.resolution:.1f} {units}); check [robot] height and size in "
            f"{self.arena.source or 'the arena file'}, or pass estimate_height=True to use "
            "the measured height"
        )

    def _fit(self) -> str | None:
        g, noise = self.geom, self.noise
        if not g.reproj_err_px > noise.warn_px:
            return None
        causes = (
            "a camera file that is not this camera's (focal length, distortion)"
            if self.camera_file
            else "lens distortion (there is no camera file, so none is modelled)"
        )
        return (
            f"the anchors fit the camera poorly: RMS reprojection error "
            f"{g.reproj_err_px:.2f} px where the {noise.describe()} (warning beyond "
            f"{noise.warn_px:.2f} px); likely {causes} or an anchor placed differently "
            f"from {self.arena.source or 'the arena file'}; check them, or pass "
            "refine_camera=True"
        )

    def _unseen(self) -> list[str]:
        if not self.unseen:
            return []
        w, h = self.image_size
        where: dict[str, list[int]] = {"in": [], "cut": [], "out": []}
        for aid in self.unseen:
            a = self.arena.anchor(aid)
            assert a is not None
            cam = self.geom.camera
            px = (
                cam.project(a.corners())
                if cam is not None
                else self.geom.to_image(a.corners()[:, :2])
            )
            inside = (px[:, 0] >= 0) & (px[:, 0] <= w - 1) & (px[:, 1] >= 0) & (px[:, 1] <= h - 1)
            where["in" if inside.all() else "out" if not inside.any() else "cut"].append(aid)
        out = []
        if where["in"]:
            out.append(
                f"anchor(s) {where['in']} never seen while fitting the camera although it "
                f"puts them inside the image; check their ids ({self.arena.dictionary}) "
                f"in {self.arena.source or 'the arena file'} and that nothing covers them"
            )
        if where["cut"]:
            out.append(
                f"anchor(s) {where['cut']} never seen: the fitted camera puts them across "
                "the image border (partly out of view); move the camera or the anchor"
            )
        if where["out"]:
            out.append(
                f"anchor(s) {where['out']} never seen: the fitted camera puts them outside "
                "the image; move the camera or the anchor to use them"
            )
        return out

    def _moves(self) -> list[str]:
        out = []
        for frame, refit in self.moves:
            out.append(
                f"the camera moved at frame {frame} (most anchors left the places its fit "
                "puts them): "
                + (
                    "it was fitted again from there"
                    if refit
                    else "it could not be fitted again, so the poses from there are lost"
                )
            )
        out += [f"fitting the moved camera failed at {e}" for e in self.refit_errors]
        for aid, (frame, px) in self.anchor_moves.items():
            out.append(
                f"anchor {aid} moved at frame {frame} (found up to {px:.1f} px from where "
                "the fitted camera puts it, while the others stayed); the poses do not "
                "depend on it once the camera is fitted, but fix it before the next recording"
            )
        return out


def robot_not_found(arena: ArenaSpec, n_frames: int, source: str, det: ArucoDetector) -> str:
    """The error when the robot marker was never detected, saying what was seen instead."""
    robot = arena.robot
    seen = []
    if det.other_ids:
        ids = ", ".join(f"{i} ({k} searches)" for i, k in sorted(det.other_ids.items()))
        seen.append(f"markers of other ids: {ids}")
    if det.full_searches:
        seen.append(
            f"{det.undecoded / det.full_searches:.1f} square shapes a frame that did not "
            "decode as markers (a blurred, out-of-focus, overexposed or too small marker "
            "looks like this)"
        )
    what = "; seen instead: " + "; ".join(seen) if seen else ""
    return (
        f"the robot marker (id {robot.id}, {arena.dictionary}) was not detected in any of "
        f"the {n_frames} frames of {source}{what}; check [robot] id in "
        f"{arena.source or 'the arena file'}, that the marker is in view, and the focus "
        "and exposure"
    )
