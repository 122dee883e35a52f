"""The report's position density, optionally beside another dataset's (e.g. before thin)."""

from __future__ import annotations

import numpy as np

from labeltools.dataset import Dataset
from labeltools.report._data import xy_of
from labeltools.report._figures import (
    Context,
    Fig,
    Section,
    grid_edges,
    ground_axes,
    plain_log_ticks,
)

__all__ = ["section_density"]


def section_density(ds: Dataset, compare: Dataset | None, ctx: Context) -> Section:
    """Frames per cell on a shared log colour scale, for ``ds`` and ``compare``."""
    from matplotlib.colors import LogNorm

    sec = Section("density", "Position density")
    sets = [(ds.card.name or "dataset", xy_of(ds.frames))]
    if compare is not None:
        sets.append((compare.card.name or "compare", xy_of(compare.frames)))
    sets = [(n, p[np.isfinite(p).all(axis=1)]) for n, p in sets]
    if not len(sets[0][1]):
        sec.skipped.append(("density", "no finite positions"))
        return sec
    ex, ey = grid_edges(np.concatenate([p for _, p in sets if len(p)]), ctx.arena)
    hists = [np.histogram2d(p[:, 0], p[:, 1], bins=(ex, ey))[0] for _, p in sets]
    vmax = max(float(h.max()) for h in hists)
    fig = ctx.ground_figure(len(sets))
    axes = fig.subplots(1, len(sets), squeeze=False)[0]
    stats = []
    mesh = None
    # The second panel's role names the CLI option that gives it (the page's wording).
    for ax, (name, pts), hist, role in zip(
        axes, sets, hists, ("this dataset", "--compare"), strict=False
    ):
        masked = np.ma.masked_equal(hist.T, 0)
        mesh = ax.pcolormesh(ex, ey, masked, norm=LogNorm(vmin=1, vmax=max(vmax, 1.0)))
        ground_axes(ax, ctx)
        ax.set_xlim(ex[0], ex[-1])
        ax.set_ylim(ey[0], ey[-1])
        occ = hist[hist > 0]
        ax.set_title(f"{name} ({role}): {len(pts):,} frames")
        stats.append(
            f"{name}: {len(pts):,} frames in {occ.size:,} occupied cells, "
            f"max {int(occ.max()) if occ.size else 0:,} per cell, "
            f"median {float(np.median(occ)) if occ.size else 0:.0f}"
        )
    if mesh is not None:
        bar = fig.colorbar(mesh, ax=list(axes), label="frames per cell (log)", shrink=0.8)
        plain_log_ticks(bar)
    cell = float(ex[1] - ex[0])
    title = "Density: before vs after" if compare is not None else "Density"
    sec.figures.append(
        Fig(
            ctx.save(fig, "density.png"),
            title,
            f"Frames per {cell:.3g} x {cell:.3g} {ctx.units} cell, all frames, shared colour "
            "scale. Over-represented places (where the robot waited or turned) are what "
            "`labeltools thin` caps. " + "; ".join(stats) + ".",
        )
    )
    if compare is None:
        # The page names the CLI option (the same name as the parameter).
        sec.skipped.append(
            ("before/after density", "no --compare: another dataset, e.g. the raw one before thin")
        )
    return sec
