"""``labeltools info``: what is in a dataset."""

from __future__ import annotations

import json

import click


@click.command("info")
@click.argument("dataset", type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(dataset: str, as_json: bool) -> None:
    """Show counts per sequence / split / room / zone, extents and the card of DATASET.

    The provenance lists every step that made DATASET, one line each: what it did and
    what it dropped (--json adds the same line to each step as "line").

    \b
    Example:
      labeltools info demo-out/final
    """
    from labeltools.dataset import read_dataset
    from labeltools.info import dataset_summary, format_summary

    ds = read_dataset(dataset)
    s = dataset_summary(ds)
    if as_json:
        click.echo(json.dumps(s, indent=2))
    else:
        click.echo(format_summary(s))
