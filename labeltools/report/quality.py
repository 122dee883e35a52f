"""The report's tracking and sync quality: tracker diagnostics over time, pose_dt."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from labeltools._typing import FloatArray, IntArray
from labeltools.dataset import Dataset
from labeltools.report._data import category_codes, float_values, has_values, relative_time_s
from labeltools.report._figures import (
    Context,
    Fig,
    Section,
    count_axis,
    hist_bins,
    new_figure,
    palette,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes

__all__ = ["TRACKING_COLUMNS", "section_quality"]

#: The tracker's per-frame diagnostics, drawn over time when present.
TRACKING_COLUMNS = ("status", "reproj_err_px", "marker_px", "n_anchors")

_STATUS_COLOURS = {
    "tracked": "#55a868",
    "ok": "#55a868",
    "interpolated": "#dd8452",
    "lost": "#c44e52",
}


def section_quality(ds: Dataset, ctx: Context) -> Section:
    """Tracker diagnostics over time and the sync's pose_dt histogram, when present."""
    sec = Section("quality", "Tracking and sync quality")
    f = ds.frames
    cols = [c for c in TRACKING_COLUMNS if has_values(f, c)]
    if cols:
        sec.figures.append(_tracking_figure(ctx, f, cols))
    else:
        sec.skipped.append(
            (
                "tracking quality",
                "no status, reproj_err_px, marker_px or n_anchors column: "
                "the poses did not come from `labeltools aruco-track`",
            )
        )
    if has_values(f, "pose_dt_ns"):
        sec.figures.append(_pose_dt_figure(ctx, f))
    else:
        sec.skipped.append(("sync quality", "no pose_dt_ns values (set by `labeltools sync`)"))
    return sec


def _tracking_figure(ctx: Context, f: pd.DataFrame, cols: list[str]) -> Fig:
    seq, seq_names = category_codes(f["sequence"])
    rel_t, t_label = relative_time_s(f, seq)
    idx = ctx.subsample(len(f))
    fig = new_figure(12.0, 1.6 * len(cols) + 0.6)
    axes = fig.subplots(len(cols), 1, sharex=True, squeeze=False)[:, 0]
    colours = palette(len(seq_names))
    legend_ax = None
    for ax, col in zip(axes, cols, strict=True):
        s = f[col]
        numeric = pd.api.types.is_numeric_dtype(s) and not isinstance(s.dtype, pd.CategoricalDtype)
        if numeric:
            _numeric_over_time(ax, float_values(s), rel_t=rel_t, seq=seq, idx=idx, colours=colours)
            legend_ax = legend_ax or ax
            ok = float_values(s)
            ok = ok[np.isfinite(ok)]
            if col == "reproj_err_px" and ok.size and ok.min() > 0 and ok.max() / ok.min() > 100:
                ax.set_yscale("log")
            if pd.api.types.is_integer_dtype(s):  # n_anchors: whole numbers only
                count_axis(ax)
        else:
            _categories_over_time(ax, s, rel_t)
        ax.set_ylabel(col)
    axes[-1].set_xlabel(t_label)
    if 1 < len(seq_names) <= 10 and legend_ax is not None:
        from matplotlib.lines import Line2D

        handles = [
            Line2D([], [], marker="o", ms=4, color=colours[k], label=name)
            for k, name in enumerate(seq_names)
        ]
        legend_ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return Fig(
        ctx.save(fig, "tracking_quality.png"),
        "Tracking quality over time",
        f"Per-frame tracker diagnostics ({', '.join(cols)}): dots are frames, lines "
        "the running median per sequence (all frames); text columns such as status "
        "as the share of frames per time bin. Rising reprojection error or a "
        "shrinking marker points to a drifting homography or a robot leaving the "
        "overhead camera's good region." + ctx.shown(idx, len(f)),
    )


def _pose_dt_figure(ctx: Context, f: pd.DataFrame) -> Fig:
    dt = float_values(f["pose_dt_ns"])
    dt = dt[np.isfinite(dt)] / 1e6
    fig = new_figure(8.0, 4.0)
    ax = fig.add_subplot()
    ax.hist(dt, bins=hist_bins(dt), histtype="stepfilled", color="#4c72b0")
    ax.set_xlabel("pose_dt [ms]: time from frame to nearest source pose")
    ax.set_ylabel("frames")
    count_axis(ax)
    ax.set_title("Sync quality")
    # The caption names `labeltools sync`'s options (the page's wording).
    return Fig(
        ctx.save(fig, "sync_pose_dt.png"),
        "Sync quality (pose_dt_ns)",
        f"All {dt.size:,} frames: median {np.median(dt):.2f} ms, 95th percentile "
        f"{np.percentile(dt, 95):.2f} ms, max {dt.max():.2f} ms. Values near half the "
        "pose period are normal; a bulk near the sync --max-gap means a wrong clock "
        "offset (--offset-ms).",
    )


def _numeric_over_time(
    ax: Axes,
    v: FloatArray,
    *,
    rel_t: FloatArray,
    seq: IntArray,
    idx: IntArray,
    colours: list[Any],
) -> None:
    """Subsampled dots plus each sequence's running median over all its frames."""
    for k in range(len(colours)):
        m = idx[seq[idx] == k]
        ax.plot(rel_t[m], v[m], ".", ms=1.5, alpha=0.35, color=colours[k], rasterized=True)
        rows = np.flatnonzero(seq == k)
        rows = rows[np.argsort(rel_t[rows], kind="stable")]
        if len(rows) < 5:
            continue
        window = max(5, len(rows) // 100)
        med = pd.Series(v[rows]).rolling(window, center=True, min_periods=1).median()
        step = max(1, len(rows) // 2000)
        ax.plot(rel_t[rows][::step], med.to_numpy()[::step], color=colours[k], lw=1.4)


def _categories_over_time(ax: Axes, s: pd.Series[Any], rel_t: FloatArray) -> None:
    """Share of frames per category in time bins, stacked (all frames)."""
    codes, names = category_codes(s)
    lo, hi = float(rel_t.min()), float(rel_t.max())
    nbins = int(np.clip(len(rel_t) // 50, 10, 200))
    edges = np.linspace(lo, hi if hi > lo else lo + 1.0, nbins + 1)
    total = np.histogram(rel_t[codes >= 0], bins=edges)[0].astype(np.float64)
    shares = [
        np.histogram(rel_t[codes == k], bins=edges)[0] / np.maximum(total, 1)
        for k in range(len(names))
    ]
    pal = palette(len(names))
    colours = [_STATUS_COLOURS.get(n, pal[i]) for i, n in enumerate(names)]
    stacked = np.asarray(shares)
    stacked = np.column_stack([stacked, stacked[:, -1:]])  # "post" steps need a last edge
    ax.stackplot(edges, stacked, labels=names, colors=colours, step="post")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
