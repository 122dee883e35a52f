"""Density thinning: cap the number of frames per place (and heading).

Robots linger (charging spots, turns, obstacles), so raw recordings over-represent a few
places. :func:`density_thin` puts a grid of square cells of side ``cell`` over (x, y),
optionally times ``yaw_bins`` heading bins, and keeps at most ``threshold`` frames per
cell. It is a *cap*, not a deletion: cells above the threshold keep exactly
``threshold`` frames, evenly spread over the cell's frames in time order; cells at or
below it are untouched, so no occupied cell ever disappears.

Properties (tested): the result is a subset; thinning again removes nothing (a capped
cell holds exactly ``threshold`` frames and is therefore untouched); the maximum cell
count is at most ``threshold``; the set of occupied cells is unchanged. The grid is
anchored at the world origin (cell ``i`` covers ``[i*cell, (i+1)*cell)``), not at the data's
minimum, so it does not move when frames are removed.

Everything is vectorised (one sort of the cell keys); 1M poses take well under a second.
See docs/thinning.md.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from labeltools._codes import str_codes
from labeltools._records import attrs, check_keywords, field_names, resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike
from labeltools.errors import InputError
from labeltools.grid import combine_keys, heading_bin, pose_arrays

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

    from labeltools.dataset import Dataset

__all__ = [
    "DEFAULT_YAW_BINS",
    "DensityGrid",
    "ThinOptions",
    "ThinParams",
    "ThinReport",
    "ThinResult",
    "default_cell",
    "density_grid",
    "density_thin",
    "heading_bin",
    "pose_arrays",
    "thin_dataset",
    "thin_frames",
]

log = logging.getLogger(__name__)

#: Heading bins used when a yaw is given without ``yaw_bins``: the same spot seen in
#: another direction is a different image.
DEFAULT_YAW_BINS = 8

#: Default cell: the longest side of the data's extent divided by this, snapped to 1, 2 or
#: 5 times a power of ten.
DEFAULT_CELLS_ACROSS = 40

_MAX_INDEX = 2.0**52  # cell indices beyond this lose integer precision in float64
_MAX_GRID_CELLS = 100_000_000


def default_cell(x: npt.ArrayLike, y: npt.ArrayLike) -> float:
    """A cell side for ``x``, ``y``: the longest extent / 40, snapped to 1, 2 or 5 x 10^k.

    Snapping goes to the nearest such number on a log scale, so a 2 m arena gives 5 cm
    cells whether its poses span 1.999 or 2.001 m, and the default rarely changes after
    thinning (the extent shrinks by less than a cell). Non-finite values are ignored; a
    degenerate extent (one point) gives 1.0. Pass ``cell`` explicitly for exact
    repeatability.
    """
    xa = np.asarray(x, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    ok = np.isfinite(xa) & np.isfinite(ya)
    if not ok.any():
        return 1.0
    extent = float(max(np.ptp(xa[ok]), np.ptp(ya[ok])))
    if extent <= 0.0:
        return 1.0
    raw = extent / DEFAULT_CELLS_ACROSS
    exp = math.floor(math.log10(raw))
    cands = [m * 10.0**e for e in (exp, exp + 1) for m in (1.0, 2.0, 5.0)]
    best = min(cands, key=lambda c: abs(math.log(c / raw)))
    return float(f"{best:.12g}")


# ----------------------------------------------------------------------------- kernels


def _check_params(threshold: int | None, cell: float, yaw_bins: int | None) -> None:
    if threshold is not None and (
        isinstance(threshold, bool) or int(threshold) != threshold or threshold < 1
    ):
        raise InputError(
            f"threshold must be an integer >= 1 (frames kept per cell), got {threshold!r}"
        )
    if not (isinstance(cell, int | float) and math.isfinite(cell) and cell > 0):
        raise InputError(f"cell must be a positive, finite length, got {cell!r}")
    if yaw_bins is not None and (int(yaw_bins) != yaw_bins or yaw_bins < 1):
        raise InputError(f"yaw_bins must be an integer >= 1, got {yaw_bins!r}")


def _as_1d(name: str, a: npt.ArrayLike, n: int | None) -> FloatArray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 1:
        raise InputError(f"{name} must be one-dimensional, got shape {arr.shape}")
    if n is not None and len(arr) != n:
        raise InputError(f"{name} has {len(arr)} values but x has {n}")
    return arr


@dataclass(frozen=True)
class _Cells:
    """Cell coordinates of the usable points."""

    usable: BoolArray  # per input point
    ix: IntArray  # per usable point
    iy: IntArray
    ib: IntArray
    ig: IntArray
    key: IntArray  # one int64 per usable point, equal iff same cell
    bins: int


def _cells(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    cell: float,
    yaw: npt.ArrayLike | None,
    yaw_bins: int | None,
    groups: npt.ArrayLike | None,
) -> _Cells:
    xa = _as_1d("x", x, None)
    n = len(xa)
    ya = _as_1d("y", y, n)
    usable = np.isfinite(xa) & np.isfinite(ya)
    bins = 1
    if yaw_bins is not None and yaw is None:
        raise InputError("yaw_bins was given without yaw; pass the headings too")
    if yaw is not None:
        bins = DEFAULT_YAW_BINS if yaw_bins is None else int(yaw_bins)
    if bins > 1:
        assert yaw is not None
        yawa = _as_1d("yaw", yaw, n)
        usable &= np.isfinite(yawa)
    everyone = bool(usable.all())  # the usual case: no per-point subset to copy

    def used(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
        return a if everyone else a[usable]

    with np.errstate(invalid="ignore", over="ignore"):
        fx = xa / cell
        np.floor(fx, out=fx)
        fy = ya / cell
        np.floor(fy, out=fy)
    # All finite: the extremes tell whether any index is too large.
    if not everyone or (n and max(-fx.min(), fx.max(), -fy.min(), fy.max()) > _MAX_INDEX):
        big = usable & ((np.abs(fx) > _MAX_INDEX) | (np.abs(fy) > _MAX_INDEX))
        if big.any():
            i = int(np.flatnonzero(big)[0])
            raise InputError(
                f"cell {cell} is too small for positions like ({xa[i]}, {ya[i]}) (row {i}); "
                "use a larger cell"
            )
    ix = used(fx).astype(np.int64)
    iy = used(fy).astype(np.int64)
    parts = [ix, iy]  # all-zero parts add nothing to the key: left out of it
    if bins > 1:
        ib = heading_bin(used(yawa), bins)
        parts.append(ib)
    else:
        ib = np.zeros(len(ix), dtype=np.int64)
    if groups is None:
        ig = np.zeros(len(ix), dtype=np.int64)
    else:
        g = np.asarray(groups)
        if g.shape != (n,):
            raise InputError(f"groups must have one value per point ({n}), got shape {g.shape}")
        ig = np.unique(used(g), return_inverse=True)[1].astype(np.int64).reshape(-1)
        parts.append(ig)
    key = combine_keys(*parts)
    return _Cells(usable, ix, iy, ib, ig, key, bins)


def _kept_ranks(count: IntArray, threshold: int) -> IntArray:
    """The ranks (0-based, in time order) kept in cells of ``count > threshold`` frames,
    shape ``(len(count), threshold)``.

    Ranks ``round(k * (count - 1) / (threshold - 1))`` for k = 0 .. threshold-1 (first and
    last included, evenly spaced, rounding half up), or the middle rank when ``threshold``
    is 1. They are distinct (the spacing is above 1). Integer arithmetic only, so the choice
    does not depend on floating-point rounding. Cells with ``count <= threshold`` keep
    every frame.
    """
    c = count.astype(np.int64)[:, None]
    if threshold == 1:
        out: IntArray = (c - 1) // 2
        return out
    m = threshold - 1
    k = np.arange(threshold, dtype=np.int64)[None, :]
    out = (2 * k * (c - 1) + m) // (2 * m)
    return out


def _cell_order(key: IntArray, *minor: npt.NDArray[Any] | None) -> tuple[IntArray, IntArray]:
    """``np.lexsort((*reversed(minor), key))`` (``None`` minors skipped) and ``key`` in that
    order: by cell, then by each of ``minor`` in turn, then by position.

    The cell pass sorts one int64 per point, the key above the position's bits: the
    values are distinct, so NumPy's (vectorised) unstable sort gives the stable order
    (3M frames: 0.08 s, where lexsort's stable sort of the keys took 0.5-0.8 s). Keys that
    leave no room for the position's bits take the stable sort.
    """
    n = len(key)
    order: IntArray | None = None
    for k in reversed([k for k in minor if k is not None]):  # least significant first
        if order is None:
            order = np.argsort(k, kind="stable")
        else:
            order = order[np.argsort(k[order], kind="stable")]
    kk = key if order is None else key[order]
    lo, hi = int(kk.min()), int(kk.max())
    bits = max(1, (n - 1).bit_length())
    if hi - lo >= 1 << (62 - bits):
        sub = np.argsort(kk, kind="stable")
        ks = kk[sub]
    else:
        packed = kk - lo
        packed <<= bits
        packed |= np.arange(n, dtype=np.int64)
        packed.sort()
        sub = packed & ((1 << bits) - 1)
        packed >>= bits
        packed += lo
        ks = packed
    return (sub if order is None else order[sub]), ks


def density_thin(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    threshold: int,
    cell: float,
    yaw: npt.ArrayLike | None = None,
    yaw_bins: int | None = None,
    t: npt.ArrayLike | None = None,
    seed: int | None = None,
    groups: npt.ArrayLike | None = None,
) -> BoolArray:
    """Keep mask that caps every grid cell at ``threshold`` points.

    Args:
        x, y: positions (dataset units), one per point.
        threshold: the most points a cell keeps (>= 1).
        cell: side of the square (x, y) cells; cell ``i`` covers ``[i*cell, (i+1)*cell)``.
        yaw: headings in radians; with it, cells are (x, y, heading bin).
        yaw_bins: number of heading bins (default 8 when ``yaw`` is given; 1 ignores it).
        t: times (e.g. int64 ns) that order points within a cell; default: input order.
        seed: breaks ties between equal times (only then); None keeps input order.
        groups: optional label per point (e.g. sequence); cells are counted per group.

    Returns:
        Boolean mask, True for kept points. In a cell with more than ``threshold`` points,
        the kept ones are evenly spaced in time order (first and last included). Points
        with a non-finite x, y (or yaw, when binned) are never kept; count them with
        ``~np.isfinite(...)``.

    Raises:
        InputError: threshold < 1, cell <= 0, mismatched lengths, non-finite ``t``.
    """
    _check_params(threshold, cell, yaw_bins)
    cells = _cells(x, y, cell=cell, yaw=yaw, yaw_bins=yaw_bins, groups=groups)
    return _thin_cells(cells, int(threshold), t=t, seed=seed)[0]


def _thin_cells(
    cells: _Cells, threshold: int, *, t: npt.ArrayLike | None, seed: int | None
) -> tuple[BoolArray, IntArray]:
    """Keep mask over all input points, and the count of every occupied cell."""
    n = len(cells.usable)
    keep = np.zeros(n, dtype=bool)
    idx = np.flatnonzero(cells.usable)
    if len(idx) == 0:
        return keep, np.zeros(0, dtype=np.int64)
    if t is None:
        order, ks = _cell_order(cells.key)
    else:
        ta = np.asarray(t)
        if ta.shape != (n,):
            raise InputError(f"t must have one value per point ({n}), got shape {ta.shape}")
        if ta.dtype.kind == "f" and not np.all(np.isfinite(ta[idx])):
            raise InputError("t has non-finite values; pass t=None to order by input position")
        tu = ta[idx]
        tie = None if seed is None else np.random.default_rng(seed).permutation(len(idx))
        order, ks = _cell_order(cells.key, tu, tie)
    starts = np.flatnonzero(np.concatenate(([True], ks[1:] != ks[:-1])))
    counts = np.diff(np.append(starts, len(ks))).astype(np.int64)
    # Every frame of a cell at or below the threshold, the evenly spaced ranks of the rest.
    sel = np.repeat(counts <= threshold, counts)
    over = np.flatnonzero(counts > threshold)
    if len(over):
        sel[(starts[over, None] + _kept_ranks(counts[over], threshold)).reshape(-1)] = True
    keep[idx[order[sel]]] = True
    return keep, counts


@dataclass(frozen=True)
class DensityGrid:
    """Frames per cell on a dense grid, for plots (``counts[ix, iy, heading_bin]``)."""

    counts: IntArray
    """Shape (nx, ny, yaw_bins)."""
    x0: float
    """x of the lower edge of the first cell column."""
    y0: float
    cell: float
    yaw_bins: int

    @property
    def x_edges(self) -> FloatArray:
        out: FloatArray = self.x0 + self.cell * np.arange(self.counts.shape[0] + 1)
        return out

    @property
    def y_edges(self) -> FloatArray:
        out: FloatArray = self.y0 + self.cell * np.arange(self.counts.shape[1] + 1)
        return out

    def xy_counts(self) -> IntArray:
        """Counts summed over heading, shape (nx, ny) (``imshow(grid.xy_counts().T)``)."""
        out: IntArray = self.counts.sum(axis=2)
        return out


def density_grid(
    x: npt.ArrayLike,
    y: npt.ArrayLike,
    *,
    cell: float,
    yaw: npt.ArrayLike | None = None,
    yaw_bins: int | None = None,
) -> DensityGrid:
    """Frames per cell, on the same grid :func:`density_thin` uses (non-finite poses skipped).

    Raises:
        InputError: cell <= 0, or the grid would have more than 1e8 cells.
    """
    _check_params(None, cell, yaw_bins)
    c = _cells(x, y, cell=cell, yaw=yaw, yaw_bins=yaw_bins, groups=None)
    if len(c.ix) == 0:
        return DensityGrid(np.zeros((0, 0, c.bins), dtype=np.int64), 0.0, 0.0, cell, c.bins)
    ix0, iy0 = int(c.ix.min()), int(c.iy.min())
    nx, ny = int(c.ix.max()) - ix0 + 1, int(c.iy.max()) - iy0 + 1
    if nx * ny * c.bins > _MAX_GRID_CELLS:
        raise InputError(f"a {nx} x {ny} x {c.bins} grid is too large to plot; use a larger cell")
    flat = ((c.ix - ix0) * ny + (c.iy - iy0)) * c.bins + c.ib
    counts = np.bincount(flat, minlength=nx * ny * c.bins).reshape(nx, ny, c.bins)
    return DensityGrid(counts.astype(np.int64), ix0 * cell, iy0 * cell, cell, c.bins)


def _cell_stats(cells: _Cells, keep_usable: BoolArray | None = None) -> tuple[int, int]:
    """(occupied cells, max count) of the usable points (or the kept subset of them)."""
    key = cells.key if keep_usable is None else cells.key[keep_usable]
    if len(key) == 0:
        return 0, 0
    _, counts = np.unique(key, return_counts=True)
    return len(counts), int(counts.max())


# ----------------------------------------------------------------------------- frames


@dataclass(frozen=True)
class ThinOptions:
    """The options of :func:`thin_frames` and :func:`thin_dataset`; checked once, here."""

    threshold: int
    """Most frames a cell keeps; cells at or below it are untouched."""
    cell: float | None = None
    """Side of the density cells, in the dataset's unit; None: :func:`default_cell`."""
    yaw_bins: int = DEFAULT_YAW_BINS
    """Heading bins per cell; 1 ignores heading."""
    by_sequence: bool = False
    """Count density per sequence (cap each recording alone)."""
    seed: int | None = None
    """Breaks ties between frames with equal timestamps; None: they keep the input order."""

    def __post_init__(self) -> None:
        _check_params(self.threshold, 1.0 if self.cell is None else self.cell, self.yaw_bins)


class ThinParams(TypedDict, total=False):
    """The fields of :class:`ThinOptions`, as single keywords of the thinning steps."""

    threshold: int
    cell: float | None
    yaw_bins: int
    by_sequence: bool
    seed: int | None


def _thin_options(
    step: str, options: ThinOptions | None, overrides: Mapping[str, Any]
) -> ThinOptions:
    check_keywords(step, overrides, field_names(ThinOptions))  # a misspelt threshold first
    if options is None and "threshold" not in overrides:
        raise TypeError(f"{step}() needs a threshold (a keyword, or in options)")
    return resolved(step, ThinOptions, options, overrides)


@dataclass(frozen=True)
class ThinReport:
    """What :func:`thin_frames` did (a :class:`~labeltools._typing.StepReport`).

    ``summary()`` is what the CLI and the demo print; ``to_json()`` is the card's summary.
    """

    threshold: int
    cell: float
    cell_is_default: bool
    yaw_bins: int
    by_sequence: bool
    seed: int | None
    units: str
    frames_before: int
    frames_after: int
    nonfinite_dropped: int
    cells_occupied: int
    cells_capped: int
    max_density_before: int
    max_density_after: int
    time_source: str
    """'timestamp_ns' or 'row order' (when some frame has no timestamp)."""
    warnings: tuple[str, ...] = ()
    """Things to look at (the StepReport protocol); thinning has none today."""

    @property
    def capped_removed(self) -> int:
        return self.frames_before - self.nonfinite_dropped - self.frames_after

    def to_json(self) -> dict[str, Any]:
        return {
            **attrs(self, "frames_before frames_after"),
            "removed_by_cap": self.capped_removed,
            "nonfinite_pose_dropped": self.nonfinite_dropped,
            **attrs(
                self,
                "cells_occupied cells_capped max_density_before max_density_after cell "
                "cell_is_default yaw_bins by_sequence time_source",
            ),
            "occupied_cells_preserved": True,
        }

    def summary(self) -> str:
        unit = f" {self.units}" if self.units else ""
        default = " (default: extent / 40)" if self.cell_is_default else ""
        heading = "heading ignored" if self.yaw_bins == 1 else f"{self.yaw_bins} heading bins"
        per = ", counted per sequence" if self.by_sequence else ""
        text = (
            f"thin: {self.frames_before:,} -> {self.frames_after:,} frames "
            f"({self.capped_removed:,} removed by the cap of {self.threshold} per cell; "
            f"{self.cells_capped:,} of {self.cells_occupied:,} occupied cells capped, none "
            f"dropped). Cells {self.cell:g}{unit}{default} x {heading}{per}. "
            f"Max frames per cell {self.max_density_before:,} -> {self.max_density_after:,}. "
            f"Kept frames evenly spaced by {self.time_source}."
        )
        if self.nonfinite_dropped:
            text += (
                f" {self.nonfinite_dropped:,} frame(s) with a non-finite x, y or yaw dropped "
                "(no ground truth)."
            )
        return text


@dataclass(frozen=True)
class ThinResult:
    keep: BoolArray
    """Per input frame: True if kept."""
    report: ThinReport

    def apply(self, frames: pd.DataFrame) -> pd.DataFrame:
        """The kept frames, in their original order, with a fresh index."""
        return frames[self.keep].reset_index(drop=True)

    def arrow_columns(self) -> dict[str, pa.Array]:
        """None: thinning only drops rows."""
        return {}


def _times(frames: pd.DataFrame) -> tuple[IntArray | None, str]:
    if "timestamp_ns" not in frames.columns:
        return None, "row order"
    ts = frames["timestamp_ns"]
    if ts.isna().any():
        return None, "row order (some frames have no timestamp_ns)"
    return ts.to_numpy(dtype=np.int64), "timestamp_ns"


def thin_frames(
    frames: pd.DataFrame,
    options: ThinOptions | None = None,
    *,
    units: str = "",
    **overrides: Unpack[ThinParams],
) -> ThinResult:
    """Density-thin a frames table: :func:`density_thin` over x, y, yaw, timestamp_ns.

    The options are a :class:`ThinOptions`, its fields as single keywords
    (``thin_frames(frames, threshold=20)``), or both (the keywords replace the record's).
    Frames with a non-finite x, y or yaw have no ground truth: they are dropped and
    counted (``report.nonfinite_dropped``), whatever ``yaw_bins`` is. ``cell=None`` uses
    :func:`default_cell`. Within a cell, frames are ordered by ``timestamp_ns``, or by
    row order when some frame lacks one.
    """
    opts = _thin_options("thin_frames", options, overrides)
    x, y, yaw, finite = pose_arrays(frames)
    xs = x if finite.all() else np.where(finite, x, np.nan)
    cell_v = default_cell(xs, y) if opts.cell is None else float(opts.cell)
    t, time_source = _times(frames)
    groups = None
    if opts.by_sequence:
        if "sequence" not in frames.columns:
            raise InputError("by_sequence needs a 'sequence' column")
        # Codes in the order of the sequence names, as strings: the same groups.
        groups = str_codes(frames["sequence"])[0]
    cells = _cells(xs, y, cell=cell_v, yaw=yaw, yaw_bins=opts.yaw_bins, groups=groups)
    keep, counts = _thin_cells(cells, int(opts.threshold), t=t, seed=opts.seed)
    occupied_after, max_after = _cell_stats(cells, keep[cells.usable])
    if occupied_after != len(counts):  # pragma: no cover - guarded by the property tests
        raise RuntimeError("density thinning emptied a cell; please report this bug")
    report = ThinReport(
        threshold=int(opts.threshold),
        cell=cell_v,
        cell_is_default=opts.cell is None,
        yaw_bins=int(opts.yaw_bins),
        by_sequence=opts.by_sequence,
        seed=opts.seed,
        units=units,
        frames_before=len(frames),
        frames_after=int(keep.sum()),
        nonfinite_dropped=int((~finite).sum()),
        cells_occupied=len(counts),
        cells_capped=int((counts > opts.threshold).sum()),
        max_density_before=int(counts.max()) if len(counts) else 0,
        max_density_after=max_after,
        time_source=time_source,
    )
    return ThinResult(keep, report)


def thin_dataset(
    dataset: PathLike | Dataset,
    output: PathLike,
    options: ThinOptions | None = None,
    *,
    overwrite: bool = False,
    materialize: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
    **overrides: Unpack[ThinParams],
) -> tuple[Path, ThinReport]:
    """Thin a dataset directory into a new one (the ``labeltools thin`` step).

    The options are those of :func:`thin_frames`, checked before anything is read. The
    card of the output records the step with its parameters (the cell actually used
    included) and the report. The output references the input's images (its card's
    ``image_root``) unless ``materialize``, which hard-links them into it;
    ``image_roots`` overrides the input's named image roots (see
    :func:`labeltools.dataset.write_derived`). Returns the output path and the report.
    """
    from labeltools.dataset import Dataset
    from labeltools.derived import deriving_source, write_kept

    opts = _thin_options("thin_dataset", options, overrides)
    with deriving_source(dataset, output, overwrite=overwrite, image_roots=image_roots) as src:
        # A folder is read as Arrow: the kernel gets only the columns it reads, and the
        # kept rows are written from Arrow (the same bytes as through pandas).
        cols = ["x", "y", "yaw", "timestamp_ns", *(["sequence"] if opts.by_sequence else [])]
        frames = src.frames if isinstance(src, Dataset) else src.kernel_frames(cols)
        result = thin_frames(frames, opts, units=src.units)
        del frames  # the kernel's columns are not needed for the write
        rep = result.report
        params = attrs(rep, "threshold cell yaw_bins by_sequence seed")
        out = write_kept(
            src, result, output, "thin", params, rep, overwrite=overwrite, materialize=materialize
        )
    log.info("%s", rep.summary())
    return out, rep
