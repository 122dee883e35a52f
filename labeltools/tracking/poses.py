"""Poses files: the tracker's table with its units, report and arena as Parquet metadata.

:func:`write_poses` writes what :func:`~labeltools.tracking.track_video` returns;
:func:`read_poses` reads it back with ``attrs`` restored (``labeltools sync`` input).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._typing import PathLike
from labeltools.arena import ArenaSpec, RobotSpec
from labeltools.errors import InputError

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.tracking.config import TrackReport

__all__ = [
    "POSES_TRACK_KEY",
    "POSES_UNITS_KEY",
    "arena_json",
    "jsonable",
    "read_poses",
    "read_poses_units",
    "same_arena",
    "write_poses",
]

POSES_UNITS_KEY = "labeltools.units"
POSES_TRACK_KEY = "labeltools.track"


def jsonable(o: Any) -> Any:
    """``o`` with numpy values as Python ones, tuples as lists and non-finite floats as None."""
    if isinstance(o, dict):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, float | np.floating):
        f = float(o)
        return f if math.isfinite(f) else None
    return o


def arena_json(arena: ArenaSpec) -> dict[str, Any]:
    """The arena as a JSON-serialisable dict (stored with the poses, copied into cards).

    Keys: ``dictionary``, ``units``, ``anchors`` (``id, x, y, size, yaw_deg`` each),
    ``robot`` (``id, size, height, yaw_offset_deg, offset_x, offset_y``, and ``name`` when
    it has one; the first robot), ``robots`` (every robot, the same keys) when there are
    several, ``width`` and
    ``height`` when the arena file declares its ``[extent]``, and ``file`` when known.
    Angles are degrees, as in the arena file; lengths are in ``units``.
    """
    d: dict[str, Any] = {
        "dictionary": arena.dictionary,
        "units": arena.units,
        "anchors": [
            {"id": a.id, "x": a.x, "y": a.y, "size": a.size, "yaw_deg": math.degrees(a.yaw)}
            for a in arena.anchors
        ],
        "robot": _robot_json(arena.robot),
    }
    if arena.multi_robot:
        d["robots"] = [_robot_json(r) for r in arena.robots]
    if arena.width is not None and arena.height is not None:
        d["width"] = arena.width
        d["height"] = arena.height
    if arena.source:
        d["file"] = arena.source
    out: dict[str, Any] = jsonable(d)
    return out


def _robot_json(r: RobotSpec) -> dict[str, Any]:
    d: dict[str, Any] = {
        "id": r.id,
        "size": r.size,
        "height": r.height,
        "yaw_offset_deg": math.degrees(r.yaw_offset),
        "offset_x": r.offset_x,
        "offset_y": r.offset_y,
    }
    if r.name is not None:
        d["name"] = r.name
    return d


def write_poses(
    poses: pd.DataFrame,
    path: PathLike,
    *,
    report: TrackReport | None = None,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Write a poses table (atomic, validated), with the units and the report as metadata.

    The report's JSON (key ``labeltools.track``, without the run's wall-clock time)
    includes the camera and the arena (:func:`arena_json`), which ``labeltools sync``
    copies into the dataset card.
    ``inputs`` (the video, arena, camera and times files) are never written over: the
    output may not be, contain or lie inside one of them.
    """
    from labeltools.dataset import write_table

    units = str(poses.attrs.get("units") or (report.units if report else ""))
    meta: dict[str, str] = {}
    if units:
        meta[POSES_UNITS_KEY] = units
    if report is not None:
        # No wall-clock timing in the file: the same video and options give the same bytes,
        # so the fingerprint every later step records is the same too.
        doc = {k: v for k, v in report.to_json().items() if k != "elapsed_s"}
        meta[POSES_TRACK_KEY] = json.dumps(doc, sort_keys=True)
    return write_table(poses, path, kind="poses", overwrite=overwrite, metadata=meta, inputs=inputs)


def same_arena(a: Mapping[str, Any], b: Mapping[str, Any]) -> bool:
    """Whether two :func:`arena_json` dicts describe the same arena (wherever its file is)."""
    return {k: v for k, v in a.items() if k != "file"} == {
        k: v for k, v in b.items() if k != "file"
    }


def read_poses_units(path: PathLike) -> tuple[str | None, dict[str, Any]]:
    """The units and the tracking report stored in a poses file written by :func:`write_poses`."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_schema(Path(path)).metadata or {}
    except (OSError, ValueError) as exc:
        raise InputError(f"{path} is not a readable Parquet file: {exc}") from exc
    units = meta.get(POSES_UNITS_KEY.encode())
    raw = meta.get(POSES_TRACK_KEY.encode())
    rep: dict[str, Any] = json.loads(raw.decode()) if raw else {}
    return (units.decode() if units else None), rep


def read_poses(path: PathLike) -> pd.DataFrame:
    """Read a poses Parquet file (validated).

    ``attrs`` holds what :func:`write_poses` recorded: ``units``, ``track`` (the tracking
    report) and ``arena`` (the arena, from the report).
    """
    from labeltools.dataset import read_table

    df = read_table(path, kind="poses")
    units, track = read_poses_units(path)
    if units:
        df.attrs["units"] = units
    if track:
        df.attrs["track"] = track
        if isinstance(track.get("arena"), dict):
            df.attrs["arena"] = track["arena"]
    return df
