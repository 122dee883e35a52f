"""Pieces every importer shares: reading listing files, path safety, the writing step.

Listing files (COLD ``places.lst``, Cambridge ``dataset_*.txt``, 7-Scenes split files) are
*data*: paths in them are checked to stay inside the dataset root and nothing in them is
ever executed or evaluated. Lines are read with CRLF, CR or LF endings, a UTF-8 byte-order
mark, blank lines and a missing final newline all tolerated, and every record keeps its
1-based line number so an error can name ``file:line`` and the offending text.

Parsing is vectorised with pyarrow compute kernels (RE2 regular expressions and
correctly rounded string-to-number casts) over the whole listing at once. Every
``import_*`` ends in :func:`write_import`: hand the report over, then write the dataset.
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike
from labeltools.errors import InputError
from labeltools.importers._options import CambridgeOptions, SevenScenesOptions, WriteOptions
from labeltools.importers._report import MAX_EXAMPLES, BadLine, ImportReport, quote

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.camera import OnboardCamera

__all__ = [
    "MAX_SEC",
    "NUMBER",
    "DirScan",
    "ImportStep",
    "Listing",
    "SceneSource",
    "as_mask",
    "categorical",
    "category_counts",
    "check_input_dir",
    "check_relative_paths",
    "check_utf8_path",
    "constant_categorical",
    "duplicate_mask",
    "examples",
    "from_codes",
    "link_error",
    "null_int64",
    "pose_columns",
    "raise_or_skip",
    "read_listing",
    "scan_dir",
    "scene_report",
    "scene_step",
    "split_fields",
    "to_float",
    "write_import",
]

#: A decimal number as the public listings print it: integers (``22``), fixed decimals
#: (``0.200554``, ``-0.000000``), ``%g`` style and exponents (``3e+09``). No nan/inf.
NUMBER = r"[-+]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?"

#: Largest whole second whose ns value (plus any fraction) still fits in int64.
MAX_SEC = (2**63 - 1) // 1_000_000_000 - 1

_IMAGE_SUFFIXES = (".jpeg", ".jpg", ".png", ".ppm", ".pgm", ".bmp", ".tif", ".tiff")


@dataclass(frozen=True)
class Listing:
    """The lines of a text listing file, with their 1-based line numbers."""

    path: Path
    lines: pa.Array
    """Every line (string), without its line ending; trailing whitespace kept."""
    numbers: IntArray
    """1-based line number of each entry of ``lines``."""
    crlf: bool
    """Whether the file uses CR or CRLF line endings anywhere."""
    final_newline: bool

    def __len__(self) -> int:
        return len(self.lines)

    def blank_mask(self) -> BoolArray:
        """True where a line is empty or only whitespace."""
        trimmed = pc.utf8_trim_whitespace(self.lines)
        return np.asarray(pc.equal(trimmed, "").to_numpy(zero_copy_only=False), dtype=bool)

    def text(self, i: int) -> str:
        return str(self.lines[i].as_py())


def read_listing(path: PathLike) -> Listing:
    """Read a text listing: UTF-8 (BOM allowed), any line ending, no final newline needed.

    Raises:
        InputError: the file is missing, unreadable or not UTF-8 text.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p} does not exist or is not a file")
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise InputError(f"{p} cannot be read: {exc.strerror or exc}") from exc
    nul = raw.find(b"\x00")
    if nul >= 0:
        # Checked before decoding: random bytes are more often reported as binary than as
        # a bad UTF-8 sequence, which is the clearer diagnosis.
        line = raw.count(b"\n", 0, nul) + 1
        raise InputError(
            f"{p}:{line}: contains a NUL byte (offset {nul}), so it is not a text listing; "
            "is this the right file (or a damaged download, or UTF-16: re-save it as UTF-8)?"
        )
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise InputError(
            f"{p}:{line}: not UTF-8 text (byte {raw[exc.start]:#04x} at offset {exc.start}); "
            "is this the right file? Re-save it as UTF-8 if it is"
        ) from exc
    crlf = "\r" in text
    if crlf:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    final_newline = text.endswith("\n")
    lines = text.split("\n")
    if final_newline or lines[-1] == "":
        lines.pop()
    return Listing(
        path=p,
        lines=pa.array(lines, type=pa.string()),
        numbers=np.arange(1, len(lines) + 1, dtype=np.int64),
        crlf=crlf,
        final_newline=final_newline,
    )


def raise_or_skip(bad: Sequence[BadLine], *, skip: bool, what: str) -> tuple[BadLine, ...]:
    """Raise InputError for the first bad line unless ``skip``; return the bad lines.

    ``what`` describes the expected record, e.g. ``"'<image> <label>'"``.
    """
    if bad and not skip:
        first = bad[0]
        more = f" ({len(bad) - 1} more bad line(s) after it)" if len(bad) > 1 else ""
        raise InputError(
            f"{first}{more}; expected {what}. Fix the file or pass skip_bad_lines=True to "
            "skip and report such lines"
        )
    return tuple(bad)


def split_fields(strings: pa.Array, n: int, *, sep: str | None = None) -> list[pa.Array]:
    """Columns of strings that each have exactly ``n`` fields (already validated).

    ``sep=None`` splits on runs of ASCII whitespace (ignoring leading/trailing), else on
    the literal ``sep``. Raises ValueError if a string does not have ``n`` fields.
    """
    if sep is None:
        lists = pc.ascii_split_whitespace(pc.ascii_trim_whitespace(strings))
    else:
        lists = pc.split_pattern(strings, sep)
    lens = np.asarray(pc.list_value_length(lists).to_numpy(zero_copy_only=False))
    if len(lens) and not (lens == n).all():
        raise ValueError(f"expected {n} fields in every string")
    flat = pc.list_flatten(lists)
    return [pc.take(flat, pa.array(np.arange(k, len(flat), n))) for k in range(n)]


def as_mask(arr: pa.Array | pa.ChunkedArray) -> BoolArray:
    """A boolean Arrow result (a regex match, ``is_in``, ...) as a NumPy mask."""
    return np.asarray(arr.to_numpy(zero_copy_only=False), dtype=bool)


def to_float(strings: pa.Array) -> FloatArray:
    """Exact (correctly rounded) float64 of decimal strings; ``-0`` becomes ``+0``."""
    values = np.asarray(pc.cast(strings, pa.float64()).to_numpy(zero_copy_only=False))
    # -0.000000 is printed by the listings for tiny negative values: store it as 0.0.
    return np.asarray(values + 0.0, dtype=np.float64)


_ABSOLUTE = r"^(?:[/\\]|[A-Za-z]:)"


def check_relative_paths(
    paths: pa.Array, numbers: IntArray, *, source: PathLike, root: PathLike
) -> None:
    """Refuse absolute paths and ``..`` components that climb out of ``root``.

    ``paths`` are listing entries relative to ``root``; ``numbers`` their line numbers.
    A ``..`` that stays inside (``seq1/../seq2/a.png``) is allowed. Backslashes count as
    separators here, so Windows-style escapes are caught too.

    Raises:
        InputError: naming the file, the line and the path.
    """
    suspicious = pc.or_(
        pc.match_substring_regex(paths, _ABSOLUTE),
        pc.match_substring(paths, ".."),
    )
    idx = np.flatnonzero(np.asarray(suspicious.to_numpy(zero_copy_only=False), dtype=bool))
    for i in idx:
        p = str(paths[int(i)].as_py())
        where = f"{source}:{int(numbers[i])}"
        if re.match(_ABSOLUTE, p):
            raise InputError(
                f"{where}: path {quote(p)} is absolute; listing paths must be relative to the "
                f"dataset root {root} (refusing to read outside it)"
            )
        depth = 0
        for part in re.split(r"[/\\]+", p):
            if part in ("", "."):
                continue
            depth += -1 if part == ".." else 1
            if depth < 0:
                raise InputError(
                    f"{where}: path {quote(p)} climbs out of the dataset root {root} with '..' "
                    "(refusing to read outside it)"
                )


@dataclass(frozen=True)
class DirScan:
    """One listing of a folder: its files, and those that are links leading out of the tree."""

    names: list[str]
    """Names of the regular files (links followed), sorted."""
    outside: dict[str, str]
    """Name -> resolved target of every symbolic link that leads outside the allowed roots
    (whether or not the target exists)."""


def _inside(target: str, roots: Sequence[str]) -> bool:
    return any(target == r or target.startswith(r.rstrip(os.sep) + os.sep) for r in roots)


def scan_dir(directory: Path, *, roots: Sequence[Path], images_only: bool = True) -> DirScan:
    """List ``directory`` once and find the file links that resolve outside ``roots``.

    A link *to a folder* (a symlinked tree or camera folder) is the user's choice and is
    not checked here: ``roots`` should hold the tree and its folders (each is resolved, so
    a linked folder's real location counts as inside). A link *to a file* whose real path
    is outside every root would make a dataset silently depend on a file elsewhere, so the
    importers refuse the listed ones (see :func:`link_error`).
    """
    real_roots = [os.path.realpath(r) for r in roots]
    names: list[str] = []
    outside: dict[str, str] = {}
    try:
        with os.scandir(directory) as it:
            for e in it:
                if images_only and not e.name.lower().endswith(_IMAGE_SUFFIXES):
                    continue
                if e.is_symlink():
                    target = os.path.realpath(e.path)
                    if not _inside(target, real_roots):
                        outside[e.name] = target
                if e.is_file():
                    names.append(e.name)
    except (FileNotFoundError, NotADirectoryError):
        return DirScan([], {})
    except OSError as exc:
        raise InputError(f"cannot list {directory}: {exc.strerror or exc}") from exc
    return DirScan(sorted(names), outside)


def link_error(link: Path, target: str, *, where: str | None, tree: Path) -> InputError:
    """The error for a listed file that is a symbolic link leading out of ``tree``.

    ``where`` is the ``file:line`` that lists it (``None`` when the link is the record).
    """
    prefix = f"{where}: " if where else ""
    return InputError(
        f"{prefix}{link} is a symbolic link to {target}, outside the imported tree "
        f"{os.path.realpath(tree)}, so the dataset would silently depend on a file elsewhere; "
        "replace the link by a copy of that file (cp --remove-destination TARGET LINK), or "
        "link the whole folder instead of single files"
    )


def check_input_dir(path: Path, *, what: str, example: str) -> None:
    """Refuse a missing path or a file where a dataset folder is expected.

    ``what`` names the folder (``a COLD sequence directory``), ``example`` shows one.
    """
    if path.is_dir():
        return
    if not (path.exists() or path.is_symlink()):
        raise InputError(f"{path} does not exist; pass {what} such as {example}")
    if path.is_symlink() and not path.exists():
        raise InputError(f"{path} is a broken symbolic link; pass {what} such as {example}")
    raise InputError(
        f"{path} is a file, not a directory; pass {what} such as {example} "
        f"(the folder holding it, {path.parent}, if it is part of the dataset)"
    )


def check_utf8_path(path: Path | str, *, what: str) -> None:
    """Refuse a path whose name is not valid UTF-8 (it could not be stored in a dataset)."""
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as exc:
        shown = text.encode("utf-8", "surrogateescape").decode("utf-8", "replace")
        raise InputError(
            f"{what} {shown} has a name that is not valid UTF-8 (character {exc.start + 1} of "
            "the path); rename it, a dataset stores its paths as UTF-8 text"
        ) from exc


def examples(values: Iterable[Any], limit: int = MAX_EXAMPLES) -> tuple[str, ...]:
    """Up to ``limit`` values as strings, for report examples."""
    out: list[str] = []
    for v in values:
        if len(out) >= limit:
            break
        out.append(str(v))
    return tuple(out)


def categorical(values: pa.Array | pa.ChunkedArray) -> pd.Categorical:
    """A pandas Categorical of strings, encoded by Arrow (no Python-level factorize)."""

    arr = values.combine_chunks() if isinstance(values, pa.ChunkedArray) else values
    enc = pc.dictionary_encode(arr)
    codes = pc.fill_null(enc.indices, -1).to_numpy(zero_copy_only=False)
    return from_codes(np.asarray(codes, dtype=np.int64), enc.dictionary.to_pylist())


def constant_categorical(value: str, n: int) -> pd.Categorical:
    """``n`` copies of ``value`` as a Categorical."""
    return from_codes(np.zeros(n, dtype=np.int64), [value])


def from_codes(codes: npt.NDArray[np.integer[Any]], categories: Sequence[str]) -> pd.Categorical:
    """``pd.Categorical.from_codes`` with plain string categories (code -1 is null)."""
    import pandas as pd

    cat: pd.Categorical = pd.Categorical.from_codes(
        codes, categories=pd.Index(list(categories), dtype=object)
    )
    return cat


def category_counts(series: pd.Series[Any]) -> dict[str, int]:
    """Rows per category of a categorical Series (nulls not counted), in category order."""
    import pandas as pd

    cat = pd.Categorical(series)
    counts = np.bincount(cat.codes[cat.codes >= 0], minlength=len(cat.categories))
    return {str(c): int(k) for c, k in zip(cat.categories, counts, strict=True)}


#: The quaternion's columns, w first.
_QUAT = ("qw", "qx", "qy", "qz")


def pose_columns(
    x: FloatArray, y: FloatArray, yaw: FloatArray, z: FloatArray, q: FloatArray
) -> dict[str, FloatArray]:
    """The frames schema's pose columns in its order: ``x y yaw z``, then ``qw qx qy qz``.

    ``q`` is the (n, 4) orientation quaternion, w first.
    """
    return {"x": x, "y": y, "yaw": yaw, "z": z, **{k: q[:, i] for i, k in enumerate(_QUAT)}}


def null_int64(n: int) -> pd.arrays.IntegerArray:
    """``n`` nulls as a nullable Int64 array (e.g. ``timestamp_ns`` of untimed frames)."""
    import pandas as pd

    return pd.arrays.IntegerArray(np.zeros(n, dtype=np.int64), np.ones(n, dtype=bool))


def duplicate_mask(keys: pa.Array) -> BoolArray:
    """True for every repeat (not the first occurrence) of a key, vectorised."""
    import pandas as pd

    if pc.count_distinct(keys).as_py() == len(keys):
        return np.zeros(len(keys), dtype=bool)
    series = pd.Series(np.asarray(keys.to_numpy(zero_copy_only=False), dtype=object))
    return np.asarray(series.duplicated(keep="first").to_numpy(), dtype=bool)


# ----------------------------------------------------------------------------- writing


@dataclass(frozen=True)
class ImportStep:
    """What an ``import_*`` records about itself: the card's Step, name, docs and trees."""

    step: str
    """The step's name in the provenance, e.g. ``import cold``."""
    name: str
    """The card's name."""
    parameters: Mapping[str, Any]
    """The input path(s), then the options (``dataclasses.asdict``)."""
    inputs: Sequence[PathLike]
    """The files (or folders) the import read, fingerprinted into the Step."""
    trees: Sequence[PathLike]
    """The imported trees: the output must not replace, contain or lie in one."""
    columns: Mapping[str, str]
    extra: Mapping[str, Any]
    tables: Mapping[str, pd.DataFrame] = field(default_factory=dict)
    """Further poses tables written beside ``frames.parquet`` (file name -> table)."""
    camera: OnboardCamera | None = None
    """The camera the images are from (the card's ``onboard_camera``), when the source says."""


@dataclass(frozen=True)
class SceneSource:
    """What a one-scene importer (Cambridge, 7-Scenes) writes about its source on the card."""

    step: str
    """The step's name in the provenance, e.g. ``import cambridge``."""
    title: str
    """The dataset's name; the card is named ``"<title> <scene folder name>"`` by default."""
    source: str
    """The card's ``source_dataset``: the dataset and its paper."""
    columns: Mapping[str, str]
    """The importer's own columns and what they mean."""
    facts: Mapping[str, Any]
    """Further card facts (paths, the pose convention, ...)."""


def scene_report(
    frames: pd.DataFrame,
    scene: SceneSource,
    *,
    inputs: Iterable[PathLike],
    counts: Mapping[str, int],
    keys: Sequence[str],
    splits: Iterable[str],
    skipped: Sequence[BadLine],
    found: Mapping[str, tuple[str, ...]],
    notes: Sequence[str],
) -> ImportReport:
    """The :class:`ImportReport` of a one-scene import, whose ``frames`` are parsed.

    The report's source is the step's (``import 7scenes`` -> ``7scenes``); ``counts`` are
    given in the order of ``keys``; frames are counted per sequence (sorted) and per split,
    for every split in ``splits`` (0 for a split without frames). ``found`` are the examples.
    """
    per_seq = category_counts(frames["sequence"])
    per_split = category_counts(frames["split"])
    return ImportReport(
        source=scene.step.removeprefix("import "),
        inputs=tuple(str(p) for p in inputs),
        frames=len(frames),
        counts={k: int(counts[k]) for k in keys},
        per_sequence=dict(sorted(per_seq.items())),
        per_split={s: per_split.get(s, 0) for s in splits},
        skipped=tuple(skipped),
        examples=found,
        notes=tuple(notes),
    )


def scene_step(
    scenedir: PathLike,
    report: ImportReport,
    opts: CambridgeOptions | SevenScenesOptions,
    scene: SceneSource,
    *,
    name: str | None,
    camera: OnboardCamera,
) -> ImportStep:
    """The :class:`ImportStep` of a one-scene import (Cambridge, 7-Scenes) from ``scenedir``.

    The card is named ``name`` or ``"<title> <scene folder name>"``; the parameters are the
    scene directory then the options (a dataclass); the inputs are the listings the report
    read and the tree is the scene; ``extra`` is ``source_dataset``, ``scene``, then the
    scene's facts.
    """
    folder = Path(scenedir).resolve().name
    return ImportStep(
        step=scene.step,
        name=name or f"{scene.title} {folder}",
        parameters={"scenedir": str(scenedir), **dataclasses.asdict(opts)},
        inputs=report.inputs,
        trees=[scenedir],
        columns=scene.columns,
        extra={"source_dataset": scene.source, "scene": folder, **scene.facts},
        camera=camera,
    )


def write_import(
    frames: pd.DataFrame,
    report: ImportReport,
    out: PathLike,
    step: ImportStep,
    write: WriteOptions,
) -> Path:
    """The end of every ``import_*``: hand ``report`` to ``on_report``, then write the dataset.

    ``write.on_report`` sees the report before anything is written. The card gets one Step
    (the parameters, a fingerprint of each input, the report's JSON), ``units="m"``, and the
    columns and facts of ``step``. With ``write.image_roots`` (``{"cold": "/data/COLD"}``)
    the absolute image paths under a root are stored as ``@NAME/rest`` and the roots go into
    the card's ``image_roots`` (:mod:`labeltools.image_roots`). Returns ``out``.
    """
    from labeltools.dataset import Card, Step, fingerprint, open_writer, write_table
    from labeltools.image_roots import to_named_paths

    card_roots: dict[str, str] = {}
    extra = dict(step.extra)
    if write.image_roots:
        paths = pa.array(frames["image_path"].astype(str).to_numpy(dtype=object), pa.string())
        named, card_roots = to_named_paths(paths, write.image_roots)
        frames = frames.assign(image_path=named.to_pandas())
        extra["image_paths"] = (
            "@NAME/..., relative to the card's image_roots (images are not copied)"
        )
    if write.on_report is not None:
        write.on_report(report)
    card = Card(
        name=step.name,
        units="m",
        provenance=(
            Step(
                step=step.step,
                parameters=step.parameters,
                inputs={str(p): fingerprint(p) for p in step.inputs},
                summary=report.to_json(),
            ),
        ),
        columns=step.columns,
        extra=extra,
        camera=step.camera,
        image_roots=card_roots,
    )
    with open_writer(out, overwrite=write.overwrite, inputs=step.trees) as w:
        for file_name, table in step.tables.items():
            write_table(table, w.tmp / file_name, kind="poses")
        w.finish(frames, card)
    return Path(out)
