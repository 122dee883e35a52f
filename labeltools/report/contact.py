"""The report's contact sheets: a seeded sample of the images per split and per zone.

Numbers say little about what a model will see; a few thumbnails per split and per zone
show at once a wrong camera, dark or blurred stretches, or splits that look alike. Each
thumbnail is titled with its ``frame_id`` and pose. The sample is seeded (the report's
seed), one fresh generator per sheet, so the same dataset gives the same sheets.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa

from labeltools._typing import IntArray, UInt8Array
from labeltools.dataset import Dataset, read_image
from labeltools.errors import InputError
from labeltools.report._figures import Context, Fig, Section, new_figure

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["MAX_GROUPS", "PER_GROUP", "THUMB_WIDTH", "sample_groups", "section_images"]

#: Thumbnails per split or zone.
PER_GROUP = 6
#: Rows (groups) on one sheet; more zones than this are said, not drawn.
MAX_GROUPS = 8
#: Thumbnail width in pixels (height keeps the aspect).
THUMB_WIDTH = 160


def sample_groups(
    frames: pd.DataFrame, column: str, *, seed: int, per_group: int = PER_GROUP
) -> dict[str, IntArray]:
    """Group name -> sorted row positions of a seeded sample of its frames (in time order)."""
    values = frames[column].astype("string").fillna("(none)").to_numpy(dtype=object)
    order = np.argsort(
        frames["timestamp_ns"].to_numpy(np.int64, na_value=0)
        if "timestamp_ns" in frames.columns
        else np.arange(len(frames)),
        kind="stable",
    )
    out: dict[str, IntArray] = {}
    rng = np.random.default_rng(seed)
    for name in sorted(set(values), key=_group_key):
        rows = order[values[order] == name]
        if len(rows) > per_group:
            pick = np.sort(rng.choice(len(rows), size=per_group, replace=False))
            rows = rows[pick]
        out[str(name)] = rows.astype(np.int64)
    return out


def _group_key(name: object) -> tuple[int, str]:
    rank = {"train": 0, "val": 1, "test": 2}
    s = str(name)
    return (rank.get(s, 3), s.zfill(6) if s.isdigit() else s)


def _thumbnail(path: Path, frame: str) -> UInt8Array | None:
    """The image of ``frame`` (RGB) scaled to :data:`THUMB_WIDTH`; None if unreadable."""
    import cv2

    try:
        img = read_image(cv2, path, grayscale=False, frame=frame)
    except InputError:
        return None
    h, w = img.shape[:2]
    scale = THUMB_WIDTH / max(w, 1)
    size = (THUMB_WIDTH, max(1, round(h * scale)))
    interp = cv2.INTER_AREA if scale < 1 else cv2.INTER_NEAREST
    out: UInt8Array = np.asarray(cv2.resize(img, size, interpolation=interp), dtype=np.uint8)
    return out


def _caption(frames: pd.DataFrame, i: int, units: str) -> str:
    row = frames.iloc[i]
    yaw = math.degrees(float(row["yaw"])) if "yaw" in frames.columns else float("nan")
    return f"{row['frame_id']}\n{row['x']:.0f}, {row['y']:.0f} {units}, {yaw:.0f}°"


def _sheet(
    ds: Dataset,
    ctx: Context,
    groups: dict[str, IntArray],
    *,
    label: str,
    name: str,
) -> tuple[Fig | None, int]:
    """One sheet: a row per group; returns the figure (None if no image read) and misses."""
    frames = ds.frames
    paths = ds.image_paths()
    shown = list(groups.items())[:MAX_GROUPS]
    cols = max(len(rows) for _, rows in shown)
    fig = new_figure(1.45 * cols + 0.9, 1.45 * len(shown) + 0.3)
    axes = fig.subplots(len(shown), cols, squeeze=False)
    missing = drawn = 0
    for r, (group, rows) in enumerate(shown):
        for c in range(cols):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            for spine in ax.spines.values():
                spine.set_visible(c < len(rows))
            if c == 0:
                ax.set_ylabel(f"{label} {group}", fontsize=8)
            if c >= len(rows):
                continue
            i = int(rows[c])
            thumb = _thumbnail(paths[i], str(frames["frame_id"].iloc[i]))
            if thumb is None:
                missing += 1
                ax.text(0.5, 0.5, "unreadable", ha="center", va="center", fontsize=7)
            else:
                drawn += 1
                ax.imshow(thumb, interpolation="nearest")
            ax.set_title(_caption(frames, i, ctx.units), fontsize=6)
    if drawn == 0:
        return None, missing
    more = len(groups) - len(shown)
    extra = f" {more} more {label}s are not drawn." if more > 0 else ""
    unread = f" {missing} sampled image(s) could not be read." if missing else ""
    what = "split" if label == "split" else "zone"
    fig_obj = Fig(
        ctx.save(fig, name),
        f"Images per {what}",
        f"A seeded sample of up to {PER_GROUP} frames per {what} (seed {ctx.seed}), in time "
        f"order, titled with `frame_id` and pose.{extra}{unread}",
    )
    return fig_obj, missing


def _zone_column(frames: pd.DataFrame) -> pd.Series | None:
    if "zone" not in frames.columns or frames["zone"].isna().all():
        return None
    zone = frames["zone"].astype("Int64").astype("string")
    if "room" in frames.columns and frames["room"].nunique(dropna=True) > 1:
        return frames["room"].astype("string").fillna("?") + "/" + zone
    return zone


def section_images(ds: Dataset, ctx: Context) -> Section:
    """Contact sheets per split and per zone (skipped, with the reason, without images)."""
    sec = Section("images", "Images")
    frames = ds.frames
    if "image_path" not in frames.columns or frames["image_path"].isna().all() or not len(frames):
        sec.skipped.append(("contact sheets", "the frames have no image_path"))
        return sec
    try:
        # The card's image roots (a parent's image_root, named roots): one line if gone.
        rels = frames["image_path"].astype(str).to_numpy(dtype=object)
        ds.image_roots().check(pa.array(rels, type=pa.string()))
    except InputError as exc:
        sec.skipped.append(("contact sheets", str(exc)))
        return sec
    work = frames.copy()
    sheets: list[tuple[str, str, str]] = []
    if "split" in frames.columns and frames["split"].notna().any():
        sheets.append(("split", "split", "contact_split.png"))
    else:
        work["_all"] = "all frames"
        sheets.append(("_all", "set", "contact_split.png"))
    zone = _zone_column(frames)
    if zone is not None:
        work["_zone"] = zone
        sheets.append(("_zone", "zone", "contact_zone.png"))
    else:
        sec.skipped.append(("contact sheet per zone", "no zone column (run split-rooms)"))
    for column, label, name in sheets:
        groups = sample_groups(work, column, seed=ctx.seed)
        fig, _ = _sheet(ds, ctx, groups, label=label, name=name)
        if fig is None:
            sec.skipped.append((f"contact sheet per {label}", "no sampled image could be read"))
        else:
            sec.figures.append(fig)
    return sec
