"""Zones of a dataset's rooms: :func:`zone_frames` (a frames table) and :func:`split_rooms`.

:func:`zone_frames` runs :func:`~labeltools.zones.spectral_zones` once per room of a
frames table, with the same :class:`~labeltools.zones.ZoneOptions` for every room;
:func:`discover_frames` finds the rooms of a table without a ``room`` column
(:func:`~labeltools.zones.discover_rooms`); :func:`split_rooms` is the dataset step behind
``labeltools split-rooms``: it writes a new dataset with the ``zone`` column (and, with
``discover``, the ``room`` column) and ``zones.json``.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

import numpy as np

from labeltools._typing import IntArray, PathLike, Units
from labeltools.errors import InputError, ParameterError
from labeltools.zones.discover import DiscoverOptions, RoomDiscovery, discover_rooms
from labeltools.zones.kernel import spectral_zones
from labeltools.zones.options import ZoneOptions, ZoneParams, ZoneResult

if TYPE_CHECKING:
    from typing import Unpack

    import pandas as pd

    from labeltools.dataset import Dataset

__all__ = [
    "DEFAULT_FEATURES",
    "ROOM_ALL",
    "ROOM_NONE",
    "ZONES_NAME",
    "Features",
    "RoomZones",
    "SplitRoomsReport",
    "discover_frames",
    "select_rooms",
    "split_rooms",
    "zone_frames",
]

log = logging.getLogger(__name__)

Features: TypeAlias = Literal["xy", "xyyaw"]

#: What is clustered unless asked otherwise: positions only.
DEFAULT_FEATURES: Features = "xy"
#: File written next to frames.parquet by :func:`split_rooms`.
ZONES_NAME = "zones.json"
ROOM_ALL = "(all)"
ROOM_NONE = "(no room)"


@dataclass(frozen=True)
class RoomZones:
    """The zones of one room of a dataset."""

    room: str
    """Room name; ``"(all)"`` when the dataset has no rooms, ``"(no room)"`` for frames
    without a room in a dataset that has rooms."""
    n_frames: int
    result: ZoneResult

    def to_json(self) -> dict[str, Any]:
        return {"frames": self.n_frames, **self.result.to_json()}


def _room_groups(frames: pd.DataFrame) -> dict[str, IntArray]:
    """Room name -> row positions, sorted by name; one group when there are no rooms."""
    import pandas as pd

    n = len(frames)
    if "room" not in frames.columns or not frames["room"].notna().any():
        return {ROOM_ALL: np.arange(n, dtype=np.int64)}
    codes, uniques = pd.factorize(frames["room"].astype(object), use_na_sentinel=True)
    codes = np.asarray(codes, dtype=np.int64)
    names = [str(u) for u in uniques]
    groups: dict[str, IntArray] = {}
    for c in sorted(range(len(names)), key=lambda c: names[c]):
        groups[names[c]] = np.flatnonzero(codes == c).astype(np.int64)
    if (codes < 0).any():
        groups[ROOM_NONE] = np.flatnonzero(codes < 0).astype(np.int64)
    return groups


def _select_rooms(groups: Mapping[str, IntArray], rooms: Sequence[str] | str | None) -> list[str]:
    if rooms is None or rooms == "all":
        return list(groups)
    wanted = [rooms] if isinstance(rooms, str) else list(rooms)
    if list(groups) == [ROOM_ALL]:
        raise InputError(
            f"the dataset has no room column (or it is empty), so there is no room "
            f"{', '.join(map(repr, wanted))}; use rooms='all' to split the whole dataset as "
            "one room"
        )
    unknown = [r for r in wanted if r not in groups]
    if unknown:
        listing = ", ".join(f"{name} ({len(idx)} frames)" for name, idx in groups.items())
        raise InputError(
            f"no room {', '.join(map(repr, unknown))} in the dataset; rooms are: {listing}"
        )
    return list(dict.fromkeys(wanted))


def select_rooms(frames: pd.DataFrame, rooms: Sequence[str] | str | None = None) -> list[str]:
    """The room names :func:`zone_frames` would split, in that order.

    ``None`` or ``"all"``: every room, sorted by name (``"(all)"`` alone when the table has
    no rooms; ``"(no room)"`` last for frames without one).

    Raises:
        InputError: a name is not a room of ``frames`` (the message lists the rooms).
    """
    return _select_rooms(_room_groups(frames), rooms)


def zone_frames(
    frames: pd.DataFrame,
    *,
    units: Units = "m",
    rooms: Sequence[str] | str | None = None,
    features: Features = DEFAULT_FEATURES,
    options: ZoneOptions | None = None,
    progress: Callable[[int], None] | None = None,
    **overrides: Unpack[ZoneParams],
) -> tuple[pd.Series[Any], tuple[RoomZones, ...]]:
    """Run :func:`~labeltools.zones.spectral_zones` on every (selected) room of a table.

    Args:
        frames: a frames table (``x``, ``y``, ``yaw``, optional ``room``, ``zone``).
        units: the dataset's unit of length.
        rooms: room names to split, or ``None`` / ``"all"`` for every room. With no
            ``room`` column (or an all-null one) the whole table is one room.
        features: ``"xy"`` (position) or ``"xyyaw"`` (position and heading).
        options: the kernel's tuning (:class:`~labeltools.zones.ZoneOptions`), the same
            for every room (seed included; default seed 0).
        progress: called with 1 after every room.
        **overrides: fields of ``options`` to replace, e.g. ``seed=3``.

    Returns:
        The new ``zone`` column (nullable Int32, aligned with ``frames``; rooms not
        selected keep their previous zones) and the result of every selected room.

    Raises:
        InputError: unknown room (the message lists the rooms), NaN positions.
        ParameterError: invalid options or ``features``.
    """
    import pandas as pd

    opts = ZoneOptions.resolve(options, **overrides)
    if features not in ("xy", "xyyaw"):
        raise ParameterError(f"features must be 'xy' or 'xyyaw', got {features!r}")
    groups = _room_groups(frames)
    selected = _select_rooms(groups, rooms)
    n = len(frames)
    zone = np.zeros(n, dtype=np.int32)
    missing = np.ones(n, dtype=bool)
    if "zone" in frames.columns:
        old = frames["zone"].astype("Int32")
        missing = np.array(old.isna().to_numpy(dtype=bool))  # writable copy
        zone = np.array(old.fillna(0).to_numpy(), dtype=np.int32)
    xy = frames[["x", "y"]].to_numpy(dtype=np.float64)
    yaw = frames["yaw"].to_numpy(dtype=np.float64) if features == "xyyaw" else None
    cols = "x/y/yaw" if yaw is not None else "x/y"
    results: list[RoomZones] = []
    for name in selected:
        idx = groups[name]
        bad = ~np.isfinite(xy[idx]).all(axis=1)
        if yaw is not None:
            bad |= ~np.isfinite(yaw[idx])
        if bad.any():
            first = frames["frame_id"].iat[int(idx[np.flatnonzero(bad)[0]])]
            raise InputError(
                f"{int(bad.sum())} frame(s) of room {name} have NaN or infinite {cols} "
                f"(first: frame {first}); drop or repair them before split-rooms"
            )
        result = spectral_zones(
            xy[idx], yaw=yaw[idx] if yaw is not None else None, units=units, options=opts
        )
        zone[idx] = result.labels.astype(np.int32)
        missing[idx] = False
        results.append(RoomZones(room=name, n_frames=len(idx), result=result))
        log.info("room %s: %d frames, k=%d", name, len(idx), result.k)
        if progress is not None:
            progress(1)
    column = pd.Series(zone, index=frames.index, name="zone", dtype="Int32").mask(missing)
    return column, tuple(results)


def discover_frames(
    frames: pd.DataFrame,
    *,
    units: Units = "m",
    options: DiscoverOptions | None = None,
) -> tuple[pd.Series[Any], RoomDiscovery]:
    """Find the rooms of a frames table that has none (:func:`~labeltools.zones.discover_rooms`).

    Args:
        frames: a frames table (``x``, ``y``) without a ``room`` column, or with an
            all-empty one.
        units: the dataset's unit of length.
        options: the discovery's tuning (:class:`~labeltools.zones.DiscoverOptions`).

    Returns:
        The new ``room`` column (categorical, ``room-1``, ``room-2``, ... along the floor's
        main axis; aligned with ``frames``) and the discovery (areas, cuts, rasters).

    Raises:
        InputError: the table already has rooms, or NaN positions (naming the first frame).
    """
    import pandas as pd

    if "room" in frames.columns and frames["room"].notna().any():
        listing = ", ".join(
            f"{name} ({len(idx)} frames)"
            for name, idx in _room_groups(frames).items()
            if name != ROOM_NONE
        )
        raise InputError(
            f"the frames already have rooms ({listing}); room discovery is for datasets "
            "without a room column: split the rooms they have, or drop the column first"
        )
    xy = frames[["x", "y"]].to_numpy(dtype=np.float64)
    bad = ~np.isfinite(xy).all(axis=1)
    if bad.any():
        first = frames["frame_id"].iat[int(np.flatnonzero(bad)[0])]
        raise InputError(
            f"{int(bad.sum())} frame(s) have NaN or infinite x/y (first: frame {first}); "
            "drop or repair them before discovering rooms"
        )
    found = discover_rooms(xy, units=units, options=options)
    column = pd.Series(
        pd.Categorical.from_codes(found.labels, categories=pd.Index(list(found.names))),
        index=frames.index,
        name="room",
    )
    log.info("discovered %d rooms in %d frames", found.n_rooms, len(frames))
    return column, found


# ----------------------------------------------------------------------------- step


@dataclass(frozen=True)
class SplitRoomsReport:
    """What :func:`split_rooms` did: per-room zones and silhouette curves.

    A :class:`~labeltools._typing.StepReport`: ``summary()`` is what the CLI prints,
    ``to_json()`` the content of ``zones.json``.
    """

    output: Path | None
    units: Units
    n_frames: int
    rooms: tuple[RoomZones, ...]
    parameters: Mapping[str, Any] = field(default_factory=dict)
    unselected: tuple[str, ...] = ()
    """Rooms that were not split (their zones were kept as they were)."""
    warnings: tuple[str, ...] = ()
    """Things to look at; split-rooms has none today (a room left whole is in the summary)."""
    discovery: RoomDiscovery | None = None
    """With ``discover``: the rooms found (areas, cuts and the free-space rasters)."""

    def to_json(self) -> dict[str, Any]:
        """The content of ``zones.json`` (with ``discover``, also ``discovery``)."""
        from labeltools._version import __version__

        doc: dict[str, Any] = {
            "step": "split-rooms",
            "labeltools_version": __version__,
            "units": self.units,
            "parameters": dict(self.parameters),
            "rooms": {r.room: r.to_json() for r in self.rooms},
            "unselected_rooms": list(self.unselected),
        }
        if self.discovery is not None:
            doc["discovery"] = self.discovery.to_json()
        return doc

    def summary(self) -> str:
        """A human summary: per room the whole silhouette curve and the chosen k."""
        columns = "room and zone columns" if self.discovery is not None else "zone column"
        where = f" -> {self.output} ({columns}, {ZONES_NAME})" if self.output else ""
        lines = [f"split-rooms: {len(self.rooms)} room(s), {self.n_frames} frames{where}"]
        if self.discovery is not None:
            lines.extend(_discovery_lines(self.discovery, self.units))
        for r in self.rooms:
            lines.extend(_room_lines(r, self.units))
        if self.unselected:
            lines.append(f"  not selected (zones kept as they were): {', '.join(self.unselected)}")
        return "\n".join(lines)


def _room_lines(r: RoomZones, units: Units) -> list[str]:
    res = r.result
    cells = "cell" if res.n_representatives == 1 else "cells"
    size = f"{res.cell:.3g} {units}"
    head = f"  {r.room}: {r.n_frames} frames, {res.n_representatives} {cells} of {size}"
    how = {
        "silhouette": "highest silhouette",
        # The summary names the CLI's flag: it is the one place a reader tunes this.
        "prefer-fewer": "fewest zones within --prefer-fewer of the best",
    }
    if res.k == 1:
        lines = [f"{head} -> one zone ({res.note})"]
    else:
        sizes = "/".join(str(s) for s in res.zone_frames)
        lines = [
            f"{head} -> k = {res.k} ({how.get(res.selected_by, res.selected_by)});"
            f" frames per zone {sizes}"
        ]
    finite = {k: s for k, s in res.scores.items() if math.isfinite(s)}
    if finite:
        curve = []
        for k, s in sorted(res.scores.items()):
            mark = "*" if k == res.k else " "
            curve.append(f"{k}:{s:6.3f}{mark}" if math.isfinite(s) else f"{k}:    - ")
        lines.append(("      silhouette  " + " ".join(curve)).rstrip())
        missing = [k for k, s in sorted(res.scores.items()) if not math.isfinite(s)]
        if missing:
            ks = ", ".join(str(k) for k in missing)
            lines.append(
                f"      k = {ks} not scored: the room has too few occupied cells (2 per "
                "zone) or fewer distinct clusters than that"
            )
    if res.cuts:
        assert res.axis is not None
        decimals = 3 if units == "m" else 0
        cuts = ", ".join(f"{c:.{decimals}f}" for c in res.cuts)
        lines.append(
            f"      cut along ({res.axis[0]:.3f}, {res.axis[1]:.3f}) at {cuts} {units}; "
            f"{100 * (res.agreement or 0.0):.1f}% of frames in their cluster's slab"
        )
    return lines


def _discovery_lines(d: RoomDiscovery, units: Units) -> list[str]:
    """The summary's account of room discovery: rooms with their areas, and the cuts."""
    scale = 1e-3 if units == "mm" else 1.0  # areas shown in m² whatever the unit
    door = d.parameters.get("door_width", math.nan)
    decimals = 2 if units == "m" else 0
    lines = [
        f"  rooms discovered in the visited free space (cells of {d.cell:.3g} {units}, cut at "
        f"passages up to {door:g} {units} wide): "
        f"{d.n_rooms} room(s), {len(d.doors)} cut(s)"
    ]
    rooms = [
        f"{name} {d.areas[i] * scale * scale:.1f} m² ({d.frames[i]} frames)"
        for i, name in enumerate(d.names)
    ]
    lines.append("      " + ", ".join(rooms))
    if d.doors:
        cuts = [
            f"{d.names[c.rooms[0]]}|{d.names[c.rooms[1]]} at "
            f"({c.x:.{decimals}f}, {c.y:.{decimals}f}) {c.width:.{decimals}f} {units}"
            for c in d.doors
        ]
        lines.append("      cuts: " + ", ".join(cuts))
    if d.speck_frames:
        lines.append(
            f"      {d.speck_frames} frame(s) in specks of free space too small for a room "
            "joined the nearest room"
        )
    lines.extend(f"      note: {n}" for n in d.notes)
    return lines


def _step_parameters(
    options: ZoneOptions,
    *,
    units: Units,
    features: Features,
    rooms: Sequence[str] | str | None,
) -> dict[str, Any]:
    """The parameters ``split-rooms`` records (card and ``zones.json``) for ``options``.

    From ``dataclasses.asdict(options)``, under the recorded names (``k_min``/``k_max``,
    ``neighbors``, ``axis`` ``"none"``), with the default lengths resolved in ``units``;
    ``rooms`` is ``"all"`` or the list of rooms split; ``yaw_scale`` only with headings.
    """
    o = dataclasses.asdict(options)
    k_min, k_max = o["k_range"]
    params: dict[str, Any] = {
        "rooms": "all" if rooms is None or rooms == "all" else list(rooms),
        "k_min": int(k_min),
        "k_max": int(k_max),
        "axis": o["axis"] or "none",
        "features": features,
        "neighbors": o["n_neighbors"],
        "sample": o["sample"],
        "seed": o["seed"],
        "cell": options.cell_in(units),
        "max_representatives": o["max_representatives"],
        "prefer_fewer": o["prefer_fewer"],
        "min_zone_frames": o["min_zone_frames"],
    }
    if features == "xyyaw":
        yaw_scale = o["yaw_scale"]
        params["yaw_scale"] = options.yaw_scale_in(units) if yaw_scale is None else yaw_scale
    return params


def split_rooms(
    dataset: PathLike | Dataset,
    output: PathLike,
    *,
    rooms: Sequence[str] | str | None = None,
    features: Features = DEFAULT_FEATURES,
    options: ZoneOptions | None = None,
    discover: bool | DiscoverOptions = False,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    materialize: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
    **overrides: Unpack[ZoneParams],
) -> SplitRoomsReport:
    """Write a new dataset whose ``zone`` column splits every room into zones.

    The output holds the input's frames with the ``zone`` column set (see
    :func:`zone_frames`), a ``split-rooms`` provenance step, and ``zones.json``: every
    room's silhouette score for every k, the chosen k and how. It references the input's
    images (its card's ``image_root``) unless ``materialize``, which hard-links them into
    it; ``image_roots`` overrides the input's named image roots.

    Args:
        dataset: input dataset directory (or a :class:`~labeltools.dataset.Dataset`).
        output: new dataset directory; an error if it exists unless ``overwrite``.
        rooms, features: as in :func:`zone_frames`; with ``discover``, ``rooms`` names
            discovered rooms (``room-1``, ...).
        options: the tuning (:class:`~labeltools.zones.ZoneOptions`); its seed defaults to
            0, so the same input always gives the same zones.
        discover: for a dataset without rooms: first find them in the visited free space
            (:func:`discover_frames`; ``True`` for the default
            :class:`~labeltools.zones.DiscoverOptions`), write them as the ``room``
            column, and record them (areas, cuts, rasters) under ``discovery`` in
            ``zones.json``.
        **overrides: fields of ``options`` to replace, e.g. ``k_range=(2, 6)``.

    Returns:
        A :class:`SplitRoomsReport` (``.summary()`` is what the CLI prints).

    Raises:
        InputError: unknown room, NaN positions; with ``discover``, a dataset that
            already has rooms.
    """
    from labeltools.dataset import Step, deriving, fingerprint, write_derived

    opts = ZoneOptions.resolve(options, **overrides)
    found_opts = discover if isinstance(discover, DiscoverOptions) else None
    discovering = found_opts is not None or discover is True
    with deriving(dataset, output, overwrite=overwrite, image_roots=image_roots) as src:
        units = src.units
        frames = src.frames.copy()
        found: RoomDiscovery | None = None
        try:
            if discovering:
                frames["room"], found = discover_frames(frames, units=units, options=found_opts)
            zone, results = zone_frames(
                frames,
                units=units,
                rooms=rooms,
                features=features,
                options=opts,
                progress=progress,
            )
        except InputError as exc:
            if src.root is None:
                raise
            raise InputError(f"{src.root}: {exc}") from exc
        selected = {r.room for r in results}
        unselected = tuple(r for r in _room_groups(frames) if r not in selected)
        split = None if rooms is None or rooms == "all" else [r.room for r in results]
        params = _step_parameters(opts, units=units, features=features, rooms=split)
        if found is not None:
            params["rooms_from"] = "discover"
            params["discover"] = dict(found.parameters)
        report = SplitRoomsReport(
            output=Path(output),
            units=units,
            n_frames=len(frames),
            rooms=results,
            parameters=params,
            unselected=unselected,
            discovery=found,
        )
        frames["zone"] = zone
        step = Step(
            step="split-rooms",
            parameters=params,
            inputs={"dataset": fingerprint(src.root)} if src.root is not None else {},
            summary={
                "rooms": {
                    r.room: {
                        "frames": r.n_frames,
                        "k": r.result.k,
                        "selected_by": r.result.selected_by,
                    }
                    for r in results
                },
                "unselected_rooms": list(unselected),
                "zones_file": ZONES_NAME,
                **({"discovered_rooms": found.n_rooms} if found is not None else {}),
            },
        )
        text = json.dumps(report.to_json(), indent=2, allow_nan=False) + "\n"
        write_derived(
            src,
            frames,
            output,
            step=step,
            overwrite=overwrite,
            extra_files={ZONES_NAME: text.encode()},
            materialize=materialize,
        )
    return report
