"""The report's trajectories: all sequences in one frame, then one figure per sequence.

Frames with a ``robot`` column (``sync --robot`` from an arena of several robots) also get
one frame of every robot's trajectory, a colour and a legend entry per robot (named from
the card's arena), and each sequence's title names its robot(s).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._typing import FloatArray, IntArray
from labeltools.dataset import Dataset
from labeltools.report._data import category_codes, relative_time_s, slug, times_ns, xy_of
from labeltools.report._figures import Context, Fig, Section, ground_axes, palette

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["MAX_SEQUENCE_FIGURES", "section_trajectory"]

#: Per-sequence trajectory figures beyond this many are left out (the overview shows all).
MAX_SEQUENCE_FIGURES = 12


def section_trajectory(ds: Dataset, ctx: Context) -> Section:
    """Trajectories over the arena, coloured by sequence and by time."""
    sec = Section("trajectory", "Trajectories")
    f = ds.frames
    if not len(f):
        sec.skipped.append(("trajectories", "the dataset has no frames"))
        return sec
    seq, names = category_codes(f["sequence"])
    xy = xy_of(f)
    arena_note = (
        " Black: arena outline and anchor markers from the card."
        if not ctx.arena.empty()
        else " No arena outline in the card (card.extra['arena'] with width/height or anchors)."
    )
    if len(names) > 1:
        sec.figures.append(_all_sequences(ctx, xy, seq, names, arena_note))
    robot, robot_names = robot_codes(f, ds.card.extra)
    if robot is not None:
        sec.figures.append(_all_robots(ctx, xy, robot, robot_names, arena_note))
    t = times_ns(f)
    rel_t, t_label = relative_time_s(f, seq)
    order = np.arange(len(f))
    if t is not None:
        order = np.lexsort((t, seq))
    for k, name in enumerate(names[:MAX_SEQUENCE_FIGURES]):
        rows = order[seq[order] == k]
        fig = ctx.ground_figure()
        ax = fig.add_subplot()
        pts = xy[rows]
        # The full path as a thin line (cheap even for 100k vertices); points subsampled.
        ax.plot(pts[:, 0], pts[:, 1], color="0.75", lw=0.6, zorder=1)
        idx = ctx.subsample(len(rows))
        sc = ax.scatter(pts[idx, 0], pts[idx, 1], c=rel_t[rows][idx], s=4, cmap="viridis", zorder=2)
        ax.scatter(
            [pts[0, 0]], [pts[0, 1]], marker="o", s=60, c="none", edgecolors="green", lw=2, zorder=3
        )
        ax.scatter([pts[-1, 0]], [pts[-1, 1]], marker="X", s=60, c="red", zorder=3)
        ground_axes(ax, ctx, pts)
        fig.colorbar(sc, ax=ax, label=t_label, shrink=0.8)
        span = f", {rel_t[rows].max():.1f} s" if t is not None else ""
        who = ""
        if robot is not None:
            who = " (" + ", ".join(robot_names[c] for c in np.unique(robot[rows]) if c >= 0) + ")"
        ax.set_title(f"Sequence {name}{who}: {len(rows):,} frames{span}")
        fname = f"trajectory_{k:02d}_{slug(name)}.png"
        sec.figures.append(
            Fig(
                ctx.save(fig, fname),
                f"Sequence {name}",
                "Ground-truth trajectory coloured by time (green circle: start, red cross: "
                "end). Jumps or a path leaving the arena point to a bad homography or a "
                "lost marker." + ctx.shown(idx, len(rows)) + arena_note,
            )
        )
    if len(names) > MAX_SEQUENCE_FIGURES:
        sec.skipped.append(
            (
                "more trajectories",
                f"{len(names) - MAX_SEQUENCE_FIGURES} more sequences are not drawn one by one "
                f"(the first {MAX_SEQUENCE_FIGURES} are; the overview shows all)",
            )
        )
    return sec


def _by_group(
    ctx: Context, xy: FloatArray, group: IntArray, names: list[str], *, labelled: bool
) -> tuple[Figure, Axes, IntArray]:
    """The (subsampled) frames on the ground, one colour per group (``group`` indexes
    ``names``), each named in the legend's labels when ``labelled``."""
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    colours = palette(len(names))
    idx = ctx.subsample(len(xy))
    for k, name in enumerate(names):
        m = group[idx] == k
        ax.scatter(
            xy[idx[m], 0],
            xy[idx[m], 1],
            s=2,
            color=colours[k],
            label=name if labelled else None,
            rasterized=True,
        )
    ground_axes(ax, ctx, xy)
    return fig, ax, idx


def _all_sequences(
    ctx: Context, xy: FloatArray, seq: IntArray, names: list[str], arena_note: str
) -> Fig:
    fig, ax, idx = _by_group(ctx, xy, seq, names, labelled=len(names) <= 20)
    ax.set_title(f"All {len(names)} sequences ({len(xy):,} frames)")
    if len(names) <= 20:
        ax.legend(markerscale=4, fontsize=7, loc="best")
    return Fig(
        ctx.save(fig, "trajectories_all.png"),
        "All sequences",
        "Every sequence in one frame, coloured by sequence." + ctx.shown(idx, len(xy)) + arena_note,
    )


def robot_codes(frames: Any, extra: Mapping[str, Any]) -> tuple[IntArray | None, list[str]]:
    """Per frame, the index of its robot (-1 where unknown), and each robot's label
    (``robot 7 (scout)``, named from the card's arena); None without a ``robot`` column."""
    if "robot" not in frames.columns or not frames["robot"].notna().any():
        return None, []
    col = frames["robot"]
    ids = sorted({int(v) for v in col.dropna().unique()})
    named: dict[int, str] = {}
    arena = extra.get("arena")
    if isinstance(arena, Mapping):
        for r in arena.get("robots") or [arena.get("robot")]:
            if isinstance(r, Mapping) and isinstance(r.get("id"), int) and r.get("name"):
                named[int(r["id"])] = str(r["name"])
    labels = [f"robot {i}" + (f" ({named[i]})" if i in named else "") for i in ids]
    known = col.notna().to_numpy()
    codes = np.full(len(col), -1, dtype=np.int64)
    codes[known] = np.searchsorted(np.asarray(ids), col[known].to_numpy(dtype=np.int64))
    return codes, labels


def _all_robots(
    ctx: Context, xy: FloatArray, robot: IntArray, names: list[str], arena_note: str
) -> Fig:
    """Every robot's frames in one frame: a colour and a legend entry per robot."""
    fig, ax, idx = _by_group(ctx, xy, robot, names, labelled=True)
    ax.set_title(f"{len(names)} robot{'s' if len(names) != 1 else ''} ({len(xy):,} frames)")
    ax.legend(markerscale=4, fontsize=7, loc="best")
    return Fig(
        ctx.save(fig, "trajectories_robots.png"),
        "Trajectories by robot",
        "Every frame coloured by the robot whose overhead poses label it (the frames' robot "
        "column)." + ctx.shown(idx, len(xy)) + arena_note,
    )
