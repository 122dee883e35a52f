"""The records of room discovery: its options (lengths in metres, scaled to the data's
unit), the doors it cut, the free-space raster (compact in JSON) and the result; the
algorithm is :mod:`labeltools.zones.discover`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypedDict

import numpy as np
import numpy.typing as npt

from labeltools._records import overridden
from labeltools._typing import BoolArray, IntArray, Units
from labeltools.errors import ParameterError
from labeltools.zones.options import unit_scale

if TYPE_CHECKING:
    from typing import Unpack

#: Side of a free-space raster cell, in metres (100 in a dataset in millimetres).
DEFAULT_RASTER_CELL_M = 0.1
#: Widest passage that is cut as a door, in metres.
DEFAULT_DOOR_WIDTH_M = 1.0
#: Default narrowest room or corridor, as a multiple of the door width (1.2 m).
MIN_ROOM_WIDTH_PER_DOOR = 1.2
#: How far the free space reaches around every visited cell, in metres.
DEFAULT_FOOTPRINT_M = 0.15
#: Smallest room, in square metres; smaller regions join a neighbour.
DEFAULT_MIN_ROOM_AREA_M2 = 1.0
#: Unvisited gaps enclosed by visited space, at most this long and wide, are filled.
DEFAULT_MAX_HOLE_M = 2.0
#: Most raster cells per connected part of the floor; above it the cell is enlarged.
DEFAULT_MAX_CELLS = 16_000_000

#: Raster value of cells outside the free space.
OUTSIDE = -1
#: Raster value of free cells in specks too small for a room (their frames join a room).
SPECK = -2


@dataclass(frozen=True)
class DiscoverOptions:
    """Tuning of :func:`discover_rooms`, validated when made (``ParameterError``).

    Lengths are in the data's unit; ``None`` is the default in metres scaled to that unit
    (see :meth:`resolved`).
    """

    cell: float | None = None
    """Raster cell side (default 0.1 m)."""
    door_width: float | None = None
    """Widest passage cut as a door (default 1 m): the visited free space is cut where it
    is at most this wide. Wider openings (double doors, arches) join their rooms."""
    min_room_width: float | None = None
    """A room (or corridor) must be at least this wide somewhere in the visited free space
    (default 1.2 x ``door_width``); narrower parts join their neighbours."""
    footprint: float | None = None
    """Radius the visited cells are dilated by to make the free space (default 0.15 m):
    at most the robot's clearance to walls, and under half the gap between the visited
    parts of two rooms on either side of a wall."""
    min_room_area: float | None = None
    """Smallest room, in the unit squared (default 1 m², i.e. 1e6 mm²)."""
    max_hole: float | None = None
    """Unvisited gaps enclosed by visited space are free space when their bounding box is
    at most this long and wide (default 2 m): gaps between passes, not walls."""
    max_cells: int = DEFAULT_MAX_CELLS
    """Cap on raster cells per connected part of the floor (a larger cell is used above)."""

    def __post_init__(self) -> None:
        for name in (
            "cell",
            "door_width",
            "min_room_width",
            "footprint",
            "min_room_area",
            "max_hole",
        ):
            value = getattr(self, name)
            if value is not None and not (float(value) > 0 and math.isfinite(float(value))):
                raise ParameterError(f"{name} must be a positive number, got {float(value)}")
        if self.max_cells < 64:
            raise ParameterError(f"max_cells must be >= 64, got {self.max_cells}")
        if (
            self.door_width is not None
            and self.min_room_width is not None
            and self.min_room_width <= self.door_width
        ):
            raise ParameterError(
                f"min_room_width ({self.min_room_width}) must be larger than door_width "
                f"({self.door_width}): a room narrower than a door cannot be told from one"
            )

    @classmethod
    def resolve(
        cls, options: DiscoverOptions | None = None, /, **overrides: Unpack[DiscoverParams]
    ) -> DiscoverOptions:
        """``options`` (default: the defaults) with the fields in ``overrides`` replaced."""
        return overridden(cls, options, overrides)

    def resolved(self, units: Units) -> dict[str, float | int]:
        """The options as used in ``units``: every length resolved (what ``zones.json``
        records under ``parameters.discover``).

        Raises:
            ParameterError: unknown ``units``; ``min_room_width`` not above the door width.
        """
        scale = unit_scale(units)

        def length(value: float | None, default_m: float) -> float:
            return default_m * scale if value is None else float(value)

        door = length(self.door_width, DEFAULT_DOOR_WIDTH_M)
        out: dict[str, float | int] = {
            "cell": length(self.cell, DEFAULT_RASTER_CELL_M),
            "door_width": door,
            "min_room_width": door * MIN_ROOM_WIDTH_PER_DOOR
            if self.min_room_width is None
            else float(self.min_room_width),
            "footprint": length(self.footprint, DEFAULT_FOOTPRINT_M),
            "min_room_area": DEFAULT_MIN_ROOM_AREA_M2 * scale**2
            if self.min_room_area is None
            else float(self.min_room_area),
            "max_hole": length(self.max_hole, DEFAULT_MAX_HOLE_M),
            "max_cells": self.max_cells,
        }
        if out["min_room_width"] <= door:
            raise ParameterError(
                f"min_room_width ({out['min_room_width']:g} {units}) must be larger than "
                f"door_width ({door:g} {units}): a room narrower than a door cannot be told "
                "from one"
            )
        return out


class DiscoverParams(TypedDict, total=False):
    """:class:`DiscoverOptions`' fields as keyword arguments."""

    cell: float | None
    door_width: float | None
    min_room_width: float | None
    footprint: float | None
    min_room_area: float | None
    max_hole: float | None
    max_cells: int


# ----------------------------------------------------------------------------- results


@dataclass(frozen=True)
class Door:
    """A cut between two discovered rooms: where their free spaces meet."""

    rooms: tuple[int, int]
    """The two rooms (indices into :attr:`RoomDiscovery.names`), smaller first."""
    x: float
    y: float
    """Middle of the cut, in the data's unit."""
    width: float
    """Length of the cut (the diagonal of its bounding box plus a cell): about the width
    of the visited passage there."""

    def to_json(self, names: tuple[str, ...]) -> dict[str, Any]:
        return {
            "rooms": [names[self.rooms[0]], names[self.rooms[1]]],
            "x": self.x,
            "y": self.y,
            "width": self.width,
        }


@dataclass(frozen=True)
class RoomRaster:
    """The free-space picture of one connected part of the floor.

    Cell ``[i, j]`` covers ``origin + (j, i) * cell`` to ``origin + (j + 1, i + 1) *
    cell`` (rows go along +y): plot it with ``imshow(labels, origin="lower", extent=...)``.
    """

    origin: tuple[float, float]
    cell: float
    labels: npt.NDArray[np.int32]
    """(rows, cols) room index of every free cell; -1 outside the free space, -2 in
    specks of free space too small for a room."""
    visited: BoolArray
    """(rows, cols) cells holding at least one frame."""

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top), for matplotlib's ``imshow``."""
        rows, cols = self.labels.shape
        x0, y0 = self.origin
        return (x0, x0 + cols * self.cell, y0, y0 + rows * self.cell)

    def to_json(self) -> dict[str, Any]:
        """JSON-ready: the rasters as zlib-compressed, base64-encoded bytes in row-major
        order (``labels``: int16; ``visited``: ``numpy.packbits`` of the flags)."""
        return {
            "origin": list(self.origin),
            "cell": self.cell,
            "shape": list(self.labels.shape),
            "labels": _pack(self.labels.astype("<i2").tobytes()),
            "labels_dtype": "int16",
            "visited": _pack(np.packbits(self.visited.ravel()).tobytes()),
            "encoding": "zlib+base64, row-major, rows along +y",
        }

    @classmethod
    def from_json(cls, doc: Mapping[str, Any]) -> RoomRaster:
        """The inverse of :meth:`to_json`."""
        shape = (int(doc["shape"][0]), int(doc["shape"][1]))
        labels = np.frombuffer(_unpack(doc["labels"]), dtype="<i2").astype(np.int32)
        bits = np.unpackbits(np.frombuffer(_unpack(doc["visited"]), dtype=np.uint8))
        return cls(
            origin=(float(doc["origin"][0]), float(doc["origin"][1])),
            cell=float(doc["cell"]),
            labels=labels.reshape(shape),
            visited=bits[: shape[0] * shape[1]].astype(bool).reshape(shape),
        )


def _pack(data: bytes) -> str:
    import base64
    import zlib

    return base64.b64encode(zlib.compress(data, 9)).decode("ascii")


def _unpack(text: str) -> bytes:
    import base64
    import zlib

    return zlib.decompress(base64.b64decode(text))


@dataclass(frozen=True)
class RoomDiscovery:
    """Rooms found by :func:`discover_rooms`.

    Rooms are numbered ``0..m-1`` along the floor's principal axis (by the centre of their
    free space, weighted by area) and named ``room-1``, ``room-2``, ... in that order
    (``room-01``, ... from 10 rooms on, so that names sort in that order too).
    """

    labels: IntArray
    """(n,) room of every input row, in ``0..m-1``."""
    names: tuple[str, ...]
    areas: tuple[float, ...]
    """Free-space area of every room, in the unit squared."""
    frames: tuple[int, ...]
    """Frames per room."""
    centres: tuple[tuple[float, float], ...]
    """Centre of every room's free space."""
    doors: tuple[Door, ...]
    """The cuts between rooms, by room pair."""
    rasters: tuple[RoomRaster, ...]
    """The free-space picture: one raster per connected part of the floor with a room."""
    axis: tuple[float, float]
    """Unit vector the rooms are numbered along."""
    cell: float
    """Largest raster cell side used (larger than asked when a part hit ``max_cells``)."""
    speck_frames: int = 0
    """Frames in specks of free space too small for a room (stray poses); each joins the
    room of the nearest other frame."""
    notes: tuple[str, ...] = ()
    parameters: Mapping[str, float | int] = field(default_factory=dict)
    """The options as used, in the data's unit (:meth:`DiscoverOptions.resolved`)."""

    @property
    def n_rooms(self) -> int:
        return len(self.names)

    def room_names(self) -> npt.NDArray[np.object_]:
        """(n,) room name of every input row."""
        names: npt.NDArray[np.object_] = np.asarray(self.names, dtype=object)[self.labels]
        return names

    def to_json(self, *, rasters: bool = True) -> dict[str, Any]:
        """JSON-ready: per room, the cuts and (with ``rasters``) the free-space picture."""
        doc: dict[str, Any] = {
            "method": "distance-transform",
            "rooms": {
                name: {
                    "frames": self.frames[i],
                    "area": self.areas[i],
                    "centre": list(self.centres[i]),
                }
                for i, name in enumerate(self.names)
            },
            "doors": [d.to_json(self.names) for d in self.doors],
            "axis": list(self.axis),
            "cell": self.cell,
            "speck_frames": self.speck_frames,
            "notes": list(self.notes),
            "parameters": dict(self.parameters),
        }
        if rasters:
            doc["rasters"] = [r.to_json() for r in self.rasters]
        return doc
