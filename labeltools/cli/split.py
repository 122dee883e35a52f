"""``labeltools split``: train/val/test or k-fold assignment by sequence or time block."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import click

from labeltools.cli._common import (
    F,
    choice_option,
    derived_dataset_options,
    field_option,
    finite,
    progress,
    report_done,
)
from labeltools.splits import BLOCK_RULE, DEFAULT_TEST, DEFAULT_VAL, Grouping, split_dataset


def _fraction(name: str, default: float, help: str) -> Callable[[F], F]:
    return click.option(
        f"--{name}", type=finite(0, 1), default=default, show_default=True, help=help
    )


@click.command(name="split")
@click.argument("dataset", type=click.Path(exists=True, file_okay=False))
@_fraction("test", DEFAULT_TEST, "Fraction of the whole dataset for test.")
@_fraction("val", DEFAULT_VAL, "Fraction of the whole dataset for val (0.16 = the rest split 4:1).")
@click.option(
    "--folds",
    type=click.IntRange(min=2),
    help="Fill the fold column with K folds instead (not with --test/--val).",
)
@choice_option(
    "--by",
    choices=["block", "sequence", "random"],
    default=Grouping.by,
    help="Unit of assignment: time blocks, whole sequences, or single frames (leaks).",
)
@click.option(
    "--block-s",
    type=finite(min=0, max=1e9, min_open=True),
    help=f"Block length in seconds (--by block) [default: {BLOCK_RULE}].",
)
@field_option(
    Grouping,
    "--gap-s",
    type=finite(min=0, max=1e9),
    help="Drop frames within this many seconds of another part (--by block).",
)
@click.option("--stratify", metavar="COLUMN", help="Split each value of COLUMN (e.g. room) alone.")
@field_option(Grouping, "--seed", type=int, help="Seed of the group hash.")
@derived_dataset_options
@click.pass_context
def split(
    ctx: click.Context,
    /,
    *,
    dataset: str,
    folds: int | None,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Assign frames to train/val/test (or K folds) in groups that do not leak.

    Consecutive frames are near duplicates, so frames go to a part in groups: time
    blocks of --block-s seconds (default), whole sequences, or (with a leakage warning)
    single frames. Fractions are of the whole dataset: "20 % test, the rest 4:1" (the
    CNN-EKF work on Cambridge Landmarks) is --test 0.2 --val 0.16. A group's part depends
    only on a hash of (seed, group key), so adding sequences does not reshuffle existing
    ones, and the same input and seed give the same output (docs/splits.md has the exact
    rule). The output references the input's images unless --materialize (docs/splits.md).

    \b
    Example:
      labeltools split thinned/ --test 0.2 --val 0.16 --by block --gap-s 2 -o final/
      labeltools split thinned/ --by sequence --test 0.25 --val 0 -o final/
      labeltools split thinned/ --folds 10 --stratify room -o cv/
    """
    if folds is not None:
        given = [
            f"--{name}"
            for name in ("test", "val")
            if ctx.get_parameter_source(name) is not click.core.ParameterSource.DEFAULT
        ]
        if given:
            raise click.UsageError(f"--folds cannot be combined with {' and '.join(given)}")
    with progress(None, "splitting"):
        out, report = split_dataset(dataset, output, folds=folds, overwrite=overwrite, **params)
    report_done(report, wrote=out)
