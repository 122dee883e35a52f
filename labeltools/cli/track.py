"""``labeltools aruco-track``: robot pose per overhead frame from ArUco anchors."""

from __future__ import annotations

from typing import Any

import click

from labeltools.cli._common import (
    finite,
    milliseconds,
    options_of,
    output_option,
    overwrite_option,
    progress,
    report_done,
    warnings_as_notes,
)
from labeltools.tracking.config import TrackConfig

#: The library's defaults, shown by --help (options are named as TrackConfig's fields).
_DEFAULT = TrackConfig()


@click.command(name="aruco-track")
@click.argument("video", type=click.Path(exists=True, dir_okay=True))
@click.option(
    "--arena",
    required=True,
    type=click.Path(exists=True, dir_okay=False),
    help="Arena TOML: dictionary, units, anchors, robot marker (see docs/tracking.md).",
)
@click.option(
    "--camera",
    type=click.Path(exists=True, dir_okay=False),
    help="OpenCV camera file (camera_matrix, distortion_coefficients). Without it the "
    "focal length is estimated from the anchors and distortion is taken as zero.",
)
@click.option(
    "--times",
    type=click.Path(exists=True, dir_okay=False),
    help="CSV frame,timestamp_ns with one row per frame [default: the video's "
    "presentation times, or the ns stamps in image names].",
)
@click.option(
    "--max-gap-ms",
    type=milliseconds(min=0),
    default=_DEFAULT.max_gap_ms,
    show_default=True,
    help="Interpolate gaps between tracked frames up to this long (marked 'interpolated'); "
    "longer than sync's default because a few lost overhead frames are common and cheap.",
)
@click.option(
    "--max-speed",
    "max_speed_m_s",
    type=finite(min=0, min_open=True),
    default=_DEFAULT.max_speed_m_s,
    show_default=True,
    help="Reject detections implying a faster robot (m/s).",
)
@click.option(
    "--max-yaw-rate",
    "max_yaw_rate_deg_s",
    type=finite(min=0, min_open=True),
    default=_DEFAULT.max_yaw_rate_deg_s,
    show_default=True,
    help="Reject detections implying a faster turn (deg/s).",
)
@click.option(
    "--calib-frames",
    type=click.IntRange(min=1),
    default=_DEFAULT.calib_frames,
    show_default=True,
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
@output_option("Output poses Parquet file (must not exist unless --overwrite).")
@overwrite_option
def aruco_track(
    *,
    video: str,
    arena: str,
    camera: str | None,
    times: str | None,
    no_roi: bool,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Track the robot marker in an overhead VIDEO (a video file or a directory of images).

    The static camera is fitted once to the anchor markers (solvePnP on their
    time-averaged corners); the robot marker is then mapped through the homography of its
    own plane z = height, not the floor's. One row per frame: frame_index, timestamp_ns,
    x, y, yaw, status (tracked / interpolated / lost), reproj_err_px, marker_px,
    n_anchors; NaN pose where lost. Units are the arena's.

    \b
    Example:
      labeltools aruco-track session/overhead.mp4 --arena session/arena.toml \\
          --camera session/camera.yaml --times session/overhead_times.csv -o poses.parquet
    """
    from labeltools._io import check_output
    from labeltools.tracking.frames import frame_count_hint
    from labeltools.tracking.poses import write_poses
    from labeltools.tracking.track import track_video

    # The output may not be, contain or lie inside an input, --overwrite or not.
    inputs = [p for p in (video, arena, camera, times) if p is not None]
    # Fail before the long run, not after it.
    check_output(output, overwrite=overwrite, inputs=inputs, kind="poses")
    config = options_of(TrackConfig, params, roi=not no_roi)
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
