"""``labeltools report``: look at a dataset before training on it."""

from __future__ import annotations

from typing import Any

import click

from labeltools.cli._common import (
    READ_ROOT_HELP,
    field_option,
    image_root_option,
    output_options,
    progress,
    report_done,
)
from labeltools.report.result import ReportOptions

_DEFAULTS = ReportOptions()


@click.command("report")
@click.argument("dataset", type=click.Path())
@click.option(
    "--compare",
    type=click.Path(),
    default=None,
    help="Another dataset to draw the density of beside DATASET's (e.g. raw vs thinned).",
)
@click.option(
    "--predictions",
    type=click.Path(),
    default=None,
    help="Parquet of frame_id, x, y, yaw predicted by a model: error plots and a per-room table.",
)
@field_option(
    _DEFAULTS,
    "--max-points",
    type=click.IntRange(min=100),
    help="Most points in a scatter plot (a seeded random subsample beyond; the report says so).",
)
@field_option(_DEFAULTS, "--seed", type=int, help="Seed of the subsampling.")
@output_options("Report directory to create: index.html plus the PNGs.")
@image_root_option(READ_ROOT_HELP)
def report(
    *,
    dataset: str,
    compare: str | None,
    output: str,
    overwrite: bool,
    image_roots: dict[str, str],
    **params: Any,
) -> None:
    """Write a visual report of DATASET: one self-contained index.html plus the PNGs.

    Trajectories over the arena, position density, splits in space and time with the
    train/test time-gap leakage check, rooms and zones with the silhouette curve, tracking
    and sync quality and, with --predictions, error distributions and maps. Figures whose
    data are missing are skipped, and the report says why. Needs matplotlib
    (pip install 'labeltools[report]').

    \b
    Example:
      labeltools report final/ --compare raw/ -o report/
      labeltools report final/ --predictions model-test.parquet -o report-model/
    """
    from labeltools.dataset import read_dataset
    from labeltools.report import N_SECTIONS, write_report

    ds = read_dataset(dataset, image_roots=image_roots)
    other = read_dataset(compare, image_roots=image_roots) if compare is not None else None
    with progress(N_SECTIONS, "rendering report") as update:
        result = write_report(
            ds,
            output,
            compare=other,
            overwrite=overwrite,
            progress=update,
            **params,
        )
    report_done(result)
