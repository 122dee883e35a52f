"""Import COLD (COsy Localization Database) sequences: poses from the image file names.

A COLD sequence directory (e.g. ``seq1_cloudy1/``) holds ``localization/places.lst``
(``<image> <room label>`` lines), the images in ``std_cam/`` (and ``omni_cam/``) and, in
full downloads, ``odom_scans/odom.tdf``. Each image name carries the ground-truth pose:
``t<sec>.<usec>_x<x>_y<y>_a<yaw>.jpeg``, metres and radians in the lab's map frame.

What this importer decides (see docs/datasets/cold.md):

* Numbers are read however the lab printed them (``0.200554``, ``-0.000000``, ``%g``
  style, integers such as ``_x22_``, exponents), correctly rounded; ``-0`` is stored as 0.
* Timestamps are parsed as integers, never through a float: the digits after the dot are
  a decimal fraction of a second (COLD always prints six), so ``t1152886489.631946`` is
  exactly 1152886489631946000 ns.
* COLD poses are planar robot poses: ``z`` is null (the listing has no height) and the
  quaternion is the rotation by ``yaw`` about +z (the robot base, x forward, z up).
* Listed images missing on disk are kept and flagged (``image_exists``), not dropped;
  ``require_images`` makes them an error. Consecutive duplicate poses are kept and
  flagged (``pose_repeated``).
* The ``sequence`` column is ``<lab>/<part>/<seq>``; lab and part come from the path
  (``.../freiburg/partA/seq1_cloudy1``) or from ``lab=``/``part=``. The layout of the
  community readers (``.../freiburg/seq1_cloudy1``, no part folder) imports as is: the
  part is then null and the name ``<lab>/<seq>``. A folder that names no known lab gives
  its own name as the lab, with a warning in the report.
* Paths stay inside the tree: a listed image that is a symbolic link to a file outside the
  sequence (its folders taken at their real locations) is refused; a linked tree or camera
  folder is fine.
* An import that would have no frames is an error that says why.
* Each sequence is parsed on its own (its listing read, its images looked up on disk), so
  ``parallel`` can parse them on worker processes or a Dask cluster, one task per
  sequence: a task reads the tree where it is mounted and returns the listing's columns
  (names and poses; never images); the result is the same wherever they run (tested).
"""

from __future__ import annotations

import dataclasses
import os
import re
from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Unpack

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from labeltools._records import field_names, resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike
from labeltools.errors import InputError, ParameterError
from labeltools.importers._cold_layout import (
    LABS,
    ROOM_CATEGORIES,
    SequenceName,
    parse_room_label,
    part_note,
    sequence_info,
    sequence_name,
    unknown_lab_warning,
)
from labeltools.importers._cold_odometry import ODOMETRY_NAME, parse_odometry_tdf, read_odometry
from labeltools.importers._common import (
    MAX_SEC,
    NUMBER,
    ImportStep,
    Listing,
    as_mask,
    categorical,
    check_input_dir,
    check_relative_paths,
    check_utf8_path,
    constant_categorical,
    duplicate_mask,
    examples,
    from_codes,
    link_error,
    pose_columns,
    raise_or_skip,
    read_listing,
    scan_dir,
    split_fields,
    to_float,
    write_import,
)
from labeltools.importers._options import (
    Camera,
    ColdImportParams,
    ColdOptions,
    ColdParams,
    import_options,
)
from labeltools.importers._report import BadLine, ImportReport, quote

if TYPE_CHECKING:
    import pandas as pd

    from labeltools._parallel import ParallelOptions

__all__ = [
    "LABS",
    "ODOMETRY_NAME",
    "POSE_SOURCE",
    "ROOM_CATEGORIES",
    "Camera",
    "ColdOptions",
    "SequenceName",
    "import_cold",
    "parse_cold",
    "parse_odometry_tdf",
    "parse_room_label",
    "sequence_info",
    "sequence_name",
]

POSE_SOURCE = "cold-filename"

# The options parse_cold takes as keywords: all but odometry, which only import_cold reads.
_PARSED = tuple(name for name in field_names(ColdOptions) if name != "odometry")

_LISTING_RE = rf"^[ \t]*t\d+\.\d+_x{NUMBER}_y{NUMBER}_a{NUMBER}\.[A-Za-z]+[ \t]+[^ \t]+[ \t]*$"
_NAME_RE = re.compile(rf"^t\d+\.\d+_x{NUMBER}_y{NUMBER}_a{NUMBER}\.[A-Za-z]+$")

COLUMN_DOCS: dict[str, str] = {
    "room_category": "COLD room category parsed from the label (CR, PA, TL, 1PO, 2PO, ST, KT, "
    "LO, LAB, TR, RL, CNR); an unknown label's base is kept as is",
    "room_part": "'A' or 'B' from a label suffix such as CR-A; null when the label has none",
    "image_exists": "whether the listed image file was found on disk at import time",
    "pose_repeated": "pose (x, y, yaw) identical to the previous frame of the same sequence "
    "(robot standing still)",
}

# The report's counts, in the order the summary gives them.
_COUNTS = (
    "lines", "blank_lines", "bad_lines_skipped", "duplicate_images_skipped",
    "images_missing", "images_unlisted", "poses_repeated", "timestamps_not_increasing",
    "yaw_wrapped", "rooms_unknown_category",
)  # fmt: skip


# ----------------------------------------------------------------------------- listing


@dataclasses.dataclass(frozen=True)
class _SeqResult:
    columns: dict[str, Any]
    n: int
    counts: Counter[str]
    examples: dict[str, list[str]]
    skipped: list[BadLine]
    listing: Path
    first_missing: tuple[int, str] | None = None
    """``(line, image name)`` of the first listed image missing on disk."""


@dataclasses.dataclass(frozen=True)
class _Records:
    """The usable records of one ``places.lst``, in listing order."""

    names: pa.Array
    stems: pa.Array
    labels: pa.Array
    ns: IntArray
    x: FloatArray
    y: FloatArray
    yaw: FloatArray
    line: IntArray
    """1-based line number of each record."""


_NO_POSE = "image name does not carry a pose 't<sec>.<usec>_x<x>_y<y>_a<yaw>.<ext>'"
_LOOSE_NAME = re.compile(r"^t(?P<t>[^_]*)_x(?P<x>[^_]*)_y(?P<y>[^_]*)_a(?P<a>.*)\.(?P<e>[^.]*)$")


def _bad_reason(text: str) -> str:
    """Why a line is not a COLD record, as precisely as the line allows."""
    fields = text.split()
    if len(fields) != 2:
        return f"expected 2 fields '<image> <room label>', found {len(fields)}"
    name = fields[0]
    if _NAME_RE.match(name):
        return "unreadable record (separate the fields with spaces or tabs)"
    if "/" in name or "\\" in name:
        return f"{_NO_POSE} (it has a folder part; COLD names are bare file names)"
    m = _LOOSE_NAME.match(name)
    if not m:
        return _NO_POSE
    if not re.fullmatch(r"\d+\.\d+", m["t"]):
        return f"{_NO_POSE}: time {quote('t' + m['t'])} is not t<seconds>.<fraction>"
    for key, what in (("x", "x"), ("y", "y"), ("a", "yaw (a)")):
        if not re.fullmatch(NUMBER, m[key]):
            return f"{_NO_POSE}: {what} {quote(m[key])} is not a number (nan, inf not accepted)"
    return f"{_NO_POSE}: no file extension such as .jpeg"


def _rsplit_ext(names: pa.Array) -> tuple[pa.Array, pa.Array]:
    """``(stem, extension)`` of file names that all have an extension."""
    parts = pc.split_pattern(names, ".", max_splits=1, reverse=True)
    flat = pc.list_flatten(parts)
    return (
        pc.take(flat, pa.array(np.arange(0, len(flat), 2))),
        pc.take(flat, pa.array(np.arange(1, len(flat), 2))),
    )


def _timestamps_ns(sec: pa.Array, frac: pa.Array) -> tuple[IntArray, BoolArray, BoolArray]:
    """Exact int64 ns from the integer and fraction digit strings; masks of bad ones."""
    sec_len = np.asarray(pc.utf8_length(sec).to_numpy(zero_copy_only=False))
    frac_len = np.asarray(pc.utf8_length(frac).to_numpy(zero_copy_only=False))
    too_big = sec_len > 10
    too_fine = frac_len > 9
    ok = ~(too_big | too_fine)
    secs = np.zeros(len(sec), dtype=np.int64)
    fracs = np.zeros(len(sec), dtype=np.int64)
    if ok.any():
        okm = pa.array(ok)
        secs[ok] = np.asarray(pc.cast(pc.filter(sec, okm), pa.int64()).to_numpy())
        padded = pc.utf8_rpad(pc.filter(frac, okm), width=9, padding="0")
        fracs[ok] = np.asarray(pc.cast(padded, pa.int64()).to_numpy())
    too_big |= ok & (secs > MAX_SEC)
    ns = np.where(too_big | too_fine, 0, secs) * np.int64(1_000_000_000) + fracs
    return ns.astype(np.int64), too_big, too_fine


def _places_listing(seqdir: Path) -> Listing:
    """The sequence's ``localization/places.lst``, read (or why it cannot be)."""
    listing_path = seqdir / "localization" / "places.lst"
    if listing_path.exists() and not listing_path.is_file():
        raise InputError(
            f"{listing_path} is not a regular file; it must be the COLD listing text file "
            "('<image> <room label>' lines)"
        )
    if not listing_path.is_file():
        raise InputError(
            f"{listing_path} not found; each SEQDIR must be one extracted COLD sequence "
            f"(e.g. seq1_cloudy1/) containing localization/places.lst{_inner_hint(seqdir)}"
        )
    return read_listing(listing_path)


def _read_records(
    listing: Listing, seqdir: Path, counts: Counter[str], *, skip_bad_lines: bool
) -> tuple[_Records, list[BadLine]]:
    """The records of a listing with a pose each, and the bad lines skipped.

    Counts ``blank_lines``, ``lines``, ``duplicate_images_skipped`` and ``yaw_wrapped``.

    Raises:
        InputError: a listed path leaves the sequence, or a line is bad (unless
            ``skip_bad_lines``).
    """
    path = str(listing.path)
    blank = listing.blank_mask()
    counts["blank_lines"] = int(blank.sum())
    keep = pa.array(~blank)
    lines = pc.filter(listing.lines, keep)
    numbers = listing.numbers[~blank]
    counts["lines"] = len(lines)
    matched = as_mask(pc.match_substring_regex(lines, _LISTING_RE))
    bad_rows = np.flatnonzero(~matched)
    if len(bad_rows):
        # Image names are data: an absolute or escaping path is refused outright (never
        # skipped); valid COLD names have no directory part at all.
        texts = [str(lines[int(i)].as_py()) for i in bad_rows]
        first = pa.array([(t.split() or [""])[0] for t in texts], type=pa.string())
        check_relative_paths(first, numbers[bad_rows], source=listing.path, root=seqdir)
    bad: list[BadLine] = [
        BadLine(path, int(numbers[i]), listing.text(int(numbers[i]) - 1),
                _bad_reason(str(lines[int(i)].as_py())))
        for i in bad_rows
    ]  # fmt: skip
    rows = np.flatnonzero(matched)
    # Validated lines: split instead of capturing (several times faster than RE2 groups).
    names, labels = split_fields(pc.filter(lines, pa.array(matched)), 2)
    stems, _ext = _rsplit_ext(names)
    t_part, x_part, y_part, a_part = split_fields(stems, 4, sep="_")
    sec, frac = split_fields(pc.utf8_slice_codeunits(t_part, 1), 2, sep=".")
    ns, too_big, too_fine = _timestamps_ns(sec, frac)
    x = to_float(pc.utf8_slice_codeunits(x_part, 1))
    y = to_float(pc.utf8_slice_codeunits(y_part, 1))
    a = to_float(pc.utf8_slice_codeunits(a_part, 1))
    nonfinite = ~(np.isfinite(x) & np.isfinite(y) & np.isfinite(a))
    for flag, reason in (
        (too_big, "timestamp out of range"),
        (too_fine, "timestamp has more than 9 decimals (finer than 1 ns)"),
        (nonfinite & ~too_big & ~too_fine, "number out of range"),
    ):
        for j in np.flatnonzero(flag):
            ln = int(numbers[rows[j]])
            bad.append(BadLine(path, ln, listing.text(ln - 1), reason))
    good = ~(too_big | too_fine | nonfinite)
    dup = duplicate_mask(names) & good
    if dup.any():
        bad += _repeats(listing, names, numbers[rows], dup)
        good &= ~dup
    bad.sort(key=lambda b: b.line)
    skipped = list(raise_or_skip(bad, skip=skip_bad_lines, what="'<image> <room label>'"))
    if dup.any():
        counts["duplicate_images_skipped"] = int(dup.sum())

    g = pa.array(good)
    a = a[good]
    # Wrap only what is outside (-pi, pi]: in-range values stay bit-exact.
    out = (a <= -np.pi) | (a > np.pi)
    if out.any():
        from labeltools.geometry import wrap_angle

        a = a.copy()
        a[out] = wrap_angle(a[out])
        counts["yaw_wrapped"] = int(out.sum())
    records = _Records(
        names=pc.filter(names, g),
        stems=pc.filter(stems, g),
        labels=pc.filter(labels, g),
        ns=ns[good],
        x=x[good],
        y=y[good],
        yaw=a,
        line=numbers[rows][good],
    )
    return records, skipped


def _repeats(listing: Listing, names: pa.Array, line: IntArray, dup: BoolArray) -> list[BadLine]:
    """A bad line for each repeat of an image name (``dup``), naming the first listing."""
    first_line: dict[str, int] = {}
    name_list = names.to_pylist()
    for k, nm in enumerate(name_list):
        first_line.setdefault(str(nm), int(line[k]))
    out = []
    for j in np.flatnonzero(dup):
        ln = int(line[j])
        out.append(
            BadLine(
                str(listing.path), ln, listing.text(ln - 1),
                f"image listed again (first at line {first_line[str(name_list[j])]})",
            )
        )  # fmt: skip
    return out


def _check_images(
    seqdir: Path,
    camdir: Path,
    rec: _Records,
    listing: Path,
    counts: Counter[str],
    ex: dict[str, list[str]],
) -> tuple[BoolArray, tuple[int, str] | None]:
    """Which listed images are in ``camdir``, and the first missing one ``(line, name)``.

    Counts (with examples) ``images_missing`` and ``images_unlisted``.

    Raises:
        InputError: the camera folder's name is not UTF-8, or a listed image is a link
            to a file outside the sequence.
    """
    names = rec.names
    check_utf8_path(camdir.resolve(), what="camera folder")
    # One listing of the folder; links to files outside the tree are refused (a linked
    # tree or std_cam/ folder is fine: the resolved sequence and its folders are roots).
    roots = [seqdir, *_subfolders(seqdir)]
    scan = scan_dir(camdir, roots=roots)
    on_disk = scan.names
    if scan.outside:
        name_list = names.to_pylist()
        for k, nm in enumerate(name_list):
            if nm in scan.outside:
                raise link_error(
                    camdir / str(nm), scan.outside[str(nm)],
                    where=f"{listing}:{int(rec.line[k])}", tree=seqdir,
                )  # fmt: skip
    exists = as_mask(pc.is_in(names, value_set=pa.array(on_disk, type=pa.string())))
    counts["images_missing"] = int((~exists).sum())
    first_missing: tuple[int, str] | None = None
    if counts["images_missing"]:
        missing = pc.filter(names, pa.array(~exists)).to_pylist()
        ex["images_missing"] = list(examples(f"{seqdir.name}/{camdir.name}/{v}" for v in missing))
        first_missing = (int(rec.line[np.flatnonzero(~exists)[0]]), str(missing[0]))
    unlisted: list[str] = []
    if on_disk:
        listed = as_mask(pc.is_in(pa.array(on_disk, type=pa.string()), value_set=names))
        unlisted = [on_disk[i] for i in np.flatnonzero(~listed)]
    counts["images_unlisted"] = len(unlisted)
    if unlisted:
        ex["images_unlisted"] = list(examples(unlisted))
    return exists, first_missing


def _parse_sequence(
    seqdir: Path,
    sequence: str,
    *,
    camera: Camera,
    skip_bad_lines: bool,
) -> _SeqResult:
    listing = _places_listing(seqdir)
    counts: Counter[str] = Counter()
    ex: dict[str, list[str]] = {}
    rec, skipped = _read_records(listing, seqdir, counts, skip_bad_lines=skip_bad_lines)
    camdir = seqdir / f"{camera}_cam"
    exists, first_missing = _check_images(seqdir, camdir, rec, listing.path, counts, ex)
    x, y, a, ns = rec.x, rec.y, rec.yaw, rec.ns
    n = len(rec.names)
    repeated = np.zeros(n, dtype=bool)
    if n > 1:
        repeated[1:] = (x[1:] == x[:-1]) & (y[1:] == y[:-1]) & (a[1:] == a[:-1])
    counts["poses_repeated"] = int(repeated.sum())
    if n > 1:
        counts["timestamps_not_increasing"] = int(np.sum(ns[1:] <= ns[:-1]))

    prefix = str(camdir.resolve()) + os.sep
    frame_ids = pc.binary_join_element_wise(pa.scalar(sequence + "/"), rec.stems, "")
    image_paths = pc.binary_join_element_wise(pa.scalar(prefix), rec.names, "")
    columns: dict[str, Any] = {
        "frame_id": frame_ids,
        "timestamp_ns": ns,
        "image_path": image_paths,
        "x": x,
        "y": y,
        "yaw": a,
        "room": rec.labels,
        "image_exists": exists,
        "pose_repeated": repeated,
    }
    return _SeqResult(columns, n, counts, ex, skipped, listing.path, first_missing)


def _subfolders(folder: Path) -> list[Path]:
    """The folders directly inside ``folder`` (std_cam/, omni_cam/, ...; links followed)."""
    try:
        return [c for c in folder.iterdir() if c.is_dir()]
    except OSError:
        return []


def _inner_hint(folder: Path) -> str:
    """A hint naming sequences found below ``folder`` (a lab or part folder was passed)."""
    try:
        inner = sorted(
            str(p.parent.parent) for p in folder.glob("*/localization/places.lst")
        ) or sorted(str(p.parent.parent) for p in folder.glob("*/*/localization/places.lst"))
    except OSError:
        return ""
    if not inner:
        return ""
    more = f" and {len(inner) - 2} more" if len(inner) > 2 else ""
    return f"; {folder} holds sequences, pass them instead: {' '.join(inner[:2])}{more}"


def _why_empty(r: _SeqResult) -> str:
    """Why a sequence gave no frames, naming its listing and the fix."""
    if not r.counts["lines"]:
        return (
            f"{r.listing}: no records (the file is empty or holds only blank lines), so there "
            "are no frames to import; is this the right localization/places.lst? It needs one "
            "'<image> <room label>' line per image"
        )
    first = f" (first: {r.skipped[0]})" if r.skipped else ""
    return (
        f"{r.listing}: all {r.counts['lines']} record line(s) are bad and were skipped "
        f"(skip_bad_lines=True){first}, so there are no frames to import; fix the file"
    )


def _as_paths(paths: Sequence[PathLike] | PathLike) -> list[Path]:
    if isinstance(paths, str | os.PathLike):
        return [Path(paths)]
    return [Path(p) for p in paths]


# ----------------------------------------------------------------------------- parsing


@dataclasses.dataclass(frozen=True)
class _Parsed:
    """The sequences of one import, each parsed on its own."""

    infos: list[SequenceName]
    results: list[tuple[str, _SeqResult]]
    """``(sequence name, result)`` in the order given."""
    warnings: list[str]


def _parse_sequences(
    dirs: list[Path], opts: ColdOptions, parallel: ParallelOptions | None = None
) -> _Parsed:
    """Name every sequence directory (in the order given), then parse each on its own:
    one after another, or one task per sequence on ``parallel``'s workers."""
    infos: list[SequenceName] = []
    warnings: list[str] = []
    seen: dict[str, Path] = {}
    for d in dirs:
        check_input_dir(
            d, what="an extracted COLD sequence directory", example="COLD/freiburg/seq1_cloudy1/"
        )
        check_utf8_path(d.resolve(), what="sequence directory")
        info = sequence_info(d, lab=opts.lab, part=opts.part)
        seq = info.name
        if seq in seen:
            raise InputError(
                f"{d} and {seen[seq]} are both sequence {seq}; import each sequence once"
            )
        seen[seq] = d
        if info.lab_from_unknown_dir is not None:
            warnings.append(unknown_lab_warning(d, info))
        infos.append(info)
    kwargs: dict[str, Any] = {"camera": opts.camera, "skip_bad_lines": opts.skip_bad_lines}
    if parallel is None or (parallel.workers == 1 and parallel.cluster is None):
        parsed = [_parse_sequence(d, i.name, **kwargs) for d, i in zip(dirs, infos, strict=True)]
    else:
        from labeltools._parallel import Task, run_tasks

        tasks = [Task(str(d), (d, i.name), kwargs) for d, i in zip(dirs, infos, strict=True)]
        outcomes = run_tasks(_parse_sequence, tasks, options=parallel)
        parsed = [o.result for o in outcomes if o.result is not None]
    results = [(i.name, r) for i, r in zip(infos, parsed, strict=True)]
    return _Parsed(infos, results, warnings)


def _require_images(results: list[tuple[str, _SeqResult]], camera: Camera, missing: int) -> None:
    """Raise for the first listed image missing on disk (``require_images=True``)."""
    r = next(r for _, r in results if r.first_missing is not None)
    assert r.first_missing is not None
    line, image = r.first_missing
    raise InputError(
        f"{r.listing}:{line}: image {quote(image, 80)} is missing on disk (not in "
        f"{r.listing.parent.parent / f'{camera}_cam'}; {missing} listed "
        "image(s) missing on disk in all); fix the tree, or drop require_images=True "
        "to import them flagged image_exists=false"
    )


def _frames(
    results: list[tuple[str, _SeqResult]], counts: Counter[str], ex: dict[str, list[str]]
) -> pd.DataFrame:
    """The frames of every sequence in one table; counts ``rooms_unknown_category``."""
    import pandas as pd

    from labeltools.geometry import quat_from_yaw

    def cat(key: str) -> Any:
        parts = [r.columns[key] for _, r in results]
        if isinstance(parts[0], pa.Array | pa.ChunkedArray):
            return pa.chunked_array(parts, type=pa.string())
        return np.concatenate(parts)

    n = sum(r.n for _, r in results)
    yaw: FloatArray = cat("yaw")
    q = quat_from_yaw(yaw) if n else np.zeros((0, 4))
    room = categorical(cat("room"))
    parsed = [parse_room_label(str(v)) for v in room.categories]
    unknown = [str(v) for v, (c, _) in zip(room.categories, parsed, strict=True)
               if c not in ROOM_CATEGORIES]  # fmt: skip
    if unknown:
        counts["rooms_unknown_category"] = int(
            np.isin(room.codes, room.categories.get_indexer(pd.Index(unknown))).sum()
        )
        ex["rooms_unknown_category"] = unknown[:5]
    cat_names = sorted({c for c, _ in parsed})
    cat_codes = np.array([cat_names.index(c) for c, _ in parsed] or [0], dtype=np.int64)
    part_codes = np.array([{"A": 0, "B": 1}.get(str(p), -1) for _, p in parsed] or [0])
    seq_codes = np.repeat(np.arange(len(results)), [r.n for _, r in results])
    return pd.DataFrame(
        {
            "frame_id": cat("frame_id").to_pandas(),
            "sequence": from_codes(seq_codes, [s for s, _ in results]),
            "timestamp_ns": cat("timestamp_ns").astype(np.int64),
            "image_path": cat("image_path").to_pandas(),
            **pose_columns(cat("x"), cat("y"), yaw, np.full(n, np.nan), q),
            "room": room,
            "room_category": from_codes(cat_codes[room.codes], cat_names),
            "room_part": from_codes(part_codes[room.codes], ["A", "B"]),
            "pose_source": constant_categorical(POSE_SOURCE, n),
            "image_exists": cat("image_exists").astype(bool),
            "pose_repeated": cat("pose_repeated").astype(bool),
        }
    )


def _parse(
    dirs: list[Path], opts: ColdOptions, parallel: ParallelOptions | None = None
) -> tuple[pd.DataFrame, ImportReport, _Parsed]:
    """:func:`parse_cold` on validated options; also returns the sequences parsed."""
    if not dirs:
        raise ParameterError("no COLD sequence directory given")
    parsed = _parse_sequences(dirs, opts, parallel)
    results = parsed.results
    counts: Counter[str] = Counter()
    ex: dict[str, list[str]] = {}
    skipped: list[BadLine] = []
    for _, r in results:
        counts.update(r.counts)
        for k, v in r.examples.items():
            ex.setdefault(k, []).extend(v)
        skipped.extend(r.skipped)
    counts["bad_lines_skipped"] = len(skipped) - counts["duplicate_images_skipped"]

    n = sum(r.n for _, r in results)
    if not n:
        raise InputError(_why_empty(results[0][1]))
    empty = [f"{seq}: {_why_empty(r)}" for seq, r in results if not r.n]
    if opts.require_images and counts["images_missing"]:
        _require_images(results, opts.camera, counts["images_missing"])
    frames = _frames(results, counts, ex)

    notes = [f"Camera: {opts.camera}_cam; poses from the image file names (metres, radians)."]
    for info, (_, r) in zip(parsed.infos, results, strict=True):
        note = part_note(info, r.columns["room"] if r.n else None)
        if note is not None:
            notes.append(note)
    if counts["images_missing"] == counts["lines"] and n:
        notes.append(f"No listed image was found in {opts.camera}_cam/ (listing-only tree?).")
    report = ImportReport(
        source="cold",
        inputs=tuple(str(d) for d in dirs),
        frames=n,
        counts={k: int(counts[k]) for k in _COUNTS},
        per_sequence={seq: r.n for seq, r in results},
        skipped=tuple(skipped),
        examples={k: tuple(v[:5]) for k, v in ex.items()},
        notes=tuple(notes),
        warnings=(*parsed.warnings, *empty),
    )
    return frames, report, parsed


def parse_cold(
    seqdirs: Sequence[PathLike] | PathLike,
    options: ColdOptions | None = None,
    *,
    parallel: ParallelOptions | None = None,
    **overrides: Unpack[ColdParams],
) -> tuple[pd.DataFrame, ImportReport]:
    """Parse one or more COLD sequence directories into a frames table (nothing written).

    Takes ``lab``, ``part``, ``camera``, ``require_images`` and ``skip_bad_lines``, in
    ``options`` or as keywords: :class:`ColdOptions` says what each does.

    Args:
        seqdirs: extracted COLD sequences, each with ``localization/places.lst``.
        options: the options (default: :class:`ColdOptions`' defaults; ``odometry`` is
            not used here).
        parallel: parse the sequences on worker processes or a Dask cluster, one task
            per sequence (:class:`~labeltools._parallel.ParallelOptions`; default: one
            after another in this process). The result is the same wherever they run.
        **overrides: fields of :class:`ColdOptions` but ``odometry``, put over ``options``.

    Returns:
        The frames (frames-schema columns plus ``room_category``, ``room_part``,
        ``image_exists``, ``pose_repeated``) and an :class:`ImportReport` with counts
        ``lines``, ``blank_lines``, ``bad_lines_skipped``, ``duplicate_images_skipped``,
        ``images_missing``, ``images_unlisted``, ``poses_repeated``,
        ``timestamps_not_increasing``, ``yaw_wrapped``, ``rooms_unknown_category``, and
        warnings for a lab taken from a folder name and for a sequence without frames.

    Raises:
        TypeError: a keyword it does not take (the message names those it does).
        InputError: a directory is missing or not a COLD sequence, a line is malformed
            (unless ``skip_bad_lines``), a listed image is a link leading out of the tree,
            images are missing with ``require_images``, or there are no frames at all.
        ParameterError: ``camera``, ``lab`` or ``part`` is not valid.
    """
    opts = resolved("parse_cold", ColdOptions, options, overrides, takes=_PARSED)
    frames, report, _ = _parse(_as_paths(seqdirs), opts, parallel)
    return frames, report


# ----------------------------------------------------------------------------- writing


def import_cold(
    seqdirs: Sequence[PathLike] | PathLike,
    out: PathLike,
    options: ColdOptions | None = None,
    *,
    parallel: ParallelOptions | None = None,
    **keywords: Unpack[ColdImportParams],
) -> Path:
    """Import COLD sequences into a new dataset at ``out``; return its path.

    Takes the options of :func:`parse_cold` (``parallel`` included) and ``odometry``, in
    ``options`` or as keywords, and the keywords of
    :class:`~labeltools.importers.WriteOptions` (``name``, ``overwrite``, ``on_report``,
    ``image_roots``).

    ``image_path`` values are absolute paths into the COLD tree (the images are not
    copied); move the tree and the dataset's image paths go stale. With ``image_roots``
    (``{"cold": "/data/COLD"}``) they are stored relative to that root instead
    (``@cold/...``), and a reader on another machine gives the root's folder there
    (:mod:`labeltools.image_roots`).
    """
    opts, write = import_options(ColdOptions, options, keywords, step="import_cold")
    dirs = _as_paths(seqdirs)
    frames, report, parsed = _parse(dirs, opts, parallel)
    inputs = [d / "localization" / "places.lst" for d in dirs]
    tables: dict[str, pd.DataFrame] = {}
    if opts.odometry:
        odo, report, tdfs = read_odometry(dirs, report, skip_bad_lines=opts.skip_bad_lines)
        inputs += tdfs
        tables[ODOMETRY_NAME] = odo
    extra: dict[str, Any] = {
        "source_dataset": "COLD (COsy Localization Database), Pronobis & Caputo, IJRR 2009",
        "parts": {i.name: i.part[-1] if i.part else None for i in parsed.infos},
        "image_paths": "absolute, into the imported COLD tree (images are not copied)",
        "pose": "planar robot pose from the image file name; z is null (no height in the "
        "listing); quaternion = rotation by yaw about +z (robot base frame)",
        "camera": f"{opts.camera}_cam",
    }
    unknown = {i.name: i.lab_from_unknown_dir for i in parsed.infos if i.lab_from_unknown_dir}
    if unknown:
        extra["labs_from_folder_names"] = unknown
    if tables:
        extra["tables"] = {ODOMETRY_NAME: "wheel odometry (poses schema) from odom_scans/odom.tdf"}
    step = ImportStep(
        step="import cold",
        name=write.name or "COLD " + ", ".join(report.per_sequence),
        parameters={"seqdirs": [str(d) for d in dirs], **dataclasses.asdict(opts)},
        inputs=inputs,
        trees=dirs,
        columns=COLUMN_DOCS,
        extra=extra,
        tables=tables,
    )
    return write_import(frames, report, out, step, write)
