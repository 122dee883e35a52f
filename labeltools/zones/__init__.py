"""Zones: split rooms into sub-zones by spectral clustering of places (``split-rooms``).

Holds the options and result (:mod:`.options`), the one-room kernel :func:`spectral_zones`
with its tested building blocks (:mod:`.kernel`), room discovery on floors without room
labels (:mod:`.discover`) and the dataset step (:mod:`.rooms`).
"""

from __future__ import annotations

from labeltools.zones.discover import DiscoverOptions, RoomDiscovery, discover_rooms
from labeltools.zones.kernel import spectral_zones
from labeltools.zones.options import (
    DEFAULT_CELL_M,
    DEFAULT_MAX_REPRESENTATIVES,
    DEFAULT_NEIGHBORS,
    DEFAULT_SAMPLE,
    DEFAULT_SEED,
    DEFAULT_YAW_SCALE_M,
    Axis,
    ZoneOptions,
    ZoneParams,
    ZoneResult,
)
from labeltools.zones.rooms import (
    DEFAULT_FEATURES,
    ROOM_ALL,
    ROOM_NONE,
    ZONES_NAME,
    Features,
    RoomZones,
    SplitRoomsReport,
    discover_frames,
    select_rooms,
    split_rooms,
    zone_frames,
)

__all__ = [
    "DEFAULT_CELL_M",
    "DEFAULT_FEATURES",
    "DEFAULT_MAX_REPRESENTATIVES",
    "DEFAULT_NEIGHBORS",
    "DEFAULT_SAMPLE",
    "DEFAULT_SEED",
    "DEFAULT_YAW_SCALE_M",
    "ROOM_ALL",
    "ROOM_NONE",
    "ZONES_NAME",
    "Axis",
    "DiscoverOptions",
    "Features",
    "RoomDiscovery",
    "RoomZones",
    "SplitRoomsReport",
    "ZoneOptions",
    "ZoneParams",
    "ZoneResult",
    "discover_frames",
    "discover_rooms",
    "select_rooms",
    "spectral_zones",
    "split_rooms",
    "zone_frames",
]
