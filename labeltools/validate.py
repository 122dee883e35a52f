"""Check a dataset before training on it or publishing it: ``labeltools validate``.

:func:`validate_dataset` never stops at the first problem: it reads what it can and
returns a :class:`ValidationReport` listing every problem found, grouped by check:

- ``dataset``: schema and versions of ``frames.parquet`` (or of each part of a parts
  dataset, see :mod:`labeltools.parts`: rows and sha256 as the card lists them) and
  ``dataset.json`` (the card), and the sidecars (``zones.json``), as
  :func:`labeltools.read_dataset` checks them; ``card-counts``: the card's frame count
  disagrees with ``frames.parquet`` (one of them was edited by hand);
- ``image-missing``, ``image-corrupt``: every image exists, and its header is a valid
  PNG or JPEG header whose file is not truncated (the fast default, see
  :func:`check_image_header`), or, with ``full=True``, it decodes;
- ``split-overlap`` (a frame id in two splits), ``image-shared`` (one image file used by
  frames of two splits), ``split-name`` (a split value other than train/val/test);
- ``leakage``: only with ``min_gap_s``: the median time from a test frame to the nearest
  train frame of its sequence is below it.

The leakage figure itself (:func:`leakage`) is always computed and reported.
"""

from __future__ import annotations

import io
import json
import logging
import math
import os
import struct
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, get_args

import numpy as np

from labeltools._typing import PathLike
from labeltools.errors import InputError, LabeltoolsError, ParameterError

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.image_roots import ImageRoots

__all__ = [
    "ImageCheck",
    "Leakage",
    "Problem",
    "ValidationReport",
    "check_image_bytes",
    "check_image_header",
    "decode_image",
    "leakage",
    "sniff_format",
    "validate_dataset",
]

log = logging.getLogger(__name__)

Check: TypeAlias = Literal[
    "dataset",
    "card-counts",
    "image-missing",
    "image-corrupt",
    "split-overlap",
    "image-shared",
    "split-name",
    "leakage",
]
#: The order problems are listed in.
CHECKS: tuple[Check, ...] = get_args(Check)
_KNOWN_SPLITS = ("train", "val", "test")
_NS = 1_000_000_000


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a dataset."""

    check: Check
    message: str
    frame_id: str | None = None

    def to_json(self) -> dict[str, Any]:
        return {"check": self.check, "message": self.message, "frame_id": self.frame_id}


@dataclass(frozen=True)
class Leakage:
    """How close test frames are in time to train frames of the same sequence."""

    test_frames: int
    """Test frames with a timestamp."""
    near_train: int
    """Of those, frames whose sequence also has train frames (the median is over these)."""
    median_s: float | None
    """Median time from such a test frame to the nearest train frame; None if there is none."""
    min_s: float | None

    def text(self) -> str:
        if self.test_frames == 0:
            return "no timed test frames, so no leakage figure"
        if self.median_s is None:
            return (
                f"no test frame shares a sequence with a train frame ({self.test_frames:,} "
                "timed test frames): no leakage in time"
            )
        apart = self.test_frames - self.near_train
        rest = f"; {apart:,} test frame(s) in sequences without train frames" if apart else ""
        return (
            f"median time from a test frame to the nearest train frame of its sequence "
            f"{_fmt_s(self.median_s)} (closest {_fmt_s(self.min_s or 0.0)}, over "
            f"{self.near_train:,} test frames{rest})"
        )

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class ValidationReport:
    """What :func:`validate_dataset` found. ``ok`` is True when ``problems`` is empty."""

    root: Path
    frames: int | None
    """Rows of frames.parquet (None if it could not be read at all)."""
    full: bool
    images_checked: int
    image_sizes: Mapping[str, int]
    """``"WxH"`` -> number of images (from headers, or decoded images with ``full``)."""
    per_split: Mapping[str, int]
    unsplit: int
    sidecars: tuple[str, ...]
    leakage: Leakage | None
    problems: tuple[Problem, ...]
    seconds: float
    counts: Mapping[str, int] = field(default_factory=dict)
    """Check -> number of problems of that check."""
    image_folders: tuple[str, ...] = ()
    """Where images were looked for: the image folder (with its card's ``image_root``),
    then ``NAME=PATH`` of each named image root."""

    @property
    def ok(self) -> bool:
        return not self.problems

    def by_check(self) -> dict[str, list[Problem]]:
        out: dict[str, list[Problem]] = {}
        for p in self.problems:
            out.setdefault(p.check, []).append(p)
        return out

    def problem_summary(self) -> str:
        """``"2 image-missing, 1 image-corrupt"``."""
        return ", ".join(f"{n:,} {c}" for c, n in self.counts.items())

    def format(self, *, max_listed: int = 10) -> str:
        """The report as text: problems by check (at most ``max_listed`` each), then facts."""
        lines: list[str] = []
        head = f"validate: {self.root}"
        if self.ok:
            lines.append(f"{head}: OK")
        else:
            lines.append(f"{head}: {len(self.problems):,} problem(s) ({self.problem_summary()})")
            for check, items in self.by_check().items():
                lines.append(f"  {check} ({len(items):,}):")
                for p in items[:max_listed]:
                    lines.append(f"    - {p.message}")
                if len(items) > max_listed:
                    lines.append(f"    ... and {len(items) - max_listed:,} more")
        lines.extend("  " + s for s in self._facts())
        return "\n".join(lines)

    def _facts(self) -> list[str]:
        out: list[str] = []
        if self.frames is None:
            return ["frames.parquet could not be read: no image or split check was made"]
        splits = ", ".join(f"{k} {v:,}" for k, v in self.per_split.items())
        unsplit = f", {self.unsplit:,} without a split" if self.unsplit else ""
        out.append(f"frames: {self.frames:,}" + (f" ({splits}{unsplit})" if splits else ""))
        how = "decoded" if self.full else "header-checked (PNG/JPEG; --full decodes them)"
        sizes = ", ".join(
            f"{k}: {v:,}" for k, v in sorted(self.image_sizes.items(), key=lambda kv: -kv[1])[:5]
        )
        more = f", ... ({len(self.image_sizes)} sizes)" if len(self.image_sizes) > 5 else ""
        out.append(
            f"images: {self.images_checked:,} {how}" + (f"; sizes {sizes}{more}" if sizes else "")
        )
        if self.image_folders and (
            len(self.image_folders) > 1 or "image_root" in self.image_folders[0]
        ):
            out.append("images looked for in: " + "; ".join(self.image_folders))
        if self.sidecars:
            out.append("sidecars: " + ", ".join(self.sidecars))
        if self.per_split:
            out.append("leakage: " + (self.leakage.text() if self.leakage else "not computed"))
        else:
            out.append("splits: none (run `labeltools split`); no split or leakage check")
        out.append(f"checked in {self.seconds:.2f} s")
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "root": str(self.root),
            "ok": self.ok,
            "frames": self.frames,
            "full": self.full,
            "images_checked": self.images_checked,
            "image_sizes": dict(self.image_sizes),
            "per_split": dict(self.per_split),
            "unsplit": self.unsplit,
            "sidecars": list(self.sidecars),
            "image_folders": list(self.image_folders),
            "leakage": self.leakage.to_json() if self.leakage else None,
            "counts": dict(self.counts),
            "problems": [p.to_json() for p in self.problems],
            "seconds": self.seconds,
        }


# ----------------------------------------------------------------------------- images


@dataclass(frozen=True)
class ImageCheck:
    """The result of checking one image file."""

    ok: bool
    format: str | None = None
    """``"png"``, ``"jpeg"`` or None (not recognised from the header)."""
    width: int = 0
    height: int = 0
    reason: str = ""


_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_PNG_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
_JPEG_SOI = b"\xff\xd8\xff"
# Start-of-frame markers (baseline, progressive, lossless, arithmetic): they hold the size.
_JPEG_SOF = frozenset(
    {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
)
_JPEG_TAIL = 64


def sniff_format(head: bytes) -> str | None:
    """``"png"`` or ``"jpeg"`` from the first bytes of a file, else None."""
    if head.startswith(_PNG_SIG):
        return "png"
    if head.startswith(_JPEG_SOI):
        return "jpeg"
    return None


def check_image_header(path: PathLike) -> ImageCheck:
    """Check a PNG or JPEG file from its first and last bytes, without decoding it.

    PNG: the signature, an ``IHDR`` chunk with a non-zero size, bit depth and colour type
    the format allows, and the ``IEND`` chunk at the very end. JPEG: the start-of-image
    marker, the segment chain up to the start-of-frame segment (which holds the size)
    and the end-of-image marker within the last 64 bytes. So a file that is missing, is
    not an image, or was cut short (an interrupted copy) fails; damage inside the
    compressed pixel data passes (``full`` decoding finds that). Other formats return
    ``ok=True, format=None``: the caller decodes them instead.
    """
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return _check_stream(fh, os.fstat(fh.fileno()).st_size, suffix=p.suffix)
    except FileNotFoundError:
        return ImageCheck(ok=False, reason="does not exist")
    except OSError as exc:
        return ImageCheck(ok=False, reason=f"cannot be read ({exc.strerror or exc})")


def check_image_bytes(data: bytes, *, suffix: str = "") -> ImageCheck:
    """:func:`check_image_header` on an image already in memory (``suffix``: its file's)."""
    return _check_stream(io.BytesIO(data), len(data), suffix=suffix)


def _check_stream(fh: Any, size: int, *, suffix: str) -> ImageCheck:
    head = fh.read(33)
    kind = sniff_format(head)
    if kind is None:
        if suffix.lower() in _OTHER_SUFFIXES and head:
            return ImageCheck(ok=True)
        return ImageCheck(ok=False, reason=_not_an_image(head))
    if kind == "png":
        return _check_png(fh, head, size)
    return _check_jpeg(fh, size)


#: Image types the header check does not know: validation decodes them instead.
_OTHER_SUFFIXES = frozenset({".bmp", ".tif", ".tiff", ".webp", ".pgm", ".ppm", ".pnm", ".exr"})


def _not_an_image(head: bytes) -> str:
    if not head:
        return "is empty (0 bytes)"
    return f"is not a PNG or JPEG file (starts with {head[:8]!r})"


def _check_png(fh: Any, head: bytes, size: int) -> ImageCheck:
    if len(head) < 33 or head[12:16] != b"IHDR" or head[8:12] != b"\x00\x00\x00\x0d":
        return ImageCheck(ok=False, format="png", reason="is a PNG file without a valid header")
    width, height, depth, colour = struct.unpack(">IIBB", head[16:26])
    allowed = {0: {1, 2, 4, 8, 16}, 2: {8, 16}, 3: {1, 2, 4, 8}, 4: {8, 16}, 6: {8, 16}}
    if width == 0 or height == 0 or depth not in allowed.get(colour, set()):
        return ImageCheck(
            ok=False,
            format="png",
            reason=f"is a PNG file with an invalid header ({width}x{height}, depth {depth}, "
            f"colour type {colour})",
        )
    return _tail_check(
        fh,
        size,
        "png",
        width,
        height,
        tail=len(_PNG_IEND),
        missing="no IEND chunk at the end",
        ends=lambda tail: tail == _PNG_IEND,
    )


def _check_jpeg(fh: Any, size: int) -> ImageCheck:
    pos = 2
    width = height = 0
    while True:
        fh.seek(pos)
        seg = fh.read(9)
        if len(seg) < 4 or seg[0] != 0xFF:
            return ImageCheck(
                ok=False, format="jpeg", reason="is a JPEG file whose header is cut short"
            )
        marker = seg[1]
        if marker == 0xFF:  # fill byte before a marker
            pos += 1
            continue
        if marker in (0xD8, 0x01) or 0xD0 <= marker <= 0xD7:  # no length field
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, or pixel data before any frame header
            return ImageCheck(ok=False, format="jpeg", reason="is a JPEG file without a frame")
        (length,) = struct.unpack(">H", seg[2:4])
        if length < 2:
            return ImageCheck(ok=False, format="jpeg", reason="is a JPEG file with a bad segment")
        if marker in _JPEG_SOF:
            if len(seg) < 9:
                return ImageCheck(ok=False, format="jpeg", reason="is a truncated JPEG file")
            height, width = struct.unpack(">HH", seg[5:9])
            break
        pos += 2 + length
    if width == 0 or height == 0:
        return ImageCheck(ok=False, format="jpeg", reason=f"is a JPEG file of {width}x{height}")
    return _tail_check(
        fh,
        size,
        "jpeg",
        width,
        height,
        tail=_JPEG_TAIL,
        missing="no end-of-image marker",
        ends=lambda tail: b"\xff\xd9" in tail,
    )


def _tail_check(
    fh: Any,
    size: int,
    fmt: Literal["png", "jpeg"],
    width: int,
    height: int,
    *,
    tail: int,
    missing: str,
    ends: Callable[[bytes], bool],
) -> ImageCheck:
    """The check of a file whose header is fine: truncated unless its last ``tail`` bytes
    ``ends`` the format's way (``missing`` says what is missing otherwise)."""
    fh.seek(max(0, size - tail))
    if not ends(fh.read(tail)):
        return ImageCheck(
            ok=False,
            format=fmt,
            width=width,
            height=height,
            reason=f"is a truncated {fmt.upper()} file ({size:,} bytes, {missing})",
        )
    return ImageCheck(ok=True, format=fmt, width=width, height=height)


def decode_image(path: PathLike) -> ImageCheck:
    """Check an image by decoding it fully with OpenCV (any format OpenCV reads)."""
    import cv2

    p = Path(path)
    try:
        data = np.fromfile(p, dtype=np.uint8)
    except FileNotFoundError:
        return ImageCheck(ok=False, reason="does not exist")
    except OSError as exc:
        return ImageCheck(ok=False, reason=f"cannot be read ({exc.strerror or exc})")
    kind = sniff_format(data[:8].tobytes())
    if kind is not None:
        # libpng and libjpeg warn on damaged data and return what they could decode; the
        # header check catches cut-off files that would otherwise decode as partial images.
        head = check_image_header(p)
        if not head.ok:
            return head
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED) if len(data) else None
    if img is None:
        return ImageCheck(ok=False, format=kind, reason=_not_decodable(data))
    return ImageCheck(ok=True, format=kind, width=int(img.shape[1]), height=int(img.shape[0]))


def _not_decodable(data: Any) -> str:
    if len(data) == 0:
        return "is empty (0 bytes)"
    return "does not decode as an image (corrupt, or a format OpenCV cannot read)"


# ----------------------------------------------------------------------------- leakage


def leakage(frames: pd.DataFrame) -> Leakage:
    """The leakage figure of a split frames table (the same figure ``labeltools split`` prints).

    For each test frame with a timestamp: the time to the nearest train frame of the same
    sequence. Near-duplicate neighbours on both sides of a split make this small (0.1 s
    for a random split of 10 Hz video); block and sequence splits give seconds or more.
    """
    from labeltools.grid import nearest_in_sequence

    if "split" not in frames.columns or "timestamp_ns" not in frames.columns:
        return Leakage(0, 0, None, None)
    split = frames["split"].astype(object).to_numpy()
    stamps = frames["timestamp_ns"]
    timed = stamps.notna().to_numpy(dtype=bool)
    test = (split == "test") & timed
    train = (split == "train") & timed
    if not test.any():
        return Leakage(0, 0, None, None)
    t = stamps.fillna(0).to_numpy(dtype=np.int64)
    seq = np.unique(frames["sequence"].astype(str).to_numpy(), return_inverse=True)[1]
    d = nearest_in_sequence(seq.astype(np.int64), t, test, train)
    near = d[np.isfinite(d)]
    if len(near) == 0:
        return Leakage(int(test.sum()), 0, None, None)
    return Leakage(
        int(test.sum()), len(near), float(np.median(near)) / _NS, float(near.min()) / _NS
    )


def _fmt_s(s: float) -> str:
    if s < 1:
        return f"{s * 1000:.0f} ms"
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


# ----------------------------------------------------------------------------- the check


class _Collector:
    def __init__(self) -> None:
        self.problems: list[Problem] = []

    def add(self, check: Check, message: str, frame_id: str | None = None) -> None:
        self.problems.append(Problem(check, message, frame_id))

    def messages(self) -> set[str]:
        return {p.message for p in self.problems}


def validate_dataset(
    path: PathLike,
    *,
    full: bool = False,
    min_gap_s: float | None = None,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    image_roots: Mapping[str, PathLike] | None = None,
) -> ValidationReport:
    """Check a dataset directory and return every problem found (see the module doc).

    Images are looked for where the card's image roots say (its ``image_root``, the
    dataset it references; its named ``image_roots``, which ``image_roots`` overrides);
    a root that is gone is one ``image-missing`` problem naming it.

    Args:
        path: the dataset directory.
        full: decode every image (OpenCV) instead of checking PNG/JPEG headers.
        min_gap_s: also a problem when the median test→train time gap (see
            :func:`leakage`) is below this many seconds (default: only reported).
        workers: threads reading images (default: up to 8).
        progress: called with the number of images checked since the last call.

    Raises:
        InputError: ``path`` does not exist or is not a folder (nothing to check).
        ParameterError: ``min_gap_s`` or ``workers`` is out of range.
    """
    from labeltools.dataset import CARD_NAME, FRAMES_NAME, SIDECARS, read_dataset

    if min_gap_s is not None and not (math.isfinite(min_gap_s) and min_gap_s >= 0):
        raise ParameterError(f"min_gap_s must be a finite number >= 0, got {min_gap_s!r}")
    if workers is not None and workers < 1:
        raise ParameterError(f"workers must be at least 1, got {workers!r}")
    started = time.perf_counter()
    root = Path(path)
    if not root.exists():
        raise InputError(f"dataset {root} does not exist")
    if not root.is_dir():
        raise InputError(f"{root} is a file, not a dataset folder")
    found = _Collector()
    frames: pd.DataFrame | None = None
    read_ok = False
    roots = None
    try:
        ds = read_dataset(root, image_roots=image_roots)
        frames = ds.frames
        read_ok = True
        roots = ds.image_roots()
    except LabeltoolsError as exc:
        found.add("dataset", str(exc))
        frames = _raw_frames(root / FRAMES_NAME)
    if frames is not None:
        _check_card_counts(root / CARD_NAME, len(frames), found)
    sidecars = _check_sidecars(root, SIDECARS, found, checked=read_ok)

    per_split: dict[str, int] = {}
    unsplit = 0
    sizes: Counter[str] = Counter()
    checked = 0
    leak: Leakage | None = None
    folders: tuple[str, ...] = ()
    if frames is not None and {"frame_id", "image_path"} <= set(frames.columns):
        ids = frames["frame_id"].astype(str).to_numpy()
        rels = frames["image_path"].astype(str).tolist()
        paths = _image_paths(root, rels) if roots is None else roots.paths(rels, resolve=False)
        gone = _missing_root(roots, rels, found)
        if roots is not None:
            folders = _folders(roots)
        if not gone:
            checked = _check_images(
                paths,
                rels,
                ids,
                full=full,
                workers=workers,
                found=found,
                sizes=sizes,
                progress=progress,
                shown=roots is not None and (roots.image_root is not None or bool(folders[1:])),
            )
        if "split" in frames.columns:
            per_split, unsplit = _check_splits(frames, ids, paths, found)
            if per_split:
                leak = leakage(frames)
                if (
                    min_gap_s is not None
                    and leak.median_s is not None
                    and leak.median_s < min_gap_s
                ):
                    found.add(
                        "leakage",
                        f"median time from a test frame to the nearest train frame of its "
                        f"sequence is {_fmt_s(leak.median_s)}, below the {min_gap_s:g} s "
                        "asked for; re-split by block or sequence with a gap (labeltools "
                        "split --by block --gap-s ...)",
                    )
    problems = sorted(found.problems, key=lambda p: CHECKS.index(p.check))
    counts = Counter(p.check for p in problems)
    return ValidationReport(
        root=root.resolve(),
        frames=len(frames) if frames is not None else None,
        full=full,
        images_checked=checked,
        image_sizes=dict(sizes),
        per_split=per_split,
        unsplit=unsplit,
        sidecars=sidecars,
        leakage=leak,
        problems=tuple(problems),
        seconds=time.perf_counter() - started,
        counts={c: counts[c] for c in CHECKS if counts[c]},
        image_folders=folders,
    )


def _missing_root(roots: ImageRoots | None, rels: list[str], found: _Collector) -> bool:
    """Add the one problem of an image root that is gone (every image would be missing)."""
    import pyarrow as pa

    if roots is None:
        return False
    try:
        roots.check(pa.array(rels, type=pa.string()))
    except LabeltoolsError as exc:
        found.add("image-missing", str(exc))
        return True
    return False


def _folders(roots: ImageRoots) -> tuple[str, ...]:
    """Where the images are looked for: the image folder, then ``NAME=PATH`` per root."""
    ref = f" (image_root {roots.image_root!r})" if roots.image_root is not None else ""
    named = [f"{n}={p}" for n, p in roots.effective_named().items()]
    return (f"{roots.base}{ref}", *named)


def _raw_frames(path: Path) -> pd.DataFrame | None:
    """frames.parquet read without the schema checks, to go on checking what it holds."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from labeltools.card import PARTS_DIR

    if not path.exists() and (path.parent / PARTS_DIR).is_dir():
        path = path.parent / PARTS_DIR  # the parts layout (labeltools.parts): every part
    try:
        df: pd.DataFrame = pq.read_table(path).to_pandas()
    except (OSError, pa.ArrowException, ValueError):
        return None
    return df


def _check_card_counts(card_path: Path, n: int, found: _Collector) -> None:
    try:
        doc = json.loads(card_path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return  # a card that does not parse is a `dataset` problem already
    counts = doc.get("counts") if isinstance(doc, dict) else None
    said = counts.get("frames") if isinstance(counts, dict) else None
    if isinstance(said, int) and said != n:
        found.add(
            "card-counts",
            f"{card_path.name} says {said:,} frames but frames.parquet holds {n:,}: one of "
            "them was changed outside labeltools; re-create the dataset with the step that "
            "wrote it",
        )


def _check_sidecars(
    root: Path, names: Iterable[str], found: _Collector, *, checked: bool
) -> tuple[str, ...]:
    from labeltools.card import check_sidecar

    present = []
    for name in names:
        p = root / name
        if not p.exists():
            continue
        present.append(name)
        if checked:
            continue  # read_dataset parsed it
        try:
            check_sidecar(p)
        except LabeltoolsError as exc:
            if str(exc) not in found.messages():
                found.add("dataset", str(exc))
    return tuple(present)


def _image_paths(root: Path, rels: list[str]) -> list[Path]:
    return [Path(r) if os.path.isabs(r) else root / r for r in rels]


def _check_images(
    paths: list[Path],
    rels: list[str],
    ids: Any,
    *,
    full: bool,
    workers: int | None,
    found: _Collector,
    sizes: Counter[str],
    progress: Callable[[int], None] | None,
    shown: bool = False,
) -> int:
    """Check ``paths``; ``shown``: name the file looked at in each problem (images kept
    outside the dataset folder)."""
    check = decode_image if full else _header_or_decode
    n_workers = workers or min(8, os.cpu_count() or 1)
    step = 256
    done = 0
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        for start in range(0, len(paths), step):
            chunk = paths[start : start + step]
            for i, res in enumerate(pool.map(check, chunk), start):
                if res.ok:
                    sizes[f"{res.width}x{res.height}"] += 1
                    continue
                rel = _shown(Path(rels[i]))
                kind: Check = "image-missing" if res.reason == "does not exist" else "image-corrupt"
                at = f", looked for at {_shown(paths[i])}" if shown else ""
                found.add(kind, f"{rel} (frame {ids[i]}{at}) {res.reason}", str(ids[i]))
            done += len(chunk)
            if progress is not None:
                progress(len(chunk))
    return done


def _header_or_decode(path: Path) -> ImageCheck:
    res = check_image_header(path)
    if res.ok and res.format is None:  # a format the header check does not know
        return decode_image(path)
    return res


def _shown(p: Path) -> str:
    return os.fsencode(p).decode("utf-8", "backslashreplace")


def _check_splits(
    frames: pd.DataFrame, ids: Any, paths: list[Path], found: _Collector
) -> tuple[dict[str, int], int]:
    col = frames["split"]
    has = col.notna().to_numpy(dtype=bool)
    values = col.astype(object).where(col.notna(), None).to_numpy()
    names = [str(v) for v in values[has]]
    counts = Counter(names)
    ordered = [s for s in _KNOWN_SPLITS if s in counts] + sorted(
        s for s in counts if s not in _KNOWN_SPLITS
    )
    per_split = {s: counts[s] for s in ordered}
    for s in ordered:
        if s not in _KNOWN_SPLITS:
            found.add(
                "split-name",
                f"split value {s!r} ({counts[s]:,} frames) is not train, val or test; training "
                "code asking for 'train'/'val'/'test' never sees these frames: re-run "
                "`labeltools split`",
            )
    # A frame id (or an image file) under two splits: the same frame trains and tests.
    import pandas as pd

    rows = np.flatnonzero(has)
    table = pd.DataFrame(
        {
            "id": ids[rows],
            "image": [str(paths[i]) for i in rows],
            "split": names,
        }
    )
    for what in ("id", "image"):
        n_splits = table.groupby(what, sort=False)["split"].nunique()
        twice = table[table[what].isin(n_splits.index[n_splits.to_numpy() > 1])]
        for key, mine in twice.groupby(what, sort=False):
            parts = " and ".join(s for s in ordered if s in set(mine["split"]))
            fid = str(mine["id"].iat[0])
            if what == "id":
                found.add(
                    "split-overlap",
                    f"frame id {key} is in {parts} (the same frame on both sides of the "
                    "split); frame ids must be unique: re-create the dataset",
                    fid,
                )
            else:
                found.add(
                    "image-shared",
                    f"image {_shown(Path(str(key)))} is used by frames in {parts} (e.g. frame "
                    f"{fid}); the same picture trains and tests: drop the duplicates and "
                    "re-split",
                    fid,
                )
    return per_split, int((~has).sum())
