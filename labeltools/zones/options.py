"""The zone step's options (:class:`ZoneOptions`) and the kernel's result (:class:`ZoneResult`).

One frozen options object carries the tuning from the CLI through
:func:`~labeltools.zones.split_rooms` and :func:`~labeltools.zones.zone_frames` to
:func:`~labeltools.zones.spectral_zones`; it is validated once, when it is made.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, TypedDict

from labeltools._records import overridden
from labeltools._typing import IntArray, Units
from labeltools.errors import ParameterError

if TYPE_CHECKING:
    from typing import Unpack

    import numpy as np

__all__ = [
    "DEFAULT_CELL_M",
    "DEFAULT_MAX_REPRESENTATIVES",
    "DEFAULT_NEIGHBORS",
    "DEFAULT_SAMPLE",
    "DEFAULT_SEED",
    "DEFAULT_YAW_SCALE_M",
    "Axis",
    "ZoneOptions",
    "ZoneParams",
    "ZoneResult",
    "unit_scale",
]

Axis: TypeAlias = Literal["auto", "x", "y"]

#: Side of a landmark grid cell, in metres (150 in a dataset in millimetres).
DEFAULT_CELL_M = 0.15
#: With ``features="xyyaw"``: length that one radian of heading counts as, in metres.
DEFAULT_YAW_SCALE_M = 1.0
DEFAULT_NEIGHBORS = 10
DEFAULT_SAMPLE = 5000
DEFAULT_MAX_REPRESENTATIVES = 5000
#: One seed default for the kernel, the rooms and the step: the same input gives the same
#: zones unless ``seed=None`` asks for fresh entropy.
DEFAULT_SEED = 0

_UNIT_SCALE: dict[str, float] = {"m": 1.0, "mm": 1000.0}
_AXES = (None, "auto", "x", "y")


@dataclass(frozen=True)
class ZoneOptions:
    """Tuning of the zone kernel, validated once (:class:`~labeltools.errors.ParameterError`).

    :func:`~labeltools.zones.spectral_zones`, :func:`~labeltools.zones.zone_frames` and
    :func:`~labeltools.zones.split_rooms` take it as ``options=`` (or its fields as
    keywords, see :class:`ZoneParams`); ``split-rooms`` records it in the card and in
    ``zones.json``. Lengths are in the data's unit; ``None`` means the default in metres
    scaled to that unit (see :meth:`cell_in`, :meth:`yaw_scale_in`).
    """

    k_range: tuple[int, int] = (2, 8)
    """(k_min, k_max), inclusive; k_min >= 2 (one zone is the room itself)."""
    axis: Axis | None = None
    """``None``: zone = cluster. ``"auto"`` (the room's principal axis), ``"x"`` or ``"y"``:
    cut the room into k contiguous slabs along that axis, at the boundaries between the
    clusters, so each zone is an interval along it."""
    n_neighbors: int = DEFAULT_NEIGHBORS
    """Neighbours of each representative (landmark cell) in the affinity graph."""
    sample: int = DEFAULT_SAMPLE
    """Frames the silhouette is scored on (a seeded sample, the same for every k; all
    frames when there are fewer)."""
    seed: int | np.random.Generator | None = DEFAULT_SEED
    """Seeds k-means, the ARPACK start vector and the silhouette sample; an int gives the
    same zones on every run, ``None`` draws fresh entropy. The same seed serves every room."""
    cell: float | None = None
    """Landmark grid cell side (default 0.15 m, i.e. 150 mm)."""
    yaw_scale: float | None = None
    """With headings: length one radian of heading counts as (default 1 m)."""
    max_representatives: int = DEFAULT_MAX_REPRESENTATIVES
    """Cap on landmark cells; a room with more is gridded with larger cells (reported in
    :attr:`ZoneResult.cell`)."""
    prefer_fewer: float = 0.0
    """Choose the smallest k whose score is within this of the best."""
    min_zone_frames: int = 0
    """Only choose a k whose every zone has at least this many frames."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "k_range", _check_k_range(self.k_range))
        if self.n_neighbors < 1:
            raise ParameterError(f"n_neighbors must be >= 1, got {self.n_neighbors}")
        if self.sample < 2:
            raise ParameterError(f"sample must be >= 2, got {self.sample}")
        if self.max_representatives < 2:
            raise ParameterError(
                f"max_representatives must be >= 2, got {self.max_representatives}"
            )
        if self.prefer_fewer < 0 or not math.isfinite(self.prefer_fewer):
            raise ParameterError(
                f"prefer_fewer must be a finite number >= 0, got {self.prefer_fewer}"
            )
        if self.min_zone_frames < 0:
            raise ParameterError(f"min_zone_frames must be >= 0, got {self.min_zone_frames}")
        if self.axis not in _AXES:
            raise ParameterError(f"axis must be None, 'auto', 'x' or 'y', got {self.axis!r}")
        for name in ("cell", "yaw_scale"):
            value = getattr(self, name)
            if value is not None and not (float(value) > 0 and math.isfinite(float(value))):
                raise ParameterError(f"{name} must be a positive length, got {float(value)}")

    @classmethod
    def resolve(
        cls, options: ZoneOptions | None = None, /, **overrides: Unpack[ZoneParams]
    ) -> ZoneOptions:
        """``options`` (default: the defaults) with the fields in ``overrides`` replaced."""
        return overridden(cls, options, overrides)

    @property
    def k_min(self) -> int:
        return self.k_range[0]

    @property
    def k_max(self) -> int:
        return self.k_range[1]

    def cell_in(self, units: Units) -> float:
        """The cell side in ``units``: ``cell``, or 0.15 m in that unit."""
        return DEFAULT_CELL_M * unit_scale(units) if self.cell is None else float(self.cell)

    def yaw_scale_in(self, units: Units) -> float:
        """The heading scale in ``units``: ``yaw_scale``, or 1 m in that unit."""
        if self.yaw_scale is None:
            return DEFAULT_YAW_SCALE_M * unit_scale(units)
        return float(self.yaw_scale)


class ZoneParams(TypedDict, total=False):
    """:class:`ZoneOptions`' fields as keyword arguments: ``spectral_zones(xy, seed=0)``."""

    k_range: tuple[int, int]
    axis: Axis | None
    n_neighbors: int
    sample: int
    seed: int | np.random.Generator | None
    cell: float | None
    yaw_scale: float | None
    max_representatives: int
    prefer_fewer: float
    min_zone_frames: int


def _check_k_range(k_range: tuple[int, int]) -> tuple[int, int]:
    try:
        k_min, k_max = (int(k) for k in k_range)
    except (TypeError, ValueError):
        raise ParameterError(f"k_range must be a pair (k_min, k_max), got {k_range!r}") from None
    if k_min < 2:
        raise ParameterError(f"k_min must be >= 2 (one zone is the room itself), got {k_min}")
    if k_max < k_min:
        raise ParameterError(f"k_max ({k_max}) must be >= k_min ({k_min})")
    return k_min, k_max


def unit_scale(units: str) -> float:
    """How many of ``units`` (``m`` or ``mm``) make a metre.

    Raises:
        ParameterError: ``units`` is neither.
    """
    if units not in _UNIT_SCALE:
        raise ParameterError(f"units must be 'm' or 'mm', got {units!r}")
    return _UNIT_SCALE[units]


@dataclass(frozen=True)
class ZoneResult:
    """Zones of one room, from :func:`~labeltools.zones.spectral_zones`.

    Attributes:
        labels: zone of every input row, int64 in ``0..k-1``, ordered along the room's
            main axis (or the requested axis).
        k: the chosen number of zones (1 when the room is too small to split).
        scores: silhouette coefficient of every ``k`` tried (NaN where ``k`` was not
            possible, e.g. fewer distinct clusters than ``k``).
        selected_by: how ``k`` was chosen: ``"silhouette"`` (highest score),
            ``"prefer-fewer"``, or ``"too-small"`` / ``"min-zone-frames"`` when the room was
            left as one zone.
        zone_frames: frames per zone, in zone order.
        n_representatives: landmark cells the room was reduced to.
        cell: side of those cells actually used (larger than asked when the room had more
            than ``max_representatives`` cells), in the positions' unit.
        axis: unit vector the zones are ordered (and with an axis, cut) along.
        cuts: with an axis: the k-1 slab boundaries, as coordinates along ``axis``.
        agreement: with an axis: fraction of frames whose slab is their cluster's slab.
        note: why the room was left as one zone, or ``None``.
    """

    labels: IntArray
    k: int
    scores: Mapping[int, float]
    selected_by: str = "silhouette"
    zone_frames: tuple[int, ...] = ()
    n_representatives: int = 0
    cell: float = float("nan")
    axis: tuple[float, float] | None = None
    cuts: tuple[float, ...] = ()
    agreement: float | None = None
    note: str | None = None

    def to_json(self) -> dict[str, Any]:
        """Everything but the labels, JSON-ready (scores keyed by ``str(k)``, NaN as null)."""
        return {
            "k": self.k,
            "selected_by": self.selected_by,
            "scores": {str(k): _finite_or_none(s) for k, s in sorted(self.scores.items())},
            "zone_frames": list(self.zone_frames),
            "representatives": self.n_representatives,
            "cell": _finite_or_none(self.cell),
            "axis": list(self.axis) if self.axis is not None else None,
            "cuts": list(self.cuts),
            "agreement": self.agreement,
            "note": self.note,
        }


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None
