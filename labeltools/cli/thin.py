"""``labeltools thin``: cap the number of frames per place and heading."""

from __future__ import annotations

from typing import Any

import click

from labeltools.cli._common import (
    derived_dataset_options,
    finite,
    progress,
    report_done,
)
from labeltools.thinning import DEFAULT_YAW_BINS, thin_dataset


@click.command(name="thin")
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@click.option(
    "--threshold",
    "-n",
    type=click.IntRange(min=1),
    required=True,
    help="Most frames a cell keeps; cells at or below it are untouched.",
)
@click.option(
    "--cell",
    type=finite(min=0, min_open=True),
    help="Side of the density cells frames are capped in, in dataset units [default: longest "
    "extent / 40, snapped to 1-2-5] (split-rooms --cell is its clustering grid, not this).",
)
@click.option(
    "--yaw-bins",
    type=click.IntRange(min=1),
    default=DEFAULT_YAW_BINS,
    show_default=True,
    help="Heading bins per cell (the same spot seen in another direction is another "
    "image); 1 ignores heading.",
)
@click.option(
    "--by-sequence", is_flag=True, help="Count density per sequence (cap each recording alone)."
)
@click.option(
    "--seed",
    type=int,
    help="Breaks ties between frames with equal timestamps [default: none, ties keep the "
    "input order].",
)
@derived_dataset_options
def thin(
    *,
    dataset: str,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Cap the frames per grid cell of (x, y) x heading at --threshold.

    Robots linger (charging spots, turns, obstacles), so raw recordings over-represent a
    few places. Cells with more than N frames keep N of them, evenly spread in time;
    smaller cells are untouched, so every occupied cell survives (a cap, not a
    deletion). Frames with a non-finite pose are dropped and counted. The card records
    the parameters (including the cell used) and the before/after counts. The output
    references the input's images where they are (its card's image_root) unless
    --materialize; overwriting or moving the input then breaks it (docs/thinning.md).

    \b
    Example:
      labeltools thin raw/ --threshold 20 -o thinned/
      labeltools thin raw/ --threshold 5 --cell 100 --yaw-bins 1 -o thinned/
    """
    with progress(None, "thinning"):
        out, report = thin_dataset(dataset, output, overwrite=overwrite, **params)
    report_done(report, wrote=out)
