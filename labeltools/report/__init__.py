"""A visual report of a dataset (:func:`write_report`): one self-contained ``index.html`` + PNGs.

A module per section (trajectory, density, splits, zones, quality, predictions), the page,
the entry point (``build``), its options and result; modules load on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.report._figures import HEATMAP_CELLS, MATPLOTLIB_MISSING
    from labeltools.report.arena import ArenaOutline, parse_arena
    from labeltools.report.build import write_report
    from labeltools.report.predictions import (
        MAX_ARROWS,
        PREDICTION_COLUMNS,
        read_predictions,
    )
    from labeltools.report.result import INDEX_NAME, N_SECTIONS, ReportOptions, ReportResult
    from labeltools.report.splits import nearest_time_gap_ns
    from labeltools.report.trajectory import MAX_SEQUENCE_FIGURES
    from labeltools.report.zones import silhouette_curves

_WHERE = {
    "ArenaOutline": "arena",
    "HEATMAP_CELLS": "_figures",
    "INDEX_NAME": "result",
    "MATPLOTLIB_MISSING": "_figures",
    "MAX_ARROWS": "predictions",
    "MAX_SEQUENCE_FIGURES": "trajectory",
    "N_SECTIONS": "result",
    "PREDICTION_COLUMNS": "predictions",
    "ReportOptions": "result",
    "ReportResult": "result",
    "nearest_time_gap_ns": "splits",
    "parse_arena": "arena",
    "read_predictions": "predictions",
    "silhouette_curves": "zones",
    "write_report": "build",
}

__all__ = [
    "HEATMAP_CELLS",
    "INDEX_NAME",
    "MATPLOTLIB_MISSING",
    "MAX_ARROWS",
    "MAX_SEQUENCE_FIGURES",
    "N_SECTIONS",
    "PREDICTION_COLUMNS",
    "ArenaOutline",
    "ReportOptions",
    "ReportResult",
    "nearest_time_gap_ns",
    "parse_arena",
    "read_predictions",
    "silhouette_curves",
    "write_report",
]


__getattr__, __dir__ = LazyExports(__name__, _WHERE, names=__all__).hooks()
