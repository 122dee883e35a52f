"""``labeltools markers`` (print-ready marker sheets) and ``labeltools arena init`` (a
commented arena file template): labeltools.rig."""

from __future__ import annotations

import click

from labeltools.cli._common import (
    choice_option,
    finite,
    output_option,
    overwrite_option,
    report_done,
)
from labeltools.rig.options import DEFAULT_PAGE, DEFAULT_QUIET_ZONE, PAGE_SIZES_MM


@click.command("markers")
@click.argument("arena", required=False, type=click.Path(dir_okay=False))
@click.option(
    "--board",
    metavar="SPEC",
    help="Print a calibration board instead, as `labeltools calibrate --board` takes it: "
    "charuco:COLSxROWS:SQUARE_MM:MARKER_MM:DICT or chessboard:COLSxROWS:SQUARE_MM "
    "(board.pdf and board.svg, exact size).",
)
@output_option("Folder for the sheets (must not exist unless --overwrite).")
@choice_option(
    "--page", choices=list(PAGE_SIZES_MM), default=DEFAULT_PAGE, help="Paper size (portrait)."
)
@click.option(
    "--quiet-zone",
    type=finite(0, 10),
    default=DEFAULT_QUIET_ZONE,
    show_default=True,
    help="White border around each marker, in cells (a cell is the side / (bits + 2)).",
)
@overwrite_option
def markers(
    *,
    arena: str | None,
    board: str | None,
    output: str,
    page: str,
    quiet_zone: float,
    overwrite: bool,
) -> None:
    """Print-ready sheets of every marker in ARENA (an arena TOML file), at exact size.

    Writes markers.pdf (all pages) and markers-N.svg (one per page) into the output
    folder. Each anchor and the robot marker is drawn as vector cells with the black
    square exactly the arena's `size` (mm or m, converted), a white quiet zone, cut marks
    at the quiet zone's corners and a label below it (role, id, side, dictionary). Every
    page has a 100 mm ruler: print at 100 % (actual size, not "fit to page") and measure
    it before cutting. A marker too large for the page is refused, naming it.

    \b
    Example:
      labeltools arena init -o arena.toml
      labeltools markers arena.toml -o markers/
      labeltools markers session/arena.toml -o markers-letter/ --page letter --quiet-zone 2
      labeltools markers --board charuco:7x5:30:22:DICT_4X4_50 -o board/
    """
    from labeltools.rig.markers import write_marker_sheets

    if (arena is None) == (board is None):
        raise click.UsageError("give ARENA (its markers) or --board SPEC (a calibration board)")
    if board is not None:
        from labeltools.rig.board import write_board_sheet

        _, board_report = write_board_sheet(board, output, page=page, overwrite=overwrite)
        report_done(board_report)
        return
    assert arena is not None

    _, report = write_marker_sheets(
        arena,
        output,
        page=page,  # type: ignore[arg-type]  # click.Choice checked it
        quiet_zone=quiet_zone,
        overwrite=overwrite,
    )
    report_done(report)


@click.group("arena")
def arena_group() -> None:
    """Arena files: the anchors and the robot marker the tracker knows (docs/tracking.md).

    \b
    Example:
      labeltools arena init -o arena.toml
      labeltools markers arena.toml -o markers/
    """


@arena_group.command("init")
@output_option("Arena file to write (must not exist unless --overwrite).")
@click.option(
    "--dictionary",
    default="DICT_4X4_50",
    show_default=True,
    help="ArUco dictionary of the markers (any cv2.aruco DICT_* name).",
)
@choice_option(
    "--units", choices=["mm", "m"], default="mm", help="Units of the lengths in the file."
)
@overwrite_option
def arena_init(*, output: str, dictionary: str, units: str, overwrite: bool) -> None:
    """Write a commented arena.toml template to edit.

    Four anchors (ids 0-3, 70 mm) near the corners of a 1200 x 900 mm table and robot
    marker 7 (90 mm, 150 mm up), in --units. The template reads back with the tracker's
    own checks; every key is explained in its comments. Measure the printed markers and
    their positions, edit the numbers, then print the sheets with `labeltools markers`.

    \b
    Example:
      labeltools arena init -o arena.toml
      labeltools arena init -o arena.toml --dictionary DICT_5X5_100 --units m --overwrite
    """
    from labeltools.rig.template import write_arena_template

    _, report = write_arena_template(
        output,
        dictionary=dictionary,
        units=units,  # type: ignore[arg-type]  # click.Choice checked it
        overwrite=overwrite,
    )
    report_done(report)
