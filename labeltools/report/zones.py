"""The report's rooms and zones, with the silhouette curve per room of ``zones.json``."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any, TypeAlias

import numpy as np
import pandas as pd

from labeltools._typing import FloatArray, IntArray
from labeltools.dataset import Dataset
from labeltools.report._data import category_codes, finite_number, has_values, xy_of
from labeltools.report._figures import Context, Fig, Section, ground_axes, new_figure, palette

__all__ = ["SilhouetteCurves", "free_space", "section_zones", "silhouette_curves"]

#: Panel title -> (ks, scores, chosen k) of one room.
SilhouetteCurves: TypeAlias = dict[str, tuple[list[int], list[float], int | None]]


def _int_k(v: Any) -> int | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    if isinstance(v, str) and v.strip().isdigit():
        return int(v)
    return None


def _score_pairs(raw: Any) -> list[tuple[int, float]]:
    """(k, score) pairs from ``{"2": 0.6, ...}``, ``[[2, 0.6], ...]`` or ``[{"k", "score"}]``."""
    items: list[tuple[Any, Any]] = []
    if isinstance(raw, Mapping):
        items = list(raw.items())
    elif isinstance(raw, Sequence) and not isinstance(raw, str):
        for item in raw:
            if isinstance(item, Mapping):
                items.append((item.get("k"), item.get("score", item.get("silhouette"))))
            elif isinstance(item, Sequence) and not isinstance(item, str) and len(item) == 2:
                items.append((item[0], item[1]))
    pairs = []
    for k, v in items:
        kk, vv = _int_k(k), finite_number(v)
        if kk is not None and vv is not None:
            pairs.append((kk, vv))
    return pairs


def silhouette_curves(doc: Any) -> SilhouetteCurves | None:
    """Panel title -> (ks, scores, chosen k) per room of a zones.json, or None if not understood.

    Rooms are under ``rooms`` (or at the top level); each gives its scores as ``scores``
    (or ``silhouette``): ``{"2": 0.6, ...}``, ``[[2, 0.6], ...]`` or ``[{"k": 2, "score":
    0.6}, ...]``, with non-finite scores left out, and its chosen k as ``k`` (or
    ``chosen_k``, ``best_k``). The title is the room, the chosen k and (unless it is the
    plain silhouette maximum) how split-rooms chose it, e.g. ``"CR-A (k = 3), prefer-fewer"``.
    """
    if not isinstance(doc, Mapping):
        return None
    rooms = doc.get("rooms", doc)
    if not isinstance(rooms, Mapping):
        return None
    out: SilhouetteCurves = {}
    for room, info in rooms.items():
        if not isinstance(info, Mapping):
            continue
        pairs = _score_pairs(info.get("scores", info.get("silhouette")))
        if not pairs:
            continue
        pairs.sort()
        k_sel = _int_k(info.get("k", info.get("chosen_k", info.get("best_k"))))
        how = info.get("selected_by")
        title = str(room) if k_sel is None else f"{room} (k = {k_sel})"
        if isinstance(how, str) and how and how != "silhouette":
            title += f", {how}"
        out[title] = ([p[0] for p in pairs], [p[1] for p in pairs], k_sel)
    return out or None


def section_zones(ds: Dataset, ctx: Context) -> Section:
    """Frames by room and by zone, and the silhouette score vs k of each room."""
    sec = Section("zones", "Rooms and zones")
    f = ds.frames
    xy = xy_of(f)
    has_room, has_zone = has_values(f, "room"), has_values(f, "zone")
    idx = ctx.subsample(len(f))
    if has_room:
        sec.figures.append(_category_scatter(ctx, xy, idx, f["room"], "rooms.png", "room"))
    else:
        sec.skipped.append(("rooms", "no room column: importers set it, or add one"))
    if has_zone:
        z = f["zone"]
        if has_room:
            both = f["room"].notna() & z.notna()
            label = f["room"].astype("object").astype(str) + " / " + z.astype("object").astype(str)
            label = label.where(both, None)
        else:
            label = z.astype("object").where(z.notna(), None)
        sec.figures.append(_category_scatter(ctx, xy, idx, label, "zones.png", "zone"))
    else:
        sec.skipped.append(("zones", "no zone column: run `labeltools split-rooms` first"))
    doc = _read_zones(ds, sec)
    if doc is None:
        return sec
    discovery = free_space(doc)
    if discovery is not None:
        sec.figures.append(_free_space_figure(ctx, xy, *discovery))
    curves = silhouette_curves(doc)
    if curves is None:
        sec.skipped.append(
            (_CURVES, f"{_zones_name()} has no per-room silhouette scores this report understands")
        )
    else:
        sec.figures.append(_silhouette_figure(ctx, curves))
    return sec


_CURVES = "silhouette vs k"


def _zones_name() -> str:
    from labeltools.zones import ZONES_NAME

    return ZONES_NAME


def _read_zones(ds: Dataset, sec: Section) -> Any:
    """The dataset's zones.json document (None, noted in ``sec``, if there is none)."""
    name = _zones_name()
    zpath = ds.root / name if ds.root is not None else None
    if zpath is None or not zpath.is_file():
        sec.skipped.append(
            (_CURVES, f"no {name} in the dataset: `labeltools split-rooms` writes it")
        )
        return None
    try:
        return json.loads(zpath.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        sec.skipped.append((_CURVES, f"{name} is not readable JSON ({exc})"))
        return None


#: A discovered room: its name and centre; a cut between rooms: its middle and width.
_Room: TypeAlias = tuple[str, float, float]
_Door: TypeAlias = tuple[float, float, float]


def free_space(doc: Any) -> tuple[list[Any], list[_Room], list[_Door]] | None:
    """The rasters, rooms and doors of a zones.json's ``discovery`` (``split-rooms --rooms
    discover``), or None when it has none this report understands."""
    import zlib

    from labeltools.zones.discover_records import RoomRaster

    d = doc.get("discovery") if isinstance(doc, Mapping) else None
    if not isinstance(d, Mapping) or not isinstance(d.get("rasters"), list):
        return None
    try:
        rasters = [RoomRaster.from_json(r) for r in d["rasters"]]
        rooms = [
            (str(k), float(v["centre"][0]), float(v["centre"][1])) for k, v in d["rooms"].items()
        ]
        doors = [(float(e["x"]), float(e["y"]), float(e["width"])) for e in d.get("doors", [])]
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, zlib.error):
        return None  # a hand-edited or truncated document: no figure rather than a crash
    return (rasters, rooms, doors) if rasters else None


def _free_space_figure(
    ctx: Context, xy: FloatArray, rasters: list[Any], rooms: list[_Room], doors: list[_Door]
) -> Fig:
    """The free-space picture of room discovery: each room's free space (pale where no
    frame is, full colour where one is), specks in grey, the cuts and the room names."""
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    colours = np.asarray(palette(len(rooms)), dtype=np.float64)
    for r in rasters:
        rgba = np.zeros((*r.labels.shape, 4))
        room = r.labels >= 0
        rgba[room] = colours[r.labels[room] % len(colours)]
        rgba[room, 3] = np.where(r.visited[room], 0.85, 0.3)
        rgba[r.labels == -2] = (0.5, 0.5, 0.5, 0.6)
        ax.imshow(rgba, origin="lower", extent=r.extent, interpolation="nearest", zorder=1)
    if doors:
        dx, dy, _ = np.asarray(doors).T
        ax.plot(dx, dy, "D", color="black", ms=6, mfc="white", mew=1.5, zorder=3, label="cut")
        ax.legend(loc="best", fontsize=7)
    for name, cx, cy in rooms:
        ax.annotate(
            name,
            (cx, cy),
            ha="center",
            fontsize=7,
            zorder=4,
            bbox={"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.7, "lw": 0},
        )
    corners = [np.array([[x0, y0], [x1, y1]]) for x0, x1, y0, y1 in (r.extent for r in rasters)]
    ground_axes(ax, ctx, np.concatenate([xy, *corners]))
    ax.set_title(f"Free space and discovered rooms ({len(rooms)} rooms, {len(doors)} cuts)")
    cell = max(r.cell for r in rasters)
    widths = ", ".join(f"{w:g}" for *_, w in doors[:8]) + (", ..." if len(doors) > 8 else "")
    cuts = f" Cut widths ({ctx.units}): {widths}." if doors else ""
    return Fig(
        ctx.save(fig, "free_space.png"),
        "Free space and discovered rooms",
        f"From {_zones_name()}: the free space room discovery rasterised (cells of "
        f"{cell:g} {ctx.units}; full colour where frames are, pale where the robot's "
        "footprint or a filled gap is, grey: specks too small for a room), coloured by the "
        "room it gave each cell, and the cuts (diamonds) where it split the floor at a "
        f"narrow passage.{cuts} Rooms that should be one, or one that should be two, show "
        "here first: tune `door_width` / `min_room_width` (DiscoverOptions, docs/zones.md).",
    )


def _silhouette_figure(ctx: Context, curves: SilhouetteCurves) -> Fig:
    from labeltools.zones import ZONES_NAME

    rooms = sorted(curves)
    ncol = min(4, len(rooms))
    nrow = math.ceil(len(rooms) / ncol)
    fig = new_figure(3.2 * ncol + 0.5, 2.6 * nrow + 0.4)
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    for ax, room in zip(axes, rooms, strict=False):
        ks, scores, chosen = curves[room]
        ax.plot(ks, scores, "o-", color="#4c72b0", ms=4)
        if chosen is not None and chosen in ks:
            ax.plot([chosen], [scores[ks.index(chosen)]], "o", ms=10, mfc="none", mec="red", mew=2)
        ax.set_title(room)
        ax.set_xlabel("k (zones)")
        ax.set_ylabel("silhouette")
        ax.set_xticks(ks)
    for ax in axes[len(rooms) :]:
        ax.set_visible(False)
    return Fig(
        ctx.save(fig, "silhouette.png"),
        "Silhouette score vs k per room",
        f"From {ZONES_NAME}: the spectral clustering's silhouette score for each number of "
        "zones; red circle: the k split-rooms chose. A flat curve means the room has no "
        "natural sub-zones.",
    )


def _category_scatter(
    ctx: Context, xy: FloatArray, idx: IntArray, label: pd.Series[Any], fname: str, what: str
) -> Fig:
    """Frames (subsampled to ``idx``) coloured by ``label``, names at their medians."""
    codes, names = category_codes(label)
    fig = ctx.ground_figure()
    ax = fig.add_subplot()
    colours = palette(len(names))
    for k, name in enumerate(names):
        m = idx[codes[idx] == k]
        ax.scatter(
            xy[m, 0],
            xy[m, 1],
            s=3,
            color=colours[k],
            label=name if len(names) <= 20 else None,
            rasterized=True,
        )
    for k, name in enumerate(names):
        m = codes == k
        if m.any() and len(names) <= 40:
            cx, cy = np.nanmedian(xy[m], axis=0)
            ax.annotate(
                name,
                (cx, cy),
                ha="center",
                fontsize=7,
                bbox={"boxstyle": "round,pad=0.2", "fc": "white", "alpha": 0.7, "lw": 0},
            )
    missing = int((codes < 0).sum())
    if missing:
        m = idx[codes[idx] < 0]
        ax.scatter(xy[m, 0], xy[m, 1], s=2, color="0.7", label=f"no {what}", rasterized=True)
    ground_axes(ax, ctx, xy)
    if len(names) <= 20:
        ax.legend(markerscale=4, fontsize=7, loc="best")
    ax.set_title(f"Frames by {what} ({len(names)} {what}s)")
    repeat = " Colours repeat (more than 20)." if len(names) > 20 else ""
    miss = f" {missing:,} frames have no {what} (grey)." if missing else ""
    return Fig(
        ctx.save(fig, fname),
        f"{what.capitalize()}s",
        f"Frames coloured by {what}, labels at each {what}'s median position.{repeat}{miss}"
        + ctx.shown(idx, len(xy)),
    )
