"""What every exporter shares: frames per split, image files, shard plans, the card text.

A shard exporter (Hugging Face, WebDataset) is :func:`export_shards` run on its
:class:`ShardFormat`: :func:`start_export` (the dataset, its splits and images, checked
before anything is written), then :func:`write_shards` inside :func:`finish_export` (one
shard set per split, in a temporary folder renamed into place) with the format's own shard
writer and side files.

Exporters never guess a split: frames without one are refused unless the caller names
the split they go to (``unsplit_as``), because putting them in "train" silently may put
neighbours of test frames into training, and dropping them silently loses data.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from labeltools._io import atomic_dir, check_output
from labeltools._typing import IntArray, PathLike
from labeltools.errors import InputError
from labeltools.exports.options import (
    ExportOptions,
    ShardOptions,
    ShardParams,
    WebDatasetParams,
    check_shard_limits,
    resolve_options,
)

if TYPE_CHECKING:
    from labeltools.dataset import Dataset

__all__ = [
    "SPLIT_ORDER",
    "Export",
    "ExportReport",
    "ImageFiles",
    "ShardFormat",
    "ShardWriter",
    "SplitExport",
    "card_markdown",
    "export_shards",
    "finish_export",
    "group_by_split",
    "image_files",
    "load",
    "plan_shards",
    "prepare",
    "report_json",
    "start_export",
    "summary_end",
    "write_shards",
]

#: Splits come in this order, then any other split names sorted.
SPLIT_ORDER = ("train", "val", "test")
# What Hugging Face accepts as a split name; also safe as a file-name prefix.
_SPLIT_NAME = re.compile(r"^\w+(\.\w+)*$", re.ASCII)


def load(dataset: Dataset | PathLike, output: PathLike, *, overwrite: bool) -> Dataset:
    """``dataset`` itself, or read from its path after a quick check of ``output``."""
    from labeltools.dataset import Dataset, read_dataset

    if isinstance(dataset, Dataset):
        return dataset
    # Refuse a bad output before reading a big dataset; the writer checks again.
    check_output(output, overwrite=overwrite, inputs=[dataset], kind="export")
    return read_dataset(dataset)


def inputs_of(ds: Dataset) -> list[Path]:
    return [ds.root] if ds.root is not None else []


# ----------------------------------------------------------------------------- splits


def group_by_split(ds: Dataset, *, unsplit_as: str | None = None) -> dict[str, IntArray]:
    """Row indices (in frame order) of each split, train/val/test first.

    Raises:
        InputError: frames without a split and no ``unsplit_as``, or a split name that
            cannot be a Hugging Face split / file name.
    """
    frames = ds.frames
    n = len(frames)
    if "split" in frames.columns:
        col = frames["split"]
        has = col.notna().to_numpy(dtype=bool)
        values = np.array(col.astype(object).where(col.notna(), "").to_numpy(), dtype=object)
    else:
        has = np.zeros(n, dtype=bool)
        values = np.full(n, "", dtype=object)
    missing = int(n - has.sum())
    where = f"dataset {ds.root}" if ds.root is not None else "the dataset"
    if missing and unsplit_as is None:
        if missing == n:
            raise InputError(
                f"{where} has no split ({n:,} frames without one); run `labeltools split` "
                "on it first, or pass unsplit_as='train' to export every frame as one split, "
                "knowing there is no test set"
            )
        raise InputError(
            f"{missing:,} of {n:,} frames of {where} have no split; exporters never guess "
            "one: pass unsplit_as='NAME' to export them as split NAME (e.g. 'unsplit'), or "
            "keep only the split frames first (ds.subset(split=['train', ...]))"
        )
    if unsplit_as is not None:
        _check_split_name(unsplit_as, shown=f"unsplit_as={unsplit_as!r}")
        values[~has] = unsplit_as
    names = sorted({str(v) for v in values})
    for name in names:
        _check_split_name(name, shown=f"split value in {where} {name!r}")
    ordered = [s for s in SPLIT_ORDER if s in names] + [s for s in names if s not in SPLIT_ORDER]
    return {s: np.flatnonzero(values == s).astype(np.int64) for s in ordered}


def prepare(ds: Dataset, *, unsplit_as: str | None) -> tuple[Dataset, dict[str, IntArray], int]:
    """Group ``ds`` by split; frames without one get ``unsplit_as`` in their ``split`` column.

    Returns the (possibly filled) dataset, the row indices per split and how many frames
    had no split.
    """
    import dataclasses

    groups = group_by_split(ds, unsplit_as=unsplit_as)
    if "split" in ds.frames.columns:
        n_missing = int(ds.frames["split"].isna().sum())
    else:
        n_missing = len(ds.frames)
    if n_missing:
        frames = ds.frames.copy()
        col = frames["split"].astype(object) if "split" in frames.columns else None
        frames["split"] = unsplit_as if col is None else col.where(col.notna(), unsplit_as)
        ds = dataclasses.replace(ds, frames=frames)
    return ds, groups, n_missing


def _check_split_name(name: str, *, shown: str) -> None:
    if not _SPLIT_NAME.fullmatch(name):
        raise InputError(
            f"{shown} cannot name a split: use letters, digits and '_' (dots between words "
            "allowed), e.g. 'train', 'unsplit'"
        )


# ----------------------------------------------------------------------------- images


@dataclass(frozen=True)
class ImageFiles:
    """The image file of every frame (in frame order) and its size in bytes."""

    paths: list[Path]
    sizes: IntArray
    frame_ids: list[str] = field(default_factory=list)

    def read(self, i: int) -> bytes:
        """The bytes of image ``i``, refused if they are not a whole image file.

        The PNG/JPEG header and end-marker check of ``labeltools validate`` (about 0.1 ms
        an image): a cut-short or non-image file would otherwise be published as is.

        Raises:
            InputError: the file vanished or fails the check.
        """
        from labeltools.validate import check_image_bytes

        p = self.paths[i]
        fid = self.frame_ids[i] if self.frame_ids else str(i)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise InputError(
                f"cannot read image {p} of frame {fid}: {exc.strerror or exc}; nothing was written"
            ) from exc
        res = check_image_bytes(data, suffix=p.suffix)
        if not res.ok:
            raise InputError(
                f"image {p} of frame {fid} {res.reason}; nothing was written: restore it "
                "(`labeltools validate` lists every bad image)"
            )
        return data

    def suffix(self, i: int) -> str:
        """The image type of row ``i`` as a lower-case extension without the dot (``png``)."""
        ext = self.paths[i].suffix.lower().lstrip(".")
        return {"jpeg": "jpg", "jpe": "jpg", "tif": "tiff"}.get(ext, ext)


def image_files(ds: Dataset, *, max_listed: int = 5) -> ImageFiles:
    """Resolve and stat every image of ``ds`` before anything is written.

    Raises:
        InputError: an image path cannot be resolved (a dataset without a root and
            relative paths) or images are missing (the first few named, with the count).
    """
    rels = ds.frames["image_path"].astype(str).tolist()
    if ds.root is None and any(not os.path.isabs(r) for r in rels):
        raise InputError(
            "the dataset has relative image paths but no root folder; read it with "
            "labeltools.read_dataset(path) so the images can be found"
        )
    paths = ds.image_paths()
    sizes = np.zeros(len(paths), dtype=np.int64)
    missing: list[int] = []
    for i, p in enumerate(paths):
        try:
            st = p.stat()
        except OSError:
            missing.append(i)
            continue
        if not p.is_file():
            missing.append(i)
            continue
        sizes[i] = st.st_size
    if missing:
        ids = ds.frames["frame_id"].astype(str)
        shown = ", ".join(f"{rels[i]} (frame {ids.iat[i]})" for i in missing[:max_listed])
        more = f" and {len(missing) - max_listed:,} more" if len(missing) > max_listed else ""
        raise InputError(
            f"{len(missing):,} of {len(paths):,} images are missing: {shown}{more}; nothing "
            f"was written: restore them, or run `labeltools validate {ds.root}` for the list"
        )
    return ImageFiles(
        paths=paths, sizes=sizes, frame_ids=ds.frames["frame_id"].astype(str).tolist()
    )


# ----------------------------------------------------------------------------- shards


def plan_shards(
    sizes: Sequence[int] | IntArray,
    *,
    max_bytes: int,
    max_frames: int | None = None,
) -> list[tuple[int, int]]:
    """Cut consecutive items into shards ``[(start, stop), ...]`` of bounded size.

    A shard takes items while its total stays within ``max_bytes`` (and it has fewer than
    ``max_frames`` items); an item larger than ``max_bytes`` on its own gets its own shard.
    No item is ever split and the order is kept, so the plan depends only on the sizes.
    """
    check_shard_limits(max_bytes, max_frames)
    cap = max_frames if max_frames is not None else math.inf
    out: list[tuple[int, int]] = []
    start, total = 0, 0
    for i, size in enumerate(np.asarray(sizes, dtype=np.int64).tolist()):
        if i > start and (total + size > max_bytes or i - start >= cap):
            out.append((start, i))
            start, total = i, 0
        total += size
    if len(sizes) > start:
        out.append((start, len(sizes)))
    return out


@dataclass(frozen=True)
class Export:
    """A dataset made ready to export: frames per split, every image checked."""

    ds: Dataset
    groups: dict[str, IntArray]
    """Row indices of each split, train/val/test first."""
    images: ImageFiles
    unsplit_as: str | None
    unsplit: int
    """How many frames had no split (exported as ``unsplit_as``)."""

    @property
    def inputs(self) -> list[Path]:
        """What the export must not replace: the dataset's folder."""
        return inputs_of(self.ds)


def start_export(
    dataset: Dataset | PathLike, output: PathLike, *, unsplit_as: str | None, overwrite: bool
) -> Export:
    """Read ``dataset`` (after a quick check of ``output``), group it by split, stat its images.

    Raises:
        InputError: frames without a split (and no ``unsplit_as``), missing images.
        OutputError: ``output`` exists (and not ``overwrite``) or is an input.
    """
    ds, groups, unsplit = prepare(load(dataset, output, overwrite=overwrite), unsplit_as=unsplit_as)
    return Export(ds, groups, image_files(ds), unsplit_as, unsplit)


#: Writes one shard: ``(path, rows of the shard, position of its first row in the split,
#: frames in the split)``.
ShardWriter = Callable[[Path, IntArray, int, int], None]


def write_shards(
    tmp: Path,
    job: Export,
    *,
    overhead: int,
    max_bytes: int,
    max_frames: int | None = None,
    name: Callable[[str, int, int], str],
    write: ShardWriter,
) -> dict[str, SplitExport]:
    """Write every split as shards of bounded size (see :func:`plan_shards`).

    A row counts as its image's size plus ``overhead``. ``name(split, k, n)`` is the
    shard file of the ``k``-th of ``n`` shards, relative to ``tmp``.
    """
    splits: dict[str, SplitExport] = {}
    for split, rows in job.groups.items():
        plan = plan_shards(
            job.images.sizes[rows] + overhead, max_bytes=max_bytes, max_frames=max_frames
        )
        files: list[str] = []
        for k, (a, b) in enumerate(plan):
            rel = name(split, k, len(plan))
            write(tmp / rel, rows[a:b], a, len(rows))
            files.append(rel)
        size = sum((tmp / f).stat().st_size for f in files)
        splits[split] = SplitExport(frames=len(rows), files=tuple(files), bytes=size)
    return splits


def finish_export(
    output: PathLike,
    job: Export,
    *,
    format: str,
    overwrite: bool,
    write: Callable[[Path], Mapping[str, SplitExport]],
) -> tuple[Path, ExportReport]:
    """Run ``write(tmp)`` in a temporary folder that becomes ``output`` when it returns."""
    with atomic_dir(output, overwrite=overwrite, inputs=job.inputs, kind="export") as tmp:
        splits = write(tmp)
    report = ExportReport(
        format=format,
        path=Path(output),
        splits=splits,
        unsplit_as=job.unsplit_as,
        unsplit=job.unsplit,
    )
    return Path(output), report


@dataclass(frozen=True)
class ShardFormat:
    """What a shard exporter adds to :func:`export_shards`: its files and their costs."""

    name: str
    """The format in the report (``hf``, ``webdataset``); its exporter is ``export_<name>``."""
    row_overhead: int
    """Bytes a row costs besides its image (counted against the shard bound)."""
    file_overhead: int
    """Bytes a shard file costs besides its rows (kept out of the shard bound)."""
    shard_name: Callable[[str, int, int], str]
    """The file of the ``k``-th of ``n`` shards of a split, relative to the export folder."""
    shard_writer: Callable[[Export, Callable[[int], None] | None], ShardWriter]
    """Makes the writer of one shard of a job, given the progress callback."""
    side_files: Callable[[Export, Mapping[str, SplitExport]], dict[str, str]]
    """Name -> text of the files written after the shards (README.md, ...), in order."""
    folders: tuple[str, ...] = ()
    """Folders made before the shards are written."""
    frame_limit: bool = False
    """Whether the format takes ``max_shard_frames``."""


def export_shards(
    spec: ShardFormat,
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None,
    overrides: Mapping[str, Any],
) -> tuple[Path, ExportReport]:
    """Write ``dataset`` as the shards of ``spec``, one shard set per split, and its side files.

    ``options`` and ``overrides`` are what ``export_<spec.name>`` was given (see
    :class:`~labeltools.exports.ShardOptions`).

    Raises:
        TypeError: a keyword the exporter does not take.
        ParameterError: a shard bound that is not a positive integer.
        InputError: frames without a split (and no ``unsplit_as``), missing images.
        OutputError: ``output`` exists, is an input, or cannot be written.
    """
    takes = (WebDatasetParams if spec.frame_limit else ShardParams).__optional_keys__
    opts = resolve_options(
        ShardOptions, options, overrides, exporter=f"export_{spec.name}", takes=takes
    )
    job = start_export(dataset, output, unsplit_as=opts.unsplit_as, overwrite=opts.overwrite)
    shard = spec.shard_writer(job, opts.progress)

    def write(tmp: Path) -> dict[str, SplitExport]:
        for folder in spec.folders:
            (tmp / folder).mkdir()
        splits = write_shards(
            tmp,
            job,
            overhead=spec.row_overhead,
            max_bytes=max(1, opts.max_shard_bytes - spec.file_overhead),
            max_frames=opts.max_shard_frames if spec.frame_limit else None,
            name=spec.shard_name,
            write=shard,
        )
        for name, text in spec.side_files(job, splits).items():
            (tmp / name).write_text(text, encoding="utf-8")
        return splits

    return finish_export(output, job, format=spec.name, overwrite=opts.overwrite, write=write)


# ----------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class SplitExport:
    """One split of an export."""

    frames: int
    files: tuple[str, ...]
    """Shard file names relative to the export folder, in order."""
    bytes: int


@dataclass(frozen=True)
class ExportReport:
    """What an exporter wrote (the step-report protocol of :mod:`labeltools._typing`)."""

    format: str
    path: Path
    splits: Mapping[str, SplitExport]
    unsplit_as: str | None = None
    unsplit: int = 0
    notes: tuple[str, ...] = field(default_factory=tuple)
    warnings: tuple[str, ...] = ()

    @property
    def frames(self) -> int:
        return sum(s.frames for s in self.splits.values())

    def summary(self) -> str:
        """The closing paragraph: frames, shards and bytes per split (no warnings)."""
        parts = [
            f"{name} {s.frames:,} ({len(s.files)} shard{'s' if len(s.files) != 1 else ''}, "
            f"{_human(s.bytes)})"
            for name, s in self.splits.items()
        ]
        text = f"export {self.format}: {self.frames:,} frames: " + "; ".join(parts) + "."
        return text + summary_end(self)

    def to_json(self) -> dict[str, Any]:
        splits = {
            name: {"frames": s.frames, "files": list(s.files), "bytes": s.bytes}
            for name, s in self.splits.items()
        }
        return report_json(self, splits)


class _ReportFields(Protocol):
    """What every export report (:class:`ExportReport`, ``PoseExportReport``) has."""

    @property
    def format(self) -> str: ...
    @property
    def path(self) -> Path: ...
    @property
    def frames(self) -> int: ...
    @property
    def unsplit_as(self) -> str | None: ...
    @property
    def unsplit(self) -> int: ...
    @property
    def notes(self) -> tuple[str, ...]: ...
    @property
    def warnings(self) -> tuple[str, ...]: ...


def summary_end(report: _ReportFields) -> str:
    """The end of an export report's summary: frames that had no split, then the notes."""
    text = ""
    if report.unsplit:
        text += f" {report.unsplit:,} frame(s) without a split exported as {report.unsplit_as!r}."
    for note in report.notes:
        text += f" {note}"
    return text


def report_json(
    report: _ReportFields, splits: Mapping[str, Any], fields: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """An export report's JSON: format, path, frames, ``splits``, ``fields``, then the rest."""
    return {
        "format": report.format,
        "path": str(report.path),
        "frames": report.frames,
        "splits": dict(splits),
        **dict(fields or {}),
        "unsplit_as": report.unsplit_as,
        "unsplit": report.unsplit,
        "notes": list(report.notes),
        "warnings": list(report.warnings),
    }


def _human(n: int) -> str:
    size = float(n)
    for unit in ("B", "kB", "MB", "GB"):
        if size < 1000 or unit == "GB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1000
    return f"{n} B"  # pragma: no cover


def card_markdown(
    ds: Dataset,
    groups: Mapping[str, IntArray],
    *,
    title: str,
    loading: str,
    unsplit_as: str | None = None,
) -> str:
    """The human part of an export's README: counts, units, conventions, provenance, leakage.

    Nothing here depends on the clock, so the same dataset gives the same README.
    """
    from labeltools.dataset import CONVENTIONS
    from labeltools.validate import leakage

    frames = ds.frames
    unit = ds.card.units
    lines = [
        f"# {ds.card.name or 'labeltools dataset'} ({title})",
        "",
        f"Ground truth for visual localisation written by labeltools: {len(frames):,} frames, "
        "one row per image with its pose.",
        "",
        "| split | frames | sequences |",
        "|---|---:|---:|",
    ]
    for name, rows in groups.items():
        n_seq = frames["sequence"].iloc[rows].nunique() if len(rows) else 0
        lines.append(f"| {name} | {len(rows):,} | {n_seq:,} |")
    if unsplit_as is not None:
        lines += ["", f"Frames that had no split were exported as split `{unsplit_as}`."]
    lines += [
        "",
        "## Loading",
        "",
        loading.strip(),
        "",
        "## Units and conventions",
        "",
        f"- `x`, `y`, `z`: position in **{'metres' if unit == 'm' else 'millimetres'}** "
        f"(`{unit}`), world frame {CONVENTIONS['world_frame']}.",
        f"- `yaw`: heading in radians, {CONVENTIONS['angles'].split('; ', 1)[1]}.",
        f"- `qw`, `qx`, `qy`, `qz`: {CONVENTIONS['quaternion']}.",
        f"- `timestamp_ns`, `pose_dt_ns`: {CONVENTIONS['time']}.",
        "- `pose_source`: where the pose came from; `pose_dt_ns`: time to the nearest source "
        "pose (sync quality).",
    ]
    if ds.card.columns:
        lines += ["", "Other columns:", ""]
        lines += [f"- `{k}`: {v}" for k, v in ds.card.columns.items()]
    lines += ["", "## Provenance", ""]
    if ds.card.provenance:
        for step in ds.card.provenance:
            params = ", ".join(f"{k}={_short(v)}" for k, v in list(step.parameters.items())[:8])
            said = f": {params}" if params else ""
            lines.append(f"1. `{step.step}` (labeltools {step.version}){said}")
    else:
        lines.append("No provenance recorded.")
    lines += ["", "## Splits and leakage", ""]
    leak = leakage(frames)
    lines.append(
        "Consecutive frames are near duplicates, so a test frame close in time to a train "
        "frame of the same sequence is seen in training in all but name. Here: " + leak.text() + "."
    )
    lines.append(
        "Use the splits as given; never merge them and re-split frames at random, and never "
        "load the data files as one split."
    )
    return "\n".join(lines) + "\n"


def _short(v: Any) -> str:
    text = repr(v) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."
