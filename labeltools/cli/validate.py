"""``labeltools validate``: check a dataset (schema, images, splits) before training on it."""

from __future__ import annotations

import json

import click

from labeltools.cli._common import READ_ROOT_HELP, finite, image_root_option, progress


@click.command("validate")
@click.argument("dataset", type=click.Path())
@click.option("--full", is_flag=True, help="Decode every image (default: check headers).")
@click.option(
    "--min-gap-s",
    type=finite(min=0, max=1e9),
    help="Also fail when the median test->train time gap is below this many seconds.",
)
@click.option(
    "--max-listed",
    type=click.IntRange(min=1),
    default=10,
    show_default=True,
    help="Problems listed per check (all are counted).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@image_root_option(READ_ROOT_HELP)
def validate(
    *,
    dataset: str,
    full: bool,
    min_gap_s: float | None,
    max_listed: int,
    as_json: bool,
    image_roots: dict[str, str],
) -> None:
    """Check DATASET and exit 1 with a list of problems, or 0 with a summary.

    Checks the schema and versions of frames.parquet and dataset.json, that the sidecars
    parse, that every image exists and is a whole PNG/JPEG file (header and end marker;
    --full decodes every image), that no frame or image is in two splits and that split
    names are train/val/test. Prints the leakage figure: the median time from a test frame
    to the nearest train frame of its sequence. Images are looked for where the card's
    image roots say (a derived dataset's image_root, named roots; the report says where).

    \b
    Example:
      labeltools validate final/
      labeltools validate final/ --full --min-gap-s 5
    """
    from labeltools.errors import LabeltoolsError
    from labeltools.validate import validate_dataset

    with progress(None, "Checking images") as update:
        report = validate_dataset(
            dataset, full=full, min_gap_s=min_gap_s, progress=update, image_roots=image_roots
        )
    if as_json:
        click.echo(json.dumps(report.to_json(), indent=2))
    else:
        click.echo(report.format(max_listed=max_listed))
    if not report.ok:
        raise LabeltoolsError(
            f"{dataset} failed validation: {len(report.problems):,} problem(s) "
            f"({report.problem_summary()})"
        )
