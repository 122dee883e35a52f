"""The report's model predictions: read and matched on frame_id, then errors drawn."""

from __future__ import annotations

import html
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from labeltools._typing import FloatArray, PathLike
from labeltools.dataset import Dataset
from labeltools.errors import InputError
from labeltools.geometry import angle_diff
from labeltools.report._data import float_values
from labeltools.report._figures import (
    Context,
    Fig,
    Section,
    count_axis,
    grid_edges,
    ground_axes,
    hist_bins,
    new_figure,
)
from labeltools.report.page import table

__all__ = [
    "MAX_ARROWS",
    "PREDICTION_COLUMNS",
    "Predictions",
    "prepare_predictions",
    "read_predictions",
    "section_predictions",
]

#: Arrows are only legible in small numbers.
MAX_ARROWS = 300
#: The columns a predictions table needs (dataset units, radians).
PREDICTION_COLUMNS = ("frame_id", "x", "y", "yaw")


def read_predictions(pred: pd.DataFrame | PathLike) -> tuple[pd.DataFrame, str]:
    """A model's predictions as ``frame_id`` (str), ``x``, ``y``, ``yaw`` (float64).

    Args:
        pred: a DataFrame or the path of a Parquet file with at least
            :data:`PREDICTION_COLUMNS`, one row per frame id.

    Returns:
        ``(table, where)``: ``where`` names the input in messages (its path, or
        ``"predictions"`` for a DataFrame).

    Raises:
        InputError: the file is missing or not Parquet, a column is missing, or a frame id
            appears twice.
    """
    if isinstance(pred, pd.DataFrame):
        df, where = pred, "predictions"
    else:
        p = Path(pred)
        where = str(p)
        if not p.is_file():
            raise InputError(f"predictions file {p} does not exist")
        try:
            df = pd.read_parquet(p)
        except Exception as exc:  # pyarrow raises several unrelated types here
            raise InputError(f"{p} is not a readable Parquet file: {exc}") from exc
    missing = [c for c in PREDICTION_COLUMNS if c not in df.columns]
    if missing:
        raise InputError(
            f"{where}: missing column(s) {', '.join(missing)}; predictions need "
            "frame_id, x, y, yaw (dataset units, radians); columns are "
            + ", ".join(map(str, df.columns))
        )
    if df["frame_id"].duplicated().any():
        dup = df.loc[df["frame_id"].duplicated(), "frame_id"].iloc[0]
        raise InputError(f"{where}: frame_id {dup!r} appears more than once")
    out = pd.DataFrame(
        {
            "frame_id": df["frame_id"].astype(str),
            "x": float_values(df["x"]),
            "y": float_values(df["y"]),
            "yaw": float_values(df["yaw"]),
        }
    )
    return out, where


@dataclass(frozen=True)
class Predictions:
    """Predictions matched to the dataset on frame_id, with their errors."""

    per: pd.DataFrame
    """x/y/yaw _true and _pred, dx, dy, pos_err, yaw_err (signed, wrapped), room."""
    summary: pd.DataFrame
    """targets.pose_errors' summary: index 'all' then rooms."""
    notes: tuple[str, ...]
    covers: str = ""
    """Which frames the predictions cover, by split ("test 120 of 120, val 3 of 80")."""


def prepare_predictions(ds: Dataset, predictions: pd.DataFrame | PathLike) -> Predictions:
    """Read, check and match predictions before anything is drawn (errors come first)."""
    from labeltools.targets import pose_errors

    pred, where = read_predictions(predictions)
    notes = []
    bad = ~np.isfinite(pred[["x", "y", "yaw"]].to_numpy()).all(axis=1)
    if bad.any():
        notes.append(f"{int(bad.sum()):,} predictions with NaN/inf values were ignored")
        pred = pred[~bad]
    truth = ds.frames.assign(frame_id=ds.frames["frame_id"].astype(str))
    known = pred["frame_id"].isin(truth["frame_id"])
    if not known.any():
        raise InputError(
            f"{where}: none of its {len(pred):,} frame ids is in the dataset "
            f"(e.g. {pred['frame_id'].iloc[0]!r} vs {truth['frame_id'].iloc[0]!r})"
            if len(pred) and len(truth)
            else f"{where}: no predictions to compare"
        )
    if (~known).any():
        notes.append(
            f"{int((~known).sum()):,} predictions name frames not in the dataset and were ignored"
        )
    # Dataset order, so the result does not depend on the order of the predictions file.
    t = truth[truth["frame_id"].isin(pred["frame_id"])].reset_index(drop=True)
    p = pred.set_index("frame_id").loc[t["frame_id"]].reset_index()
    errs = pose_errors(p, t)
    per = pd.DataFrame(
        {
            "x_true": float_values(t["x"]),
            "y_true": float_values(t["y"]),
            "yaw_true": float_values(t["yaw"]),
            "x_pred": p["x"].to_numpy(),
            "y_pred": p["y"].to_numpy(),
            "yaw_pred": p["yaw"].to_numpy(),
        }
    )
    per["dx"] = per["x_pred"] - per["x_true"]
    per["dy"] = per["y_pred"] - per["y_true"]
    per["pos_err"] = errs.per_frame["position_error"].to_numpy()
    per["yaw_err"] = angle_diff(per["yaw_pred"].to_numpy(), per["yaw_true"].to_numpy())
    notes.append(f"predictions: {len(per):,} of {len(truth):,} dataset frames have one")
    return Predictions(
        per=per, summary=errs.summary, notes=tuple(notes), covers=_coverage(truth, t)
    )


def _coverage(truth: pd.DataFrame, matched: pd.DataFrame) -> str:
    """``test 120 of 120, val 3 of 80``: predicted frames per split (or in all)."""
    if "split" not in truth.columns or truth["split"].isna().all():
        return f"{len(matched):,} of {len(truth):,} frames (the dataset has no split)"
    have = matched["split"].astype("string").fillna("no split").value_counts()
    total = truth["split"].astype("string").fillna("no split").value_counts()
    order = sorted(total.index, key=lambda s: ({"test": 0, "val": 1, "train": 2}.get(s, 3), s))
    return ", ".join(f"{s} {int(have.get(s, 0)):,} of {int(total[s]):,}" for s in order)


def section_predictions(prepared: Predictions | None, ctx: Context) -> Section:
    """Predicted vs true poses, error histograms, an error map and a per-room table."""
    sec = Section("predictions", "Model predictions")
    if prepared is None:
        # The page names the CLI option (the same name as the parameter).
        sec.skipped.append(
            ("predictions", "no --predictions: a Parquet of frame_id, x, y, yaw from a model")
        )
        return sec
    per = prepared.per
    true_xy = per[["x_true", "y_true"]].to_numpy(dtype=np.float64)
    pred_xy = per[["x_pred", "y_pred"]].to_numpy(dtype=np.float64)
    sec.figures.append(_arrows(ctx, per, true_xy, pred_xy))
    sec.figures.append(_error_histograms(ctx, per))
    sec.figures.append(_error_map(ctx, true_xy, per["pos_err"].to_numpy()))
    sec.html.insert(0, f"<p>Predictions cover: {html.escape(prepared.covers)}.</p>")
    sec.html.append(_room_table(prepared.summary, ctx.units))
    return sec


def _arrows(ctx: Context, per: pd.DataFrame, true_xy: FloatArray, pred_xy: FloatArray) -> Fig:
    from matplotlib.collections import LineCollection

    n = len(per)
    idx = ctx.subsample(n, min(MAX_ARROWS, ctx.max_points))
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    allp = np.concatenate([true_xy, pred_xy, ctx.arena.points()])
    span = float(max(np.ptp(allp, axis=0))) or 1.0
    length = 0.03 * span
    segs = np.stack([true_xy[idx], pred_xy[idx]], axis=1)
    ax.add_collection(LineCollection(list(segs), colors="0.6", lw=0.7, zorder=1))
    for pts, yaw, colour, label in (
        (true_xy[idx], per["yaw_true"].to_numpy()[idx], "#2a9d8f", "true pose"),
        (pred_xy[idx], per["yaw_pred"].to_numpy()[idx], "#e76f51", "predicted pose"),
    ):
        ax.quiver(
            pts[:, 0],
            pts[:, 1],
            length * np.cos(yaw),
            length * np.sin(yaw),
            angles="xy",
            scale_units="xy",
            scale=1,
            width=0.004,
            color=colour,
            label=label,
            zorder=3,
        )
    ground_axes(ax, ctx, np.concatenate([true_xy, pred_xy]))
    ax.legend(loc="best")
    ax.set_title("Predicted vs true pose")
    return Fig(
        ctx.save(fig, "pred_arrows.png"),
        "Predicted vs true pose",
        "Arrows: heading at the true (green) and predicted (orange) positions; grey "
        "lines join each pair."
        + (f" {len(idx):,} of {n:,} frames shown (seeded subsample)." if len(idx) < n else ""),
    )


def _error_histograms(ctx: Context, per: pd.DataFrame) -> Fig:
    dx, dy = per["dx"].to_numpy(), per["dy"].to_numpy()
    pe = per["pos_err"].to_numpy()
    ye = np.degrees(per["yaw_err"].to_numpy())
    fig = new_figure(12.0, 6.5)
    axes = fig.subplots(2, 2).ravel()
    u = ctx.units
    for ax, v, label, colour in (
        (axes[0], dx, f"x error (pred - true) [{u}]", "#4c72b0"),
        (axes[1], dy, f"y error (pred - true) [{u}]", "#4c72b0"),
        (axes[2], pe, f"position error [{u}]", "#55a868"),
        (axes[3], ye, "yaw error, wrapped to (-180, 180] [deg]", "#c44e52"),
    ):
        ax.hist(v, bins=hist_bins(v), histtype="stepfilled", color=colour)
        ax.axvline(float(np.median(v)), color="black", ls="--", lw=1)
        ax.set_xlabel(label)
        ax.set_ylabel("frames")
        count_axis(ax)
        ax.set_title(f"median {np.median(v):.3g}, mean {np.mean(v):.3g}, sd {np.std(v):.3g}")
    return Fig(
        ctx.save(fig, "pred_error_hist.png"),
        "Error distributions",
        f"All {len(per):,} predicted frames; dashed line: median. A shifted x or y histogram "
        "is a bias (a unit or origin mismatch); a yaw peak at ±180° is a flipped heading.",
    )


def _error_map(ctx: Context, true_xy: FloatArray, pe: FloatArray) -> Fig:
    """Smoothed (kernel-regression) position error over the arena."""
    from scipy.ndimage import gaussian_filter

    ex, ey = grid_edges(true_xy, ctx.arena)
    cnt = np.histogram2d(true_xy[:, 0], true_xy[:, 1], bins=(ex, ey))[0]
    tot = np.histogram2d(true_xy[:, 0], true_xy[:, 1], bins=(ex, ey), weights=pe)[0]
    sigma = 1.5
    cs = gaussian_filter(cnt, sigma)
    ts = gaussian_filter(tot, sigma)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_err = np.where(cs > 0.05, ts / cs, np.nan)
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    u = ctx.units
    mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(mean_err.T), cmap="magma_r")
    fig.colorbar(mesh, ax=ax, label=f"mean position error [{u}]", shrink=0.8)
    ground_axes(ax, ctx)
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    ax.set_title("Where the model is wrong")
    cell = float(ex[1] - ex[0])
    return Fig(
        ctx.save(fig, "pred_error_map.png"),
        "Error heatmap over the arena",
        f"Position error at the true positions, Gaussian-smoothed (kernel regression, "
        f"sigma {sigma * cell:.3g} {u}) over {cell:.3g} {u} cells; blank where there are "
        "no frames.",
    )


def _room_table(summary: pd.DataFrame, u: str) -> str:
    """The per-room table of :func:`labeltools.targets.pose_errors`' summary, as HTML."""
    from labeltools.targets import SUMMARY_COLUMNS

    head = ["room", "frames"]
    head += [f"position {k} [{u}]" for k in ("mean", "median", "95%", "max")]
    head += [f"yaw {k} [deg]" for k in ("mean", "median", "95%", "max")]
    stats = [c for c in SUMMARY_COLUMNS if c != "n"]
    body = [
        [str(name), f"{int(r['n']):,}"] + [f"{float(r[c]):.3g}" for c in stats]
        for name, r in summary.iterrows()
    ]
    return (
        "<h3>Errors per room</h3><p>From <code>labeltools.targets.pose_errors</code>: "
        "position error in dataset units, absolute wrapped yaw error.</p>" + table(head, body)
    )
