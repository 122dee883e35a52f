"""``labeltools aruco-track``: robot pose per overhead frame from ArUco anchors."""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import click

from labeltools.cli._batch import (
    batch_from,
    manifest_option,
    recordings_of,
    refuse_batch_flags,
    run_batch,
    select_shard,
    session_options,
    shard_of,
)
from labeltools.cli._common import (
    F,
    field_option,
    finite,
    input_file_option,
    milliseconds,
    options_of,
    output_options,
    progress,
    report_done,
    warnings_as_notes,
)
from labeltools.tracking.config import TrackConfig

#: The library's defaults, shown by --help (options are named as TrackConfig's fields).
_DEFAULT = TrackConfig()
#: An option whose default is the TrackConfig field it sets.
_track_option = partial(field_option, _DEFAULT)


def _rate_limit(flag: str, field: str, what: str) -> Callable[[F], F]:
    """The TrackConfig ``field``: the fastest motion (``what``) a detection may imply."""
    return _track_option(
        flag,
        field,
        type=finite(min=0, min_open=True),
        help=f"Reject detections implying a faster {what}.",
    )


@click.command(name="aruco-track")
@click.argument("videos", nargs=-1, type=click.Path(dir_okay=True))
@input_file_option(
    "--arena",
    help="Arena TOML: dictionary, units, anchors, robot marker ([robot], or [[robot]] tables "
    "for several robots: the poses then get a robot column; see docs/tracking.md); "
    "required unless every --manifest row gives its arena.",
)
@input_file_option(
    "--camera",
    help="OpenCV camera file (camera_matrix, distortion_coefficients). Without it the "
    "focal length is estimated from the anchors and distortion is taken as zero.",
)
@input_file_option(
    "--times",
    help="CSV frame,timestamp_ns with one row per frame [default: the video's "
    "presentation times, or the ns stamps in image names].",
)
@_track_option(
    "--max-gap-ms",
    type=milliseconds(min=0),
    help="Interpolate gaps between tracked frames up to this long (marked 'interpolated'); "
    "longer than sync's default because a few lost overhead frames are common and cheap.",
)
@_rate_limit("--max-speed", "max_speed_m_s", "robot (m/s)")
@_rate_limit("--max-yaw-rate", "max_yaw_rate_deg_s", "turn (deg/s)")
@_track_option(
    "--calib-frames",
    type=click.IntRange(min=1),
    help="Frames of anchor detections the static camera is fitted to.",
)
@click.option(
    "--no-roi",
    is_flag=True,
    help="Search every frame in full (slower; for checking the region-of-interest search).",
)
@click.option(
    "--naive-floor",
    is_flag=True,
    help="Map the robot through the FLOOR homography, ignoring the marker height (the "
    "published method; wrong by centimetres, for comparison only).",
)
@click.option(
    "--estimate-height",
    is_flag=True,
    help="Measure the robot marker's height from its apparent size (a camera model is "
    "fitted even for a marker on the floor) and map it through that plane instead of the "
    "arena's [robot] height; the summary reports it either way.",
)
@click.option(
    "--refine-camera",
    is_flag=True,
    help="Refine focal length, k1 and the camera pose jointly over the anchors and the "
    "robot detections (known side and height) and use that camera: for an uncalibrated or "
    "mis-calibrated camera. Without it the refinement runs as a check that warns.",
)
@manifest_option
@session_options
@output_options(
    "Output poses Parquet file; with several videos or --manifest, a folder of one "
    "<session>.parquet each (must not exist unless --overwrite)."
)
def aruco_track(
    *,
    videos: tuple[str, ...],
    manifest: str | None,
    arena: str | None,
    camera: str | None,
    times: str | None,
    no_roi: bool,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Track the robot marker in overhead VIDEOS (video files or directories of images).

    The static camera is fitted once to the anchor markers (solvePnP on their
    time-averaged corners); the robot marker is then mapped through the homography of its
    own plane z = height, not the floor's. One row per frame: frame_index, timestamp_ns,
    x, y, yaw, status (tracked / interpolated / lost), reproj_err_px, marker_px,
    n_anchors; NaN pose where lost. Units are the arena's. Several videos (or a
    --manifest with per-session arena, camera and times) give a folder of one poses file
    per session, tracked --workers at a time.

    \b
    Examples:
      labeltools aruco-track session/overhead.mp4 --arena session/arena.toml \\
          --camera session/camera.yaml --times session/overhead_times.csv -o poses.parquet
      labeltools aruco-track --manifest sessions.csv --workers 2 -o tracks/
    """
    from labeltools._io import check_output
    from labeltools.tracking.frames import frame_count_hint
    from labeltools.tracking.poses import write_poses
    from labeltools.tracking.track import track_video

    items = recordings_of(videos, manifest, written_later=("poses",))  # sync's columns
    # One config for both paths; the flags' types already hold TrackConfig's bounds.
    config = options_of(TrackConfig, params, roi=not no_roi)
    if len(items) > 1 or manifest is not None:
        if times is not None:
            raise click.UsageError(
                "--times names one video's frame times: with several videos give each its "
                "times file in a --manifest (column times)"
            )
        _track_many(items, arena=arena, camera=camera, config=config, output=output,
                    overwrite=overwrite, params=params)  # fmt: skip
        return
    refuse_batch_flags(
        params, "is for several videos (or --manifest); one video is tracked in this process"
    )
    video = str(items[0])
    if not Path(video).exists():
        raise click.BadParameter(f"{video} does not exist", param_hint="VIDEOS")
    if arena is None:
        raise click.UsageError("--arena is needed: give the arena TOML of the session")

    # The output may not be, contain or lie inside an input, --overwrite or not.
    inputs = [p for p in (video, arena, camera, times) if p is not None]
    # Fail before the long run, not after it.
    check_output(output, overwrite=overwrite, inputs=inputs, kind="poses")
    # The report carries the tracking's warnings; the frame reader logs its own (a video
    # shorter than its header says), shown as notes too.
    with (
        warnings_as_notes("labeltools.tracking"),
        progress(frame_count_hint(video), "tracking") as update,
    ):
        poses, report = track_video(
            video, arena, camera=camera, times=times, config=config, progress=update
        )
    out = write_poses(poses, output, report=report, overwrite=overwrite, inputs=inputs)
    report_done(report, wrote=out)


def _track_many(
    items: list[Any],
    *,
    arena: str | None,
    camera: str | None,
    config: TrackConfig,
    output: str,
    overwrite: bool,
    params: dict[str, Any],
) -> None:
    """Several sessions, each with its own times: one poses file each in the folder ``output``."""
    from labeltools._io import check_output
    from labeltools.tracking.frames import frame_count_hint
    from labeltools.tracking.many import sessions_of, track_many

    batch = batch_from(params)
    shard = shard_of(params)
    if shard is not None:
        items = select_shard(shard, items)
    sessions = sessions_of(items, arena=arena, camera=camera)
    inputs = [p for s in sessions for p in (s.video, s.arena, s.camera, s.times) if p is not None]
    check_output(output, overwrite=overwrite, inputs=inputs, kind="tracks")
    hints = [frame_count_hint(s.video) for s in sessions]
    total = None if None in hints else sum(h for h in hints if h is not None)
    step = partial(track_many, sessions, output, config=config, batch=batch, overwrite=overwrite)
    with warnings_as_notes("labeltools.tracking"):
        run_batch(step, "tracking", len(sessions), length=total, word="sessions", wrote=output)
