"""Import a Cambridge Landmarks scene (PoseNet, Kendall et al. 2015).

A scene directory (e.g. ``KingsCollege/``) holds ``dataset_train.txt`` and
``dataset_test.txt``: three header lines, then ``<image> X Y Z W P Q R`` per image, and
the images in ``seqN/`` folders (Street: ``img_*`` folders).

* ``X Y Z`` is the camera centre in the scene's SfM world frame (roughly metres).
* ``W P Q R`` is a w-first unit quaternion of the **world-to-camera** rotation R_cw
  (VisualSFM / NVM convention): a world point X maps to camera coordinates
  ``R_cw (X - C)``, and the camera looks along its +z axis.

Stored as labeltools stores every pose, body (here: camera) in world: position =
``X Y Z``; orientation = R_wc = R(WPQR)ᵀ as a unit quaternion with qw >= 0 (camera to
world); ``yaw`` = heading of the optical axis (camera +z expressed in the world) about
world z, which means something only where the scene's z is up (the up axis differs
between scenes). ``split`` comes from the file a line is in, ``sequence`` from the first
folder of the image path.

Quirks handled: non-unit quaternions are renormalised and flagged (``quat_renormalized``),
absurd positions (GreatCourt has a line at ~3e9 m) are flagged and excluded by default,
blank lines, CRLF and a missing final newline are fine.
"""

from __future__ import annotations

import dataclasses
import os
import posixpath
import re
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING, Unpack

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from labeltools._records import resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike
from labeltools.errors import InputError
from labeltools.importers._common import (
    NUMBER,
    DirScan,
    SceneSource,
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
    null_int64,
    pose_columns,
    raise_or_skip,
    read_listing,
    scan_dir,
    scene_report,
    scene_step,
    split_fields,
    to_float,
    write_import,
)
from labeltools.importers._options import (
    DEFAULT_MAX_ABS_POSITION,
    CambridgeImportParams,
    CambridgeOptions,
    CambridgeParams,
    import_options,
)
from labeltools.importers._report import BadLine, ImportReport, quote

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.camera import OnboardCamera

__all__ = [
    "DEFAULT_MAX_ABS_POSITION",
    "POSE_SOURCE",
    "QUAT_TOLERANCE",
    "SPLIT_FILES",
    "CambridgeOptions",
    "import_cambridge",
    "parse_cambridge",
]

POSE_SOURCE = "cambridge-txt"

#: Split name -> listing file name.
SPLIT_FILES: dict[str, str] = {"train": "dataset_train.txt", "test": "dataset_test.txt"}

#: Header lines before the records.
HEADER_LINES = 3

#: A quaternion whose norm is further than this from 1 is flagged ``quat_renormalized``.
#: The official files print 6 decimals, so genuine unit quaternions are within ~2e-6.
QUAT_TOLERANCE = 1e-5

_FIELDS = ("x", "y", "z", "w", "p", "q", "r")
_RECORD_RE = r"^[ \t]*[^\x00-\x20\x7f]+" + "".join(rf"[ \t]+{NUMBER}" for _ in _FIELDS) + r"[ \t]*$"

_RECORD = re.compile(_RECORD_RE)

COLUMN_DOCS: dict[str, str] = {
    "quat_renormalized": "the listed quaternion was not unit norm (|norm - 1| > "
    f"{QUAT_TOLERANCE:g}) and was renormalised",
    "position_absurd": "the listed camera centre is non-finite or beyond the absurd-position "
    "limit (only true when such frames were kept)",
}

# The report's counts, in the order the summary gives them.
_COUNTS = (
    "lines", "header_lines", "blank_lines", "bad_lines_skipped", "duplicate_images_skipped",
    "quat_renormalized", "positions_absurd_excluded", "positions_absurd_kept",
)  # fmt: skip

_SCENE = SceneSource(
    step="import cambridge",
    title="Cambridge Landmarks",
    source="Cambridge Landmarks (Kendall, Grimes, Cipolla, PoseNet, ICCV 2015)",
    columns=COLUMN_DOCS,
    facts={
        "image_paths": "absolute, into the scene directory (images are not copied)",
        "pose": "x y z = camera centre in the scene's SfM frame; quaternion = camera-to-"
        "world R_wc = R(WPQR)^T; the camera looks along its +z (OpenCV/VisualSFM)",
        "yaw": "heading of the optical axis about the scene's z; meaningful only where the "
        "scene's z is up",
    },
)


def _bad_reason(text: str) -> str:
    fields = text.split()
    if len(fields) != 8:
        return f"expected 8 fields '<image> X Y Z W P Q R', found {len(fields)}"
    for name, value in zip(("X", "Y", "Z", "W", "P", "Q", "R"), fields[1:], strict=True):
        if not re.fullmatch(NUMBER, value):
            return f"{name} is not a number"
    return "unreadable record"


@dataclasses.dataclass(frozen=True)
class _Split:
    """The well-formed records of one listing file."""

    path: Path
    split: str
    image: pa.Array
    numbers: IntArray
    vals: FloatArray
    """(n, 7): ``X Y Z W P Q R``."""
    texts: pa.Array


def _parse_split(path: Path, split: str, *, counts: Counter[str], bad: list[BadLine]) -> _Split:
    listing = read_listing(path)
    # Up to three header lines; a line that already reads as a record is not a header.
    n_head = 0
    for i in range(min(HEADER_LINES, len(listing))):
        if _RECORD.match(listing.text(i)):
            break
        n_head += 1
    counts["header_lines"] += n_head
    body = listing.lines[n_head:]
    numbers = listing.numbers[n_head:]
    trimmed = pc.utf8_trim_whitespace(body)
    blank = as_mask(pc.equal(trimmed, ""))
    counts["blank_lines"] += int(blank.sum())
    body = pc.filter(body, pa.array(~blank))
    numbers = numbers[~blank]
    counts["lines"] += len(body)
    ok = as_mask(pc.match_substring_regex(body, _RECORD_RE))
    for j in np.flatnonzero(~ok):
        text = str(body[int(j)].as_py())
        bad.append(BadLine(str(path), int(numbers[j]), text, _bad_reason(text)))
    good = pc.filter(body, pa.array(ok))
    numbers = numbers[ok]
    cols = split_fields(good, 8)
    images = cols[0]
    check_relative_paths(images, numbers, source=path, root=path.parent)
    images = _normalise_paths(images)
    vals = np.stack([to_float(c) for c in cols[1:]], axis=1) if len(good) else np.zeros((0, 7))
    return _Split(path=path, split=split, image=images, numbers=numbers, vals=vals, texts=good)


def _normalise_paths(paths: pa.Array) -> pa.Array:
    """Collapse ``.``/``..``/``//`` in the few paths that have them (already checked safe)."""
    odd = as_mask(pc.match_substring_regex(paths, r"(?:^|/)\.\.?(?:/|$)|//"))
    if not odd.any():
        return paths
    values = paths.to_pylist()
    for i in np.flatnonzero(odd):
        values[i] = posixpath.normpath(values[i])
    return pa.array(values, type=pa.string())


def _why_empty(
    paths: list[str],
    counts: Counter[str],
    skipped: tuple[BadLine, ...],
    absurd: BoolArray,
    ex: dict[str, tuple[str, ...]],
    *,
    max_abs_position: float,
) -> str:
    """Why a scene gave no frames, naming the listings and the fix."""
    files = " and ".join(paths)
    if not counts["lines"]:
        return (
            f"{files}: no records after the header (the list is empty), so there are no frames "
            "to import; is this the right scene? Each record is '<image> X Y Z W P Q R'"
        )
    if absurd.any():
        return (
            f"{files}: all {int(absurd.sum())} remaining frame(s) have absurd positions "
            f"(a |coordinate| above max_abs_position={max_abs_position:g} m, or not finite; "
            f"e.g. {', '.join(ex['positions_absurd_excluded'][:2])}), so there are no frames to "
            "import; raise that limit or pass keep_absurd=True"
        )
    first = f" (first: {skipped[0]})" if skipped else ""
    return (
        f"{files}: all {counts['lines']} record line(s) are bad and were skipped "
        f"(skip_bad_lines=True){first}, so there are no frames to import; fix the file(s)"
    )


def _cat_strings(parts: list[pa.Array]) -> pa.ChunkedArray:
    return pa.chunked_array(parts, type=pa.string())


@dataclasses.dataclass(frozen=True)
class _Listed:
    """Every well-formed record of a scene, train file first."""

    images: pa.Array
    stems: pa.Array
    """The image paths without extension: the frame ids (unique, readable, stable)."""
    numbers: IntArray
    vals: FloatArray
    file_of: IntArray
    """Index into ``paths`` / ``splits`` of the file each record is in."""
    paths: list[str]
    splits: list[str]
    texts: pa.Array

    def bad_at(self, i: int, reason: str) -> BadLine:
        return BadLine(
            self.paths[self.file_of[i]], int(self.numbers[i]), str(self.texts[i].as_py()), reason
        )


def _read_listings(
    present: dict[str, Path], *, counts: Counter[str], bad: list[BadLine]
) -> _Listed:
    parsed = [_parse_split(p, s, counts=counts, bad=bad) for s, p in present.items()]
    images = _cat_strings([p.image for p in parsed]).combine_chunks()
    return _Listed(
        images=images,
        stems=pc.replace_substring_regex(images, r"\.[A-Za-z0-9]+$", ""),
        numbers=np.concatenate([p.numbers for p in parsed]),
        vals=np.concatenate([p.vals for p in parsed]),
        file_of=np.repeat(np.arange(len(parsed)), [len(p.numbers) for p in parsed]),
        paths=[str(p.path) for p in parsed],
        splits=[str(p.split) for p in parsed],
        texts=_cat_strings([p.texts for p in parsed]).combine_chunks(),
    )


def _unusable(
    listed: _Listed, qnorm: FloatArray, counts: Counter[str], bad: list[BadLine]
) -> BoolArray:
    """Records with a zero quaternion or a repeated image (bad lines; the first is kept)."""
    zero_q = ~(np.isfinite(qnorm) & (qnorm > 1e-9))
    bad.extend(
        listed.bad_at(int(i), "quaternion W P Q R has zero or non-finite norm")
        for i in np.flatnonzero(zero_q)
    )
    stems = listed.stems
    dup = duplicate_mask(stems) & ~zero_q
    if dup.any():
        first: dict[str, int] = {}
        stem_list = [str(s) for s in stems.to_pylist()]
        for k, stem in enumerate(stem_list):
            first.setdefault(stem, k)
        for i in np.flatnonzero(dup):
            j = first[stem_list[int(i)]]
            where = f"{listed.paths[listed.file_of[j]]}:{listed.numbers[j]}"
            bad.append(listed.bad_at(int(i), f"image listed again (first at {where})"))
        counts["duplicate_images_skipped"] = int(dup.sum())
    return np.asarray(zero_q | dup, dtype=bool)


def _absurd(
    listed: _Listed,
    keep: BoolArray,
    opts: CambridgeOptions,
    counts: Counter[str],
    ex: dict[str, tuple[str, ...]],
) -> BoolArray:
    """Kept records with an absurd camera centre (counted, with examples)."""
    pos = listed.vals[:, :3]
    absurd = ~np.isfinite(pos).all(axis=1) | (np.abs(pos) > opts.max_abs_position).any(axis=1)
    absurd &= keep
    if absurd.any():
        key = "positions_absurd_kept" if opts.keep_absurd else "positions_absurd_excluded"
        counts[key] = int(absurd.sum())
        ex[key] = examples(
            f"{Path(listed.paths[listed.file_of[i]]).name}:{listed.numbers[i]} "
            f"({pos[i, 0]:g}, {pos[i, 1]:g}, {pos[i, 2]:g})"
            for i in np.flatnonzero(absurd)
        )
    return np.asarray(absurd, dtype=bool)


def _check_tree(
    root_abs: Path,
    rel: list[str],
    where: list[str],
    *,
    check_images: bool,
) -> list[str]:
    """Refuse listed files linked out of the scene (and, if asked, missing ones); notes.

    ``where`` is the ``file:line`` of each of ``rel``.
    """
    scans = _scan_folders(root_abs, rel)
    linked_out = any(scan.outside for scan in scans.values())
    for j, r in enumerate(rel if linked_out else ()):
        d, _, name = r.rpartition("/")
        target = scans[d].outside.get(name)
        if target is not None:
            raise link_error(root_abs / r, target, where=where[j], tree=root_abs)
    if not check_images:
        return ["Images were not checked on disk (pass check_images=True)."]
    on_disk = {d: set(scan.names) for d, scan in scans.items()}
    missing = [
        j for j, r in enumerate(rel) if r.rpartition("/")[2] not in on_disk[r.rpartition("/")[0]]
    ]
    if missing:
        m0 = missing[0]
        raise InputError(
            f"{where[m0]}: image {quote(rel[m0], 80)} is missing "
            f"under {root_abs} ({len(missing)} listed image(s) missing in all, e.g. "
            f"{', '.join(rel[j] for j in missing[:3])}); fix the tree or drop check_images=True"
        )
    return ["All listed images exist (check_images=True)."]


def _scan_folders(root: Path, rel: list[str]) -> dict[str, DirScan]:
    """One listing of every folder the image paths name (relative folder -> scan)."""
    folders = list(dict.fromkeys(r.rpartition("/")[0] for r in rel))
    # The scene and every folder it lists, resolved: a linked folder's files are inside.
    roots = [root, *(root / d for d in folders if d)]
    return {d: scan_dir(root / d if d else root, roots=roots, images_only=False) for d in folders}


def _present(root: Path) -> dict[str, Path]:
    """The listing file of each split the scene has."""
    check_input_dir(root, what="a Cambridge Landmarks scene directory", example="KingsCollege/")
    check_utf8_path(root.resolve(), what="scene directory")
    present = {s: root / f for s, f in SPLIT_FILES.items() if (root / f).is_file()}
    if not present:
        raise InputError(
            f"{root} has neither {' nor '.join(SPLIT_FILES.values())}; "
            "is this a Cambridge Landmarks scene directory?"
        )
    return present


def _parse(root: Path, opts: CambridgeOptions) -> tuple[pd.DataFrame, ImportReport]:
    """:func:`parse_cambridge` on validated options."""
    import pandas as pd

    from labeltools.geometry import quat_conjugate, quat_normalize, quat_to_matrix, wrap_angle

    present = _present(root)
    scene = root.resolve().name
    counts: Counter[str] = Counter()
    bad: list[BadLine] = []
    listed = _read_listings(present, counts=counts, bad=bad)
    qnorm = np.linalg.norm(listed.vals[:, 3:7], axis=1)
    keep = ~_unusable(listed, qnorm, counts, bad)
    bad.sort(key=lambda b: (b.path, b.line))
    skipped = raise_or_skip(bad, skip=opts.skip_bad_lines, what="'<image> X Y Z W P Q R'")
    counts["bad_lines_skipped"] = len(skipped) - counts["duplicate_images_skipped"]
    ex: dict[str, tuple[str, ...]] = {}
    absurd = _absurd(listed, keep, opts, counts, ex)
    if not opts.keep_absurd:
        keep &= ~absurd
    if not keep.any():
        raise InputError(
            _why_empty(
                listed.paths, counts, skipped, absurd, ex, max_abs_position=opts.max_abs_position
            )
        )
    k = pa.array(keep)
    images, stems = pc.filter(listed.images, k), pc.filter(listed.stems, k)
    vals, qnorm, absurd = listed.vals[keep], qnorm[keep], absurd[keep]
    file_of = listed.file_of[keep]
    numbers = listed.numbers[keep]
    n = len(images)

    renorm = np.abs(qnorm - 1.0) > QUAT_TOLERANCE
    counts["quat_renormalized"] = int(renorm.sum())
    if renorm.any():
        ex["quat_renormalized"] = examples(
            f"{v} (norm {qn:.6g})"
            for v, qn in zip(
                pc.filter(images, pa.array(renorm)).to_pylist(), qnorm[renorm], strict=True
            )
        )
    q_cw = vals[:, 3:7] / qnorm[:, None] if n else np.zeros((0, 4))
    q_wc: FloatArray = quat_normalize(quat_conjugate(q_cw)) if n else np.zeros((0, 4))
    r_wc = quat_to_matrix(q_wc) if n else np.zeros((0, 3, 3))
    axis = r_wc[:, :, 2]  # camera +z (optical axis) in world coordinates
    yaw = wrap_angle(np.arctan2(axis[:, 1], axis[:, 0])) if n else np.zeros(0)

    # Paths are normalised already, so the first folder is the text before the first '/'.
    heads = pc.split_pattern(images, "/", max_splits=1)
    has_dir = pc.equal(pc.list_value_length(heads), 2)
    seq = pc.if_else(has_dir, pc.list_element(heads, 0), pa.scalar(scene)) if n else images
    root_abs = root.resolve()
    image_paths = pc.binary_join_element_wise(pa.scalar(str(root_abs) + os.sep), images, "")
    if os.sep != "/":
        image_paths = pc.replace_substring(image_paths, "/", os.sep)

    rel = [str(v) for v in images.to_pylist()]
    where = [f"{listed.paths[f]}:{int(ln)}" for f, ln in zip(file_of, numbers, strict=True)]
    notes = _check_tree(root_abs, rel, where, check_images=opts.check_images)
    notes.append(
        "Orientation stored as camera-to-world (the files give world-to-camera); yaw is the "
        "optical axis heading about the scene's z, meaningful only where z is up."
    )
    frames = pd.DataFrame(
        {
            "frame_id": stems.to_pandas(),
            "sequence": categorical(seq),
            "timestamp_ns": null_int64(n),
            "image_path": image_paths.to_pandas(),
            **pose_columns(vals[:, 0], vals[:, 1], yaw, vals[:, 2], q_wc),
            "split": from_codes(file_of, listed.splits),
            "pose_source": constant_categorical(POSE_SOURCE, n),
            "quat_renormalized": renorm,
            "position_absurd": absurd,
        }
    )
    return frames, scene_report(
        frames, _SCENE, inputs=present.values(), counts=counts, keys=_COUNTS, splits=present,
        skipped=skipped, found=ex, notes=notes,
    )  # fmt: skip


def parse_cambridge(
    scenedir: PathLike,
    options: CambridgeOptions | None = None,
    **overrides: Unpack[CambridgeParams],
) -> tuple[pd.DataFrame, ImportReport]:
    """Parse a Cambridge Landmarks scene directory into a frames table (nothing written).

    Takes ``check_images``, ``keep_absurd``, ``max_abs_position`` and ``skip_bad_lines``,
    in ``options`` or as keywords: :class:`CambridgeOptions` says what each does.

    Args:
        scenedir: the scene directory with ``dataset_train.txt`` and/or ``dataset_test.txt``.
        options: the options (default: :class:`CambridgeOptions`' defaults).
        **overrides: fields of :class:`CambridgeOptions`, put over ``options``.

    Returns:
        The frames (frames-schema columns plus ``quat_renormalized`` and
        ``position_absurd``) and an :class:`ImportReport` with counts ``lines``,
        ``header_lines``, ``blank_lines``, ``bad_lines_skipped``,
        ``duplicate_images_skipped``, ``quat_renormalized``,
        ``positions_absurd_excluded`` / ``positions_absurd_kept``.

    Raises:
        TypeError: a keyword it does not take (the message names those it does).
        InputError: no listing file, a malformed line (unless ``skip_bad_lines``), a path
            that is absolute or climbs out of the scene, or (with ``check_images``) a
            missing image.
        ParameterError: ``max_abs_position`` is not a positive finite number.
    """
    opts = resolved("parse_cambridge", CambridgeOptions, options, overrides)
    return _parse(Path(scenedir), opts)


def _camera() -> OnboardCamera:
    from labeltools.camera import Mount, OnboardCamera

    # The listings give no intrinsics (the NVM reconstructions do, per image, not imported).
    return OnboardCamera(mount=Mount.identity(), source={"mount": "poses are camera poses"})


def import_cambridge(
    scenedir: PathLike,
    out: PathLike,
    options: CambridgeOptions | None = None,
    **keywords: Unpack[CambridgeImportParams],
) -> Path:
    """Import a Cambridge Landmarks scene into a new dataset at ``out``; return its path.

    Takes the options of :func:`parse_cambridge`, in ``options`` or as keywords, and the
    keywords of :class:`~labeltools.importers.WriteOptions` (``name``, ``overwrite``,
    ``on_report``, ``image_roots``). ``image_path`` values are absolute paths into the scene
    directory (images are not copied), or, with ``image_roots``
    (``{"cambridge": "/data/Cambridge"}``), ``@NAME/...`` paths relative to a named root.
    """
    opts, write = import_options(CambridgeOptions, options, keywords, step="import_cambridge")
    frames, report = _parse(Path(scenedir), opts)
    step = scene_step(scenedir, report, opts, _SCENE, name=write.name, camera=_camera())
    return write_import(frames, report, out, step, write)
