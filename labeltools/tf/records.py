"""TF records: edges, chain steps, lookup results, reasons and the lookup error."""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, TypeAlias

import numpy as np
import numpy.typing as npt

from labeltools._records import attrs
from labeltools._typing import BoolArray, FloatArray, IntArray
from labeltools.errors import InputError, ParameterError
from labeltools.sync.stamps import stamp_array
from labeltools.tf.kernels import canonical, planar_columns

__all__ = [
    "DEFAULT_MAX_GAP_NS",
    "QUAT_TOLERANCE",
    "EdgeKey",
    "Missing",
    "NonFinite",
    "TfEdge",
    "TfLookup",
    "TfLookupError",
    "TfReason",
    "TfStep",
]

Missing: TypeAlias = Literal["raise", "nan"]
NonFinite: TypeAlias = Literal["raise", "drop"]
EdgeKey: TypeAlias = tuple[str, str]
"""``(parent, child)`` frame names of an edge."""

DEFAULT_MAX_GAP_NS = 200_000_000
"""The default ``max_gap_ns`` of a lookup: bag-extract's (200 ms)."""
QUAT_TOLERANCE = 1e-2
"""Quaternions with ``|norm**2 - 1|`` up to this are normalised, beyond it refused (as tf2)."""

_LIST_LIMIT = 20


class TfReason(enum.IntEnum):
    """Why a looked-up stamp has a transform or not (codes as :class:`labeltools.sync.Reason`)."""

    OK = 0
    BEFORE_START = 1
    """The stamp is before the edge's first transform (never extrapolated)."""
    AFTER_END = 2
    """The stamp is after the edge's last transform (never extrapolated)."""
    GAP = 3
    """The edge's transforms around the stamp are ``max_gap_ns`` or more apart."""

    @property
    def label(self) -> str:
        """Short name as used in messages, e.g. ``'before-start'``."""
        return self.name.lower().replace("_", "-")


class TfLookupError(InputError):
    """A lookup cannot be answered: an unknown frame, two frames in different trees, or a
    stamp that an edge's transforms do not cover.

    Attributes:
        kind: ``unknown-frame``, ``not-connected``, ``before-start``, ``after-end`` or ``gap``.
        edge: the ``(parent, child)`` edge that does not cover the stamp, if any.
        stamp_ns: the first stamp that failed, if any.
        gap_ns: for ``gap``, how far apart the bracketing transforms are.
    """

    def __init__(
        self,
        message: str,
        *,
        kind: str,
        edge: EdgeKey | None = None,
        stamp_ns: int | None = None,
        gap_ns: int | None = None,
    ) -> None:
        super().__init__(message)
        self.kind = kind
        self.edge = edge
        self.stamp_ns = stamp_ns
        self.gap_ns = gap_ns


# ----------------------------------------------------------------------------- helpers


def normalise_frame(name: object) -> str:
    """A frame name without surrounding blanks and leading ``/`` (as tf2 does)."""
    return str(name).strip().lstrip("/")


def duration_text(ns: float) -> str:
    """A duration for messages: ``12.5 ms``, ``3.20 s``."""
    if abs(ns) < 10e9:
        return f"{ns / 1e6:.1f} ms"
    return f"{ns / 1e9:.2f} s"


def listing_text(names: Sequence[str]) -> str:
    text = ", ".join(names[:_LIST_LIMIT])
    if len(names) > _LIST_LIMIT:
        text += f", ... ({len(names)} in all)"
    return text or "(none)"


def stamp_values(values: npt.ArrayLike, what: str) -> IntArray:
    return stamp_array(values, what, any_shape=True)


def gap_value(value: object, what: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or int(value) <= 0:
        raise ParameterError(f"{what} must be a positive integer (ns) or None; got {value!r}")
    return int(value)


def unit_quaternions(q: FloatArray, tol: float, where: str, stamps: IntArray) -> FloatArray:
    """Normalised, ``qw >= 0``; refuses norms beyond ``tol`` naming the first bad one."""
    n2 = np.sum(q * q, axis=-1)
    bad = np.flatnonzero(~(np.abs(n2 - 1.0) <= tol))
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{where}: the quaternion (w, x, y, z) = {tuple(float(v) for v in q[k])} at stamp "
            f"{int(stamps[k])} ns has norm {math.sqrt(float(n2[k])):.6g}, beyond the tolerance "
            f"|norm^2 - 1| <= {tol:g} ({bad.size} of {q.shape[0]} such); fix the publisher, or "
            "check the order of the quaternion fields (w-first here)"
        )
    return np.ascontiguousarray(canonical(q.T).T)


def _readonly(a: npt.NDArray[Any]) -> npt.NDArray[Any]:
    a = np.array(a, copy=True)
    a.flags.writeable = False
    return a


# ----------------------------------------------------------------------------- records


@dataclass(frozen=True, eq=False, repr=False)
class TfEdge:
    """The transforms ``T_parent<-child`` of one edge, sorted by stamp.

    Build edges with :meth:`TfTree.from_transforms` (which sorts, deduplicates and
    normalises); constructing one directly checks the arrays and normalises quaternions.

    Attributes:
        parent, child: frame names (no leading ``/``).
        stamps_ns: (n,) strictly increasing int64 stamps; one for a static edge.
        translations: (n, 3) the child's origin in the parent frame.
        quaternions: (n, 4) w-first unit, ``qw >= 0``: child coordinates into the parent.
        static: from ``/tf_static``: holds at every time.
        duplicates: transforms dropped because a later one had the same stamp (for a static
            edge: every earlier one, as the latest wins).
        reordered: times a stamp was lower than the one before it, in input order.
        dropped: non-finite transforms dropped (``nonfinite="drop"``).
    """

    parent: str
    child: str
    stamps_ns: IntArray
    translations: FloatArray
    quaternions: FloatArray
    static: bool = False
    duplicates: int = 0
    reordered: int = 0
    dropped: int = 0
    _qt: FloatArray = field(init=False, repr=False)
    _pt: FloatArray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        name = f"TF edge {self.parent} -> {self.child}"
        if not self.parent or not self.child or self.parent == self.child:
            raise ParameterError(f"{name}: frames must be two different, non-empty names")
        s = stamp_values(self.stamps_ns, f"{name}: stamps_ns")
        p = np.asarray(self.translations, dtype=np.float64)
        q = np.asarray(self.quaternions, dtype=np.float64)
        n = s.shape[0] if s.ndim == 1 else -1
        if n < 1 or p.shape != (n, 3) or q.shape != (n, 4):
            raise ParameterError(
                f"{name}: stamps_ns {s.shape}, translations {p.shape}, quaternions {q.shape} "
                "must be (n,), (n, 3), (n, 4) with n >= 1"
            )
        if self.static and n != 1:
            raise ParameterError(f"{name}: a static edge holds one transform; got {n}")
        if np.any(np.diff(s) <= 0):
            raise ParameterError(
                f"{name}: stamps_ns must be strictly increasing; build edges with "
                "TfTree.from_transforms, which sorts them and drops duplicates"
            )
        bad = np.flatnonzero(~(np.isfinite(p).all(axis=1) & np.isfinite(q).all(axis=1)))
        if bad.size:
            raise InputError(f"{name}: non-finite transform at stamp {int(s[bad[0]])} ns")
        q = unit_quaternions(q, QUAT_TOLERANCE, name, s)
        object.__setattr__(self, "stamps_ns", _readonly(s))
        object.__setattr__(self, "translations", _readonly(p))
        object.__setattr__(self, "quaternions", _readonly(q))
        object.__setattr__(self, "_qt", _readonly(q.T))
        object.__setattr__(self, "_pt", _readonly(p.T))

    def __repr__(self) -> str:
        kind = "static" if self.static else f"{self.count} transforms"
        return f"TfEdge({self.parent!r} -> {self.child!r}, {kind})"

    @property
    def key(self) -> EdgeKey:
        """``(parent, child)``."""
        return (self.parent, self.child)

    @property
    def count(self) -> int:
        """Number of transforms kept."""
        return int(self.stamps_ns.shape[0])

    @property
    def start_ns(self) -> int:
        """First stamp."""
        return int(self.stamps_ns[0])

    @property
    def end_ns(self) -> int:
        """Last stamp."""
        return int(self.stamps_ns[-1])

    @property
    def rate_hz(self) -> float | None:
        """Mean rate over the stamps; None for a static edge or a single transform."""
        if self.static or self.count < 2:
            return None
        return (self.count - 1) * 1e9 / (self.end_ns - self.start_ns)

    @property
    def max_interval_ns(self) -> int | None:
        """Largest interval between consecutive stamps (what ``max_gap_ns`` is compared to)."""
        if self.static or self.count < 2:
            return None
        return int(np.diff(self.stamps_ns).max())

    def to_json(self) -> dict[str, Any]:
        """The edge's summary (no samples), for reports and cards."""
        return attrs(
            self,
            "parent child static count start_ns end_ns rate_hz max_interval_ns duplicates "
            "reordered dropped",
        )


@dataclass(frozen=True)
class TfStep:
    """One edge of a chain, used as ``T_parent<-child`` or (``inverse``) ``T_child<-parent``."""

    edge: TfEdge
    inverse: bool

    def __str__(self) -> str:
        e = self.edge
        return f"{e.child} -> {e.parent} (inverse)" if self.inverse else f"{e.parent} -> {e.child}"


@dataclass(frozen=True, eq=False)
class TfLookup:
    """Transforms ``T_target<-source`` (the pose of ``source`` in ``target``) at stamps.

    Arrays have the shape of the stamps looked up (a scalar stamp gives ``(3,)``, ``(4,)``
    and 0-d arrays). Rows that no transform covers (``missing="nan"``) are NaN.

    Attributes:
        target, source: the frames.
        stamps_ns: the stamps looked up.
        translation: (..., 3) the source origin in the target frame.
        quaternion: (..., 4) w-first, ``qw >= 0``: source coordinates into the target frame.
        valid: (...) every edge of the chain covers the stamp.
        reason: (...) :class:`TfReason` code of the first chain step that does not.
        failed_step: (...) index into ``chain`` of that step, -1 where valid.
        dt_ns: (...) largest distance, over the chain's dynamic edges, from the stamp to the
            edge's nearest transform (0 when all edges are static, -1 where invalid).
        chain: the steps composed, in multiplication order.
    """

    target: str
    source: str
    stamps_ns: IntArray
    translation: FloatArray
    quaternion: FloatArray
    valid: BoolArray
    reason: npt.NDArray[np.int8]
    failed_step: IntArray
    dt_ns: IntArray
    chain: tuple[TfStep, ...]

    @property
    def missing(self) -> int:
        """Number of stamps without a transform."""
        return int(np.count_nonzero(~self.valid))

    def matrix(self) -> FloatArray:
        """Homogeneous transforms (..., 4, 4)."""
        w, x, y, z = np.moveaxis(self.quaternion, -1, 0)
        rot = np.stack(
            [
                np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
                np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
                np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
            ],
            axis=-2,
        )
        m = np.zeros((*self.valid.shape, 4, 4))
        m[..., :3, :3] = rot
        m[..., :3, 3] = self.translation
        m[..., 3, 3] = 1.0
        return m

    def columns(self) -> dict[str, FloatArray]:
        """``x, y, z, qw, qx, qy, qz, yaw`` as in labeltools' tables (:func:`planar_columns`)."""
        return planar_columns(self.translation, self.quaternion)

    def missing_summary(self) -> str:
        """Which edges left how many stamps without a transform, or ``""`` when none."""
        if self.valid.all():
            return ""
        fs, rs = self.failed_step.ravel(), self.reason.ravel()
        parts = []
        for k, step in enumerate(self.chain):
            for r in (TfReason.BEFORE_START, TfReason.AFTER_END, TfReason.GAP):
                n = int(np.count_nonzero((fs == k) & (rs == r)))
                if n:
                    parts.append(f"{n} {r.label} on {step.edge.parent} -> {step.edge.child}")
        return f"{self.missing} of {self.valid.size} stamps have no transform: " + ", ".join(parts)
