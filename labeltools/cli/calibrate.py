"""``labeltools calibrate``: the camera file from views of a ChArUco board or a chessboard
(labeltools.rig.calibrate)."""

from __future__ import annotations

from typing import Any

import click

from labeltools.cli._common import (
    field_option,
    finite,
    output_option,
    overwrite_option,
    progress,
    quiet_ffmpeg,
    report_done,
)
from labeltools.rig.options import CalibrateOptions


@click.command("calibrate")
@click.argument("source", metavar="IMAGES_OR_VIDEO", type=click.Path())
@click.option(
    "--board",
    required=True,
    help="The board: charuco:COLSxROWS:SQUARE:MARKER:DICT (squares across x down, sides in "
    "mm, e.g. charuco:7x5:40:30:DICT_5X5_100) or chessboard:COLSxROWS:SQUARE (inner "
    "corners, e.g. chessboard:9x6:25).",
)
@output_option("Camera file to write: .yaml, .yml, .xml or .json (must not exist unless "
               "--overwrite).")  # fmt: skip
@field_option(
    CalibrateOptions,
    "--max-views",
    type=click.IntRange(4, 500),
    help="Most views to calibrate with: the sharpest that differ most in board position, "
    "size and tilt.",
)
@click.option("--fix-k3", is_flag=True, help="Hold k3 at 0 (mild lenses: k3 only fits noise).")
@field_option(
    CalibrateOptions,
    "--min-coverage",
    type=finite(0, 1),
    help="Refuse when the corners were seen in fewer of the image's 8 x 6 cells.",
)
@field_option(
    CalibrateOptions,
    "--max-rms",
    type=finite(0, min_open=True),
    help="Warn above this reprojection RMS (px).",
)
@click.option("--force", is_flag=True, help="Write the file even when the coverage is too low.")
@overwrite_option
def calibrate(*, source: str, board: str, output: str, **params: Any) -> None:
    """Calibrate a camera from IMAGES_OR_VIDEO (a folder of photos or a video of a board).

    Finds the board's corners in every image (up to 300 evenly spaced frames of a
    video), keeps the sharp views that differ most, runs OpenCV's calibration (k1, k2,
    p1, p2, k3) and writes the OpenCV FileStorage camera file that `aruco-track --camera`
    reads, with the RMS and per-view reprojection errors, the board and a coverage grid.
    Views whose corners fall in fewer than --min-coverage of the image's 8 x 6 cells are
    refused (unless --force); a high RMS or views that fit much worse than the rest are
    warned about. Print the board at exact size and measure a square before calibrating.

    \b
    Example:
      labeltools calibrate board-photos/ --board charuco:7x5:40:30:DICT_5X5_100 -o camera.yaml
      labeltools calibrate board.mp4 --board chessboard:9x6:25 -o camera.yaml --fix-k3
    """
    from pathlib import Path

    from labeltools.rig.calibrate import calibrate as run
    from labeltools.tracking.frames import frame_count_hint

    quiet_ffmpeg()
    total = frame_count_hint(source) if Path(source).exists() else None
    with progress(total, "calibrating") as update:
        path, report = run(source, board, output, progress=update, **params)
    report_done(report, wrote=path)
