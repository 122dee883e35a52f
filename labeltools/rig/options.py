"""The options of the rig's steps: camera calibration as one frozen record, validated once,
and the page and quiet zone of the printed sheets.

Light on purpose (it imports no NumPy or OpenCV), so the CLI takes its defaults from here
without loading the steps (``labeltools calibrate --help`` loads no OpenCV).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeAlias, TypedDict

from labeltools.errors import ParameterError

__all__ = [
    "DEFAULT_PAGE",
    "DEFAULT_QUIET_ZONE",
    "MIN_VIEWS",
    "PAGE_SIZES_MM",
    "CalibrateOptions",
    "CalibrateParams",
    "PageName",
    "check_page",
]

PageName: TypeAlias = Literal["a4", "letter"]

#: Paper sizes (width, height) in millimetres, portrait.
PAGE_SIZES_MM: dict[str, tuple[float, float]] = {"a4": (210.0, 297.0), "letter": (215.9, 279.4)}
DEFAULT_PAGE: PageName = "a4"
DEFAULT_QUIET_ZONE = 1.0
"""White border around each marker of a sheet, in the marker's cells."""

MIN_VIEWS = 4
"""Fewer views with the board than this cannot constrain nine unknowns well."""


def check_page(page: str) -> None:
    """Refuse a page size that is not one of :data:`PAGE_SIZES_MM`."""
    if page not in PAGE_SIZES_MM:
        raise ParameterError(f"page={page!r} is not a known page size; use one of a4, letter")


@dataclass(frozen=True)
class CalibrateOptions:
    """Options of :func:`~labeltools.rig.calibrate.calibrate`."""

    max_views: int = 40
    """Most views calibrated with: the sharpest that differ most (``select_views``)."""
    fix_k3: bool = False
    """Hold k3 at 0 (for mild lenses, where k3 only fits noise)."""
    min_coverage: float = 0.4
    """Refuse when the corners were seen in fewer of the image's 8 x 6 cells."""
    max_rms: float = 0.5
    """Warn above this reprojection RMS (px)."""
    force: bool = False
    """Write the file even when the coverage is too low (it is then a warning)."""

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_coverage <= 1.0:
            raise ParameterError(f"min_coverage={self.min_coverage} must be a fraction from 0 to 1")
        if not (math.isfinite(self.max_rms) and self.max_rms > 0):
            raise ParameterError(f"max_rms={self.max_rms} must be a positive number of pixels")
        if self.max_views < MIN_VIEWS:
            raise ParameterError(f"max_views={self.max_views} must be at least {MIN_VIEWS}")


class CalibrateParams(TypedDict, total=False):
    """The fields of :class:`CalibrateOptions`, as single keywords of ``calibrate``."""

    max_views: int
    fix_k3: bool
    min_coverage: float
    max_rms: float
    force: bool
