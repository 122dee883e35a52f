"""A labeltools dataset directory: ``frames.parquet`` + ``dataset.json`` (+ ``images/``).

This is the only module that writes Parquet. Every write is atomic: everything goes into
a temporary sibling directory that is renamed into place at the end, so an interrupted
step leaves no partial dataset, and an existing output is an error unless ``overwrite``.

The same frames and card always give the same ``frames.parquet`` bytes: no wall-clock
value goes into the Parquet file (the card's provenance keeps the time of each step).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path, PurePosixPath
from typing import TYPE_CHECKING, Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from labeltools._io import atomic_dir, atomic_file, claim_output
from labeltools._typing import PathLike, TableKind, UInt8Array, Units
from labeltools.card import (
    CONVENTIONS,
    FRAMES_NAME,
    Card,
    Step,
    check_sidecar,
    fingerprint,
    read_card,
)
from labeltools.errors import InputError, SchemaError
from labeltools.schema import check_version, validate

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CARD_NAME",
    "CONVENTIONS",
    "FRAMES_NAME",
    "IMAGES_DIR",
    "SPLIT_NAMES",
    "Card",
    "Dataset",
    "DatasetWriter",
    "Step",
    "deriving",
    "fingerprint",
    "open_writer",
    "read_dataset",
    "read_image",
    "read_table",
    "value_counts",
    "write_dataset",
    "write_derived",
    "write_table",
]

log = logging.getLogger(__name__)

CARD_NAME = "dataset.json"
IMAGES_DIR = "images"
#: Files beside frames.parquet that later steps carry forward unchanged.
SIDECARS = ("zones.json",)
_PROVENANCE_KEY = b"labeltools.provenance"

# ----------------------------------------------------------------------------- tables


def write_table(
    data: pa.Table | pd.DataFrame,
    path: PathLike,
    *,
    kind: TableKind,
    overwrite: bool = False,
    metadata: Mapping[str, str] | None = None,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Validate ``data`` as a ``kind`` table and write it atomically as Parquet.

    ``inputs`` are the files the table was made from: the output may not be one of them
    (see :mod:`labeltools._io`).
    """
    report = validate(data, kind)
    with atomic_file(path, overwrite=overwrite, inputs=inputs, kind="poses") as tmp:
        _write_parquet(report.table, tmp, metadata=metadata)
    return Path(path)


def _write_parquet(table: pa.Table, path: Path, *, metadata: Mapping[str, str] | None) -> None:
    meta = dict(table.schema.metadata or {})
    for k, v in (metadata or {}).items():
        meta[k.encode()] = v.encode()
    table = table.replace_schema_metadata(meta)
    # Fixed options so the same table always gives the same bytes.
    pq.write_table(
        table,
        path,
        compression="zstd",
        use_dictionary=True,
        write_statistics=True,
        row_group_size=1 << 20,
        store_schema=True,
    )


def read_table(path: PathLike, *, kind: TableKind) -> pd.DataFrame:
    """Read and validate a ``kind`` Parquet table written by labeltools."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p} does not exist")
    try:
        table = pq.read_table(p)
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{p} is not a readable Parquet file: {exc}") from exc
    check_version(table.schema, source=p)
    kind_meta = (table.schema.metadata or {}).get(b"labeltools.table")
    if kind_meta is not None and kind_meta.decode() != kind:
        raise SchemaError(f"{p} is a {kind_meta.decode()} table, expected a {kind} table")
    report = validate(table, kind, source=p)
    return _to_pandas(report.table)


def _to_pandas(table: pa.Table) -> pd.DataFrame:
    import pandas as pd

    mapping = {
        pa.int64(): pd.Int64Dtype(),
        pa.int32(): pd.Int32Dtype(),
        pa.int16(): pd.Int16Dtype(),
    }
    df: pd.DataFrame = table.to_pandas(types_mapper=mapping.get)
    # Required int64 columns never hold nulls; keep them plain numpy int64.
    for name in df.columns:
        if isinstance(df[name].dtype, pd.Int64Dtype) and not df[name].isna().any():
            if name == "timestamp_ns" and table.schema.field(name).nullable:
                continue
            df[name] = df[name].astype("int64")
    return df


# ----------------------------------------------------------------------------- datasets


@dataclass(frozen=True)
class Dataset:
    """A dataset: its frames table, its card and the directory it lives in."""

    frames: pd.DataFrame
    card: Card
    root: Path | None = None

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def units(self) -> Units:
        return self.card.units

    def __repr__(self) -> str:
        # Short on purpose: the default dataclass repr printed the whole frames table and
        # card (thousands of characters) in a notebook cell.
        f = self.frames
        parts = [f"{len(f):,} frames in {self.units}"]
        counts = value_counts(f, "split")
        if counts:
            order = [*SPLIT_NAMES, *sorted(set(counts) - set(SPLIT_NAMES))]
            parts.append("splits " + " / ".join(f"{k} {counts[k]:,}" for k in order if k in counts))
        for col, what in (("room", "rooms"), ("sequence", "sequences")):
            n = len(value_counts(f, col))
            if n:
                parts.append(f"{n:,} {what if n != 1 else what[:-1]}")
        parts.append(f"root {self.root}" if self.root is not None else "not on disk")
        return f"Dataset({self.card.name!r}: {', '.join(parts)})"

    def splits(self) -> dict[str, Dataset]:
        """The parts named by the ``split`` column: ``{"train": ..., "val": ..., "test": ...}``.

        All three keys are always there, in that order, a part with no frames as an empty
        Dataset (e.g. after ``split --val 0``), so ``parts["val"]`` and
        ``train, val, test = ds.splits().values()`` work on every split dataset; check
        ``len()`` where a part may be empty. Other split values, if any, follow in sorted
        order. Frames with no split are in no part.

        Raises:
            InputError: the dataset has no split column, or no frame has a split.
        """
        counts = value_counts(self.frames, "split")
        if not counts:
            raise InputError(
                f"{self._where()} has no train/val/test split (no split values); run "
                "`labeltools split` on it first"
            )
        names = [*SPLIT_NAMES, *sorted(set(counts) - set(SPLIT_NAMES))]
        col = self.frames["split"].astype(object)
        out: dict[str, Dataset] = {}
        for name in names:
            mask = (col == name).to_numpy(dtype=bool)
            out[name] = dataclasses.replace(self, frames=self.frames[mask].reset_index(drop=True))
        return out

    def subset(self, **filters: Any) -> Dataset:
        """Frames where every ``column=value`` holds (a list/tuple/set value means 'in').

        Example: ``ds.subset(split="train", room=["CR-A", "CR-B"])``. Every value must occur
        in its column (so a typo such as ``split="training"`` is an error, not 0 frames);
        a combination of values may still select no frame.

        Raises:
            InputError: no such column, or a value that no frame has (the message lists
                the values that occur).
        """
        mask = np.ones(len(self.frames), dtype=bool)
        for col, value in filters.items():
            if col not in self.frames.columns:
                raise InputError(
                    f"cannot filter on {col!r}: no such column; columns are "
                    + ", ".join(map(str, self.frames.columns))
                )
            series = self.frames[col]
            many = isinstance(value, list | tuple | set | frozenset)
            values = list(value) if many else [value]
            present = set(series.dropna().unique().tolist())
            absent = [v for v in values if not _hashable(v) or v not in present]
            if absent:
                raise InputError(self._absent_message(col, absent))
            if many:
                mask &= series.isin(values).to_numpy(dtype=bool)
            else:
                mask &= (series == value).fillna(False).to_numpy(dtype=bool)
        return dataclasses.replace(self, frames=self.frames[mask].reset_index(drop=True))

    def _where(self) -> str:
        return f"dataset {self.root}" if self.root is not None else f"dataset {self.card.name!r}"

    def _absent_message(self, col: str, absent: Sequence[Any], limit: int = 10) -> str:
        shown = ", ".join(repr(v) for v in absent[:5]) + (", ..." if len(absent) > 5 else "")
        vc = self.frames[col].dropna().astype(object).value_counts()
        if vc.empty:
            return f"no frame of {self._where()} has {col} {shown}: every {col} is null"
        listed = ", ".join(f"{k!r} ({int(n):,})" for k, n in vc.head(limit).items())
        more = f", and {len(vc) - limit:,} more" if len(vc) > limit else ""
        return (
            f"no frame of {self._where()} has {col} {shown}; the {col} values that occur "
            f"are {listed}{more}"
        )

    def image_paths(self) -> list[Path]:
        """Absolute image paths, in frame order."""
        return [_resolve_image(self.root, p) for p in self.frames["image_path"]]

    def iter_images(
        self,
        *,
        size: tuple[int, int] | None = None,
        grayscale: bool = False,
        batch_size: int = 256,
    ) -> Iterator[UInt8Array]:
        """Yield uint8 image batches (B, H, W[, 3], RGB) in frame order, one batch in memory."""
        import cv2

        paths = self.image_paths()
        shape: tuple[int, ...] | None = None
        for start in range(0, len(paths), batch_size):
            chunk = paths[start : start + batch_size]
            batch: list[UInt8Array] = []
            for i, p in enumerate(chunk, start):
                img = read_image(cv2, p, grayscale=grayscale, frame=self._frame_id(i))
                if size is not None:
                    img = np.asarray(cv2.resize(img, size, interpolation=cv2.INTER_AREA), np.uint8)
                if shape is None:
                    shape = img.shape
                elif img.shape != shape:
                    raise InputError(
                        f"{p} (frame {self._frame_id(i)}) is {img.shape[1]}x{img.shape[0]} but "
                        f"earlier images are {shape[1]}x{shape[0]}; pass size=(W, H) to resize"
                    )
                batch.append(img)
            yield np.stack(batch)

    def load_images(
        self, *, size: tuple[int, int] | None = None, grayscale: bool = False
    ) -> UInt8Array:
        """All images as one uint8 array (N, H, W) or (N, H, W, 3) RGB.

        ``size`` is (width, height) as in OpenCV. Images are read one at a time into a
        preallocated array, so memory is the output array plus one image.
        """
        out: UInt8Array | None = None
        n = len(self.frames)
        pos = 0
        for batch in self.iter_images(size=size, grayscale=grayscale, batch_size=64):
            if out is None:
                out = np.empty((n, *batch.shape[1:]), dtype=np.uint8)
            out[pos : pos + len(batch)] = batch
            pos += len(batch)
        if out is None:
            h, w = (size[1], size[0]) if size else (0, 0)
            return np.empty((0, h, w) if grayscale else (0, h, w, 3), dtype=np.uint8)
        return out

    def _frame_id(self, i: int) -> str:
        return str(self.frames["frame_id"].iat[i])


#: The parts :meth:`Dataset.splits` always returns, in order.
SPLIT_NAMES: tuple[str, str, str] = ("train", "val", "test")


def value_counts(frames: pd.DataFrame, col: str) -> dict[str, int]:
    """Frames per non-null value of ``col`` (as strings); empty if there is no such column."""
    if col not in frames.columns:
        return {}
    vc = frames[col].dropna().astype(str).value_counts()
    return {str(k): int(v) for k, v in vc.items()}


def _hashable(v: Any) -> bool:
    try:
        hash(v)
    except TypeError:
        return False
    return True


def _is_inside(rel: str) -> bool:
    """True if the relative path ``rel`` stays inside the folder it is relative to."""
    parts = PurePosixPath(rel.replace("\\", "/")).parts
    depth = 0
    for part in parts:
        if part == "..":
            depth -= 1
            if depth < 0:
                return False
        elif part not in ("", "."):
            depth += 1
    return bool(parts) and not PurePosixPath(rel).is_absolute()


def _resolve_image(root: Path | None, rel: str) -> Path:
    p = Path(rel)
    if p.is_absolute() or root is None:
        return p
    return (root / p).resolve()


def read_image(cv2: Any, path: Path, *, grayscale: bool, frame: str) -> UInt8Array:
    """One image as uint8 (RGB, or grayscale), 16-bit scaled to 8; errors name the frame."""
    if not path.is_file():
        raise InputError(f"image {path} of frame {frame} does not exist")
    data = np.fromfile(path, dtype=np.uint8)
    flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
    img: UInt8Array | None = cv2.imdecode(data, flag)
    if img is None:
        raise InputError(f"image {path} of frame {frame} is corrupt or not an image")
    if img.dtype != np.uint8:  # 16-bit PNGs: scale to 8 bits
        img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
        assert img is not None
    if not grayscale:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(img)


def read_dataset(path: PathLike) -> Dataset:
    """Read and validate a dataset directory.

    Raises:
        InputError: the directory or one of its files is missing or unreadable.
        SchemaError: frames.parquet does not match the schema or its version.
    """
    root = Path(path)
    if not root.exists():
        raise InputError(f"dataset {root} does not exist")
    if not root.is_dir():
        hint = f": give its folder, {root.parent}" if root.name in (FRAMES_NAME, CARD_NAME) else ""
        raise InputError(
            f"{root} is a file, not a dataset folder (one holding {FRAMES_NAME} and "
            f"{CARD_NAME}){hint}"
        )
    frames_path = root / FRAMES_NAME
    card_path = root / CARD_NAME
    if not frames_path.is_file():
        raise InputError(f"{root} is not a labeltools dataset: {FRAMES_NAME} is missing")
    if not card_path.is_file():
        raise InputError(f"{root} is not a labeltools dataset: {CARD_NAME} is missing")
    frames = read_table(frames_path, kind="frames")
    card = read_card(card_path)
    _check_image_paths(frames, frames_path)
    for name in SIDECARS:
        if (root / name).exists():
            check_sidecar(root / name)
    return Dataset(frames=frames, card=card, root=root.resolve())


def _check_image_paths(frames: pd.DataFrame, frames_path: Path) -> None:
    """Refuse relative image paths that climb out of the dataset root (``../``)."""
    paths = frames["image_path"].astype(str)
    suspect = np.flatnonzero(
        paths.str.contains("..", regex=False).to_numpy(dtype=bool)
        | paths.str.contains("\\", regex=False).to_numpy(dtype=bool)
    )
    for i in suspect.tolist():
        rel = str(paths.iat[i])
        if PurePosixPath(rel).is_absolute():
            continue
        if not _is_inside(rel):
            raise SchemaError(
                f"{frames_path}: row {i} (frame {frames['frame_id'].iat[i]}) has image_path "
                f"{rel!r}, which climbs out of the dataset folder; image paths are relative "
                "to the dataset root without '..' (or absolute for imported trees)"
            )


class DatasetWriter:
    """Builds a dataset in a temporary directory; see :func:`open_writer`."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self._done = False
        self._dirs: set[Path] = set()
        self.linked = 0
        """Images hard-linked by :meth:`link_image` (they share their bytes with the source)."""
        self.copied = 0
        """Images :meth:`link_image` had to copy (another filesystem, or no hard links)."""

    @property
    def images_dir(self) -> Path:
        d = self.tmp / IMAGES_DIR
        self._ensure_dir(d)
        return d

    def _ensure_dir(self, d: Path) -> None:
        if d not in self._dirs:
            d.mkdir(parents=True, exist_ok=True)
            self._dirs.add(d)

    def _image_dst(self, name: str) -> Path:
        # INVARIANT: a writer never writes outside its temporary output folder.
        if not _is_inside(name):
            raise InputError(
                f"image name {name!r} climbs out of the dataset's images/ folder; "
                "image names must be relative paths without '..'"
            )
        return self.tmp / IMAGES_DIR / name

    def write_image_bytes(self, name: str, data: bytes) -> str:
        """Write an encoded image as ``images/<name>`` (``name`` may hold subfolders).

        Returns its dataset-relative path.
        """
        dst = self._image_dst(name)
        self._ensure_dir(dst.parent)
        dst.write_bytes(data)
        return f"{IMAGES_DIR}/{name}"

    def link_image(self, src: Path, name: str) -> str:
        """Hard-link (or copy, across filesystems) ``src`` as ``images/<name>``."""
        dst = self._image_dst(name)
        self._ensure_dir(dst.parent)
        try:
            os.link(src, dst)
            self.linked += 1
        except OSError:
            shutil.copy2(src, dst)
            self.copied += 1
        return f"{IMAGES_DIR}/{name}"

    def finish(
        self, frames: pd.DataFrame | pa.Table, card: Card, *, allow_empty: bool = False
    ) -> None:
        """Validate and write frames.parquet and dataset.json.

        A dataset with no frame is refused unless ``allow_empty``: a step that keeps
        nothing almost always had a wrong input or parameter, and an empty dataset only
        fails later, further from the cause.
        """
        if len(frames) == 0 and not allow_empty:
            last = card.provenance[-1] if card.provenance else None
            what = f"`{last.step}`" if last is not None else "this step"
            said = _summary_text(last.summary) if last is not None else ""
            raise InputError(
                f"{what} kept no frame, so no dataset was written{said}; check the input and "
                "the parameters that drop frames"
            )
        report = validate(frames, "frames")
        undocumented = [c for c in report.extra_columns if c not in card.columns]
        if undocumented:
            card = dataclasses.replace(
                card,
                columns={**card.columns, **{c: "(undocumented)" for c in undocumented}},
            )
        prov = json.dumps([s.to_json() for s in card.provenance], sort_keys=True, default=str)
        _write_parquet(
            report.table,
            self.tmp / FRAMES_NAME,
            metadata={_PROVENANCE_KEY.decode(): prov, "labeltools.units": card.units},
        )
        df = _to_pandas(report.table)
        card_json = card.to_json(df)
        card_json["written_utc"] = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        (self.tmp / CARD_NAME).write_text(
            json.dumps(card_json, indent=2, default=_json_default) + "\n", encoding="utf-8"
        )
        self._done = True


def _summary_text(summary: Mapping[str, Any]) -> str:
    """`` (frames_before 10, nonfinite_pose_dropped 10)``: a step's non-zero counts."""
    counts = [
        f"{k} {v}"
        for k, v in summary.items()
        if isinstance(v, int) and not isinstance(v, bool) and v
    ]
    return f" ({', '.join(counts[:8])})" if counts else ""


def _json_default(o: Any) -> Any:
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


@contextlib.contextmanager
def open_writer(
    path: PathLike, *, overwrite: bool = False, inputs: Sequence[PathLike] = ()
) -> Iterator[DatasetWriter]:
    """Write a dataset atomically: add images, then call ``finish(frames, card)``.

    Example::

        with open_writer("out/ds") as w:
            rel = w.write_image_bytes("000001.png", png_bytes)
            w.finish(frames, card)

    If the block raises or never calls ``finish``, nothing appears at ``path``. ``inputs``
    are what the dataset is made from: the output may not be, contain or lie inside any of
    them (see :mod:`labeltools._io`).
    """
    with atomic_dir(path, overwrite=overwrite, inputs=inputs, kind="dataset") as tmp:
        writer = DatasetWriter(tmp)
        yield writer
        if not writer._done:
            raise RuntimeError("open_writer block ended without finish(frames, card)")


def write_dataset(
    frames: pd.DataFrame | pa.Table,
    path: PathLike,
    *,
    card: Card,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Validate ``frames`` and write a dataset directory atomically; return its path."""
    with open_writer(path, overwrite=overwrite, inputs=inputs) as w:
        w.finish(frames, card)
    return Path(path)


@contextlib.contextmanager
def deriving(
    dataset: PathLike | Dataset, output: PathLike, *, overwrite: bool = False
) -> Iterator[Dataset]:
    """Claim ``output`` for a step made from ``dataset``, then read and yield the dataset.

    The claim (see :func:`labeltools._io.claim_output`) checks the output against the
    input before any work and holds the output's lock until the block ends, so a second
    run to the same output is refused at its start.
    """
    if isinstance(dataset, Dataset):
        inputs = [dataset.root] if dataset.root is not None else []
    else:
        inputs = [Path(dataset)]
    with claim_output(output, overwrite=overwrite, inputs=inputs, kind="dataset"):
        yield dataset if isinstance(dataset, Dataset) else read_dataset(dataset)


def _missing_image(src: Dataset, frames: pd.DataFrame, rel: str) -> str:
    row = int(np.flatnonzero(frames["image_path"].astype(str).to_numpy() == rel)[0])
    return (
        f"image {rel} of frame {frames['frame_id'].iat[row]} is missing from the dataset "
        f"{src.root}; restore the file, or drop the frame from frames.parquet and re-run"
    )


def write_derived(
    src: Dataset,
    frames: pd.DataFrame,
    path: PathLike,
    *,
    step: Step,
    overwrite: bool = False,
    extra_files: Mapping[str, bytes] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write a dataset made from ``src`` by one step (thin, split, split-rooms, ...).

    Images that ``src`` holds under its own ``images/`` are hard-linked into the new
    dataset (no copy on the same filesystem), so the output is self-contained and can be
    moved on its own; absolute image paths are kept as they are. ``extra_files`` are
    written beside frames.parquet (e.g. split-rooms' ``zones.json``); the :data:`SIDECARS`
    of ``src`` are carried forward.
    """
    reserved = {FRAMES_NAME, CARD_NAME, IMAGES_DIR}
    for name in extra_files or {}:
        if Path(name).name != name or name in reserved or name.startswith("."):
            raise ValueError(f"extra file name {name!r} must be a plain, unreserved file name")
    out = Path(path)
    card = src.card.with_step(step)
    inputs = [src.root] if src.root is not None else []
    with open_writer(out, overwrite=overwrite, inputs=inputs) as w:
        if src.root is not None:
            prefix = IMAGES_DIR + "/"
            rels: Sequence[str] = [
                p for p in frames["image_path"].astype(str) if p.startswith(prefix)
            ]
            # Frames may share an image (e.g. one image labelled twice): link it once.
            unique = list(dict.fromkeys(rels))
            for i, rel in enumerate(unique, 1):
                try:
                    w.link_image(src.root / rel, rel[len(prefix) :])
                except FileNotFoundError:
                    raise InputError(_missing_image(src, frames, rel)) from None
                if progress is not None and (i % 1000 == 0 or i == len(unique)):
                    progress(i % 1000 or 1000)  # click's bar takes increments
        # Sidecars describe columns that travel with the frames (zones.json for `zone`).
        if src.root is not None:
            for name in SIDECARS:
                if (src.root / name).is_file() and name not in (extra_files or {}):
                    shutil.copy2(src.root / name, w.tmp / name)
        for name, data in (extra_files or {}).items():
            (w.tmp / name).write_bytes(data)
        w.finish(frames, card)
    return out
