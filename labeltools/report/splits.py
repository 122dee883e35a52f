"""The report's splits: in space, in time, and the train/test time-gap leakage check."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from labeltools._typing import BoolArray, FloatArray, IntArray
from labeltools.dataset import Dataset
from labeltools.report._data import (
    category_codes,
    frame_period_ns,
    has_values,
    relative_time_s,
    times_ns,
    xy_of,
)
from labeltools.report._figures import (
    SPLIT_COLOURS,
    Context,
    Fig,
    Section,
    count_axis,
    ground_axes,
    new_figure,
    palette,
)

__all__ = ["nearest_time_gap_ns", "section_splits"]

_GAP = "train/test time gap"


def nearest_time_gap_ns(seq: IntArray, t: IntArray, ref: BoolArray, query: BoolArray) -> IntArray:
    """For each ``query`` frame, the time to the nearest ``ref`` frame of its sequence.

    Args:
        seq: sequence code of every frame.
        t: time of every frame, int64 ns.
        ref: the frames to measure to (e.g. train).
        query: the frames to measure from (e.g. test).

    Returns:
        int64 ns in query order; -1 where the sequence has no ``ref`` frame. Sorted
        reference times and a binary search per sequence: O(n log n), no pairwise distances.
    """
    q_idx = np.flatnonzero(query)
    out = np.full(len(q_idx), -1, dtype=np.int64)
    q_seq = seq[q_idx]
    for s in np.unique(q_seq):
        r = np.sort(t[ref & (seq == s)])
        if r.size == 0:
            continue
        qm = q_seq == s
        tq = t[q_idx[qm]]
        pos = np.searchsorted(r, tq)
        left = r[np.clip(pos - 1, 0, r.size - 1)]
        right = r[np.clip(pos, 0, r.size - 1)]
        out[qm] = np.minimum(np.abs(tq - left), np.abs(right - tq))
    return out


@dataclass(frozen=True)
class _Splits:
    """The split (or fold) of every frame, as the three figures need it."""

    col: str
    """'split' or 'fold'."""
    codes: IntArray
    names: list[str]
    colours: list[Any]
    draw_order: list[int]
    seq: IntArray
    seq_names: list[str]


def _split_labels(f: pd.DataFrame) -> tuple[str, IntArray, list[str]] | None:
    if has_values(f, "split"):
        codes, names = category_codes(f["split"])
        return "split", codes, names
    if has_values(f, "fold"):
        codes, names = category_codes(f["fold"])
        return "fold", codes, [f"fold {n}" for n in names]
    return None


def _split_colours(names: list[str]) -> list[Any]:
    pal = palette(len(names))
    return [SPLIT_COLOURS.get(n, pal[i]) for i, n in enumerate(names)]


def section_splits(ds: Dataset, ctx: Context) -> Section:
    """Splits (or folds) in space and in time, and the leakage check when times exist."""
    sec = Section("splits", "Splits")
    f = ds.frames
    got = _split_labels(f)
    if got is None:
        sec.skipped.append(("splits", "no split or fold column: run `labeltools split` first"))
        return sec
    col, codes, names = got
    seq, seq_names = category_codes(f["sequence"])
    sp = _Splits(
        col=col,
        codes=codes,
        names=names,
        colours=_split_colours(names),
        # Draw train first so the (smaller) val/test sets stay visible on top.
        draw_order=sorted(range(len(names)), key=lambda k: (names[k] != "train", k)),
        seq=seq,
        seq_names=seq_names,
    )
    sec.figures.append(_in_space(ctx, f, sp))
    sec.figures.append(_in_time(ctx, f, sp))
    t = times_ns(f)
    if t is None:
        sec.skipped.append((_GAP, "timestamp_ns is missing for some frames"))
        return sec
    leak = _leakage(ctx, sp, t)
    if isinstance(leak, str):
        sec.skipped.append((_GAP, leak))
    else:
        sec.figures.append(leak)
    return sec


def _in_space(ctx: Context, f: pd.DataFrame, sp: _Splits) -> Fig:
    xy = xy_of(f)
    counts = {sp.names[k]: int((sp.codes == k).sum()) for k in range(len(sp.names))}
    unassigned = int((sp.codes < 0).sum())
    count_text = ", ".join(f"{n}: {c:,}" for n, c in counts.items())
    if unassigned:
        count_text += f", unassigned: {unassigned:,}"
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    idx = ctx.subsample(len(f))
    for k in sp.draw_order:
        m = idx[sp.codes[idx] == k]
        ax.scatter(xy[m, 0], xy[m, 1], s=3, color=sp.colours[k], label=sp.names[k], rasterized=True)
    ground_axes(ax, ctx, xy)
    ax.legend(markerscale=4, loc="best")
    ax.set_title(f"Frames by {sp.col} in space")
    return Fig(
        ctx.save(fig, "splits_space.png"),
        f"{sp.col.capitalize()}s in space",
        f"Where each {sp.col}'s frames are ({count_text}). Test frames inside a dense "
        "train cloud test interpolation, not generalisation." + ctx.shown(idx, len(f)),
    )


def _in_time(ctx: Context, f: pd.DataFrame, sp: _Splits) -> Fig:
    """Contiguous runs of one split per sequence, as bars (exact, no subsample)."""
    from matplotlib.patches import Patch

    seq, seq_names, codes = sp.seq, sp.seq_names, sp.codes
    rel_t, t_label = relative_time_s(f, seq)
    order = np.lexsort((rel_t, seq))
    n_seq_shown = min(len(seq_names), 40)
    fig = new_figure(12.0, max(2.5, 0.9 + 0.3 * n_seq_shown))
    ax = fig.add_subplot()
    t = times_ns(f)
    period = frame_period_ns(seq, t) if t is not None else None
    width_pad = (period / 1e9) if period else 1.0
    bars = _runs(order, seq, codes, rel_t, n_seq_shown, width_pad)
    for k in sp.draw_order:
        for s in range(n_seq_shown):
            if (k, s) in bars:
                ax.broken_barh(bars[k, s], (s - 0.4, 0.8), facecolors=sp.colours[k], lw=0)
    ax.legend(
        handles=[Patch(color=sp.colours[k], label=sp.names[k]) for k in range(len(sp.names))],
        loc="upper left",
        bbox_to_anchor=(1.0, 1.0),
        fontsize=8,
    )
    ax.set_yticks(range(n_seq_shown), seq_names[:n_seq_shown])
    ax.set_ylim(n_seq_shown - 0.5, -0.5)
    ax.set_xlabel(t_label)
    ax.set_title(f"Frames by {sp.col} in time")
    more = (
        f" Only the first {n_seq_shown} of {len(seq_names)} sequences are drawn."
        if len(seq_names) > n_seq_shown
        else ""
    )
    return Fig(
        ctx.save(fig, "splits_time.png"),
        f"{sp.col.capitalize()}s in time",
        f"Which frames went where, along each sequence (all frames).{more} Thin "
        "alternating stripes mean neighbouring frames, nearly identical images, sit on "
        "both sides of the split.",
    )


def _runs(
    order: IntArray,
    seq: IntArray,
    codes: IntArray,
    rel_t: FloatArray,
    n_seq: int,
    width_pad: float,
) -> dict[tuple[int, int], list[tuple[float, float]]]:
    """(split code, sequence) -> (start, width) of each run of one split, in time order."""
    bars: dict[tuple[int, int], list[tuple[float, float]]] = {}
    for s in range(n_seq):
        rows = order[seq[order] == s]
        c = codes[rows]
        tt = rel_t[rows]
        if not len(rows):
            continue
        starts = np.flatnonzero(np.r_[True, c[1:] != c[:-1]])
        ends = np.r_[starts[1:], len(rows)] - 1
        for a, b in zip(starts, ends, strict=True):
            if c[a] >= 0:
                bars.setdefault((int(c[a]), s), []).append(
                    (float(tt[a]), float(tt[b] - tt[a]) + width_pad)
                )
    return bars


def _gap_series(sp: _Splits, t: IntArray) -> list[tuple[str, IntArray]] | str:
    """(name, gaps) of the held-out frames to the nearest train frame, or why there are none."""
    codes, names, seq = sp.codes, sp.names, sp.seq
    series: list[tuple[str, IntArray]] = []
    if sp.col == "split":
        if "train" not in names:
            return "no train frames"
        is_train = codes == names.index("train")
        for other in ("test", "val"):
            if other in names:
                series.append(
                    (other, nearest_time_gap_ns(seq, t, is_train, codes == names.index(other)))
                )
    else:
        pooled = [
            nearest_time_gap_ns(seq, t, (codes != k) & (codes >= 0), codes == k)
            for k in range(len(names))
        ]
        series.append(("each fold vs the other folds", np.concatenate(pooled)))
    if not series:
        return "no test or val frames"
    return series


def _leakage(ctx: Context, sp: _Splits, t: IntArray) -> Fig | str:
    """Histogram of the time from each test (and val) frame to the nearest train frame."""
    series = _gap_series(sp, t)
    if isinstance(series, str):
        return series
    period = frame_period_ns(sp.seq, t)
    fig = new_figure(8.0, 4.5)
    ax = fig.add_subplot()
    valid = [g[g >= 0] for _, g in series]
    pos = np.concatenate([g[g > 0] for g in valid]) if valid else np.empty(0)
    lo = float(pos.min()) / 1e9 if pos.size else 1e-3
    hi = float(pos.max()) / 1e9 if pos.size else 1.0
    edges = np.geomspace(lo * 0.9, max(hi * 1.1, lo * 2), 50)
    texts = []
    for (name, g), gv in zip(series, valid, strict=True):
        gs = np.maximum(gv, 1).astype(np.float64) / 1e9
        colour = SPLIT_COLOURS.get(name, "#555555")
        ax.hist(
            np.clip(gs, edges[0], edges[-1]),
            bins=edges.tolist(),
            histtype="stepfilled",
            alpha=0.6,
            color=colour,
            label=name,
        )
        no_train = int((g < 0).sum())
        near = float(np.mean(gv <= 2 * period)) if (period and gv.size) else float("nan")
        txt = f"{name}: {gv.size:,} frames, median gap {np.median(gs) if gs.size else 0:.3g} s"
        if period:
            txt += f", {100 * near:.1f}% within 2 frame periods of a train frame"
        if no_train:
            txt += f", {no_train:,} in sequences without train frames"
        texts.append(txt)
    if period:
        ax.axvline(period / 1e9, color="black", ls="--", lw=1, label="median frame period")
    ax.set_xscale("log")
    ax.set_xlabel("time to the nearest train frame in the same sequence [s]")
    ax.set_ylabel("frames")
    count_axis(ax)
    ax.legend(loc="best")
    ax.set_title("Leakage check: test-to-train time gap")
    return Fig(
        ctx.save(fig, "leakage_time_gap.png"),
        "Leakage check: nearest train frame in time",
        "For every held-out frame, the time to the closest train frame of the same "
        "sequence (all frames). A peak at one frame period means test images have "
        "near-duplicates in train: split by blocks (`labeltools split --by block`). "
        + "; ".join(texts)
        + ".",
    )
