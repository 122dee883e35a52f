"""Writing a synthetic session: :func:`render_session`.

It writes a directory that looks like a real recording::

    overhead.mp4            overhead video (mp4v), ``fps`` nominal
    overhead_times.csv      frame,timestamp_ns (int64 Unix ns, small jitter)
    arena.toml              the arena file the tracker reads (layout in docs/tracking.md)
    camera.yaml             OpenCV FileStorage camera file (K, distortion)
    truth.parquet           exact robot pose per overhead frame (poses table, mm)
    onboard/<stamp>.png     small onboard "forward view" images named by the onboard clock
    onboard_truth.parquet   exact pose at each onboard image, in overhead time
    onboard_camera.yaml     the onboard camera: intrinsics and mount (``sync --onboard-camera``)
    session.json            every parameter (seed, camera pose, K, distortion, occlusion, ...)

Ground truth is analytic: the trajectory (:mod:`labeltools.synth.trajectory`) is evaluated
in closed form at every timestamp, and image corners are projected with
``cv2.projectPoints``; the frames come from :mod:`labeltools.synth.renderer`.

Clocks: overhead timestamps are the reference. The onboard clock runs ``onboard_offset_ms``
ahead of it: an image captured at overhead time ``t`` is stamped ``t + offset``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._io import atomic_dir, check_output
from labeltools._threads import opencv_threads
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike, UInt8Array
from labeltools.arena import ArenaSpec, marker_corners, save_arena, save_camera
from labeltools.camera import save_onboard_camera
from labeltools.errors import DependencyError
from labeltools.synth.info import (
    ARENA_FILE,
    CAMERA_FILE,
    ONBOARD_CAMERA_FILE,
    ONBOARD_DIR,
    ONBOARD_TRUTH,
    SESSION_JSON,
    TIMES,
    TRUTH,
    VIDEO,
    Occlusion,
    SessionInfo,
)
from labeltools.synth.onboard import simulated_camera, write_onboard
from labeltools.synth.renderer import OverheadRenderer
from labeltools.synth.scene import ARENA_HEIGHT, ARENA_WIDTH, SynthCamera, keep_out, marker_pose
from labeltools.synth.session_doc import session_doc
from labeltools.synth.spec import SessionSpec
from labeltools.synth.trajectory import LEAD_NS, frame_times, make_trajectory

if TYPE_CHECKING:
    from concurrent.futures import Executor

    import pandas as pd

__all__ = ["EPOCH_BASE_NS", "render_session"]

log = logging.getLogger(__name__)

#: 2024-06-01T10:00:00Z: sessions start a seed-dependent time after this.
EPOCH_BASE_NS = 1_717_236_000 * 1_000_000_000
#: Metadata of the truth tables.
_META = {"labeltools.units": "mm", "labeltools.source": "labeltools.synth"}


def render_session(
    out_dir: PathLike,
    spec: SessionSpec | None = None,
    *,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    **overrides: Any,
) -> SessionInfo:
    """Render a synthetic session into ``out_dir`` (atomically) and return what was written.

    ``render_session(out, SessionSpec(seed=3))`` and ``render_session(out, seed=3)`` are
    the same: keywords other than ``overwrite`` and ``progress`` are
    :class:`~labeltools.synth.SessionSpec` fields, and override those of ``spec``.

    The work overlaps: the video is encoded on a thread of its own while the next frames
    render, and the truth tables and onboard images are written on another; the files
    are byte for byte those of doing one step after the other.

    Args:
        out_dir: output directory; must not exist unless ``overwrite``.
        spec: what to render (default ``SessionSpec()``).
        overwrite: replace ``out_dir`` if it exists.
        progress: called with the number of frames just rendered.
        **overrides: :class:`~labeltools.synth.SessionSpec` fields.

    Raises:
        OutputExistsError: ``out_dir`` exists and ``overwrite`` is False.
        DependencyError: OpenCV cannot write mp4v video.
        ParameterError: a parameter is out of range, or the camera placement cannot keep
            the arena in view (also a ``ValueError``).
        TypeError: a keyword that is not a field of :class:`~labeltools.synth.SessionSpec`.
    """
    if spec is None:
        spec = SessionSpec(**overrides)
    elif overrides:
        spec = dataclasses.replace(spec, **overrides)
    return _render(out_dir, spec, overwrite=overwrite, progress=progress, overlap=True)


def _render(
    out_dir: PathLike,
    spec: SessionSpec,
    *,
    overwrite: bool,
    progress: Callable[[int], None] | None,
    overlap: bool,
) -> SessionInfo:
    """:func:`render_session`; ``overlap=False`` runs every step in turn on this thread
    (the path the tests hold the overlapped one to, byte for byte)."""
    from concurrent.futures import ThreadPoolExecutor

    arena = spec.arena()
    camera = spec.camera(arena)
    check_output(out_dir, overwrite=overwrite, kind="session")  # fail before the rendering
    started = time.perf_counter()
    r_scene, r_traj, r_time, r_frames, r_onboard = np.random.default_rng(spec.seed).spawn(5)
    with ThreadPoolExecutor(1, thread_name_prefix="labeltools-session") as side:
        make_renderer = functools.partial(
            OverheadRenderer,
            arena,
            camera,
            rng=r_scene,
            supersample=spec.supersample,
            occluded_anchor=spec.occluded_anchor if spec.occlude else None,
        )
        # The renderer's backgrounds and the trajectory draw from their own generators.
        pending = side.submit(make_renderer) if overlap else None
        tl = _timeline(spec, arena, camera, r_time=r_time, r_traj=r_traj)
        renderer = make_renderer() if pending is None else pending.result()
        with atomic_dir(out_dir, overwrite=overwrite, kind="session") as tmp:
            _write_session(
                tmp,
                spec,
                tl,
                (arena, camera, renderer),
                (r_frames, r_onboard),
                progress,
                side=side if overlap else None,
            )
    root = Path(out_dir)
    elapsed = time.perf_counter() - started
    log.info("rendered %d frames into %s in %.1f s", spec.n_frames, root, elapsed)
    return _session_info(root, spec, tl, arena, camera, elapsed)


def _session_info(
    root: Path,
    spec: SessionSpec,
    tl: _Timeline,
    arena: ArenaSpec,
    camera: SynthCamera,
    elapsed: float,
) -> SessionInfo:
    return SessionInfo(
        root=root,
        video=root / VIDEO,
        times=root / TIMES,
        arena_file=root / ARENA_FILE,
        camera_file=root / CAMERA_FILE,
        truth=root / TRUTH,
        onboard_dir=root / ONBOARD_DIR,
        onboard_truth=root / ONBOARD_TRUTH,
        session_json=root / SESSION_JSON,
        seed=spec.seed,
        n_frames=spec.n_frames,
        n_onboard=tl.n_onboard,
        width=spec.width,
        height=spec.height,
        fps=spec.fps,
        robot_height=spec.robot_height,
        distort=spec.distort,
        occlusion=tl.occlusion,
        onboard_hz=spec.onboard_hz,
        onboard_offset_ns=tl.offset_ns,
        first_ns=int(tl.times[0]),
        last_ns=int(tl.times[-1]),
        arena=arena,
        camera=camera,
        render_seconds=elapsed,
        spec=spec,
    )


@dataclass(frozen=True, eq=False)
class _Timeline:
    """Every timestamp and exact pose of a session, drawn before any frame is rendered."""

    t0: int
    """Session start (ns); the first frame is a little after it."""
    times: IntArray
    """Overhead frame timestamps."""
    poses: FloatArray
    vel: FloatArray
    corners: FloatArray
    """Image corners (N, 4, 2) of the robot marker per overhead frame."""
    occluded: BoolArray
    occlusion: Occlusion | None
    n_onboard: int
    onb_capture: IntArray
    """Onboard capture times, overhead clock."""
    onb_stamp: IntArray
    """Onboard stamps, onboard clock (``onb_capture + offset_ns``)."""
    offset_ns: int
    onb_poses: FloatArray
    onb_vel: FloatArray


def _timeline(
    spec: SessionSpec,
    arena: ArenaSpec,
    camera: SynthCamera,
    *,
    r_time: np.random.Generator,
    r_traj: np.random.Generator,
) -> _Timeline:
    n_frames, fps = spec.n_frames, spec.fps
    t0 = (
        EPOCH_BASE_NS
        + int(r_time.integers(0, 6 * 3600)) * 1_000_000_000
        + int(r_time.integers(0, 1_000_000_000))
    )
    times = frame_times(r_time, n_frames, fps=fps, t0_ns=t0)
    onb_period = 1e9 / spec.onboard_hz
    # First onboard image 20 ms into the session; the last one lands before the last
    # overhead frame despite its jitter (at most 3 ms).
    n_onboard = int((times[-1] - times[0] - 25_000_000) // onb_period) + 1
    onb_capture = frame_times(
        r_time, n_onboard, fps=spec.onboard_hz, t0_ns=int(times[0]) + 20_000_000, jitter_ns=1e6
    )
    offset_ns = round(spec.onboard_offset_ms * 1e6)

    traj = make_trajectory(
        r_traj,
        n_frames,
        rate_hz=fps,
        bounds=(140.0, 140.0, ARENA_WIDTH - 140.0, ARENA_HEIGHT - 140.0),
        keep_out=keep_out(arena, camera),
    )
    origin = int(times[0]) - LEAD_NS
    poses = traj.pose_at(times - origin)
    occluded, occlusion = _occlusion(spec, times)
    return _Timeline(
        t0=t0,
        times=times,
        poses=poses,
        vel=traj.velocity_at(times - origin),
        corners=_robot_corners_px(arena, camera, poses),
        occluded=occluded,
        occlusion=occlusion,
        n_onboard=n_onboard,
        onb_capture=onb_capture,
        onb_stamp=onb_capture + np.int64(offset_ns),
        offset_ns=offset_ns,
        onb_poses=traj.pose_at(onb_capture - origin),
        onb_vel=traj.velocity_at(onb_capture - origin),
    )


def _occlusion(spec: SessionSpec, times: IntArray) -> tuple[BoolArray, Occlusion | None]:
    """Which overhead frames hide ``spec.occluded_anchor``, and the window as a record."""
    n_frames = spec.n_frames
    occluded = np.zeros(n_frames, dtype=bool)
    if not spec.occlude:
        return occluded, None
    lo, hi = spec.occlusion_window
    a, b = round(lo * n_frames), round(hi * n_frames)
    occluded[a:b] = True
    period_ns = round(1e9 / spec.fps)
    stop_ns = int(times[b]) if b < n_frames else int(times[-1]) + period_ns
    start_ns = int(times[a]) if a < n_frames else stop_ns
    return occluded, Occlusion(spec.occluded_anchor, a, b, start_ns, stop_ns)


def _robot_corners_px(arena: ArenaSpec, camera: SynthCamera, poses: FloatArray) -> FloatArray:
    """Image corners (N, 4, 2) of the robot marker at each pose, OpenCV order."""
    r = arena.robot
    world = np.empty((len(poses), 4, 3))
    for i, (x, y, yaw) in enumerate(poses):
        mx, my, m_yaw = marker_pose(r, x, y, yaw)
        world[i] = marker_corners(mx, my, r.size, m_yaw, z=r.height)
    return camera.project(world.reshape(-1, 3)).reshape(-1, 4, 2)


def _write_session(
    tmp: Path,
    spec: SessionSpec,
    tl: _Timeline,
    scene: tuple[ArenaSpec, SynthCamera, OverheadRenderer],
    rngs: tuple[np.random.Generator, np.random.Generator],
    progress: Callable[[int], None] | None,
    *,
    side: Executor | None,
) -> None:
    """Write every file of the session into ``tmp`` (the atomic directory).

    With ``side``, the tables and onboard images are written there while this thread
    renders the video (nothing they use is shared with it); else one after the other.
    """
    arena, camera, renderer = scene
    r_frames, r_onboard = rngs
    save_arena(arena, tmp / ARENA_FILE)
    save_camera(camera.spec, tmp / CAMERA_FILE)
    if side is None:
        _write_video(tmp, spec, tl, renderer, r_frames, progress, overlap=False)
        _write_tables_and_onboard(tmp, spec, tl, arena, r_onboard)
    else:
        try:
            rest = side.submit(_write_tables_and_onboard, tmp, spec, tl, arena, r_onboard)
            _write_video(tmp, spec, tl, renderer, r_frames, progress, overlap=True)
        finally:
            # Never leave it writing into a directory being removed: wait for everything
            # submitted, also when an interrupt lands before ``rest`` is assigned. Nothing
            # is submitted to ``side`` after this.
            side.shutdown(wait=True)
        rest.result()
    doc = session_doc(
        spec,
        arena=arena,
        camera=camera,
        occlusion=tl.occlusion,
        n_onboard=tl.n_onboard,
        offset_ns=tl.offset_ns,
        t0=tl.t0,
        times=tl.times,
    )
    (tmp / SESSION_JSON).write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")


def _write_tables_and_onboard(
    tmp: Path, spec: SessionSpec, tl: _Timeline, arena: ArenaSpec, rng: np.random.Generator
) -> None:
    """The truth tables, onboard images and onboard camera file."""
    from labeltools.dataset import write_table

    write_table(_truth_table(spec, tl), tmp / TRUTH, kind="poses", metadata=_META)
    names = write_onboard(tmp / ONBOARD_DIR, tl.onb_stamp, tl.onb_poses, arena=arena, rng=rng)
    save_onboard_camera(simulated_camera(), tmp / ONBOARD_CAMERA_FILE)
    write_table(_onboard_table(tl, names), tmp / ONBOARD_TRUTH, kind="poses", metadata=_META)


def _write_video(
    tmp: Path,
    spec: SessionSpec,
    tl: _Timeline,
    renderer: OverheadRenderer,
    rng: np.random.Generator,
    progress: Callable[[int], None] | None,
    *,
    overlap: bool,
) -> None:
    """Render every overhead frame into the video and its timestamp into the times CSV.

    With ``overlap`` the frames are encoded by an :class:`_Encoder` thread while the next
    ones render (OpenCV lets go of the GIL while it encodes); the encoder gets the same
    frames in the same order, so the same bytes.
    """
    import cv2

    writer = cv2.VideoWriter(
        str(tmp / VIDEO), cv2.VideoWriter.fourcc(*"mp4v"), spec.fps, (spec.width, spec.height)
    )
    if not writer.isOpened():
        raise DependencyError(
            "OpenCV cannot write mp4v video here; install opencv-contrib-python-headless "
            "with its bundled FFmpeg"
        )
    times = tl.times
    encoder = _Encoder(writer) if overlap else None
    write = writer.write if encoder is None else encoder.write
    # The encoder keeps one core busy; OpenCV's own worker threads in the rendering
    # would take turns on it with the encoder. One thread renders (OpenCV's results do
    # not depend on its thread count) and the encoder keeps its core.
    with opencv_threads(1) if encoder is not None else contextlib.nullcontext():
        try:
            with (tmp / TIMES).open("w", encoding="utf-8", newline="\n") as csv:
                csv.write("frame,timestamp_ns\n")
                for i in range(spec.n_frames):
                    x, y, yaw = (float(v) for v in tl.poses[i])
                    img = renderer.render(
                        x,
                        y,
                        yaw,
                        rng=rng,
                        time_s=(int(times[i]) - tl.t0) * 1e-9,
                        occluded=bool(tl.occluded[i]),
                    )
                    write(img)
                    csv.write(f"{i},{int(times[i])}\n")
                    if progress is not None:
                        progress(1)
        finally:
            failed = None if encoder is None else encoder.stop()
            writer.release()
    if failed is not None:
        raise failed


class _Encoder:
    """Feeds a ``cv2.VideoWriter`` from a thread of its own, through a bounded queue.

    :meth:`write` hands a frame over (blocking while ``depth`` frames wait, so memory stays
    bounded); :meth:`stop` lets the thread finish the queue and returns what the writer
    raised, if anything (later frames are then dropped, and :meth:`write` raises it).
    """

    def __init__(self, writer: Any, *, depth: int = 4) -> None:
        import queue
        import threading

        self._writer = writer
        self._queue: queue.Queue[UInt8Array | None] = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="labeltools-encode", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (img := self._queue.get()) is not None:
            if self._error is None:
                try:
                    self._writer.write(img)
                except BaseException as exc:  # handed to the rendering thread
                    self._error = exc

    def write(self, img: UInt8Array) -> None:
        if self._error is not None:
            raise self._error
        self._queue.put(img)

    def stop(self) -> BaseException | None:
        self._queue.put(None)
        self._thread.join()
        return self._error


def _truth_table(spec: SessionSpec, tl: _Timeline) -> pd.DataFrame:
    """The overhead truth: exact pose, speed and robot marker corners per frame."""
    import pandas as pd

    n_frames, poses, vel = spec.n_frames, tl.poses, tl.vel
    cols: dict[str, Any] = {
        "frame_index": np.arange(n_frames, dtype=np.int64),
        "timestamp_ns": tl.times,
        "x": poses[:, 0],
        "y": poses[:, 1],
        "yaw": poses[:, 2],
        "z": np.zeros(n_frames),
        "speed": vel[:, 0],
        "yaw_rate": vel[:, 1],
    }
    for c in range(4):
        cols[f"marker_u{c}"] = tl.corners[:, c, 0]
        cols[f"marker_v{c}"] = tl.corners[:, c, 1]
    cols["occluded_anchor"] = np.where(tl.occluded, spec.occluded_anchor, -1).astype(np.int64)
    return pd.DataFrame(cols)


def _onboard_table(tl: _Timeline, names: list[str]) -> pd.DataFrame:
    """The onboard truth: exact pose at each onboard image, in overhead time."""
    import pandas as pd

    return pd.DataFrame(
        {
            "timestamp_ns": tl.onb_capture,
            "x": tl.onb_poses[:, 0],
            "y": tl.onb_poses[:, 1],
            "yaw": tl.onb_poses[:, 2],
            "z": np.zeros(tl.n_onboard),
            "onboard_timestamp_ns": tl.onb_stamp,
            "image_path": names,
            "speed": tl.onb_vel[:, 0],
            "yaw_rate": tl.onb_vel[:, 1],
        }
    )
