"""``labeltools demo``: synthesise a session and run the whole pipeline on it."""

from __future__ import annotations

import inspect

import click

from labeltools.cli._common import overwrite_option, summary
from labeltools.demo import run_demo

#: run_demo's keyword defaults (the options' defaults come from there).
_DEFAULTS = {k: p.default for k, p in inspect.signature(run_demo).parameters.items()}


@click.command("demo")
@click.argument("directory", default=None, required=False, type=click.Path(file_okay=False))
@click.option(
    "-o",
    "--output",
    type=click.Path(file_okay=False),
    help="Directory to write (the same as DIRECTORY) [default: labeltools-demo].",
)
@click.option(
    "--seed", default=_DEFAULTS["seed"], show_default=True, help="Seed of the synthetic session."
)
@click.option(
    "--frames",
    "n_frames",
    default=_DEFAULTS["n_frames"],
    show_default=True,
    type=click.IntRange(60, 10_000),
    help="Overhead frames to render (30 fps).",
)
@overwrite_option
def demo(
    directory: str | None, output: str | None, seed: int, n_frames: int, overwrite: bool
) -> None:
    """Render a synthetic overhead session into DIRECTORY and run every pipeline step.

    simulate -> aruco-track (with the camera file, self-calibrated, and the naive floor
    homography for comparison) -> sync -> thin -> split-rooms -> split -> report, then
    prints accuracy against the synthetic ground truth. Takes well under a minute.

    \b
    Example:
      labeltools demo -o demo-out --overwrite
      labeltools info demo-out/final
    """
    if directory is not None and output is not None and directory != output:
        raise click.UsageError(f"give the directory once: {directory} or -o {output}")
    target = output or directory or "labeltools-demo"
    result = run_demo(target, seed=seed, n_frames=n_frames, overwrite=overwrite, echo=summary)
    summary(f"Open {result.report / 'index.html'} to look at it." if result.report else "")
