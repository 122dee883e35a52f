"""``labeltools sync``: label onboard frames with poses interpolated from the overhead track."""

from __future__ import annotations

from functools import partial
from typing import Any

import click

from labeltools.cli._batch import (
    batch_from,
    batch_options,
    manifest_option,
    recordings_of,
    refuse_batch_flags,
    run_batch,
    select_shard,
    shard_of,
)
from labeltools.cli._common import (
    DATASET_OUTPUT_HELP,
    field_option,
    input_file_option,
    milliseconds,
    onboard_camera_option,
    output_options,
    progress,
    report_done,
)
from labeltools.onboard import SyncOptions, read_onboard, sync_frames

#: The library's defaults, shown by --help (options are named as SyncOptions' fields).
_DEFAULT = SyncOptions()


@click.command(name="sync")
@click.argument("frames", required=False, type=click.Path(exists=True, dir_okay=True))
@input_file_option(
    "--poses",
    help="Poses Parquet file written by `labeltools aruco-track` (with --manifest: a "
    "poses column per session).",
)
@input_file_option(
    "--times",
    help="CSV frame,timestamp_ns: the onboard stamp of every frame when FRAMES is a video.",
)
@field_option(
    _DEFAULT,
    "--offset-ms",
    type=milliseconds(),
    help="The onboard clock is ahead of the overhead clock by this much "
    "(overhead time = onboard stamp - offset).",
)
@field_option(
    _DEFAULT,
    "--max-gap-ms",
    type=milliseconds(min=0, min_open=True),
    help="Interpolate only between tracked poses less than this far apart in time (tighter "
    "than aruco-track's default: an onboard label should not span a lost stretch).",
)
@click.option("--sequence", help="Sequence name in the dataset [default: from the FRAMES path].")
@click.option(
    "--skip-bad-images",
    is_flag=True,
    help="Leave out images that are empty, truncated or corrupt (counted in the summary) "
    "instead of refusing them.",
)
@click.option(
    "--robot",
    type=click.IntRange(min=0),
    help="Marker id of the robot the onboard camera rode on: picks its poses from a poses "
    "table of several robots (an arena with [[robot]] tables; required there), and adds a "
    "robot column to the frames.",
)
@onboard_camera_option
@manifest_option
@batch_options
@output_options(DATASET_OUTPUT_HELP)
def sync_cmd(
    *,
    frames: str | None,
    poses: str | None,
    manifest: str | None,
    times: str | None,
    onboard_camera: str | None,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Give every onboard frame in FRAMES the overhead pose at its capture time.

    FRAMES is a folder of images named by their ns stamp (1700000000123456789.png), a
    CSV with columns image,timestamp_ns, or a video with --times. x, y are interpolated
    linearly and yaw along the shortest arc, only between two tracked poses less than
    --max-gap-ms apart, never extrapolated. Frames that cannot be labelled are counted
    per reason and left out. Every image file is checked first: an empty, truncated or
    corrupt one is an error (or, with --skip-bad-images, left out and counted). Images
    are hard-linked into DATASET/images/ (copied across filesystems; video frames are
    written as PNG).

    With --manifest (columns frames, poses, onboard_times, offset_ms, sequence: one row
    per session) every session becomes one sequence of one dataset, --workers at a time;
    frame ids and images are then prefixed with the sequence.

    \b
    Examples:
      labeltools sync session/onboard --poses poses.parquet --offset-ms 35 -o raw/
      labeltools sync --manifest sessions.csv --workers 2 -o raw/
    """
    from labeltools._io import check_output

    if manifest is not None:
        _sync_many(manifest, frames=frames, poses=poses, times=times,
                   onboard_camera=onboard_camera, output=output, overwrite=overwrite,
                   params=params)  # fmt: skip
        return
    if frames is None or poses is None:
        raise click.UsageError(
            "give the onboard FRAMES and --poses, or a --manifest listing the sessions"
        )
    refuse_batch_flags(params, "is for several sessions: give a --manifest")

    # The output may not be, contain or lie inside an input, --overwrite or not (the
    # library checks the listed images too, when it writes).
    inputs = [p for p in (frames, poses, times, onboard_camera) if p is not None]
    check_output(output, overwrite=overwrite, inputs=inputs)
    onboard = read_onboard(frames, times=times)
    with progress(len(onboard), "syncing") as update:
        out, report = sync_frames(
            onboard,
            poses,
            output,
            times=times,
            onboard_camera=onboard_camera,
            overwrite=overwrite,
            progress=update,
            **params,
        )
    report_done(report, wrote=out)


def _sync_many(
    manifest: str,
    *,
    frames: str | None,
    poses: str | None,
    times: str | None,
    onboard_camera: str | None,
    output: str,
    overwrite: bool,
    params: dict[str, Any],
) -> None:
    """One dataset of the manifest's sessions."""
    from labeltools._io import check_output
    from labeltools.onboard_many import sessions_of, sync_many

    if frames is not None or poses is not None or times is not None:
        raise click.UsageError(
            "with --manifest the frames, poses and times come from its rows: drop FRAMES, "
            "--poses and --times (or give them in the manifest)"
        )
    batch = batch_from(params)
    shard = shard_of(params)
    items = recordings_of((), manifest)
    if shard is not None:
        items = select_shard(shard, items)
    sessions = sessions_of(items, offset_ms=params.pop("offset_ms"))
    inputs = [p for s in sessions for p in (s.frames, s.poses, s.times) if p is not None]
    check_output(output, overwrite=overwrite, inputs=inputs)
    options = SyncOptions(**{k: v for k, v in params.items() if k != "sequence"})
    if params.get("sequence"):
        raise click.UsageError("with --manifest, name the sessions in its sequence column")
    step = partial(
        sync_many,
        sessions,
        output,
        options=options,
        onboard_camera=onboard_camera,
        batch=batch,
        overwrite=overwrite,
    )
    run_batch(step, "syncing", len(sessions), word="sessions", wrote=output)
