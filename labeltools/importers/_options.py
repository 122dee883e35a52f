"""The options of each importer: one frozen record per step, validated once.

Each ``parse_*`` and ``import_*`` takes its options as an object, as keywords, or both (the
keywords replace the object's fields); a keyword it does not take is a ``TypeError`` naming
those it does. Each ``import_*`` also takes the keywords of :class:`WriteOptions` (how the
dataset is written) and records its options in the card's Step as ``dataclasses.asdict()``
after the input path(s). The CLI takes its defaults from these fields. Light on purpose (no
NumPy or Arrow), so ``labeltools import --help`` does not load the parsers.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, TypedDict, TypeVar, get_args

from labeltools._records import check_keywords, field_names, resolved
from labeltools.errors import ParameterError
from labeltools.importers._report import ReportHook, quote

if TYPE_CHECKING:
    from labeltools._typing import PathLike

__all__ = [
    "CAMERAS",
    "DEFAULT_MAX_ABS_POSITION",
    "CambridgeImportParams",
    "CambridgeOptions",
    "CambridgeParams",
    "Camera",
    "ColdImportParams",
    "ColdOptions",
    "ColdParams",
    "SevenScenesImportParams",
    "SevenScenesOptions",
    "SevenScenesParams",
    "WriteOptions",
    "WriteParams",
    "import_options",
]

#: A COLD camera: ``std`` (perspective, ``std_cam/``) or ``omni`` (``omni_cam/``).
Camera: TypeAlias = Literal["std", "omni"]
CAMERAS: tuple[Camera, ...] = get_args(Camera)

#: Positions with any |coordinate| above this (metres) are absurd; scenes span < 1 km.
DEFAULT_MAX_ABS_POSITION = 1e4


@dataclass(frozen=True)
class ColdOptions:
    """Options of :func:`~labeltools.importers.parse_cold` and ``import_cold``.

    ``lab`` and ``part`` are checked where they are used (:func:`sequence_info`), which
    also normalises them.

    Attributes:
        lab: lab name for the ``sequence`` column when the path does not say it (a
            folder that names no known lab is used as the lab, with a warning).
        part: ``A`` or ``B`` (or ``partA``/``partB``) when the path does not say it;
            without it such a sequence's part is null (``<lab>/<seq>``).
        camera: ``std`` (perspective, ``std_cam/``) or ``omni`` (``omni_cam/``); the
            listing's image names are looked up in that camera's directory.
        odometry: also parse each sequence's ``odom_scans/odom.tdf`` into
            ``odometry.parquet``, a poses table with a ``sequence`` column (``import_cold``
            only).
        require_images: make listed images missing on disk an error.
        skip_bad_lines: skip (and report) malformed lines instead of failing.

    Raises:
        ParameterError: ``camera`` is not ``std`` or ``omni``.
    """

    lab: str | None = None
    part: str | None = None
    camera: Camera = "std"
    odometry: bool = False
    require_images: bool = False
    skip_bad_lines: bool = False

    def __post_init__(self) -> None:
        if self.camera not in CAMERAS:
            raise ParameterError(f"camera {quote(str(self.camera))} is not 'std' or 'omni'")


@dataclass(frozen=True)
class CambridgeOptions:
    """Options of :func:`~labeltools.importers.parse_cambridge` and ``import_cambridge``.

    Attributes:
        check_images: verify every listed image exists (missing ones are an error).
        keep_absurd: keep frames with absurd positions (flagged ``position_absurd``)
            instead of excluding them.
        max_abs_position: a position with any |coordinate| above this (metres), or a
            non-finite one, is absurd.
        skip_bad_lines: skip (and report) malformed lines instead of failing.

    Raises:
        ParameterError: ``max_abs_position`` is not a positive finite number.
    """

    check_images: bool = False
    keep_absurd: bool = False
    max_abs_position: float = DEFAULT_MAX_ABS_POSITION
    skip_bad_lines: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_abs_position) and self.max_abs_position > 0):
            raise ParameterError(
                f"max_abs_position must be a positive finite number of metres, not "
                f"{self.max_abs_position!r} (the default is {DEFAULT_MAX_ABS_POSITION:g})"
            )


@dataclass(frozen=True)
class SevenScenesOptions:
    """Options of :func:`~labeltools.importers.parse_7scenes` and ``import_7scenes``.

    Attributes:
        require_images: make a pose without its ``.color.png`` an error.
        skip_bad_lines: skip (and report) malformed split lines and pose files.
    """

    require_images: bool = False
    skip_bad_lines: bool = False


@dataclass(frozen=True)
class WriteOptions:
    """How an ``import_*`` writes its dataset: keywords every importer takes beside its options.

    They say nothing about what is imported, so the card's Step does not record them.

    Attributes:
        name: the card's name (default: from the input).
        overwrite: replace ``out`` if it is a labeltools dataset (else it must not exist).
        on_report: called with the :class:`ImportReport` before anything is written.
        image_roots: named roots such as ``{"cold": "/data/COLD"}``: the image paths under
            one are stored as ``@NAME/...`` relative to it (:mod:`labeltools.image_roots`);
            default: absolute paths.
    """

    name: str | None = None
    overwrite: bool = False
    on_report: ReportHook | None = None
    image_roots: Mapping[str, PathLike] | None = None


class WriteParams(TypedDict, total=False):
    """The fields of :class:`WriteOptions`, as keywords of every ``import_*``."""

    name: str | None
    overwrite: bool
    on_report: ReportHook | None
    image_roots: Mapping[str, PathLike] | None


class ColdParams(TypedDict, total=False):
    """The keywords of ``parse_cold``: the fields of :class:`ColdOptions` but ``odometry``."""

    lab: str | None
    part: str | None
    camera: Camera
    require_images: bool
    skip_bad_lines: bool


class ColdImportParams(ColdParams, WriteParams, total=False):
    """The keywords of ``import_cold``: those of ``parse_cold``, ``odometry`` and the writing."""

    odometry: bool


class CambridgeParams(TypedDict, total=False):
    """The fields of :class:`CambridgeOptions`, as keywords of ``parse_cambridge``."""

    check_images: bool
    keep_absurd: bool
    max_abs_position: float
    skip_bad_lines: bool


class CambridgeImportParams(CambridgeParams, WriteParams, total=False):
    """The keywords of ``import_cambridge``: those of ``parse_cambridge`` and the writing."""


class SevenScenesParams(TypedDict, total=False):
    """The fields of :class:`SevenScenesOptions`, as keywords of ``parse_7scenes``."""

    require_images: bool
    skip_bad_lines: bool


class SevenScenesImportParams(SevenScenesParams, WriteParams, total=False):
    """The keywords of ``import_7scenes``: those of ``parse_7scenes`` and the writing."""


_O = TypeVar("_O", ColdOptions, CambridgeOptions, SevenScenesOptions)


def import_options(
    kind: type[_O], options: _O | None, keywords: Mapping[str, Any], *, step: str
) -> tuple[_O, WriteOptions]:
    """The options and the :class:`WriteOptions` of ``step``, an ``import_*``.

    ``keywords`` are fields of ``kind`` (put over ``options``) and of :class:`WriteOptions`.

    Raises:
        TypeError: a keyword ``step`` does not take (the message names those it does), or
            ``options`` is not a ``kind``.
        ParameterError: a value the options refuse.
    """
    writes: tuple[str, ...] = field_names(WriteOptions)
    check_keywords(step, keywords, (*field_names(kind), *writes))
    overrides = {k: v for k, v in keywords.items() if k not in writes}
    write = WriteOptions(**{k: v for k, v in keywords.items() if k in writes})
    return resolved(step, kind, options, overrides), write
