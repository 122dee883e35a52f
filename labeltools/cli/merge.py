"""``labeltools merge``: combine datasets of different recordings into one."""

from __future__ import annotations

import click

from labeltools.cli._common import (
    DATASET_OUTPUT_HELP,
    choice_option,
    output_options,
    progress,
    report_done,
)


@click.command(name="merge")
@click.argument("datasets", nargs=-1, required=True, type=click.Path(exists=True, file_okay=False))
@output_options(DATASET_OUTPUT_HELP)
@choice_option(
    "--layout",
    choices=["parts", "single"],
    default="parts",
    help="parts: one frames/part-<sequence>.parquet per sequence; single: one frames.parquet.",
)
def merge(*, datasets: tuple[str, ...], output: str, overwrite: bool, layout: str) -> None:
    """Merge the DATASETs (sessions, rooms, shards of one job) into one dataset.

    The inputs must agree on units, schema version and, where both cards say, onboard
    camera and arena; no sequence, frame id or image path may be in two of them. Images
    are hard-linked at the same paths (copied across filesystems). The card's merge step
    lists the inputs and keeps each one's provenance.

    \b
    Example:
      labeltools merge shard-*/ -o all/
      labeltools merge room-a/ room-b/ -o both/ --layout single
    """
    from labeltools.merge import merge_datasets

    with progress(None, "merging"):
        report = merge_datasets(
            datasets,
            output,
            layout="single" if layout == "single" else "parts",
            overwrite=overwrite,
        )
    report_done(report, wrote=output)
