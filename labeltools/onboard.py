"""Onboard frames for ``labeltools sync``: reading them and labelling them with poses.

FRAMES may be

* a directory of images named by their capture stamp in ns (``1700000000123456789.png``);
* a CSV with columns ``image,timestamp_ns`` (image paths relative to the CSV's folder);
* a video file, with ``times`` (a CSV ``frame,timestamp_ns``, one row per frame).

:func:`sync_frames` interpolates the overhead poses at each frame's time (onboard stamp
minus the clock offset) with :func:`labeltools.sync.interpolate_poses` and writes a
dataset of the labelled frames. Only rows of the poses table with status ``tracked``
are used as source poses (rows without a status column: every finite row), so
``max_gap_ms`` is a bound on the distance between real measurements, never bridged by
the tracker's own interpolation. Frames that cannot be labelled are counted per reason
and not written. Its options are a :class:`SyncOptions`, validated once.

When the poses carry the tracker's quality columns, each labelled frame gets them too
(:data:`QUALITY_COLUMNS`): ``reproj_err_px``, ``marker_px`` and ``n_anchors`` of the
nearer (in time) of the two tracked poses it was interpolated between, and a ``status``
saying whether that interpolation bridged a tracker gap (``interpolated``) or ran between
two consecutive tracked overhead frames (``tracked``). The arena stored with the poses
(:func:`labeltools.tracking.poses.arena_json`) goes into ``card.extra["arena"]``.

A poses table of several robots (a ``robot`` column, the marker id) holds one trajectory per
robot: ``robot`` (:attr:`SyncOptions.robot`) picks the one the onboard camera rode on, and
is required there. The labelled frames then get a ``robot`` column too, and the card's
``sync`` step records the robot.

Images are **hard-linked** into the dataset's ``images/`` (copied when the dataset is on
another filesystem): no extra disk space, and the dataset stays valid when the source
folder is deleted or moved. Frames from a video are encoded as PNG.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict, Unpack

import numpy as np

from labeltools._records import resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike, Units
from labeltools.camera import OnboardCamera, resolve_camera
from labeltools.errors import InputError, ParameterError
from labeltools.onboard_frames import OnboardFrames, read_onboard
from labeltools.onboard_robots import one_robot
from labeltools.tracking.frames import (
    MAX_MS,
    image_problem,
    iter_frames,
)
from labeltools.tracking.poses import read_poses

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.dataset import Card, DatasetWriter

__all__ = [
    "QUALITY_COLUMNS",
    "OnboardFrames",
    "PreparedSync",
    "SyncOptions",
    "SyncParams",
    "SyncReport",
    "default_sequence",
    "prepare_sync",
    "read_onboard",
    "read_poses",
    "sync_frames",
    "with_image_counts",
    "write_frames",
]

ProgressFn = Callable[[int], None]

_GENERIC_DIRS = {"onboard", "frames", "images", "img", "rgb", "camera", "cam"}
_REASON_TEXT = {
    "before-start": "before the first pose",
    "after-end": "after the last pose",
    "gap": "in a tracking gap longer than the max gap",
    "nan-neighbour": "next to lost poses with no close tracked pose beyond them",
    "no-poses": "no usable poses at all",
    "bad-image": "unreadable images (empty, truncated or corrupt; skipped)",
}

#: Per-frame tracking-quality columns ``sync`` adds when the poses table has them: name ->
#: meaning (also the card's column docs).
QUALITY_COLUMNS: dict[str, str] = {
    "status": "'tracked': the frame lies between two consecutive overhead frames that "
    "aruco-track both tracked (or exactly at one); 'interpolated': its pose was "
    "interpolated across a tracker gap, i.e. overhead frames between the two tracked poses "
    "it comes from were 'interpolated' or 'lost' in the track (the gap is still shorter "
    "than the max gap of sync)",
    "reproj_err_px": "robot-marker reprojection error (px) of the nearer (in time) of the "
    "two tracked poses the frame was interpolated between",
    "marker_px": "robot-marker side in the overhead image (px) at the nearer of the two "
    "tracked poses the frame was interpolated between",
    "n_anchors": "anchors detected in the overhead frame of the nearer of the two tracked "
    "poses the frame was interpolated between",
}


#: The card's doc of the ``robot`` column sync adds when it picks a robot.
ROBOT_COLUMN = (
    "marker id of the robot (in the arena) whose overhead poses label the frame; the onboard "
    "camera rode on it"
)


@dataclass(frozen=True)
class SyncReport:
    """What :func:`sync_frames` labelled, and what it could not label and why."""

    n_frames: int
    n_labelled: int
    dropped: Mapping[str, int]
    """Reason label (``before-start``, ``after-end``, ``gap``, ``nan-neighbour``) -> count."""
    offset_ms: float
    max_gap_ms: float
    n_source_poses: int
    pose_dt_ms_median: float
    pose_dt_ms_max: float
    images: str
    frames_span_ns: tuple[int, int]
    poses_span_ns: tuple[int, int]
    warnings: tuple[str, ...] = field(default=())

    def to_json(self) -> dict[str, Any]:
        """The report as the card's provenance records it (the warnings are not part of it)."""

        def f(v: float) -> float | None:
            return v if math.isfinite(v) else None

        return {
            "n_frames": self.n_frames,
            "n_labelled": self.n_labelled,
            "dropped": dict(self.dropped),
            "offset_ms": self.offset_ms,
            "max_gap_ms": self.max_gap_ms,
            "n_source_poses": self.n_source_poses,
            "pose_dt_ms_median": f(self.pose_dt_ms_median),
            "pose_dt_ms_max": f(self.pose_dt_ms_max),
            "images": self.images,
            "frames_span_ns": list(self.frames_span_ns),
            "poses_span_ns": list(self.poses_span_ns),
        }

    def summary(self) -> str:
        """What was labelled, and why the rest was not (without :attr:`warnings`)."""
        n_drop = self.n_frames - self.n_labelled
        why = "; ".join(
            f"{n} {_REASON_TEXT.get(k, k)}" for k, n in sorted(self.dropped.items()) if n
        )
        lines = [
            f"{self.n_labelled} of {self.n_frames} onboard frames labelled from "
            f"{self.n_source_poses} tracked poses (offset {self.offset_ms:g} ms, max gap "
            f"{self.max_gap_ms:g} ms); nearest pose median {self.pose_dt_ms_median:.1f} ms, "
            f"max {self.pose_dt_ms_max:.1f} ms. Images {self.images}.",
            f"{n_drop} not labelled" + (f": {why}." if why else "."),
        ]
        return "\n".join(lines)


def _default_sequence(frames: OnboardFrames) -> str:
    return default_sequence(frames.source)


def default_sequence(source: PathLike) -> str:
    """The sequence name of onboard frames at ``source``: a folder's name (its parent's for
    generic names like ``onboard`` or ``images``), a CSV's or video's stem."""
    p = Path(source).resolve()
    if p.is_dir():
        return p.parent.name if p.name.lower() in _GENERIC_DIRS and p.parent.name else p.name
    return p.stem


@dataclass(frozen=True)
class SyncOptions:
    """What :func:`sync_frames` is told (besides its inputs and output); validated once.

    ``offset_ms`` and ``max_gap_ms`` are recorded in the card's ``sync`` step.
    """

    offset_ms: float = 0.0
    """The onboard clock is ahead of the overhead clock by this much (overhead time =
    onboard stamp - offset)."""
    max_gap_ms: float = 200.0
    """Interpolate only between tracked poses less than this apart."""
    sequence: str | None = None
    """The dataset's sequence name [default: from the FRAMES path]."""
    units: Units | None = None
    """The poses' units [default: ``poses.attrs["units"]`` / the file's metadata]."""
    skip_bad_images: bool = False
    """Leave out (and count as ``bad-image``) image files that are empty, truncated or
    corrupt, instead of refusing them."""
    robot: int | None = None
    """The robot (its marker id) whose poses label the frames: required with a poses table
    of several robots (a ``robot`` column); with one robot's table it must be that robot's
    id. The frames then get a ``robot`` column."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_gap_ms) and 0 < self.max_gap_ms <= MAX_MS):
            raise ParameterError(
                f"max_gap_ms must be in (0, {MAX_MS:g}] ms, got {self.max_gap_ms!r}"
            )
        if not (math.isfinite(self.offset_ms) and abs(self.offset_ms) <= MAX_MS):
            raise ParameterError(
                f"offset_ms must be a finite number of ms, at most {MAX_MS:g} in size, "
                f"got {self.offset_ms!r}"
            )
        if self.robot is not None and (
            isinstance(self.robot, bool) or not isinstance(self.robot, int) or self.robot < 0
        ):
            raise ParameterError(
                f"robot must be a robot's marker id (a non-negative integer), got {self.robot!r}"
            )


class SyncParams(TypedDict, total=False):
    """The fields of :class:`SyncOptions`, as single keywords of :func:`sync_frames`."""

    offset_ms: float
    max_gap_ms: float
    sequence: str | None
    units: Units | None
    skip_bad_images: bool
    robot: int | None


def sync_frames(
    frames_src: PathLike | OnboardFrames,
    poses: pd.DataFrame | PathLike,
    out: PathLike,
    *,
    options: SyncOptions | None = None,
    times: PathLike | None = None,
    onboard_camera: OnboardCamera | PathLike | None = None,
    overwrite: bool = False,
    progress: ProgressFn | None = None,
    **overrides: Unpack[SyncParams],
) -> tuple[Path, SyncReport]:
    """Label onboard frames with interpolated overhead poses and write a dataset.

    Args:
        frames_src: a folder of ns-named images, a CSV ``image,timestamp_ns``, a video
            (with ``times``), or an :class:`OnboardFrames`.
        poses: a poses DataFrame (e.g. from :func:`~labeltools.tracking.track_video`) or
            the path of a poses Parquet file.
        out: the dataset directory to write (must not exist unless ``overwrite``).
        options: see :class:`SyncOptions` (default: its defaults): ``offset_ms``,
            ``max_gap_ms``, ``sequence``, ``units``, ``skip_bad_images``, ``robot``.
        times: per-frame stamps CSV when ``frames_src`` is a video.
        onboard_camera: the onboard camera (intrinsics and mount on the robot) for the
            card, or the path of a camera file (:func:`~labeltools.camera.read_onboard_camera`).
        overwrite: replace an existing dataset at ``out``.
        progress: called with the number of frames written since its last call.
        **overrides: single fields of ``options`` by name, replacing those of ``options``
            (``sync_frames(src, poses, out, offset_ms=40)``).

    Returns:
        The dataset path and a :class:`SyncReport`.

    Raises:
        InputError: unreadable inputs (a corrupt image unless ``skip_bad_images``), no
            tracked pose, duplicate pose times, no frame could be labelled, unknown units;
            poses of several robots without ``robot``, or without that robot.
        ParameterError: ``offset_ms`` or ``max_gap_ms`` not finite or out of range.
    """
    opts = resolved("sync_frames", SyncOptions, options, overrides)
    job = prepare_sync(frames_src, poses, times=times, opts=opts, onboard_camera=onboard_camera)
    report = _write_dataset(out, job, overwrite=overwrite, progress=progress)
    return Path(out), report


@dataclass(frozen=True)
class PreparedSync:
    """A sync worked out but not written: inputs read and checked, frames labelled."""

    src: _Inputs
    labels: _Labels
    report: SyncReport
    """Without the images' fate (set when they are written)."""
    seq: str
    quality: dict[str, Any]
    columns: dict[str, str]
    camera: OnboardCamera | None
    opts: SyncOptions

    def card(self, report: SyncReport) -> Card:
        """The dataset card of this sync alone."""
        card = _card(self.src, self.seq, self.opts, report, self.columns)
        return dataclasses.replace(card, camera=self.camera)


def prepare_sync(
    frames_src: PathLike | OnboardFrames,
    poses: pd.DataFrame | PathLike,
    *,
    times: PathLike | None,
    opts: SyncOptions,
    onboard_camera: OnboardCamera | PathLike | None = None,
) -> PreparedSync:
    """Read and check the inputs and label the frames, as :func:`sync_frames` does before
    it writes anything (same arguments, same errors)."""
    src = _read_inputs(frames_src, poses, times, opts)
    camera = resolve_camera(onboard_camera, src.fingerprints, src.sources)
    pose = _source_poses(src.poses, src.poses_name)
    bad, bad_note = _bad_images(src.frames, skip=opts.skip_bad_images)
    labels = _label(src.frames, pose, bad, opts)
    warnings: list[str] = [bad_note] if bad_note else []
    if labels.n_labelled / len(src.frames) < 0.5:
        warnings.append(
            f"only {labels.n_labelled} of {len(src.frames)} frames could be labelled; check "
            "the clock offset and the tracking report"
        )
    report = SyncReport(
        n_frames=len(src.frames),
        n_labelled=labels.n_labelled,
        dropped=labels.dropped,
        offset_ms=opts.offset_ms,
        max_gap_ms=opts.max_gap_ms,
        n_source_poses=int(pose.usable.sum()),
        pose_dt_ms_median=float(np.median(labels.dt_ns)) * 1e-6,
        pose_dt_ms_max=float(np.max(labels.dt_ns)) * 1e-6,
        images="encoded as PNG" if src.frames.kind == "video" else "linked",
        frames_span_ns=labels.frames_span,
        poses_span_ns=labels.poses_span,
        warnings=tuple(warnings),
    )
    quality = _quality_columns(pose.table, pose.usable, labels.q)
    return PreparedSync(
        src=src,
        labels=labels,
        report=report,
        seq=opts.sequence or _default_sequence(src.frames),
        quality=quality,
        columns={c: QUALITY_COLUMNS[c] for c in quality}
        | ({} if opts.robot is None else {"robot": ROBOT_COLUMN}),
        camera=camera,
        opts=opts,
    )


def with_image_counts(report: SyncReport, linked: int, copied: int) -> SyncReport:
    """Say how the images got into the dataset, and warn that hard links share bytes."""
    if report.images != "linked":
        return report
    parts = []
    if linked:
        parts.append(f"{linked} hard-linked (shared with the source: editing one edits both)")
    if copied:
        parts.append(f"{copied} copied (another filesystem, or no hard links there)")
    return dataclasses.replace(report, images="; ".join(parts) or "none written")


@dataclass(frozen=True)
class _Inputs:
    """The inputs of a sync, read and checked: frames, poses, their names and fingerprints."""

    frames: OnboardFrames
    poses: pd.DataFrame
    poses_name: str
    units: Units
    times: PathLike | None
    fingerprints: dict[str, str]
    sources: list[PathLike]
    """Every file the dataset is made from: the output may not be, contain or lie in one."""


def _read_inputs(
    frames_src: PathLike | OnboardFrames,
    poses: pd.DataFrame | PathLike,
    times: PathLike | None,
    opts: SyncOptions,
) -> _Inputs:
    import pandas as pd

    from labeltools.dataset import fingerprint

    inputs: dict[str, str] = {}
    sources: list[PathLike] = []
    if isinstance(poses, pd.DataFrame):
        pdf = poses
        poses_name = "poses"
    else:
        pdf = read_poses(poses)
        poses_name = str(poses)
        inputs["poses"] = fingerprint(poses)
        sources.append(poses)
    u = opts.units or pdf.attrs.get("units")
    if u not in ("m", "mm"):
        raise InputError(
            f"the units of {poses_name} are not recorded; pass units='m' or 'mm' "
            "(files written by labeltools aruco-track carry them)"
        )
    frames = (
        frames_src
        if isinstance(frames_src, OnboardFrames)
        else read_onboard(frames_src, times=times)
    )
    inputs["frames"] = fingerprint(frames.source)
    # A folder covers its images; a CSV's images may lie anywhere.
    sources += [frames.source, *(frames.paths if frames.kind == "csv" else ())]
    if times is not None:
        sources.append(times)
    missing = [c for c in ("timestamp_ns", "x", "y", "yaw") if c not in pdf.columns]
    if missing:
        raise InputError(f"{poses_name} lacks column(s) {', '.join(missing)}")
    pdf = one_robot(pdf, poses_name, opts.robot)
    return _Inputs(frames, pdf, poses_name, u, times, inputs, sources)


@dataclass(frozen=True)
class _SourcePoses:
    """The poses sorted by time (plain index), and the tracked ones to interpolate from."""

    table: pd.DataFrame
    t: IntArray
    x: FloatArray
    """NaN where the pose is not ``tracked``."""
    y: FloatArray
    yaw: FloatArray
    usable: BoolArray


def _source_poses(pdf: pd.DataFrame, name: str) -> _SourcePoses:
    pdf, t = _sorted_poses(pdf, name)
    x = pdf["x"].to_numpy(dtype=np.float64).copy()
    y = pdf["y"].to_numpy(dtype=np.float64).copy()
    yaw = pdf["yaw"].to_numpy(dtype=np.float64).copy()
    if "status" in pdf.columns:
        not_tracked = pdf["status"].astype(str).to_numpy() != "tracked"
        x[not_tracked] = np.nan
    usable = np.isfinite(x) & np.isfinite(y) & np.isfinite(yaw)
    if not usable.any():
        raise InputError(_no_tracked_pose(pdf, name))
    return _SourcePoses(pdf, t, x, y, yaw, usable)


@dataclass(frozen=True)
class _Labels:
    """The interpolated poses of the labelled frames, and the others counted by reason."""

    idx: IntArray
    """Frames labelled (indices into the onboard frames)."""
    q: IntArray
    """Their overhead-clock times."""
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    dt_ns: IntArray
    """Time to the nearest source pose."""
    dropped: dict[str, int]
    frames_span: tuple[int, int]
    poses_span: tuple[int, int]

    @property
    def n_labelled(self) -> int:
        return len(self.idx)


def _label(frames: OnboardFrames, pose: _SourcePoses, bad: BoolArray, opts: SyncOptions) -> _Labels:
    """Interpolate the poses at every frame's overhead time; leave out the ``bad`` frames.

    Raises:
        InputError: the offset takes a stamp out of int64, or no frame can be labelled.
    """
    from labeltools.sync import Reason, apply_offset, interpolate_poses

    offset_ns = round(opts.offset_ms * 1e6)
    try:
        q = apply_offset(frames.timestamps_ns, offset_ns)
    except ValueError as exc:
        raise InputError(
            f"the stamps of {frames.source} shifted by offset_ms={opts.offset_ms:g} leave the "
            "int64 nanosecond range; check the stamps and the offset"
        ) from exc
    max_gap_ns = max(1, round(opts.max_gap_ms * 1e6))
    res = interpolate_poses(pose.t, pose.x, pose.y, pose.yaw, q, max_gap_ns=max_gap_ns)
    ok = res.valid & ~bad
    dropped = {
        Reason(int(c)).label: int(n)
        for c, n in zip(*np.unique(res.reason[~bad], return_counts=True), strict=True)
        if c != Reason.OK
    }
    if bad.any():
        dropped["bad-image"] = int(bad.sum())
    tu = pose.t[pose.usable]
    poses_span = (int(tu[0]), int(tu[-1]))
    frames_span = (int(q.min()), int(q.max())) if q.size else (0, 0)
    if not ok.any():
        raise InputError(
            f"none of the {len(frames)} frames in {frames.source} could be labelled "
            f"({', '.join(f'{n} {k}' for k, n in dropped.items())}): on the overhead clock "
            f"the frames span {frames_span[0]}..{frames_span[1]} ns and the tracked poses "
            f"{poses_span[0]}..{poses_span[1]} ns; check offset_ms={opts.offset_ms:g}, and "
            "that both use one clock (give aruco-track the overhead video's real stamps, "
            "times=CSV)"
        )
    idx = np.flatnonzero(ok)
    return _Labels(
        idx=idx,
        q=q[idx],
        x=res.x[idx],
        y=res.y[idx],
        yaw=res.yaw[idx],
        dt_ns=res.dt_ns[idx],
        dropped=dropped,
        frames_span=frames_span,
        poses_span=poses_span,
    )


#: What the card's ``extra.tracking`` keeps of the tracking report.
_TRACKING_KEYS = (
    "source",
    "n_frames",
    "n_tracked",
    "focal_px",
    "focal_estimated",
    "tilt_deg",
    "camera_reproj_err_px",
    "median_reproj_err_px",
    "naive_floor",
    "camera",
)


def _card(
    src: _Inputs, seq: str, opts: SyncOptions, report: SyncReport, columns: dict[str, str]
) -> Card:
    """The dataset card: the ``sync`` step, and the arena and camera from the poses."""
    from labeltools.dataset import Card, Step

    step = Step(
        step="sync",
        parameters={
            "frames": str(src.frames.source),
            "frames_kind": src.frames.kind,
            "poses": src.poses_name,
            "offset_ms": opts.offset_ms,
            "max_gap_ms": opts.max_gap_ms,
            "sequence": seq,
            **({} if opts.robot is None else {"robot": opts.robot}),
        },
        inputs=src.fingerprints,
        summary=report.to_json(),
    )
    extra: dict[str, Any] = {}
    arena = src.poses.attrs.get("arena")
    if isinstance(arena, Mapping):
        extra["arena"] = dict(arena)
    track = src.poses.attrs.get("track")
    if isinstance(track, dict):
        extra["tracking"] = {k: track[k] for k in _TRACKING_KEYS if k in track}
        own = [
            r
            for r in track.get("robots") or []
            if isinstance(r, Mapping) and r.get("id") == opts.robot
        ]
        if own:
            # Several robots: the card counts the labelled robot's poses.
            keys = ("n_tracked", "n_interpolated", "n_lost", "median_reproj_err_px")
            extra["tracking"].update({k: own[0][k] for k in keys if k in own[0]})
            extra["tracking"]["robot"] = opts.robot
    return Card(name=seq, units=src.units, provenance=(step,), columns=columns, extra=extra)


def _write_dataset(
    out: PathLike, job: PreparedSync, *, overwrite: bool, progress: ProgressFn | None
) -> SyncReport:
    """Write the labelled frames' images (linked or encoded), table and card to ``out``;
    return the report with the images' fate."""
    from labeltools.dataset import open_writer

    with open_writer(out, overwrite=overwrite, inputs=job.src.sources) as w:
        df = write_frames(w, job, progress=progress)
        report = with_image_counts(job.report, w.linked, w.copied)
        w.finish(df, job.card(report))
    return report


def write_frames(
    w: DatasetWriter, job: PreparedSync, *, prefix: str = "", progress: ProgressFn | None
) -> pd.DataFrame:
    """Write the labelled frames' images into ``w``; return their frame rows.

    ``prefix`` (``"<sequence>/"`` in a dataset of many sequences) goes before every image
    name and frame id, so the sequences' images and ids never meet.
    """
    import pandas as pd

    frames, idx, labels = job.src.frames, job.labels.idx, job.labels
    rel: list[str] = []
    if frames.kind == "video":
        rel = _encode_video_frames(w, frames, idx, job.src.times, progress, prefix=prefix)
    else:
        for n, i in enumerate(idx, start=1):
            rel.append(w.link_image(frames.paths[i], prefix + frames.names[i]))
            if progress is not None and n % 50 == 0:
                progress(50)
        if progress is not None and len(idx) % 50:
            progress(len(idx) % 50)
    names = [frames.names[i] for i in idx]
    return pd.DataFrame(
        {
            "frame_id": [prefix + n.rsplit(".", 1)[0] for n in names],
            "sequence": job.seq,
            "timestamp_ns": frames.timestamps_ns[idx],
            "image_path": rel,
            "x": labels.x,
            "y": labels.y,
            "yaw": labels.yaw,
            "pose_source": "aruco",
            "pose_dt_ns": labels.dt_ns.astype(np.int64),
            **job.quality,
            **({} if job.opts.robot is None else {"robot": np.int64(job.opts.robot)}),
        }
    )


def _sorted_poses(pdf: pd.DataFrame, name: str) -> tuple[pd.DataFrame, IntArray]:
    """The poses sorted by time, and their times; duplicate or null times are refused.

    Errors give rows as counted from 1 in the file (or the DataFrame as given).
    """
    ts = pdf["timestamp_ns"]
    null = ts.isna().to_numpy()
    if null.any():
        r = int(np.flatnonzero(null)[0]) + 1
        raise InputError(
            f"{name}, row {r} (counted from 1): timestamp_ns is null; every pose needs the "
            "time of its overhead frame"
        )
    raw = ts.to_numpy(dtype=np.int64)
    order = np.argsort(raw, kind="stable")
    t = raw[order]
    dup = np.flatnonzero(np.diff(t) == 0)
    if dup.size:
        i = int(dup[0])
        a, b = sorted((int(order[i]), int(order[i + 1])))
        frames = ""
        if "frame_index" in pdf.columns:
            fi = pdf["frame_index"]
            frames = f", frame_index {fi.iloc[a]} and {fi.iloc[b]}"
        raise InputError(
            f"{name}: rows {a + 1} and {b + 1} (counted from 1{frames}) have the same "
            f"timestamp_ns {int(t[i])}; every pose needs its own time: rerun aruco-track "
            "with times=CSV (stamps that strictly increase)"
        )
    return pdf.take(order).reset_index(drop=True), t


def _no_tracked_pose(pdf: pd.DataFrame, name: str) -> str:
    """Why no pose of ``pdf`` can be a source pose, and what to check."""
    n = len(pdf)
    if n == 0:
        return (
            f"{name} has no poses (0 rows); rerun aruco-track on the overhead video of this session"
        )
    if "status" in pdf.columns:
        counts = Counter(pdf["status"].astype(str))
        how = ", ".join(f"{k} {c}" for k, c in sorted(counts.items()))
        what = f"none of its {n} poses is 'tracked' ({how})"
    else:
        what = f"all of its {n} poses are NaN"
    return (
        f"no pose in {name} was tracked: {what}, so there is nothing to interpolate from; "
        "check the aruco-track summary: is the robot marker in view, and do [robot] id and "
        "size in the arena file match the printed marker?"
    )


def _bad_images(frames: OnboardFrames, *, skip: bool) -> tuple[BoolArray, str | None]:
    """Which image files are empty, truncated or corrupt (refused unless ``skip``), and a
    warning naming the first when they are skipped.

    Every file is checked (PNG chunk CRCs, JPEG segments, see
    :func:`~labeltools.tracking.frames.image_problem`): a dataset must not hold an image
    that fails only when it is loaded for training.
    """
    bad = np.zeros(len(frames), dtype=bool)
    first: tuple[Path, str] | None = None
    for i, path in enumerate(frames.paths):
        problem = image_problem(path)
        if problem is not None:
            bad[i] = True
            first = first or (path, problem)
    if first is not None and not skip:
        n = int(bad.sum())
        more = f" ({n} unreadable images in all)" if n > 1 else ""
        raise InputError(
            f"image {first[0]} is {first[1]}{more}; replace or remove it, or pass "
            "skip_bad_images=True to leave unreadable images out"
        )
    note = None
    if first is not None:
        note = f"left out {int(bad.sum())} unreadable image(s), e.g. {first[0]} ({first[1]})"
    return bad, note


def _quality_columns(poses: pd.DataFrame, usable: BoolArray, q: IntArray) -> dict[str, Any]:
    """The tracker's quality columns for frames at overhead times ``q`` (all labelled).

    ``poses`` is sorted by time with a plain index; ``usable`` marks the source poses.
    Values come from the nearer of the two usable poses bracketing each query (the
    earlier on a tie); ``status`` says whether unusable rows lie between the two.
    """
    import pandas as pd

    present = [c for c in QUALITY_COLUMNS if c in poses.columns]
    if not present or not q.size:
        return {}
    uidx = np.flatnonzero(usable)
    tu = poses["timestamp_ns"].to_numpy(dtype=np.int64)[uidx]
    # Every query is labelled, so it lies inside [tu[0], tu[-1]].
    left = np.clip(np.searchsorted(tu, q, side="right") - 1, 0, tu.size - 1)
    right = np.clip(np.searchsorted(tu, q, side="left"), 0, tu.size - 1)
    nearer = np.where(q - tu[left] <= tu[right] - q, left, right)
    rows = uidx[nearer]
    out: dict[str, Any] = {}
    for c in present:
        if c == "status":
            bridged = uidx[right] - uidx[left] > 1
            out[c] = pd.Categorical(
                np.where(bridged, "interpolated", "tracked"),
                categories=["tracked", "interpolated"],
            )
        else:
            out[c] = poses[c].take(rows).reset_index(drop=True)
    return out


def _encode_video_frames(
    writer: Any,
    frames: OnboardFrames,
    idx: IntArray,
    times: PathLike | None,
    progress: ProgressFn | None,
    *,
    prefix: str = "",
) -> list[str]:
    import cv2

    # Entries are in video order (the times file is strictly increasing).
    wanted = {int(i): int(i) for i in idx}
    by_entry: dict[int, str] = {}
    src = f"times file {times}" if times is not None else "the onboard frames' times"
    stream = iter_frames(frames.source, times=frames.timestamps_ns, times_source=src)
    with contextlib.closing(stream):
        for vi, _, img in stream:
            entry = wanted.get(vi)
            if entry is None:
                continue
            ok, buf = cv2.imencode(".png", img)
            if not ok:
                raise InputError(f"cannot encode frame {vi} of {frames.source} as PNG")
            name = prefix + frames.names[entry]
            by_entry[entry] = writer.write_image_bytes(name, buf.tobytes())
            if progress is not None:
                progress(1)
    return [by_entry[int(i)] for i in idx]
