"""The options every exporter takes: one frozen record, validated once.

:class:`ExportOptions` holds what the exporters share; :class:`ShardOptions` (Hugging
Face, WebDataset) and :class:`TumOptions` add what their formats have of their own. An
exporter takes an options object, its fields as keywords, or both (the keywords replace
the object's fields); a keyword the exporter does not take is a ``TypeError`` naming those
it does. The CLI takes its defaults from these fields. Light on purpose (no NumPy or
Arrow), so ``labeltools export --help`` does not load the writers.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Collection, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, TypedDict, TypeVar

from labeltools._records import check_keywords, overridden
from labeltools.errors import ParameterError

if TYPE_CHECKING:
    from labeltools._typing import PathLike
    from labeltools.camera import OnboardCamera

__all__ = [
    "DEFAULT_SHARD_BYTES",
    "ExportOptions",
    "ExportParams",
    "PoseKind",
    "PoseParams",
    "ShardOptions",
    "ShardParams",
    "TumOptions",
    "TumParams",
    "WebDatasetParams",
    "check_shard_limits",
    "resolve_options",
]

#: Default upper bound of one shard file (the Hub's recommended Parquet file size).
DEFAULT_SHARD_BYTES = 500_000_000

#: What a pose export writes: the robot's (body) poses or the onboard camera's.
PoseKind: TypeAlias = Literal["body", "camera"]
_POSE_KINDS = ("body", "camera")


@dataclass(frozen=True)
class ExportOptions:
    """Options the exporters share; each uses the fields that apply to its format.

    Every exporter is ``export_<format>(dataset, output, options=None, **overrides)``:
    ``dataset`` is a :class:`~labeltools.Dataset` or the path of a dataset directory,
    ``output`` the export folder (it must not exist unless ``overwrite``), ``options`` an
    options object (default: the defaults below) and ``overrides`` fields put over it.
    Each returns the output path and its report.

    :func:`~labeltools.exports.export_cambridge`, ``export_7scenes``, ``export_colmap`` and
    ``export_kapture`` take every field; :func:`~labeltools.exports.export_tum` all but
    ``unsplit_as`` and ``copy_images`` (see :class:`TumOptions`);
    :func:`~labeltools.exports.export_hf` and ``export_webdataset`` ``unsplit_as``,
    ``overwrite`` and ``progress`` (see :class:`ShardOptions`). A field a format has no use
    for is ignored, so one object can serve several exporters.

    Attributes:
        onboard_camera: an :class:`~labeltools.camera.OnboardCamera` or a camera file, put
            over the card's camera (its mount places the camera on the robot).
        unsplit_as: the split that frames without a split go to (default: refuse them).
        copy_images: copy the images instead of linking to the dataset's files.
        overwrite: replace ``output`` if it is a labeltools export.
        progress: called with the number of frames written since the last call.
    """

    onboard_camera: OnboardCamera | PathLike | None = None
    unsplit_as: str | None = None
    copy_images: bool = False
    overwrite: bool = False
    progress: Callable[[int], None] | None = None


@dataclass(frozen=True)
class ShardOptions(ExportOptions):
    """:class:`ExportOptions` plus the shard bounds of the Hugging Face and WebDataset exports.

    Attributes:
        max_shard_bytes: upper bound of one shard file, counted as image bytes plus a small
            per-frame allowance (an image larger than this gets a shard of its own).
        max_shard_frames: at most this many frames per shard (default: no limit;
            :func:`~labeltools.exports.export_webdataset` only).

    Raises:
        ParameterError: a bound is not a positive integer.
    """

    max_shard_bytes: int = DEFAULT_SHARD_BYTES
    max_shard_frames: int | None = None

    def __post_init__(self) -> None:
        check_shard_limits(self.max_shard_bytes, self.max_shard_frames)


@dataclass(frozen=True)
class TumOptions(ExportOptions):
    """:class:`ExportOptions` plus the pose kind of the TUM export.

    Attributes:
        pose: ``"body"`` (robot poses) or ``"camera"`` (onboard camera poses; needs the
            mount, and only then is ``onboard_camera`` used).

    Raises:
        ParameterError: ``pose`` is not ``"body"`` or ``"camera"``.
    """

    pose: PoseKind = "body"

    def __post_init__(self) -> None:
        if self.pose not in _POSE_KINDS:
            raise ParameterError(f"pose must be 'body' or 'camera', got {self.pose!r}")


def check_shard_limits(max_shard_bytes: int, max_shard_frames: int | None = None) -> None:
    """Refuse shard bounds that are not positive integers.

    Raises:
        ParameterError: ``max_shard_bytes`` is not an integer or below 1, or
            ``max_shard_frames`` is below 1.
    """
    import numpy as np  # numpy integers count; only needed when a bound is checked

    if isinstance(max_shard_bytes, bool) or not isinstance(max_shard_bytes, int | np.integer):
        raise ParameterError(f"max_shard_bytes must be an integer, got {max_shard_bytes!r}")
    if max_shard_bytes < 1:
        raise ParameterError(f"max_shard_bytes must be at least 1, got {max_shard_bytes:,}")
    if max_shard_frames is not None and max_shard_frames < 1:
        raise ParameterError(f"max_shard_frames must be at least 1, got {max_shard_frames!r}")


class ExportParams(TypedDict, total=False):
    """The keywords every exporter takes (fields of :class:`ExportOptions`)."""

    overwrite: bool
    progress: Callable[[int], None] | None


class PoseParams(ExportParams, total=False):
    """The keywords of the split-wise pose exporters (Cambridge, 7-Scenes, COLMAP, kapture)."""

    onboard_camera: OnboardCamera | PathLike | None
    unsplit_as: str | None
    copy_images: bool


class TumParams(ExportParams, total=False):
    """The keywords of :func:`~labeltools.exports.export_tum` (:class:`TumOptions`)."""

    pose: PoseKind
    onboard_camera: OnboardCamera | PathLike | None


class ShardParams(ExportParams, total=False):
    """The keywords of :func:`~labeltools.exports.export_hf` (:class:`ShardOptions`)."""

    unsplit_as: str | None
    max_shard_bytes: int


class WebDatasetParams(ShardParams, total=False):
    """The keywords of :func:`~labeltools.exports.export_webdataset`."""

    max_shard_frames: int | None


_O = TypeVar("_O", bound=ExportOptions)


def resolve_options(
    kind: type[_O],
    options: ExportOptions | None,
    overrides: Mapping[str, Any],
    *,
    exporter: str,
    takes: Collection[str],
) -> _O:
    """``options`` as a ``kind`` (default: its defaults) with ``overrides`` put over it.

    The fields ``options`` shares with ``kind`` carry over (another exporter's options
    serve as they are). ``takes`` are the keywords ``exporter`` accepts.

    Raises:
        TypeError: a keyword ``exporter`` does not take (the message names those it does).
        ParameterError: a value the options refuse.
    """
    check_keywords(exporter, overrides, takes)
    if isinstance(options, kind):
        return overridden(kind, options, overrides)
    names = {f.name for f in dataclasses.fields(kind)}
    carried = {
        f.name: getattr(options, f.name)
        for f in (dataclasses.fields(options) if options is not None else ())
        if f.name in names
    }
    return kind(**{**carried, **overrides})
