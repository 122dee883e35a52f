"""Entry point of the report: read the inputs, draw every section, write the page.

The pictures are the ones that catch a bad homography, a wrong clock offset or a leaky
split before hours of training: trajectories coloured by time over the arena, position
density (optionally against another dataset, e.g. raw vs thinned), splits in space and in
time with the train/test time-gap histogram, rooms and zones with the silhouette curve of
``split-rooms``, tracking and sync quality, and, given a model's predictions, error
distributions and maps.

Each figure is drawn only when its data exist; the HTML says which were skipped and why.
matplotlib is an optional extra (``labeltools[report]``) imported only inside the
functions that draw, and used without pyplot (no global backend or state). Scatter plots
of large datasets show a seeded random subsample of at most ``max_points`` frames (the
report says so); histograms and heatmaps always use every frame. The same inputs give the
same bytes.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from labeltools._io import atomic_dir
from labeltools._typing import PathLike
from labeltools.dataset import Dataset, read_dataset
from labeltools.errors import InputError
from labeltools.report._data import xy_of
from labeltools.report._figures import Context, Section, aspect, load_matplotlib, style
from labeltools.report.arena import parse_arena
from labeltools.report.contact import section_images
from labeltools.report.density import section_density
from labeltools.report.overhead import section_overhead
from labeltools.report.page import render_html
from labeltools.report.predictions import prepare_predictions, section_predictions
from labeltools.report.quality import section_quality
from labeltools.report.result import INDEX_NAME, ReportOptions, ReportResult
from labeltools.report.splits import section_splits
from labeltools.report.trajectory import section_trajectory
from labeltools.report.zones import section_zones
from labeltools.schema import FRAMES

__all__ = ["write_report"]

log = logging.getLogger(__name__)

_DEFAULTS = ReportOptions()


def _as_dataset(d: Dataset | PathLike) -> Dataset:
    if not isinstance(d, Dataset):
        return read_dataset(d)
    # A Dataset built in memory may lack optional columns that files always have.
    missing = [f.name for f in FRAMES.fields if f.name not in d.frames.columns]
    absent = [f.name for f in FRAMES.fields if f.required and f.name in missing]
    if absent:
        raise InputError(f"dataset {d.card.name!r} has no {', '.join(absent)} column(s)")
    if missing:
        return dataclasses.replace(d, frames=d.frames.assign(**dict.fromkeys(missing)))
    return d


def write_report(
    ds: Dataset | PathLike,
    out_dir: PathLike,
    *,
    compare: Dataset | PathLike | None = None,
    predictions: pd.DataFrame | PathLike | None = None,
    overwrite: bool = False,
    max_points: int = _DEFAULTS.max_points,
    seed: int = _DEFAULTS.seed,
    progress: Callable[[int], None] | None = None,
) -> ReportResult:
    """Render the visual report of ``ds`` into ``out_dir`` (``index.html`` + PNGs).

    Args:
        ds: the dataset (or its directory).
        out_dir: the report directory to create (atomically).
        compare: another dataset whose density is drawn beside this one's (e.g. the raw
            dataset before thinning).
        predictions: a model's poses: a DataFrame or Parquet file with ``frame_id, x, y,
            yaw`` (dataset units, radians), matched to the dataset on ``frame_id``.
        overwrite: replace an existing ``out_dir``.
        max_points: most points in any scatter plot (seeded random subsample beyond;
            default 20,000, see :class:`ReportOptions`).
        seed: seed of the subsampling (default 0).
        progress: called with 1 after each of the report's sections.

    Returns:
        What was written: figures, notes (subsampling, ignored predictions) and what was
        skipped and why.

    Raises:
        DependencyError: matplotlib is not installed (the ``report`` extra).
        InputError: a dataset or the predictions cannot be read or do not match.
        OutputExistsError: ``out_dir`` exists and ``overwrite`` is False.
        ParameterError: ``max_points`` is not positive.
    """
    options = ReportOptions(max_points=max_points, seed=seed)
    mpl = load_matplotlib()
    dataset = _as_dataset(ds)
    other = _as_dataset(compare) if compare is not None else None
    tick = progress or (lambda n: None)
    prepared = prepare_predictions(dataset, predictions) if predictions is not None else None
    inputs = [d.root for d in (dataset, other) if d is not None and d.root is not None]
    if isinstance(predictions, str | os.PathLike):
        inputs.append(Path(predictions))
    with (
        atomic_dir(out_dir, overwrite=overwrite, inputs=inputs, kind="report") as tmp,
        style(mpl),
    ):
        ctx = Context(
            out=tmp,
            units=dataset.units,
            max_points=max_points,
            seed=seed,
            arena=parse_arena(dataset.card.extra, dataset.units),
        )
        ctx.aspect = aspect(np.concatenate([xy_of(dataset.frames), ctx.arena.points()]))
        if len(dataset.frames) > max_points:
            ctx.notes.append(
                f"scatter plots show at most {max_points:,} of {len(dataset.frames):,} frames "
                f"(seeded random subsample, seed {seed}); histograms, heatmaps and the "
                "split timeline use every frame"
            )
        if prepared is not None:
            ctx.notes.extend(prepared.notes)
        builders: list[Callable[[], Section]] = [
            lambda: section_trajectory(dataset, ctx),
            lambda: section_images(dataset, ctx),
            lambda: section_overhead(dataset, ctx),
            lambda: section_density(dataset, other, ctx),
            lambda: section_splits(dataset, ctx),
            lambda: section_zones(dataset, ctx),
            lambda: section_quality(dataset, ctx),
            lambda: section_predictions(prepared, ctx),
        ]
        sections = []
        for build in builders:
            sections.append(build())
            tick(1)
        (tmp / INDEX_NAME).write_text(render_html(dataset, other, sections, ctx), encoding="utf-8")
        result = ReportResult(
            path=Path(out_dir),
            figures=tuple(ctx.figures),
            notes=tuple(ctx.notes),
            skipped={what: why for s in sections for what, why in s.skipped},
            dataset=dataset.card.name,
            frames=len(dataset.frames),
            options=options,
        )
    log.info("wrote report %s (%d figures)", result.index, len(result.figures))
    return result
