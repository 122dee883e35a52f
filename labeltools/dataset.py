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
import functools
import json
import logging
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

from labeltools._io import atomic_dir, claim_output
from labeltools._typing import PathLike, UInt8Array, Units
from labeltools.card import (
    CONVENTIONS,
    FRAMES_NAME,
    PARTS_DIR,
    Card,
    Step,
    check_sidecar,
    fingerprint,
    read_card,
)
from labeltools.errors import InputError
from labeltools.frames_arrow import (
    Background,
    card_counts,
    check_image_paths,
    derived_table,
    is_inside,
    read_hashed,
)
from labeltools.image_roots import ImageRoots, derived_card, image_inputs
from labeltools.image_roots import link_images as _link_images
from labeltools.schema import validate
from labeltools.tables import read_arrow, read_table, table_to_pandas, write_parquet, write_table

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.parts import PartInfo

__all__ = [
    "CARD_NAME",
    "CONVENTIONS",
    "FRAMES_NAME",
    "IMAGES_DIR",
    "SPLIT_NAMES",
    "Card",
    "Dataset",
    "DatasetSource",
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
    "write_derived_table",
    "write_table",
]

log = logging.getLogger(__name__)

CARD_NAME = "dataset.json"
IMAGES_DIR = "images"
#: Files beside frames.parquet that later steps carry forward unchanged.
SIDECARS = ("zones.json",)
PROVENANCE_KEY = b"labeltools.provenance"

# ----------------------------------------------------------------------------- datasets


@dataclass(frozen=True)
class Dataset:
    """A dataset: its frames table, its card and the directory it lives in."""

    frames: pd.DataFrame
    card: Card
    root: Path | None = None
    root_overrides: Mapping[str, str] = field(default_factory=dict, repr=False)
    """Image roots given by the reader (``read_dataset(..., image_roots=...)``)."""

    def __len__(self) -> int:
        return len(self.frames)

    def image_roots(self) -> ImageRoots:
        """How this dataset's image paths resolve (:mod:`labeltools.image_roots`)."""
        c = self.card
        return ImageRoots.of(
            self.root, image_root=c.image_root, named=c.image_roots, overrides=self.root_overrides
        )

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

    def image_paths(self, *, check: bool = True) -> list[Path]:
        """Absolute image paths, in frame order, through the card's image roots.

        ``check``: first refuse, in one line, an image root the frames need that is gone.
        """
        roots = self.image_roots()
        rels = self.frames["image_path"].astype(str)
        if check:
            roots.check(pa.array(rels.to_numpy(dtype=object), type=pa.string()))
        return roots.paths(rels)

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


def read_dataset(path: PathLike, *, image_roots: Mapping[str, PathLike] | None = None) -> Dataset:
    """Read and validate a dataset directory.

    ``image_roots`` overrides the folders of the card's named image roots on this machine,
    e.g. ``{"cold": "/mnt/COLD"}`` (see :mod:`labeltools.image_roots`).

    Raises:
        InputError: the directory or one of its files is missing or unreadable.
        SchemaError: frames.parquet does not match the schema or its version.
    """
    src = open_dataset(path, image_roots=image_roots)
    return Dataset(table_to_pandas(src.table), src.card, src.root, src.root_overrides)


def open_dataset(
    path: PathLike,
    *,
    with_fingerprint: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
) -> DatasetSource:
    """:func:`read_dataset` with the frames kept as the validated Arrow table.

    ``with_fingerprint``: also :func:`fingerprint` the dataset, in a thread (hashing
    releases the GIL), for the step's provenance; a single frames.parquet is hashed from
    the memory map it was read from (:func:`labeltools.frames_arrow.read_hashed`).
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
    if not frames_path.is_file() and not (root / PARTS_DIR).is_dir():
        raise InputError(f"{root} is not a labeltools dataset: {FRAMES_NAME} is missing")
    if not card_path.is_file():
        raise InputError(f"{root} is not a labeltools dataset: {CARD_NAME} is missing")
    fp = None
    table = None  # None: the single-file layout
    if not (frames_path.is_file() and _says_single(card_path)):
        from labeltools.parts import read_layout

        table = read_layout(root, card_path)
    if table is not None:
        frames_path = root / PARTS_DIR
        fp = Background(fingerprint, root.resolve()) if with_fingerprint else None
    elif with_fingerprint:
        table, fp = read_hashed(frames_path)
    else:
        table = read_arrow(frames_path, kind="frames")
    card = read_card(card_path)
    given = {k: os.fspath(v) for k, v in (image_roots or {}).items()}
    check_image_paths(table, frames_path, roots=[*card.image_roots, *given])
    for name in SIDECARS:
        if (root / name).exists():
            check_sidecar(root / name)
    return DatasetSource(table, card, root.resolve(), fp, given)


def _says_single(card_path: Path) -> bool:
    """Whether the card names the single-file layout (no ``layout``, or ``single``): then
    :func:`labeltools.parts.read_layout` would find no parts, and is not imported."""
    try:
        doc = json.loads(card_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False  # read_layout, then read_card, say what is wrong
    return isinstance(doc, dict) and doc.get("layout") in (None, "single")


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
        if not is_inside(name):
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
        self._write(report.table, report.extra_columns, card)

    def _write(self, table: pa.Table, extra_columns: Sequence[str], card: Card) -> None:
        """Write a validated frames ``table`` and the card."""
        prov = json.dumps([s.to_json() for s in card.provenance], sort_keys=True, default=str)
        write_parquet(
            table,
            self.tmp / FRAMES_NAME,
            metadata={PROVENANCE_KEY.decode(): prov, "labeltools.units": card.units},
        )
        # The counts Card.to_json(frames) adds, taken from Arrow (no pandas copy).
        self._write_card(card, extra_columns, card_counts(table))

    def _write_card(
        self,
        card: Card,
        extra_columns: Sequence[str],
        counts: Mapping[str, Any],
        fields: Mapping[str, Any] | None = None,
    ) -> None:
        """Write dataset.json: ``card`` with ``counts`` and ``fields`` (e.g. the layout)."""
        undocumented = [c for c in extra_columns if c not in card.columns]
        if undocumented:
            card = dataclasses.replace(
                card,
                columns={**card.columns, **{c: "(undocumented)" for c in undocumented}},
            )
        card_json = card.to_json()
        card_json.update(fields or {})
        card_json["counts"] = dict(counts)
        card_json["written_utc"] = datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
        (self.tmp / CARD_NAME).write_text(
            json.dumps(card_json, indent=2, default=_json_default) + "\n", encoding="utf-8"
        )
        self._done = True

    def finish_parts(
        self,
        card: Card,
        parts: Sequence[PartInfo],
        *,
        layout: Literal["parts", "single"] = "parts",
        allow_empty: bool = False,
    ) -> None:
        """Finish from parts (:func:`labeltools.parts.write_part`); see :mod:`labeltools.parts`.

        ``layout="single"`` concatenates them, in order, into frames.parquet (as
        :meth:`finish` of that table) and removes ``frames/``.
        """
        from labeltools.parts import finish_parts

        finish_parts(self, card, parts, layout=layout, allow_empty=allow_empty)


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
    dataset: PathLike | Dataset,
    output: PathLike,
    *,
    overwrite: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
) -> Iterator[Dataset]:
    """Claim ``output`` for a step made from ``dataset``, then read and yield the dataset.

    The claim (see :func:`labeltools._io.claim_output`) checks the output against the
    input before any work and holds the output's lock until the block ends, so a second
    run to the same output is refused at its start. The folder whose images the dataset
    references (its card's ``image_root``) is an input too.
    """
    if isinstance(dataset, Dataset):
        inputs = [dataset.root, *image_inputs(dataset.root)] if dataset.root is not None else []
    else:
        inputs = [Path(dataset), *image_inputs(dataset)]
    with claim_output(output, overwrite=overwrite, inputs=inputs, kind="dataset"):
        if isinstance(dataset, Dataset):
            given = {k: os.fspath(v) for k, v in (image_roots or {}).items()}
            yield dataclasses.replace(dataset, root_overrides=given) if given else dataset
        else:
            yield read_dataset(dataset, image_roots=image_roots)


def _missing_image(folder: Path, frames: pd.DataFrame, rel: str) -> str:
    row = int(np.flatnonzero(frames["image_path"].astype(str).to_numpy() == rel)[0])
    return (
        f"image {rel} of frame {frames['frame_id'].iat[row]} is missing from the dataset "
        f"{folder}; restore the file, or drop the frame from frames.parquet and re-run"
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
    materialize: bool = False,
) -> Path:
    """Write a dataset made from ``src`` by one step (thin, split, split-rooms, ...).

    By default the new dataset references the images where they are: its card's
    ``image_root`` names the folder holding ``src``'s relative image paths (see
    :mod:`labeltools.image_roots`). With ``materialize`` the images under that folder's
    ``images/`` are hard-linked (copied across filesystems) into the new dataset, which is
    then self-contained. Absolute and ``@NAME/`` image paths are kept as they are.
    ``extra_files`` are written beside frames.parquet (e.g. split-rooms' ``zones.json``);
    the :data:`SIDECARS` of ``src`` are carried forward.
    """
    reserved = {FRAMES_NAME, CARD_NAME, IMAGES_DIR}
    for name in extra_files or {}:
        if Path(name).name != name or name in reserved or name.startswith("."):
            raise ValueError(f"extra file name {name!r} must be a plain, unreserved file name")
    out = Path(path)
    paths = pa.array(frames["image_path"].astype(str), type=pa.string())
    card, link_from = derived_card(
        src.card.with_step(step), src.image_roots(), paths, out, materialize=materialize
    )
    inputs = [src.root, *image_inputs(src.root)] if src.root is not None else []
    with open_writer(out, overwrite=overwrite, inputs=inputs) as w:
        if link_from is not None:
            miss = functools.partial(_missing_image, link_from, frames)
            _link_images(w, link_from, paths, miss, progress)
        _carry_files(w, src.root, extra_files)
        w.finish(frames, card)
    return out


def _carry_files(
    w: DatasetWriter, root: Path | None, extra_files: Mapping[str, bytes] | None
) -> None:
    # Sidecars describe columns that travel with the frames (zones.json for `zone`).
    if root is not None:
        for name in SIDECARS:
            if (root / name).is_file() and name not in (extra_files or {}):
                shutil.copy2(root / name, w.tmp / name)
    for name, data in (extra_files or {}).items():
        (w.tmp / name).write_bytes(data)


# ----------------------------------------------------------------------------- Arrow steps


@dataclass(frozen=True)
class DatasetSource:
    """A dataset read for a step, its frames still the validated Arrow table.

    Steps that only need a few columns for their kernel (thin, split) read those into
    pandas and write the output from Arrow, instead of converting every column twice.
    """

    table: pa.Table
    card: Card
    root: Path
    _fingerprint: Background | None = None
    root_overrides: Mapping[str, str] = field(default_factory=dict)

    @property
    def units(self) -> Units:
        return self.card.units

    def image_roots(self) -> ImageRoots:
        """How this dataset's image paths resolve (:mod:`labeltools.image_roots`)."""
        c = self.card
        return ImageRoots.of(
            self.root, image_root=c.image_root, named=c.image_roots, overrides=self.root_overrides
        )

    def fingerprint(self) -> str:
        """:func:`fingerprint` of the dataset folder (computed while it was read)."""
        if self._fingerprint is None:
            return fingerprint(self.root)
        return self._fingerprint.result()

    def frames(self, columns: Sequence[str] | None = None) -> pd.DataFrame:
        """The frames as :func:`read_dataset` gives them; only ``columns`` when given."""
        t = self.table
        if columns is not None:
            want = set(columns)
            t = t.select([c for c in t.column_names if c in want])
        return table_to_pandas(t)

    def kernel_frames(self, columns: Sequence[str]) -> pd.DataFrame:
        """:meth:`frames` of ``columns`` for a step's kernel, except that a numeric column
        without nulls is a plain NumPy column sharing the table's memory (the kernels read
        an ``Int64`` or ``int64`` column alike) instead of a converted copy."""
        import pandas as pd

        t = self.table.select([c for c in self.table.column_names if c in set(columns)])
        plain = {}
        for name, col in zip(t.column_names, t.columns, strict=True):
            numeric = pa.types.is_floating(col.type) or pa.types.is_integer(col.type)
            if numeric and col.num_chunks == 1 and col.null_count == 0:
                plain[name] = col.chunk(0).to_numpy()
        others = [c for c in t.column_names if c not in plain]
        # No pandas conversion (nor its import) when every column is plain.
        rest = table_to_pandas(t.select(others)) if others else pd.DataFrame()
        cols = {c: plain[c] if c in plain else rest[c] for c in t.column_names}
        return pd.DataFrame(cols, copy=False)


def write_derived_table(
    src: DatasetSource,
    keep: npt.NDArray[np.bool_],
    path: PathLike,
    *,
    step: Step,
    replace: Mapping[str, pa.Array] | None = None,
    overwrite: bool = False,
    materialize: bool = False,
) -> Path:
    """:func:`write_derived` for a :class:`DatasetSource`: rows ``keep``, ``replace`` columns set.

    Gives the same dataset (frames.parquet bytes included) as ``write_derived`` of the
    same rows as a DataFrame.
    """
    out = Path(path)
    table = derived_table(src.table, keep, replace or {})
    paths = table.column("image_path")
    card, link_from = derived_card(
        src.card.with_step(step), src.image_roots(), paths, out, materialize=materialize
    )
    with open_writer(out, overwrite=overwrite, inputs=[src.root, *image_inputs(src.root)]) as w:
        if link_from is not None:
            miss = functools.partial(_missing_arrow, link_from, table)
            _link_images(w, link_from, paths, miss, None)
        _carry_files(w, src.root, None)
        if table.num_rows == 0:
            w.finish(table, card)  # raises: nothing kept
        # The rows of a validated table keep unique frame ids: no need to hash them again.
        report = validate(table, "frames", _unique_ids=True)
        w._write(report.table, report.extra_columns, card)
        w._done = True
    return out


def _missing_arrow(folder: Path, table: pa.Table, rel: str) -> str:
    row = int(pc.index(table.column("image_path"), rel).as_py())
    return (
        f"image {rel} of frame {table.column('frame_id')[row].as_py()} is missing from the "
        f"dataset {folder}; restore the file, or drop the frame from frames.parquet and re-run"
    )
