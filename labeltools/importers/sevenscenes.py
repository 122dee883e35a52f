"""Import a Microsoft 7-Scenes scene (Shotton et al., CVPR 2013).

A scene directory (e.g. ``chess/``) holds ``seq-XX/`` folders with, per frame,
``frame-XXXXXX.color.png``, ``frame-XXXXXX.depth.png`` and ``frame-XXXXXX.pose.txt`` (a
4x4 camera-to-world matrix, whitespace/tab separated, CRLF allowed), plus ``TrainSplit.txt``
and ``TestSplit.txt`` listing ``sequenceN`` lines (``sequence1`` -> ``seq-01``).

Stored: position = the matrix's translation (camera centre in the world), orientation =
its rotation R_wc as a unit quaternion (qw >= 0), ``yaw`` = heading of the optical axis
(camera +z) about world z. The 7-Scenes world frame is the KinectFusion frame (roughly the
first camera's, y pointing down), so world z is **not** up and ``yaw`` is not a ground-plane
heading there; use the quaternion. Frames have no timestamps.
"""

from __future__ import annotations

import dataclasses
import re
from collections import Counter
from collections.abc import Sequence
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
    SceneSource,
    as_mask,
    categorical,
    check_input_dir,
    check_utf8_path,
    constant_categorical,
    examples,
    link_error,
    null_int64,
    pose_columns,
    raise_or_skip,
    read_listing,
    scan_dir,
    scene_report,
    scene_step,
    to_float,
    write_import,
)
from labeltools.importers._options import (
    SevenScenesImportParams,
    SevenScenesOptions,
    SevenScenesParams,
    import_options,
)
from labeltools.importers._report import BadLine, ImportReport

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.camera import OnboardCamera

__all__ = ["POSE_SOURCE", "SPLIT_FILES", "SevenScenesOptions", "import_7scenes", "parse_7scenes"]

POSE_SOURCE = "7scenes-pose"

#: Split name -> split file name.
SPLIT_FILES: dict[str, str] = {"train": "TrainSplit.txt", "test": "TestSplit.txt"}

#: Rotation blocks further than this from orthonormal (max |RᵀR - I|) are projected onto
#: the nearest rotation and counted; further than ``_ROT_BAD`` they are bad records.
ROT_TOLERANCE = 1e-5
_ROT_BAD = 1e-2

_SEQ_DIR = re.compile(r"^seq-(\d+)$")
_POSE_FILE = re.compile(r"^frame-(\d+)\.pose\.txt$")
_SPLIT_LINE = r"^[ \t]*[Ss]equence[ \t]*(?P<n>\d+)[ \t]*$"

COLUMN_DOCS: dict[str, str] = {
    "image_exists": "whether frame-XXXXXX.color.png was found next to the pose file",
    "rotation_orthonormalized": "the pose's rotation block was not orthonormal (max |R^T R - I| "
    f"> {ROT_TOLERANCE:g}) and was projected onto the nearest rotation",
}

# The report's counts, in the order the summary gives them.
_COUNTS = (
    "lines", "bad_lines_skipped", "images_missing", "rotations_orthonormalized",
    "sequences_missing", "sequences_unsplit",
)  # fmt: skip

_SCENE = SceneSource(
    step="import 7scenes",
    title="7-Scenes",
    source="Microsoft 7-Scenes (Shotton et al., CVPR 2013)",
    columns=COLUMN_DOCS,
    facts={
        "image_paths": "absolute, to frame-XXXXXX.color.png in the scene tree (not copied)",
        "pose": "camera-to-world 4x4 from frame-XXXXXX.pose.txt; camera looks along +z",
        "world_up": "not z: the KinectFusion world frame has y roughly down; yaw is the "
        "optical axis heading about world z and not a ground-plane heading",
    },
)


def _read_splits(root: Path, *, bad: list[BadLine]) -> tuple[dict[str, str], dict[str, Path]]:
    """``{seq-XX: split}`` from the split files present, and the files read."""
    assigned: dict[str, str] = {}
    where: dict[str, str] = {}
    files: dict[str, Path] = {}
    for split, fname in SPLIT_FILES.items():
        path = root / fname
        if not path.is_file():
            continue
        files[split] = path
        listing = read_listing(path)
        blank = listing.blank_mask()
        lines = pc.filter(listing.lines, pa.array(~blank))
        numbers = listing.numbers[~blank]
        m = pc.extract_regex(lines, _SPLIT_LINE)
        ok = as_mask(pc.is_valid(m))
        for i in np.flatnonzero(~ok):
            bad.append(
                BadLine(str(path), int(numbers[i]), str(lines[int(i)].as_py()),
                        "expected a sequence name such as 'sequence1'")
            )  # fmt: skip
        nums = pc.filter(m, pa.array(ok)).field("n").to_pylist()
        for ln, num in zip(numbers[ok], nums, strict=True):
            seq = f"seq-{int(num):02d}"
            here = f"{path}:{int(ln)}"
            if seq in assigned:
                if assigned[seq] != split:
                    raise InputError(
                        f"{here}: {seq} is in both the {assigned[seq]} split ({where[seq]}) "
                        f"and the {split} split; a sequence belongs to one split"
                    )
                continue
            assigned[seq] = split
            where[seq] = here
    return assigned, files


def _read_text(f: Path, *, bad: list[BadLine]) -> str | None:
    """The text of a pose file, or ``None`` (and a bad record) when it is not text."""
    try:
        raw = f.read_bytes()
    except OSError as exc:
        raise InputError(f"{f} cannot be read: {exc.strerror or exc}") from exc
    nul = raw.find(b"\x00")
    try:
        if nul >= 0:
            raise ValueError(f"contains a NUL byte (offset {nul})")
        return raw.decode("utf-8-sig")
    except (UnicodeDecodeError, ValueError) as exc:
        at = exc.start if isinstance(exc, UnicodeDecodeError) else nul
        line = raw.count(b"\n", 0, at) + 1
        text = raw.splitlines()[line - 1].decode("utf-8", "replace") if raw else ""
        why = str(exc) if nul >= 0 else f"not UTF-8 text (byte {raw[at]:#04x} at offset {at})"
        bad.append(BadLine(str(f), line, text, f"{why}; not a text pose file"))
        return None


def _read_poses(files: list[Path], *, bad: list[BadLine]) -> tuple[FloatArray, BoolArray]:
    """(N, 4, 4) matrices of the pose files and a mask of the usable ones."""
    read = [_read_text(f, bad=bad) for f in files]
    texts = [t if t is not None else "" for t in read]
    n = len(files)
    if not n:
        return np.zeros((0, 4, 4)), np.zeros(0, dtype=bool)
    tokens = pc.ascii_split_whitespace(pc.ascii_trim_whitespace(pa.array(texts, type=pa.string())))
    lens = np.asarray(pc.list_value_length(tokens).to_numpy(zero_copy_only=False), dtype=np.int64)
    empty = as_mask(pc.equal(pc.utf8_trim_whitespace(pa.array(texts, type=pa.string())), ""))
    lens[empty] = 0
    good = lens == 16
    unreadable = np.array([t is None for t in read], dtype=bool)
    for i in np.flatnonzero(~good & ~unreadable):
        what = "found an empty file" if empty[i] else f"found {int(lens[i])} value(s)"
        bad.append(
            BadLine(str(files[i]), 1, _line(texts[i], 1),
                    f"expected a 4x4 matrix (16 numbers), {what}")
        )  # fmt: skip
    good &= ~unreadable
    mats = np.full((n, 16), np.nan)
    if good.any():
        flat = pc.list_flatten(pc.filter(tokens, pa.array(good)))
        isnum = as_mask(pc.match_substring_regex(flat, rf"^{NUMBER}$"))
        vals = np.full(len(flat), np.nan)
        vals[isnum] = to_float(pc.filter(flat, pa.array(isnum)))
        mats[good] = vals.reshape(-1, 16)
        per_file = np.zeros(n, dtype=bool)
        per_file[good] = ~isnum.reshape(-1, 16).all(axis=1)
        for i in np.flatnonzero(per_file):
            ln, text = _first_non_number(texts[i])
            bad.append(BadLine(str(files[i]), ln, text, "not a number (nan/inf?)"))
        good &= ~per_file
    finite = np.isfinite(mats).all(axis=1)
    for i in np.flatnonzero(good & ~finite):
        row = int(np.flatnonzero(~np.isfinite(mats[i]))[0]) // 4 + 1
        ln, text = _row_line(texts[i], row)
        bad.append(BadLine(str(files[i]), ln, text, "number out of range (overflows a float)"))
    good &= finite
    m = mats.reshape(n, 4, 4)
    last_ok = np.abs(m[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])).max(axis=1) < 1e-6
    for i in np.flatnonzero(good & ~last_ok):
        ln, text = _row_line(texts[i], 4)
        bad.append(BadLine(str(files[i]), ln, text, "last row is not 0 0 0 1"))
    good &= last_ok
    return m, good


def _line(text: str, n: int) -> str:
    lines = text.splitlines()
    return lines[n - 1] if len(lines) >= n else ""


def _row_line(text: str, row: int) -> tuple[int, str]:
    """1-based line number and text of the ``row``-th non-blank line of a pose file."""
    k = 0
    for ln, line in enumerate(text.splitlines(), 1):
        if line.strip():
            k += 1
            if k == row:
                return ln, line
    return 1, _line(text, 1)


def _first_non_number(text: str) -> tuple[int, str]:
    for ln, line in enumerate(text.splitlines(), 1):
        if any(not re.fullmatch(NUMBER, t) for t in line.split()):
            return ln, line
    return 1, text[:200]


def _all_skipped(root: Path, n_files: int, skipped: tuple[BadLine, ...]) -> str:
    first = f" (first: {skipped[0]})" if skipped else ""
    return (
        f"{root}: all {n_files} pose file(s) are bad and were skipped (skip_bad_lines=True)"
        f"{first}, so there are no frames to import; fix the files"
    )


def _seq_dirs(root: Path) -> list[Path]:
    """The scene's ``seq-XX/`` folders, in sequence order."""
    seq_dirs = sorted(
        (d for d in root.iterdir() if d.is_dir() and _SEQ_DIR.match(d.name)),
        key=lambda d: int(_SEQ_DIR.match(d.name).group(1)),  # type: ignore[union-attr]
    )
    if not seq_dirs:
        raise InputError(
            f"{root} has no seq-XX/ folders; is this an extracted 7-Scenes scene "
            "(unzip the seq-XX.zip files inside the scene's zip)?"
        )
    return seq_dirs


@dataclasses.dataclass(frozen=True)
class _PoseFiles:
    """Every ``frame-XXXXXX.pose.txt`` of a scene, sequence by sequence."""

    files: list[Path]
    seq: list[str]
    stem: list[str]
    """``frame-XXXXXX``."""
    exists: list[bool]
    """Whether ``<stem>.color.png`` is next to the pose file."""


def _pose_files(root: Path, seq_dirs: Sequence[Path]) -> _PoseFiles:
    """The pose files of every sequence folder (one listing of each folder).

    Raises:
        InputError: a folder name is not UTF-8, or a pose or image file is a link to a
            file outside the scene.
    """
    found = _PoseFiles([], [], [], [])
    for d in seq_dirs:
        check_utf8_path(d.resolve(), what="sequence directory")
        # A linked seq-XX/ folder is fine; a pose or image file linked out of the tree is not.
        scan = scan_dir(d, roots=[root, *seq_dirs], images_only=False)
        have = set(scan.names)
        for name in scan.names:
            m = _POSE_FILE.match(name)
            if not m:
                continue
            stem = f"frame-{m.group(1)}"
            for linked in (name, f"{stem}.color.png"):
                if linked in scan.outside:
                    raise link_error(d / linked, scan.outside[linked], where=None, tree=root)
            found.files.append(d / name)
            found.seq.append(d.name)
            found.stem.append(stem)
            found.exists.append(f"{stem}.color.png" in have)
    if not found.files:
        raise InputError(
            f"{root}: its seq-XX/ folders ({', '.join(d.name for d in seq_dirs[:3])}"
            f"{', ...' if len(seq_dirs) > 3 else ''}) hold no frame-XXXXXX.pose.txt files, so "
            "there are no frames to import; unzip each seq-XX.zip inside its folder"
        )
    return found


def _rotations(
    mats: FloatArray, idx: IntArray, files: list[Path], *, skip_bad_lines: bool
) -> tuple[IntArray, FloatArray, FloatArray, tuple[BadLine, ...]]:
    """The poses ``mats`` (of the files ``idx``) whose rotation block is a rotation.

    Returns ``(idx, rotation blocks, orthonormality errors, skipped)`` of those kept; a
    block that is no rotation (not orthonormal, or a reflection) makes its pose file a bad
    record (raised unless ``skip_bad_lines``).
    """
    n = len(idx)
    rot = mats[:, :3, :3]
    err = (
        np.abs(np.einsum("nji,njk->nik", rot, rot) - np.eye(3)).max(axis=(1, 2))
        if n
        else np.zeros(0)
    )
    det = np.linalg.det(rot) if n else np.zeros(0)
    not_rot = (err > _ROT_BAD) | (det <= 0)
    if not not_rot.any():
        return idx, rot, err, ()
    extra_bad = [
        BadLine(str(files[idx[j]]), 1, _line(files[idx[j]].read_text(), 1),
                "rotation block is not a rotation (not orthonormal or a reflection)")
        for j in np.flatnonzero(not_rot)
    ]  # fmt: skip
    skipped = raise_or_skip(extra_bad, skip=skip_bad_lines, what="a 4x4 pose")
    keep = ~not_rot
    return idx[keep], rot[keep], err[keep], skipped


def _split_counts(
    seq_dirs: list[Path],
    assigned: dict[str, str],
    split_files: dict[str, Path],
    counts: Counter[str],
    ex: dict[str, tuple[str, ...]],
) -> None:
    """Count sequences listed but not on disk, and on disk but in no split file."""
    on_disk = {d.name for d in seq_dirs}
    missing_seqs = sorted(s for s in assigned if s not in on_disk)
    counts["sequences_missing"] = len(missing_seqs)
    if missing_seqs:
        ex["sequences_missing"] = examples(missing_seqs)
    unsplit = [d.name for d in seq_dirs if d.name not in assigned] if split_files else []
    counts["sequences_unsplit"] = len(unsplit)
    if unsplit:
        ex["sequences_unsplit"] = examples(unsplit)


def _parse(root: Path, opts: SevenScenesOptions) -> tuple[pd.DataFrame, ImportReport]:
    """:func:`parse_7scenes` on validated options."""
    import pandas as pd

    from labeltools.geometry import quat_from_matrix, wrap_angle

    check_input_dir(root, what="a 7-Scenes scene directory", example="chess/")
    root_abs = root.resolve()
    check_utf8_path(root_abs, what="scene directory")
    bad: list[BadLine] = []
    assigned, split_files = _read_splits(root, bad=bad)
    seq_dirs = _seq_dirs(root)
    counts: Counter[str] = Counter()
    ex: dict[str, tuple[str, ...]] = {}
    _split_counts(seq_dirs, assigned, split_files, counts, ex)
    poses = _pose_files(root, seq_dirs)
    counts["lines"] = len(poses.files)
    mats, good = _read_poses(poses.files, bad=bad)
    bad.sort(key=lambda b: (b.path, b.line))
    skipped = raise_or_skip(
        bad, skip=opts.skip_bad_lines, what="'sequenceN' split lines and 4x4 pose matrices"
    )
    counts["bad_lines_skipped"] = len(skipped)
    idx = np.flatnonzero(good)
    if not len(idx):
        raise InputError(_all_skipped(root, len(poses.files), skipped))
    idx, rot, err, more = _rotations(
        mats[idx], idx, poses.files, skip_bad_lines=opts.skip_bad_lines
    )
    if more:
        skipped = (*skipped, *more)
        counts["bad_lines_skipped"] = len(skipped)
        if not len(idx):
            raise InputError(_all_skipped(root, len(poses.files), skipped))
    mats = mats[idx]
    n = len(idx)
    fix = err > ROT_TOLERANCE
    if fix.any():
        u, _, vt = np.linalg.svd(rot[fix])
        rot = rot.copy()
        rot[fix] = u @ vt
    counts["rotations_orthonormalized"] = int(fix.sum())
    q = quat_from_matrix(rot) if n else np.zeros((0, 4))
    yaw = wrap_angle(np.arctan2(rot[:, 1, 2], rot[:, 0, 2])) if n else np.zeros(0)
    seq_arr = np.asarray(poses.seq, dtype=object)[idx] if n else np.array([], dtype=object)
    stem_arr = np.asarray(poses.stem, dtype=object)[idx] if n else np.array([], dtype=object)
    exist_arr = np.asarray(poses.exists, dtype=bool)[idx] if n else np.zeros(0, dtype=bool)
    counts["images_missing"] = int((~exist_arr).sum())
    if counts["images_missing"]:
        ex["images_missing"] = examples(
            f"{s}/{t}.color.png"
            for s, t in zip(seq_arr[~exist_arr], stem_arr[~exist_arr], strict=True)
        )
        if opts.require_images:
            first = int(np.flatnonzero(~exist_arr)[0])
            pose = root / str(seq_arr[first]) / f"{stem_arr[first]}.pose.txt"
            raise InputError(
                f"{pose}: no {stem_arr[first]}.color.png next to it ({counts['images_missing']} "
                f"pose file(s) have no .color.png next to them, e.g. "
                f"{', '.join(ex['images_missing'][:3])}); fix the tree, or drop "
                "require_images=True to import them flagged image_exists=false"
            )
    frame_ids = [f"{s}/{t}" for s, t in zip(seq_arr, stem_arr, strict=True)]
    image_paths = [
        str(root_abs / s / f"{t}.color.png") for s, t in zip(seq_arr, stem_arr, strict=True)
    ]
    splits = [assigned.get(str(s)) for s in seq_arr]
    frames = pd.DataFrame(
        {
            "frame_id": frame_ids,
            "sequence": categorical(pa.array(seq_arr, type=pa.string())),
            "timestamp_ns": null_int64(n),
            "image_path": image_paths,
            **pose_columns(mats[:, 0, 3], mats[:, 1, 3], yaw, mats[:, 2, 3], q),
            "split": categorical(pa.array(splits, type=pa.string())),
            "pose_source": constant_categorical(POSE_SOURCE, n),
            "image_exists": exist_arr,
            "rotation_orthonormalized": fix,
        }
    )
    notes = [] if split_files else ["No TrainSplit.txt/TestSplit.txt: split is null."]
    notes.append("World frame is the KinectFusion frame (z not up): yaw is not a ground heading.")
    return frames, scene_report(
        frames, _SCENE, inputs=[*split_files.values(), *seq_dirs], counts=counts, keys=_COUNTS,
        splits=split_files, skipped=skipped, found=ex, notes=notes,
    )  # fmt: skip


def parse_7scenes(
    scenedir: PathLike,
    options: SevenScenesOptions | None = None,
    **overrides: Unpack[SevenScenesParams],
) -> tuple[pd.DataFrame, ImportReport]:
    """Parse a 7-Scenes scene directory into a frames table (nothing written).

    Every ``seq-XX/`` folder on disk is imported; ``split`` comes from ``TrainSplit.txt``
    / ``TestSplit.txt`` (null for a folder in neither file, counted). Sequences listed in a
    split file but absent on disk are counted, not an error (scenes are often extracted
    partly). Takes ``require_images`` and ``skip_bad_lines``, in ``options`` or as
    keywords: :class:`SevenScenesOptions` says what each does.

    Args:
        scenedir: the scene directory (e.g. ``chess/``).
        options: the options (default: :class:`SevenScenesOptions`' defaults).
        **overrides: fields of :class:`SevenScenesOptions`, put over ``options``.

    Returns:
        The frames (frames-schema columns plus ``image_exists`` and
        ``rotation_orthonormalized``) and an :class:`ImportReport` with counts ``lines``
        (pose files), ``bad_lines_skipped``, ``images_missing``,
        ``rotations_orthonormalized``, ``sequences_missing``, ``sequences_unsplit``.

    Raises:
        TypeError: a keyword it does not take (the message names those it does).
        InputError: no ``seq-XX`` folder, a malformed split line or pose file (unless
            ``skip_bad_lines``), a sequence in both splits, or missing images with
            ``require_images``.
    """
    opts = resolved("parse_7scenes", SevenScenesOptions, options, overrides)
    return _parse(Path(scenedir), opts)


#: The intrinsics the 7-Scenes page gives for its Kinect frames (640x480, principal point
#: (320, 240), focal length 585 px). Work on the RGB stream alone often uses 525 px instead:
#: give a camera file to ``sync``/``export --onboard-camera`` to override.
PUBLISHED_INTRINSICS = (640, 480, 585.0, 585.0, 320.0, 240.0)


def published_camera() -> OnboardCamera:
    """The 7-Scenes camera: the published intrinsics; the poses are the camera's own."""
    from labeltools.camera import Intrinsics, Mount, OnboardCamera

    return OnboardCamera(
        Intrinsics(*PUBLISHED_INTRINSICS),
        Mount.identity(),
        {"intrinsics": "7-Scenes published calibration", "mount": "poses are camera poses"},
    )


def import_7scenes(
    scenedir: PathLike,
    out: PathLike,
    options: SevenScenesOptions | None = None,
    **keywords: Unpack[SevenScenesImportParams],
) -> Path:
    """Import a 7-Scenes scene into a new dataset at ``out``; return its path.

    Takes the options of :func:`parse_7scenes`, in ``options`` or as keywords, and the
    keywords of :class:`~labeltools.importers.WriteOptions` (``name``, ``overwrite``,
    ``on_report``, ``image_roots``). ``image_path`` values are absolute paths to the
    ``.color.png`` files (not copied), or, with ``image_roots`` (``{"7scenes": ...}`` is not
    a name: use e.g. ``{"scenes": ...}``), ``@NAME/...`` paths relative to a named root.
    """
    opts, write = import_options(SevenScenesOptions, options, keywords, step="import_7scenes")
    frames, report = _parse(Path(scenedir), opts)
    step = scene_step(scenedir, report, opts, _SCENE, name=write.name, camera=published_camera())
    return write_import(frames, report, out, step, write)
