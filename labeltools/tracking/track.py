"""Robot pose per overhead frame: the tracking loop, gating, gap filling.

:func:`track_video` streams frames (a video file or a directory of images, see
:mod:`labeltools.tracking.frames`) once:

1. **Camera fit.** For the first ``calib_frames`` frames (longer while an anchor has
   been seen too rarely) every frame is searched in full; anchor corners are collected
   and the per-corner medians give one time-averaged observation per anchor. The static
   camera's pose is fitted to them (solvePnP + LM refinement; the focal length is
   self-calibrated first when there is no camera file) and kept until the camera moves.
   Only small per-frame detection records are buffered meanwhile, never frames.
2. **Tracking.** The robot marker is searched in a region of interest around its
   predicted position, falling back to the full frame when it is not found there; the
   anchors are re-detected in small ROIs around their known image positions (for
   ``n_anchors``, and checked one by one, :class:`~labeltools.tracking.selfcheck.
   MotionMonitor`: when most of them moved, so did the camera, and step 1 starts again
   from that frame). An occluded anchor costs nothing: the camera pose is already known.
3. **Poses.** The robot corners are mapped through the homography of the marker's own
   plane z = height (:meth:`~labeltools.tracking.homography.CameraModel.image_to_plane`);
   position is the centre of the mapped corners (plus the arena's offset), yaw the
   direction of the mapped marker x-axis plus ``yaw_offset``.
4. **Gating and gaps.** Detections whose mapped size disagrees with the arena, or that
   imply a speed / yaw rate above the limits, are rejected; gaps up to ``max_gap_ms``
   between tracked frames are linearly interpolated (yaw along the shortest arc) and
   marked ``interpolated``; everything else is ``lost`` with a NaN pose.

Steps 1 and 2 are the :class:`_Tracker`, one :meth:`~_Tracker.step` per frame; steps 3
and 4 are functions of the arrays it recorded (:mod:`labeltools.tracking.robots`).

An arena of several robots (``[[robot]]`` tables) has every robot's marker searched in
step 2 (each near its own prediction; the full-frame search when any is missing) and
steps 3 and 4 run per robot, each through the plane of its own height with its own gates
and gaps; the poses table then has a ``robot`` column and one row per robot per frame.
Before step 3 the run checks itself (:mod:`labeltools.tracking.selfcheck`): the marker
height its apparent size gives, and a joint refinement of the camera over anchors and
robot (:mod:`labeltools.tracking.refine`); ``estimate_height`` and ``refine_camera`` use
them.
"""

from __future__ import annotations

import array
import contextlib
import dataclasses
import math
import time
from collections.abc import Callable, Generator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, TypeAlias, cast

import numpy as np
import numpy.typing as npt

from labeltools._threads import decode_split, opencv_threads
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike, UInt8Array
from labeltools.arena import (
    ArenaSpec,
    CameraSpec,
    load_arena,
    load_camera,
)
from labeltools.errors import InputError, TrackingError
from labeltools.tracking.aruco import ArucoDetector, Detection, marker_side_px, roi_around
from labeltools.tracking.config import TrackConfig, TrackReport
from labeltools.tracking.frames import iter_frames, read_times_csv
from labeltools.tracking.homography import PlaneMap, fit_plane_map
from labeltools.tracking.poses import arena_json
from labeltools.tracking.refine import Refinement
from labeltools.tracking.robots import (
    Measured,
    RobotRun,
    multi_poses_table,
    robot_track,
    run_robot,
    summed_rejections,
)
from labeltools.tracking.segments import (
    Segments,
    at_height,
    choose_cameras,
    marker_height,
    plane_height,
)
from labeltools.tracking.selfcheck import (
    FitNoise,
    MotionMonitor,
    SelfCheck,
    measure_noise,
    robot_not_found,
)

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["Status", "track_video"]

Status: TypeAlias = Literal["tracked", "interpolated", "lost"]
ProgressFn: TypeAlias = Callable[[int], None]

_UNIT_PER_M = {"m": 1.0, "mm": 1000.0}


# ----------------------------------------------------------------------------- tracking


@dataclass
class _Buffers:
    """Per-frame records in compact typed arrays: 74 bytes a frame, never an image."""

    ts: array.array[int] = field(default_factory=lambda: array.array("q"))
    corners: list[array.array[float]] = field(default_factory=list)
    """Per robot (the arena's order), 8 values per frame (its marker's corners), NaN where
    it was not found."""
    n_anchors: array.array[int] = field(default_factory=lambda: array.array("h"))


_NO_CORNERS = [math.nan] * 8
#: Frames between full searches for anchors not seen yet, while fitting the camera.
_FULL_EVERY = 10


class _Anchors:
    """Where each anchor is expected in the image: its centre and its ROI's half side."""

    def __init__(self) -> None:
        self.px: dict[int, FloatArray] = {}
        self.half: dict[int, float] = {}

    def seen(self, aid: int, d: Detection) -> None:
        """Expect the anchor where it was just detected."""
        self.px[aid] = d.centre
        self.half[aid] = 0.75 * d.side_px + 10.0

    def expect(self, geom: PlaneMap) -> None:
        """From now on, expect the anchors where the fitted camera puts them."""
        self.px.clear()
        self.half.clear()
        for i, proj in geom.anchor_img.items():
            self.px[i] = proj.mean(axis=0)
            self.half[i] = 0.75 * marker_side_px(proj) + 10.0

    def find(
        self, frame: UInt8Array, detector: ArucoDetector, *, refine: bool | None
    ) -> dict[int, Detection]:
        """The anchors detected in the ROIs around where they are expected."""
        here: dict[int, Detection] = {}
        for aid, centre in self.px.items():
            roi = roi_around(centre, self.half[aid], frame.shape)
            for d in detector.detect(frame, roi, refine=refine):
                if d.id == aid:
                    here[aid] = d
                    break
        return here


class _Robot:
    """The robot marker's last detection and its image velocity (px a frame), for the ROI."""

    def __init__(self) -> None:
        self.last_i: int | None = None
        self.last_c: FloatArray | None = None
        self.vel = np.zeros(2)

    def predicted(self, i: int) -> FloatArray | None:
        """Where the marker centre should be in frame ``i`` (None before the first sighting)."""
        if self.last_i is None or self.last_c is None:
            return None
        out: FloatArray = self.last_c.mean(axis=0) + self.vel * (i - self.last_i)
        return out

    def roi_half(self, i: int, margin: float) -> float | None:
        """Half side (px) of the ROI to search in frame ``i`` (None: not seen recently)."""
        if self.last_c is None or self.last_i is None or i - self.last_i > 10:
            return None
        return (
            marker_side_px(self.last_c) * (0.75 + margin)
            + float(np.hypot(*self.vel)) * (i - self.last_i)
            + 4.0
        )

    def update(self, found: Detection | None, i: int) -> None:
        if found is None:
            return
        c = found.corners
        if self.last_c is not None and self.last_i is not None and i - self.last_i <= 3:
            self.vel = (c.mean(axis=0) - self.last_c.mean(axis=0)) / (i - self.last_i)
        else:
            self.vel = np.zeros(2)
        self.last_c, self.last_i = c, i


class _Calibration:
    """Anchor corners collected for the camera fit: every ``stride``-th frame, per anchor."""

    def __init__(self, anchor_ids: set[int], cfg: TrackConfig) -> None:
        self.corners: dict[int, list[FloatArray]] = {i: [] for i in anchor_ids}
        self.n = 0
        """Frames seen so far."""
        self.stride = max(1, min(5, cfg.calib_frames // 10))
        self.min_obs = max(1, min(20, cfg.calib_frames // (2 * self.stride)))
        self.cfg = cfg

    @property
    def sampling(self) -> bool:
        """Whether this frame's anchor corners are kept (and so worth refining)."""
        return self.n % self.stride == 0

    def ready(self) -> bool:
        """Enough frames, and every anchor in view seen often enough (or two, at the
        longest). An anchor not seen at all in ``calib_frames`` frames is out of view (or
        not there): it is not waited for."""
        seen = [len(v) for v in self.corners.values() if v]
        return (
            self.n >= self.cfg.calib_frames
            and bool(seen)
            and (
                min(seen) >= self.min_obs
                or (
                    self.n >= self.cfg.calib_limit
                    and sum(1 for s in seen if s >= min(self.min_obs, 3)) >= 2
                )
            )
        )

    def medians(self) -> dict[int, FloatArray]:
        return {i: np.median(np.stack(v), axis=0) for i, v in self.corners.items() if v}

    def unseen(self) -> tuple[int, ...]:
        return tuple(sorted(i for i, v in self.corners.items() if not v))


def _anchor_checker(arena: ArenaSpec, geom: PlaneMap) -> ArucoDetector:
    """A detector for counting the anchors where the camera puts them (no refinement)."""
    sides = [marker_side_px(c) for c in geom.anchor_img.values()]
    win = int(np.clip(0.5 * float(np.median(sides)), 7, 51)) if sides else None
    return ArucoDetector(
        arena.dictionary, [a.id for a in arena.anchors], edge_refine=False, threshold_window=win
    )


def _pick(cands: list[Detection], predicted: FloatArray | None) -> Detection | None:
    if not cands:
        return None
    if predicted is None or len(cands) == 1:
        return max(cands, key=lambda d: d.side_px)
    return min(cands, key=lambda d: float(np.hypot(*(d.centre - predicted))))


class _Tracker:
    """Steps 1 and 2 of :func:`track_video`, one :meth:`step` per frame.

    Until the camera is fitted every frame feeds the calibration; afterwards the
    anchors are only counted (a quicker detector) and checked for drift. The robot is
    searched near its prediction first, in the full frame when not found there.
    """

    def __init__(
        self, arena: ArenaSpec, camera: CameraSpec | None, cfg: TrackConfig, source: str
    ) -> None:
        self.arena = arena
        self.camera = camera
        self.cfg = cfg
        self.source = source
        self.detector = ArucoDetector(
            arena.dictionary, arena.known_ids(), edge_refine=cfg.edge_refine
        )
        self.anchor_ids = {a.id for a in arena.anchors}
        self.robot_ids = [r.id for r in arena.robots]
        self.buf = _Buffers(corners=[array.array("d") for _ in arena.robots])
        self.calib = _Calibration(self.anchor_ids, cfg)
        self.anchors = _Anchors()
        self.robots = [_Robot() for _ in arena.robots]
        """Each robot's own ROI state (last sighting, image velocity)."""
        self.geom: PlaneMap | None = None
        self.segments: list[tuple[int, PlaneMap | None]] = [(0, None)]
        """(first frame, camera fit) from the start and after every camera move; None
        where fitting the camera again failed."""
        self.monitor: MotionMonitor | None = None
        self.noise: FitNoise | None = None
        """The corner noise of the first camera fit."""
        self.anchor_moves: dict[int, tuple[int, float]] = {}
        self.calib_frames = 0
        self.medians: dict[int, dict[int, FloatArray]] = {}
        """The anchor corners each segment's camera was fitted to, by its first frame."""
        self.unseen: tuple[int, ...] = ()
        """Anchors never seen while fitting the camera the first time."""
        self.refit_errors: list[str] = []
        self.checker: ArucoDetector | None = None
        self.image_size: tuple[int, int] | None = None
        self.n_roi = 0
        self.n_full = 0
        self.since_full = _FULL_EVERY

    def step(self, i: int, ts: int, frame: UInt8Array) -> None:
        if self.image_size is None:
            self.image_size = (int(frame.shape[1]), int(frame.shape[0]))
        self.buf.ts.append(ts)
        predicted = [r.predicted(i) for r in self.robots]
        found: list[Detection | None] = [None] * len(self.robots)
        here: dict[int, Detection] = {}
        # Anchors are static: look for each where it was (or where the camera puts it).
        if self.cfg.roi:
            # Once the camera is fitted the anchors are only counted (quicker detector).
            # While calibrating, refine (and keep) the anchor corners every stride-th
            # frame only: their per-corner median needs a few dozen, not every frame.
            sample = self.geom is None and self.calib.sampling
            detector = self.detector if self.checker is None else self.checker
            here = self.anchors.find(frame, detector, refine=None if sample else False)
            found = [self._robot_near(frame, i, k, p) for k, p in enumerate(predicted)]
        if self._needs_full_search(found):
            found = self._full_search(frame, here, found, predicted)
        else:
            self.since_full += 1
        if self.geom is None:
            self._calibrate(here)
        elif self.monitor is not None:
            moved = self.monitor.add(i, {aid: d.centre for aid, d in here.items()})
            if moved is not None:
                self._camera_moved(moved)
        self.buf.n_anchors.append(len(here))
        for k, f in enumerate(found):
            self.buf.corners[k].extend(_NO_CORNERS if f is None else f.corners.ravel().tolist())
            self.robots[k].update(f, i)

    def _robot_near(
        self, frame: UInt8Array, i: int, k: int, predicted: FloatArray | None
    ) -> Detection | None:
        """Robot ``k``'s marker in the ROI around its prediction, if it is there."""
        half = self.robots[k].roi_half(i, self.cfg.roi_margin)
        if predicted is None or half is None:
            return None
        roi = roi_around(predicted, half, frame.shape)
        dets = self.detector.detect(frame, roi)
        found = _pick([d for d in dets if d.id == self.robot_ids[k]], predicted)
        if found is not None:
            self.n_roi += 1
        return found

    def _needs_full_search(self, found: list[Detection | None]) -> bool:
        unseen_anchor = self.geom is None and len(self.anchors.px) < len(self.anchor_ids)
        return (
            any(f is None for f in found)
            or (unseen_anchor and self.since_full >= _FULL_EVERY)
            or not self.cfg.roi
        )

    def _full_search(
        self,
        frame: UInt8Array,
        here: dict[int, Detection],
        found: list[Detection | None],
        predicted: list[FloatArray | None],
    ) -> list[Detection | None]:
        """Search the whole frame: anchors not found yet go into ``here``; each robot's
        marker is returned (searched for where ``found`` has None)."""
        dets = self.detector.detect(frame)
        self.n_full += 1
        self.since_full = 0
        for d in dets:
            if d.id in self.anchor_ids and d.id not in here:
                here[d.id] = d
        return [
            _pick([d for d in dets if d.id == rid], p) if f is None else f
            for rid, f, p in zip(self.robot_ids, found, predicted, strict=True)
        ]

    def _calibrate(self, here: Mapping[int, Detection]) -> None:
        cal = self.calib
        for aid, d in here.items():
            if cal.sampling:
                cal.corners[aid].append(d.corners)
            self.anchors.seen(aid, d)
        cal.n += 1
        if cal.ready():
            self._fit_segment()

    def _camera_moved(self, frame: int) -> None:
        """The camera moved at ``frame``: collect the anchors again and fit it again."""
        assert self.monitor is not None
        own = self.monitor.moved_anchors().items()
        self.anchor_moves.update({a: v for a, v in own if v[0] < frame})
        self.segments.append((frame, None))
        self.geom = self.checker = self.monitor = None
        self.calib = _Calibration(self.anchor_ids, self.cfg)

    def _fit_segment(self) -> None:
        """Fit the camera of the current segment; a failed re-fit leaves it None."""
        start, _ = self.segments[-1]
        try:
            g = self.fit()
        except TrackingError as e:
            if len(self.segments) == 1:
                raise
            self.refit_errors.append(f"frame {start}: {e}")
            # Keep counting anchors with the old fit, but map no pose through it.
            self.geom = next(g for _, g in reversed(self.segments) if g is not None)
            self.checker = _anchor_checker(self.arena, self.geom)
            return
        if len(self.segments) == 1:
            self.unseen = self.calib.unseen()
            self.calib_frames = self.calib.n
        self.segments[-1] = (start, g)
        self.medians[start] = self.calib.medians()
        self.geom = g
        self.checker = _anchor_checker(self.arena, g)
        errs = g.camera.anchor_err_px if g.camera is not None else {}
        noise = self.noise
        assert noise is not None
        fixed = self.cfg.camera_motion_px
        self.monitor = MotionMonitor(
            expected={i: p.mean(axis=0) for i, p in g.anchor_img.items()},
            limit_px={
                i: fixed if fixed is not None else noise.drift_px(errs.get(i, g.reproj_err_px))
                for i in g.anchor_img
            },
        )

    def fit(self) -> PlaneMap:
        """Fit the camera to the anchor corners collected so far."""
        assert self.image_size is not None
        arena, cam, size = self.arena, self.camera, self.image_size
        medians = self.calib.medians()
        if not medians:
            raise TrackingError(
                f"no anchor marker (ids {sorted(self.anchor_ids)}, {arena.dictionary}) was "
                f"detected in the first {self.calib.n} frames of {self.source}; check the "
                f"dictionary and the ids in {arena.source or 'the arena file'} against the "
                "printed markers"
            )
        if (
            cam is not None
            and cam.image_width
            and cam.image_height
            and (cam.image_width, cam.image_height) != size
        ):
            raise TrackingError(
                f"the camera file is for {cam.image_width}x{cam.image_height} images but "
                f"{self.source} is {size[0]}x{size[1]}; use the calibration of this "
                "camera mode (or scale camera_matrix)"
            )
        noise = measure_noise(self.calib.corners)
        if self.noise is None:
            self.noise = noise
        cfg = self.cfg
        g = fit_plane_map(
            medians,
            arena,
            camera=cam,
            image_size=size,
            naive_floor=cfg.naive_floor,
            min_tilt_deg=cfg.min_tilt_deg,
            outlier_px=cfg.anchor_outlier_px or noise.outlier_px,
            rest_px=None if cfg.anchor_outlier_px else noise.rest_px,
            source=self.source,
            need_camera=cfg.estimate_height or cfg.refine_camera,
        )
        self.anchors.expect(g)
        return g

    def finish(self) -> list[tuple[int, PlaneMap | None]]:
        """The camera fits once every frame was seen (the last fitted now if it was not
        yet): (first frame, fit) per segment between camera moves."""
        if self.geom is None:
            if not self.buf.ts:
                raise InputError(f"{self.source} has no frames")
            self._fit_segment()
        if self.monitor is not None:
            self.anchor_moves.update(self.monitor.moved_anchors())
        return self.segments


def _track_frames(
    tracker: _Tracker,
    frames: Generator[tuple[int, int, UInt8Array], None, None],
    progress: ProgressFn | None,
) -> None:
    """Feed every frame to ``tracker``; ``progress`` hears of every 10 frames."""
    pending = 0
    # Closed on any error in the loop too, so the frame reader thread stops at once.
    with contextlib.closing(frames):
        for i, ts, frame in frames:
            tracker.step(i, ts, frame)
            pending += 1
            if progress is not None and pending >= 10:
                progress(pending)
                pending = 0
    if progress is not None and pending:
        progress(pending)


def _track_video_frames(
    tracker: _Tracker,
    video: PathLike,
    times: IntArray | None,
    times_source: str,
    progress: ProgressFn | None,
) -> None:
    """Decode ``video`` and feed its frames to ``tracker``, the decoder and the detection
    each on half of OpenCV's threads (see :func:`~labeltools._threads.decode_split`):
    with every core each, they mostly wait for each other."""
    decode_threads, cv_threads = decode_split()
    stream = iter_frames(
        video,
        times=times,
        times_source=times_source,
        prefetch=tracker.cfg.prefetch,
        grey=True,
        decode_threads=decode_threads,
    )
    with opencv_threads(cv_threads):
        _track_frames(tracker, stream, progress)


# ----------------------------------------------------------------------------- poses


def _load_inputs(
    arena: ArenaSpec | PathLike, camera: CameraSpec | PathLike | None
) -> tuple[ArenaSpec, CameraSpec | None]:
    a = arena if isinstance(arena, ArenaSpec) else load_arena(arena)
    c = camera if camera is None or isinstance(camera, CameraSpec) else load_camera(camera)
    return a, c


def track_video(
    video: PathLike,
    arena: ArenaSpec | PathLike,
    *,
    camera: CameraSpec | PathLike | None = None,
    times: IntArray | PathLike | None = None,
    config: TrackConfig | None = None,
    progress: ProgressFn | None = None,
) -> tuple[pd.DataFrame, TrackReport]:
    """Track the robot marker through an overhead video (or a directory of frames).

    Args:
        video: a video file, or a directory of images sorted by name (numeric stems are
            timestamps in ns).
        arena: an :class:`~labeltools.arena.ArenaSpec` or the path of an arena TOML file.
        camera: a :class:`~labeltools.arena.CameraSpec` or camera file; without it the
            focal length is estimated from the anchors (no lens distortion).
        times: per-frame timestamps (ns), or a CSV ``frame,timestamp_ns``.
        config: tuning; see :class:`~labeltools.tracking.TrackConfig`. Its ``prefetch``
            frames are decoded ahead in a thread while this one detects markers (0:
            serially); the results are the same either way. FFmpeg decodes on half of
            OpenCV's threads (``cv2.getNumThreads()``, every core unless set lower) and
            the detection runs on the other half (restored afterwards).
        progress: called with the number of frames processed since its last call.

    Returns:
        ``(poses, report)``: one row per frame with ``frame_index, timestamp_ns, x, y,
        yaw, status, reproj_err_px, marker_px, n_anchors`` (NaN pose where lost; units
        of the arena, in ``poses.attrs["units"]``; the arena as
        :func:`~labeltools.tracking.poses.arena_json` in ``poses.attrs["arena"]``), and a
        :class:`~labeltools.tracking.TrackReport`. With several robots in the arena: one
        row per robot per frame (robots in the arena's order), with a ``robot`` column
        after ``timestamp_ns`` (the marker id), and ``report.robots`` per robot.

    Raises:
        InputError: unreadable video, bad times.
        ConfigError: bad arena or camera file.
        TrackingError: no anchors visible, a robot never seen, degenerate view.
    """
    cfg = config or TrackConfig()
    started = time.perf_counter()
    arena_s, camera_s = _load_inputs(arena, camera)
    times_source = "the times array"
    if times is not None and not isinstance(times, np.ndarray):
        times_source = f"times file {times}"
        times = read_times_csv(times)
    src = str(video)
    tracker = _Tracker(arena_s, camera_s, cfg, src)
    _track_video_frames(tracker, video, times, times_source, progress)
    segments = tracker.finish()
    size = tracker.image_size
    assert size is not None and tracker.noise is not None  # set by the first frame / fit
    geom = segments[0][1]
    assert geom is not None  # a failed first fit raised

    buf = tracker.buf
    n = len(buf.ts)
    ts = np.frombuffer(buf.ts, dtype=np.int64).copy()
    runs, segments, refined = _robot_runs(tracker, ts, segments, cfg)
    geom = segments[0][1]
    assert geom is not None
    multi = arena_s.multi_robot
    warnings = _self_check_warnings(
        tracker, runs, segments, refined, camera_file=camera_s is not None, image_size=size
    )
    r0 = runs[0]
    n_anchors = np.frombuffer(buf.n_anchors, dtype=np.int16).astype(np.int64)
    if multi:
        df = multi_poses_table(ts, runs, n_anchors, arena_s)
    else:
        df = _poses_table(ts, r0.x, r0.y, r0.yaw, r0.status, r0.m, n_anchors, arena_s)
    reproj = np.concatenate([r.m.reproj for r in runs])
    n_tracked = sum(int(r.keep.sum()) for r in runs)
    n_filled = sum(int(r.filled.sum()) for r in runs)
    report = TrackReport(
        source=src,
        units=arena_s.units,
        n_frames=n,
        n_tracked=n_tracked,
        n_interpolated=n_filled,
        n_lost=sum(r.n_lost for r in runs),
        rejected=summed_rejections(runs),
        n_not_detected=sum(int((~r.have).sum()) for r in runs),
        focal_px=geom.focal,
        focal_estimated=geom.focal_estimated,
        tilt_deg=geom.tilt_deg,
        camera_reproj_err_px=geom.reproj_err_px,
        median_reproj_err_px=float(np.nanmedian(reproj)),
        anchors_used=geom.anchors_used,
        anchors_dropped=geom.dropped_anchors,
        anchors_unseen=tracker.unseen,
        calib_frames=tracker.calib_frames,
        n_roi_hits=tracker.n_roi,
        n_full_searches=tracker.n_full,
        naive_floor=cfg.naive_floor,
        elapsed_s=time.perf_counter() - started,
        warnings=tuple(warnings),
        camera=geom.describe(size),
        arena=df.attrs["arena"],
        marker_height=plane_height(segments),
        marker_height_measured=math.nan if r0.height is None else r0.height.height,
        marker_height_resolution=math.nan if r0.height is None else r0.height.resolution,
        height_estimated=cfg.estimate_height and r0.height is not None,
        corner_noise_px=tracker.noise.frame_px,
        fit_warn_px=tracker.noise.warn_px,
        camera_moves=tuple(s for s, _ in segments[1:]),
        refinement={}
        if 0 not in refined
        else {
            **refined[0].to_json(),
            "used": cfg.refine_camera and geom.camera is refined[0].camera,
        },
        robots=tuple(robot_track(r) for r in runs) if multi else (),
    )
    return df, report


def _self_check_warnings(
    tracker: _Tracker,
    runs: list[RobotRun],
    segments: Segments,
    refined: dict[int, Refinement],
    *,
    camera_file: bool,
    image_size: tuple[int, int],
) -> list[str]:
    """The self-checks' warnings: the camera fit, anchors, moves and the first robot's
    height (:class:`SelfCheck`), then every other robot's marker size against its height."""
    arena, cfg = tracker.arena, tracker.cfg
    geom = segments[0][1]
    assert geom is not None and tracker.noise is not None
    checked = SelfCheck(
        arena=arena.with_robot(arena.robot),
        camera_file=camera_file,
        cfg=cfg,
        source=tracker.source,
        geom=geom,
        noise=tracker.noise,
        height=runs[0].height,
        unseen=tracker.unseen,
        image_size=image_size,
        moves=[(s, g is not None) for s, g in segments[1:]],
        refit_errors=tuple(tracker.refit_errors),
        anchor_moves=tracker.anchor_moves,
        refinement=refined.get(0),
        label=arena.robot.label if arena.multi_robot else "",
    )
    r0 = runs[0]
    warnings = checked.warnings(r0.m.size_ratio[r0.keep], r0.rejected)
    for r in runs[1:]:
        # The other robots' own check: their marker's size against its declared height.
        own = dataclasses.replace(
            checked, arena=arena.with_robot(r.robot), height=r.height, label=r.robot.label
        )
        w = own.size_warning(r.m.size_ratio[r.keep], r.rejected)
        if w:
            warnings.append(w)
    return warnings


def _robot_runs(
    tracker: _Tracker, ts: IntArray, segments: Segments, cfg: TrackConfig
) -> tuple[list[RobotRun], Segments, dict[int, Refinement]]:
    """Steps 3 and 4 for every robot, after the self-checks chose the cameras (over the
    first robot's detections).

    Returns:
        ``(runs, segments, refinements)``: one run per robot (the arena's order), the
        first robot's segments as mapped, each segment's refinement by its first frame.

    Raises:
        TrackingError: a robot's marker was never detected.
    """
    arena, n, noise = tracker.arena, len(ts), tracker.noise
    assert noise is not None
    corners = [
        np.frombuffer(c, dtype=np.float64).reshape(n, 4, 2).copy() for c in tracker.buf.corners
    ]
    haves = [cast(BoolArray, np.isfinite(c).all(axis=(1, 2))) for c in corners]
    for robot, have in zip(arena.robots, haves, strict=True):
        if not have.any():
            view = arena.with_robot(robot)
            raise TrackingError(robot_not_found(view, n, tracker.source, tracker.detector))
    first = arena.with_robot(arena.robot)
    segments, height, refined = choose_cameras(
        corners[0], haves[0], segments, first, tracker.medians, noise, cfg
    )
    runs = [run_robot(ts, corners[0], haves[0], segments, arena.robot, height, cfg, arena.units)]
    for robot, c, have in zip(arena.robots[1:], corners[1:], haves[1:], strict=True):
        moved = at_height(segments, robot.height)
        segs, h = marker_height(c, have, moved, robot, noise, cfg)
        runs.append(run_robot(ts, c, have, segs, robot, h, cfg, arena.units))
    return runs, segments, refined


def _poses_table(
    ts: IntArray,
    x: FloatArray,
    y: FloatArray,
    yaw: FloatArray,
    status: npt.NDArray[np.str_],
    m: Measured,
    n_anchors: IntArray,
    arena: ArenaSpec,
) -> pd.DataFrame:
    """The poses DataFrame, with the units and the arena in ``attrs``."""
    import pandas as pd

    df = pd.DataFrame(
        {
            "frame_index": np.arange(len(ts), dtype=np.int64),
            "timestamp_ns": ts,
            "x": x,
            "y": y,
            "yaw": yaw,
            "status": pd.Categorical(status, categories=["tracked", "interpolated", "lost"]),
            "reproj_err_px": m.reproj,
            "marker_px": m.mpx,
            "n_anchors": n_anchors,
        }
    )
    df.attrs["units"] = arena.units
    df.attrs["arena"] = arena_json(arena)
    return df
