"""Figure plumbing shared by the report's sections: the drawing context, figures, axes.

matplotlib is used without pyplot (no global backend or state) and imported only inside
the functions that draw.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._typing import FloatArray, IntArray
from labeltools.errors import DependencyError
from labeltools.report.arena import ArenaOutline

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "DPI",
    "HEATMAP_CELLS",
    "MATPLOTLIB_MISSING",
    "SPLIT_COLOURS",
    "Context",
    "Fig",
    "Section",
    "aspect",
    "grid_edges",
    "ground_axes",
    "hist_bins",
    "load_matplotlib",
    "new_figure",
    "palette",
    "plain_log_ticks",
    "style",
]

MATPLOTLIB_MISSING = "the report needs matplotlib: pip install 'labeltools[report]'"
#: Cells along the longer side of the arena in density and error heatmaps.
HEATMAP_CELLS = 60
DPI = 100
SPLIT_COLOURS = {"train": "#4c72b0", "val": "#dd8452", "test": "#c44e52"}


@dataclass
class Fig:
    """A figure of the page: its PNG, title and caption (which may use `backticks`)."""

    file: str
    title: str
    caption: str


@dataclass
class Section:
    """A section of the page: its figures, what it skipped and why, and extra HTML."""

    key: str
    title: str
    figures: list[Fig] = field(default_factory=list)
    skipped: list[tuple[str, str]] = field(default_factory=list)
    html: list[str] = field(default_factory=list)


@dataclass
class Context:
    """What every section draws with: the output folder, units, subsampling and arena."""

    out: Path
    units: str
    max_points: int
    seed: int
    arena: ArenaOutline
    aspect: float = 0.75
    """Height / width of the ground-plane extent (frames and arena), for figure sizes."""
    notes: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)

    def ground_figure(self, panels: int = 1) -> Figure:
        """A figure for ``panels`` x-y plots side by side, as tall as the arena needs."""
        panel_w = 6.0 if panels == 1 else 5.4
        h = min(9.0, max(3.5, 1.2 + panel_w * self.aspect))
        return new_figure(7.5 if panels == 1 else 6.5 * panels, h)

    def save(self, fig: Figure, name: str) -> str:
        """Write ``fig`` as the PNG ``name`` and list it; returns ``name``."""
        # No "Software" chunk and no timestamps: identical inputs give identical bytes.
        fig.savefig(self.out / name, dpi=DPI, metadata={"Software": None})
        self.figures.append(name)
        return name

    def subsample(self, n: int, limit: int | None = None) -> IntArray:
        """Sorted indices of at most ``limit`` (default max_points) of ``n`` items, seeded.

        A fresh generator per call, so a figure's sample does not depend on which other
        figures were drawn before it.
        """
        cap = self.max_points if limit is None else limit
        if n <= cap:
            return np.arange(n, dtype=np.int64)
        rng = np.random.default_rng(self.seed)
        return np.sort(rng.choice(n, size=cap, replace=False)).astype(np.int64)

    def shown(self, idx: IntArray, n: int) -> str:
        """The caption's sentence on subsampling ("" when every frame is shown)."""
        if len(idx) == n:
            return ""
        return f" Scatter shows {len(idx):,} of {n:,} frames (seeded random subsample)."


def load_matplotlib() -> Any:
    """The matplotlib module; DependencyError naming the extra if it is not installed."""
    try:
        import matplotlib
        import matplotlib.figure
    except ImportError as exc:
        raise DependencyError(MATPLOTLIB_MISSING) from exc
    return matplotlib


def new_figure(w: float, h: float) -> Figure:
    """A pyplot-free figure of ``w`` x ``h`` inches, constrained layout."""
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


@contextmanager
def style(mpl: Any) -> Iterator[None]:
    """The report's matplotlib settings, for the ``with`` block only."""
    params = {
        "svg.hashsalt": "labeltools",
        "font.size": 9,
        "axes.titlesize": 10,
        "axes.grid": True,
        "grid.alpha": 0.3,
        "image.cmap": "viridis",
        "savefig.facecolor": "white",
    }
    with mpl.rc_context(params):
        yield


def ground_axes(ax: Axes, ctx: Context, xy: FloatArray | None = None) -> None:
    """Equal-aspect x-y axes with the arena drawn, fitted around ``xy`` and the arena."""
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(f"x [{ctx.units}]")
    ax.set_ylabel(f"y [{ctx.units}]")
    ctx.arena.draw(ax)
    pts = [p for p in (xy, ctx.arena.points()) if p is not None and len(p)]
    if pts:
        allp = np.concatenate(pts)
        allp = allp[np.isfinite(allp).all(axis=1)]
        if len(allp):
            lo, hi = allp.min(axis=0), allp.max(axis=0)
            pad = 0.03 * float(max(hi - lo)) or 1.0
            ax.set_xlim(lo[0] - pad, hi[0] + pad)
            ax.set_ylim(lo[1] - pad, hi[1] + pad)


def palette(n: int) -> list[Any]:
    """``n`` categorical colours (tab10, or tab20 beyond 10; repeating beyond 20)."""
    from matplotlib import colormaps

    cmap = colormaps["tab10" if n <= 10 else "tab20"]
    return [cmap(i % cmap.N) for i in range(max(n, 1))]


def grid_edges(
    xy: FloatArray, arena: ArenaOutline, cells: int = HEATMAP_CELLS
) -> tuple[FloatArray, FloatArray]:
    """Square-cell bin edges covering ``xy`` and the arena outline."""
    pts = np.concatenate([xy, arena.points()]) if not arena.empty() else xy
    pts = pts[np.isfinite(pts).all(axis=1)]
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = float(max(hi - lo))
    cell = span / cells if span > 0 else 1.0
    nx = max(1, math.ceil((hi[0] - lo[0]) / cell))
    ny = max(1, math.ceil((hi[1] - lo[1]) / cell))
    ex = lo[0] + cell * np.arange(nx + 1, dtype=np.float64)
    ey = lo[1] + cell * np.arange(ny + 1, dtype=np.float64)
    if ex[-1] <= hi[0]:
        ex = np.append(ex, ex[-1] + cell)
    if ey[-1] <= hi[1]:
        ey = np.append(ey, ey[-1] + cell)
    return ex, ey


def plain_log_ticks(colorbar: Any) -> None:
    """Label a log colour bar 1, 2, 5, 10, ... (not ``2×10⁰``)."""
    from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

    axis = colorbar.ax.yaxis
    axis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:,.0f}" if v >= 1 else f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def count_axis(ax: Axes) -> None:
    """Ticks of a counting y axis (frames, anchors) at whole numbers only: a histogram of
    three frames reads 0, 1, 2, 3, not 0.5, 1.0, 1.5. Call it once the data is drawn."""
    from matplotlib.ticker import MaxNLocator

    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    lo, hi = ax.get_ylim()
    if hi - lo < 1:  # below one unit the locator falls back to fractions (an empty plot)
        bottom = max(math.floor(lo), 0) if lo > -1 else math.floor(lo)
        ax.set_ylim(bottom, max(math.ceil(hi), bottom + 1))


def hist_bins(v: FloatArray, n: int = 60) -> list[float]:
    """``n`` equal bins over ``v``, widened when all values are (nearly) equal."""
    v = v[np.isfinite(v)]
    if not v.size:
        return [0.0, 1.0]
    lo, hi = float(v.min()), float(v.max())
    scale = max(abs(lo), abs(hi), 1e-12)
    if hi - lo < 1e-9 * scale:
        pad = max(0.01 * scale, 1e-9)
        lo, hi = lo - pad, hi + pad
    edges: list[float] = np.linspace(lo, hi, n + 1).tolist()
    return edges


def aspect(pts: FloatArray) -> float:
    """Height / width of the extent of ``pts``, clipped to [0.3, 1.5]."""
    pts = pts[np.isfinite(pts).all(axis=1)]
    if not len(pts):
        return 0.75
    dx, dy = np.ptp(pts, axis=0)
    return float(np.clip(dy / dx, 0.3, 1.5)) if dx > 0 else 1.5
