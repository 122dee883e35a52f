"""The rig planner: how well will ``aruco-track`` do with this camera placement?

:func:`plan_rig` renders a short synthetic session of the user's arena (anchors, robot
marker, dictionary, extent) seen by the planned camera, tracks it with the real tracker
(given the true camera, as a calibration would give it) and compares the poses with the
simulator's truth. The robot sweeps the arena lane by lane while it turns, so that every
cell of the report's grid is crossed in a few seconds of video. Everything is simulated
in millimetres with the extent starting at (0, 0) and reported back in the arena's units
and coordinates. docs/rig.md ("Planning the rig") has the measurements behind the advice.
"""

from __future__ import annotations

import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labeltools._typing import BoolArray, FloatArray, PathLike
from labeltools.arena import AnchorSpec, ArenaSpec, CameraSpec, RobotSpec, load_arena
from labeltools.errors import ParameterError, TrackingError
from labeltools.rig import plan_report
from labeltools.rig.plan_report import *  # noqa: F403  (re-exported: they were here first)
from labeltools.rig.plan_report import PlanReport, PlanView, plan_advice

if TYPE_CHECKING:
    from labeltools.synth.scene import SynthCamera

__all__ = ["PlanOptions", "plan_rig", "rig_camera", "sweep_poses"]
__all__ += plan_report.__all__

_PER_MM = {"mm": 1.0, "m": 0.001}
_ROBOT_REACH = 106.0
"""The synthetic robot's body reaches this far (mm) from its centre."""
_SPIN_DEG_S = 90.0
_CELL_MIN = 3
"""A cell needs this many tracked frames for its median to be reported."""


@dataclass(frozen=True)
class PlanOptions:
    """The planned camera and the simulated session, validated once on construction.

    Lengths are in the arena file's units except ``target_mm``. ``labeltools plan`` takes
    its option defaults from these fields.
    """

    camera_height: float
    """Above the floor, arena units (at least 300 mm above the robot marker)."""
    tilt_deg: float
    """From vertical, degrees in [0, 60); the camera aims at the arena's centre."""
    resolution: tuple[int, int]
    """Image width and height, px (even numbers, as video is encoded)."""
    focal_px: float | None = None
    """Focal length, px. With neither this nor ``fov_deg``: the largest that keeps the
    whole arena in view (as ``labeltools simulate`` frames it)."""
    fov_deg: float | None = None
    """Horizontal field of view, degrees (instead of ``focal_px``)."""
    azimuth_deg: float = 90.0
    """Direction the camera looks in, degrees from world +x (90: from the y = min side)."""
    fps: float = 30.0
    seconds: float = 6.0
    """Length of the simulated video (the robot sweeps the arena once in this time)."""
    seed: int = 0
    """Seed of the simulated session (sensor noise, lighting, floor, lanes, heading)."""
    grid: tuple[int, int] = (6, 4)
    """Cells across x and y of the error map over the arena's extent."""
    target_mm: float = 5.0
    """Position error (95th percentile) the rig should achieve, millimetres."""

    def __post_init__(self) -> None:
        (w, h), (cols, rows) = self.resolution, self.grid
        focal, fov = self.focal_px, self.fov_deg
        # (name, value as shown, rule, valid); NaN fails every comparison.
        checks = (
            ("camera_height", f"{self.camera_height:g}", "> 0", 0 < self.camera_height < math.inf),
            ("tilt_deg", f"{self.tilt_deg:g}", "degrees in [0, 60)", 0 <= self.tilt_deg < 60),
            (
                "resolution",
                f"{w}x{h}",
                "even numbers of px (as video is encoded), 64x48 to 8192x8192",
                64 <= w <= 8192 and 48 <= h <= 8192 and w % 2 == 0 and h % 2 == 0,
            ),
            ("focal_px", f"{focal}", "px, > 0", focal is None or 0 < focal < 1e6),
            ("fov_deg", f"{fov}", "horizontal degrees, 1 to 120", fov is None or 1 <= fov <= 120),
            ("azimuth_deg", f"{self.azimuth_deg:g}", "finite", math.isfinite(self.azimuth_deg)),
            ("fps", f"{self.fps:g}", "in (0, 240]", 0 < self.fps <= 240),
            ("seconds", f"{self.seconds:g}", "in (0, 600]", 0 < self.seconds <= 600),
            ("seed", f"{self.seed}", ">= 0", self.seed >= 0),
            ("grid", f"{cols}x{rows}", "1..50 cells each way", 0 < cols <= 50 and 0 < rows <= 50),
            ("target_mm", f"{self.target_mm:g}", "mm, > 0", 0 < self.target_mm < math.inf),
        )
        bad = [f"{name}={shown} ({rule})" for name, shown, rule, ok in checks if not ok]
        if bad:
            raise ParameterError(f"invalid plan option(s): {'; '.join(bad)}")
        if focal is not None and fov is not None:
            raise ParameterError(f"give focal_px={focal:g} or fov_deg={fov:g}, not both")
        if self.n_frames < 30:
            raise ParameterError(
                f"seconds={self.seconds:g} at fps={self.fps:g} is {self.n_frames} frames; the "
                "plan needs at least 30 (more seconds or a higher fps)"
            )

    @property
    def n_frames(self) -> int:
        return round(self.fps * self.seconds)

    def focal_for(self, width: int) -> float | None:
        """The focal length (px) given directly or by ``fov_deg``; None to frame the arena."""
        if self.fov_deg is not None:
            return (width / 2) / math.tan(math.radians(self.fov_deg) / 2)
        return self.focal_px


@dataclass(frozen=True)
class _Rig:
    """The arena as simulated (millimetres, extent from (0, 0)), and the way back."""

    arena: ArenaSpec
    scale: float
    """Arena units per millimetre."""
    origin: tuple[float, float]
    """Arena coordinates of the simulated (0, 0)."""

    @property
    def size(self) -> tuple[float, float]:
        return self.arena.width or 0.0, self.arena.height or 0.0


def _sim_arena(arena: ArenaSpec) -> _Rig:
    """``arena`` in millimetres, shifted so that its extent starts at (0, 0).

    The extent is the file's ``[extent]`` (from the origin) or, without one, the anchors'
    bounding box grown by the largest anchor's side.
    """
    if arena.width is not None and arena.height is not None:
        x0, y0, x1, y1 = 0.0, 0.0, arena.width, arena.height
    else:
        grow = max(a.size for a in arena.anchors)
        xs, ys = [a.x for a in arena.anchors], [a.y for a in arena.anchors]
        x0, y0, x1, y1 = min(xs) - grow, min(ys) - grow, max(xs) + grow, max(ys) + grow
    scale = _PER_MM[arena.units]
    k = 1.0 / scale
    anchors = tuple(
        AnchorSpec(id=a.id, x=(a.x - x0) * k, y=(a.y - y0) * k, size=a.size * k, yaw=a.yaw)
        for a in arena.anchors
    )
    r = arena.robot
    robot = RobotSpec(r.id, r.size * k, r.height * k, r.yaw_offset, r.offset_x * k, r.offset_y * k)
    sim = replace(
        arena, units="mm", anchors=anchors, robot=robot, width=(x1 - x0) * k, height=(y1 - y0) * k
    )
    return _Rig(arena=sim, scale=scale, origin=(x0, y0))


def rig_camera(
    arena: ArenaSpec,
    *,
    camera_height: float,
    tilt_deg: float,
    resolution: tuple[int, int],
    focal_px: float | None = None,
    azimuth_deg: float = 90.0,
) -> SynthCamera:
    """The planned camera over ``arena`` (millimetres, extent from (0, 0)), aimed at its centre.

    Without ``focal_px`` it is :func:`~labeltools.synth.place_camera`'s camera (the largest
    focal length that keeps the arena in view); with it, the same pose with that lens,
    which may leave part of the arena out of view.

    Raises:
        ParameterError: the camera is less than 300 mm above the robot marker or part of
            the arena is beside or behind it; without ``focal_px``, the arena would need
            a lens wider than :data:`~labeltools.synth.MAX_FOV_DEG`.
    """
    from labeltools.synth.scene import SynthCamera, look_at_centre, place_camera

    width, height = resolution
    if focal_px is None:
        return place_camera(
            arena,
            image_width=width,
            image_height=height,
            camera_height=camera_height,
            tilt_deg=tilt_deg,
            azimuth_deg=azimuth_deg,
        )
    zr = arena.robot.height
    if camera_height <= zr + 300:
        raise ParameterError(
            f"camera height {camera_height:g} mm must be at least 300 mm above the robot "
            f"marker ({zr:g} mm)"
        )
    w, h = arena.width or 0.0, arena.height or 0.0
    rot, t = look_at_centre(w, h, camera_height, tilt_deg, azimuth_deg)
    corners = np.array([[x, y, 0.0] for x in (0.0, w) for y in (0.0, h)])
    if np.any((corners @ rot.T + t)[:, 2] <= 0.05 * camera_height):
        raise ParameterError(
            f"a camera {camera_height:g} mm up, tilted {tilt_deg:g} deg, cannot see the whole "
            "arena in front of it; raise the camera or lower the tilt"
        )
    k = np.array([[focal_px, 0, (width - 1) / 2], [0, focal_px, (height - 1) / 2], [0, 0, 1.0]])
    spec = CameraSpec(k, np.zeros(5), image_width=width, image_height=height)
    return SynthCamera(spec, rot, t, camera_height, tilt_deg, azimuth_deg)


def sweep_poses(
    size: tuple[float, float],
    n: int,
    *,
    lanes: int,
    rng: np.random.Generator,
    fps: float = 30.0,
    reach: float = _ROBOT_REACH,
    spin_deg_s: float = _SPIN_DEG_S,
) -> tuple[FloatArray, float]:
    """``n`` robot poses ``(x, y, yaw)`` sweeping an arena of ``size`` (mm) lane by lane.

    The lanes run along x through the middle of each of ``lanes`` rows (jittered by up to
    10 % of a row), joined at their ends, ``reach`` inside the edges (at most a quarter of
    the width); the robot covers them at constant speed while turning at ``spin_deg_s``
    from a random heading.

    Returns:
        The poses (n, 3) and the speed (mm/s).
    """
    w, h = size
    inset = min(reach, w / 4)
    ys = (np.arange(lanes) + 0.5 + rng.uniform(-0.1, 0.1, lanes)) * h / lanes
    ends = [(inset, w - inset) if i % 2 == 0 else (w - inset, inset) for i in range(lanes)]
    path = np.array([(x, y) for y, xs in zip(ys, ends, strict=True) for x in xs])
    along = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    s = np.linspace(0.0, along[-1], n)
    t = np.arange(n) / fps
    yaw = float(rng.uniform(-math.pi, math.pi)) + math.radians(spin_deg_s) * t
    xy = np.column_stack([np.interp(s, along, path[:, 0]), np.interp(s, along, path[:, 1])])
    return np.column_stack([xy, np.angle(np.exp(1j * yaw))]), float(along[-1] / t[-1])


# ----------------------------------------------------------------------------- the view


def _quads(camera: SynthCamera, world: FloatArray) -> tuple[FloatArray, BoolArray]:
    """Image corners of world quads (..., 4, 3) and whether each is wholly in the image."""
    flat = world.reshape(-1, 3)
    depth = (flat @ camera.rotation.T + camera.translation)[:, 2].reshape(world.shape[:-1])
    uv = camera.project(flat).reshape(*world.shape[:-1], 2)
    w, h = int(camera.spec.image_width or 0), int(camera.spec.image_height or 0)
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= w - 1) & (uv[..., 1] >= 0) & (uv[..., 1] <= h - 1)
    return uv, np.asarray((inside & (depth > 0)).all(axis=-1), dtype=bool)


def _view(rig: _Rig, camera: SynthCamera, samples: tuple[int, int] = (48, 36)) -> PlanView:
    """Marker sizes, anchor spread and the part in view, over ``samples`` points of the arena."""
    import cv2

    from labeltools.arena import marker_corners
    from labeltools.tracking.aruco import marker_side_px

    (w, h), robot = rig.size, rig.arena.robot
    gx = (np.arange(samples[0]) + 0.5) * w / samples[0]
    gy = (np.arange(samples[1]) + 0.5) * h / samples[1]
    world = np.array(
        [[marker_corners(x, y, robot.size, 0.0, robot.height) for x in gx] for y in gy]
    )
    uv, seen = _quads(camera, world)
    sides = np.array([[marker_side_px(q) for q in row] for row in uv])
    anchors = rig.arena.anchors
    auv, a_seen = _quads(camera, np.array([a.corners() for a in anchors]))
    a_sides = [marker_side_px(q) for q in auv[a_seen]]
    spread = 0.0
    if a_seen.sum() >= 2:
        hull = cv2.convexHull(auv[a_seen].reshape(-1, 1, 2).astype(np.float32))
        spread = float(cv2.contourArea(hull)) / (camera.spec.image_width or 1)
        spread /= camera.spec.image_height or 1
    return PlanView(
        robot_px_min=float(sides[seen].min()) if seen.any() else math.nan,
        anchor_px_min=min(a_sides) if a_sides else math.nan,
        anchor_spread=spread,
        in_view=float(seen.mean()),
        out_of_view=_describe_out(rig, camera, ~seen),
        anchors_out=tuple(a.id for a, ok in zip(anchors, a_seen, strict=True) if not ok),
    )


def _describe_out(rig: _Rig, camera: SynthCamera, out: BoolArray) -> str:
    """Which edges of the arena the out-of-view samples ``out`` (rows along y) lie along."""
    if not out.any():
        return ""
    qy, qx = max(1, out.shape[0] // 4), max(1, out.shape[1] // 4)
    (x0, y0), (w, h), k = rig.origin, rig.size, rig.scale
    az = math.radians(camera.azimuth_deg)
    edges = (  # the outer quarter of samples along an edge, its outward normal, its name
        (out[:, :qx], (-1.0, 0.0), f"x = {x0:.4g}"),
        (out[:, -qx:], (1.0, 0.0), f"x = {x0 + w * k:.4g}"),
        (out[:qy, :], (0.0, -1.0), f"y = {y0:.4g}"),
        (out[-qy:, :], (0.0, 1.0), f"y = {y0 + h * k:.4g}"),
    )
    parts = []
    for strip, (nx, ny), name in edges:
        if strip.mean() >= 0.02:
            facing = nx * math.cos(az) + ny * math.sin(az)
            side = (
                "the far side" if facing > 0.7 else "the near side" if facing < -0.7 else "a side"
            )
            parts.append(f"the {name} edge ({side})")
    frac = f"{out.mean():.0%} of the arena"
    if not parts:
        return f"{frac}, in the middle"
    return (
        f"{frac}, along " + (f"{', '.join(parts[:-1])} and " if len(parts) > 1 else "") + parts[-1]
    )


# ----------------------------------------------------------------------------- running


def _render(
    video: Path,
    rig: _Rig,
    camera: SynthCamera,
    poses: FloatArray,
    rngs: tuple[np.random.Generator, np.random.Generator],
    fps: float,
    progress: Callable[[int], None] | None,
) -> None:
    """Render the sweep into an mp4v video, as a simulated session's."""
    import cv2

    from labeltools.errors import DependencyError
    from labeltools.synth.renderer import OverheadRenderer

    renderer = OverheadRenderer(rig.arena, camera, rng=rngs[0])
    size = (int(camera.spec.image_width or 0), int(camera.spec.image_height or 0))
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"mp4v"), fps, size)
    if not writer.isOpened():
        raise DependencyError(
            "OpenCV cannot write mp4v video here; install opencv-contrib-python-headless "
            "with its bundled FFmpeg"
        )
    try:
        for i, (x, y, yaw) in enumerate(poses):
            writer.write(
                renderer.render(float(x), float(y), float(yaw), rng=rngs[1], time_s=i / fps)
            )
            if progress is not None:
                progress(1)
    finally:
        writer.release()


def _cells(
    err: FloatArray, truth: FloatArray, size: tuple[float, float], grid: tuple[int, int]
) -> tuple[FloatArray, FloatArray]:
    """Median error and tracked frames per grid cell (rows, cols), binned by true position."""
    cols, rows = grid
    ci = np.clip((truth[:, 0] / size[0] * cols).astype(int), 0, cols - 1)
    ri = np.clip((truth[:, 1] / size[1] * rows).astype(int), 0, rows - 1)
    median, count = np.full((rows, cols), np.nan), np.zeros((rows, cols))
    ok = np.isfinite(err)
    for r in range(rows):
        for c in range(cols):
            e = err[ok & (ri == r) & (ci == c)]
            count[r, c] = len(e)
            if len(e) >= _CELL_MIN:
                median[r, c] = float(np.median(e))
    return median, count


def _framing_focal(rig: _Rig, options: PlanOptions, height_mm: float) -> float | None:
    """The focal length that frames the whole arena from the planned pose (None if none does)."""
    from labeltools.synth.scene import place_camera

    w, h = options.resolution
    try:
        cam = place_camera(rig.arena, image_width=w, image_height=h, camera_height=height_mm,
                           tilt_deg=options.tilt_deg, azimuth_deg=options.azimuth_deg)  # fmt: skip
    except ParameterError:
        return None
    return cam.spec.focal


def plan_rig(
    arena: ArenaSpec | PathLike,
    options: PlanOptions,
    *,
    progress: Callable[[int], None] | None = None,
) -> PlanReport:
    """Simulate and track a session with the planned camera; predict the tracking error.

    Args:
        arena: an arena file (or its :class:`~labeltools.arena.ArenaSpec`).
        options: the camera placement and the session to simulate.
        progress: called with the frames rendered, then tracked (2 x ``n_frames`` in all).

    Raises:
        ConfigError: a bad arena file.
        ParameterError: a camera that cannot see the arena (too low, tilted away, or a
            lens wider than 120 degrees needed to frame it).
    """
    import pandas as pd

    from labeltools.synth.session import EPOCH_BASE_NS
    from labeltools.synth.trajectory import frame_times
    from labeltools.tracking import TrackConfig, evaluate, track_video

    started = time.perf_counter()
    spec = arena if isinstance(arena, ArenaSpec) else load_arena(arena)
    rig = _sim_arena(spec)
    height_mm = options.camera_height / rig.scale
    focal = options.focal_for(options.resolution[0])
    try:
        camera = rig_camera(rig.arena, camera_height=height_mm, tilt_deg=options.tilt_deg,
                            resolution=options.resolution, focal_px=focal,
                            azimuth_deg=options.azimuth_deg)  # fmt: skip
    except ParameterError as exc:
        if spec.units == "mm":
            raise
        raise ParameterError(f"{exc} (camera_height={options.camera_height:g} m)") from None
    view = _view(rig, camera)
    n = options.n_frames
    r_scene, r_sweep, r_time, r_frames = np.random.default_rng(options.seed).spawn(4)
    truth, speed = sweep_poses(rig.size, n, lanes=options.grid[1], rng=r_sweep, fps=options.fps)
    times = frame_times(r_time, n, fps=options.fps, t0_ns=EPOCH_BASE_NS)
    # The sweep is faster than a robot drives: the speed gate must let it through.
    config = TrackConfig(max_speed_m_s=max(3.0, 2e-3 * speed))
    warnings: list[str] = []
    poses = None
    with tempfile.TemporaryDirectory(prefix="labeltools-plan-") as tmp:
        video = Path(tmp) / "overhead.mp4"
        _render(video, rig, camera, truth, (r_scene, r_frames), options.fps, progress)
        try:
            poses, _ = track_video(
                video, rig.arena, camera=camera.spec, times=times, config=config, progress=progress
            )
        except TrackingError as exc:
            warnings.append(f"the simulated session could not be tracked: {exc}")
    err, marker_px = np.full(n, np.nan), np.full(n, np.nan)
    med = p95 = math.nan
    if poses is not None:
        ok = poses["status"].to_numpy() == "tracked"
        d = np.hypot(poses["x"].to_numpy() - truth[:, 0], poses["y"].to_numpy() - truth[:, 1])
        err[ok] = d[ok] * rig.scale
        marker_px[ok] = poses["marker_px"].to_numpy()[ok]
        cols = {"frame_index": np.arange(n), "x": truth[:, 0], "y": truth[:, 1], "yaw": truth[:, 2]}
        stats = evaluate(poses, pd.DataFrame(cols))
        med, p95 = stats["pos_err_median"] * rig.scale, stats["pos_err_p95"] * rig.scale
    cell_median, cell_count = _cells(err, truth, rig.size, options.grid)
    (x0, y0), (w, h) = rig.origin, rig.size
    f = camera.spec.focal
    report = PlanReport(
        source=spec.source or "the arena",
        units=spec.units,
        options=options,
        focal_px=f,
        fov_deg=2 * math.degrees(math.atan(options.resolution[0] / 2 / f)),
        extent=(x0, y0, x0 + w * rig.scale, y0 + h * rig.scale),
        n_frames=n,
        n_tracked=int(np.isfinite(err).sum()),
        pos_err_median=med,
        pos_err_p95=p95,
        cell_median=cell_median,
        cell_count=cell_count,
        robot_px_seen=float(np.nanmin(marker_px)) if np.isfinite(marker_px).any() else math.nan,
        view=view,
        anchors=tuple((a.id, a.x, a.y) for a in spec.anchors),
        target=options.target_mm * _PER_MM[spec.units],
        warnings=tuple(warnings),
    )
    framing = _framing_focal(rig, options, height_mm) if focal is not None else None
    advice = plan_advice(report, framing, spec.robot.size)
    return replace(report, advice=advice, elapsed_s=time.perf_counter() - started)
