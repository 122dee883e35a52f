"""Overhead frames and their timestamps: times files, videos, image directories.

:func:`iter_frames` streams ``(frame_index, timestamp_ns, image)`` from a video file or
a directory of images, decoding a few frames ahead in a thread; :func:`read_times_csv`
reads a ``frame,timestamp_ns`` file; :func:`image_problem` checks an image file's
structure without decoding it. ``labeltools sync`` uses them for the onboard frames too.
"""

from __future__ import annotations

import atexit
import contextlib
import csv
import io
import logging
import math
import queue
import re
import threading
import weakref
import zlib
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from labeltools._text import brief, read_text
from labeltools._typing import IntArray, PathLike, UInt8Array
from labeltools.errors import InputError

__all__ = [
    "IMAGE_SUFFIXES",
    "INT64_MAX",
    "MAX_MS",
    "frame_count_hint",
    "image_files",
    "image_problem",
    "is_int",
    "iter_frames",
    "read_times_csv",
]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = frozenset({".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".pgm"})
#: Longest time in ms (gaps, offsets; as the CLI's millisecond options, ~11.6 days): its
#: ns value stays far from the int64 range.
MAX_MS = 1e9
INT64_MAX = (1 << 63) - 1
_INT_RE = re.compile(r"[+-]?[0-9]+")


def is_int(text: str) -> bool:
    """Whether ``text`` is a decimal integer (an optional sign, then digits only)."""
    return _INT_RE.fullmatch(text) is not None


def read_times_csv(path: PathLike) -> IntArray:
    """Timestamps (ns) per frame index from a CSV with columns ``frame,timestamp_ns``.

    Rows may come in any order; errors name the file and its 1-based line.

    Raises:
        InputError: unreadable or non-UTF-8 file, missing columns, values that are not
            integers or not int64 nanoseconds, frame indices that are not 0..n-1 exactly
            once each, or timestamps that do not strictly increase with the frame index.
    """
    p = Path(path)
    where = f"times file {p}"
    fix = "it must be a CSV with columns frame,timestamp_ns"
    text = read_text(p, where, fix=fix, encoding="utf-8-sig")
    frames: list[int] = []
    stamps: list[int] = []
    lines: list[int] = []
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        cols = [c.strip() for c in (reader.fieldnames or [])]
    except csv.Error as exc:
        raise InputError(f"{where}, line 1: not a CSV header ({exc})") from exc
    if "frame" not in cols or "timestamp_ns" not in cols:
        found = ", ".join(brief(c) for c in cols[:8]) or "no header"
        raise InputError(f"{where} needs a header with columns frame,timestamp_ns (found {found})")
    reader.fieldnames = cols
    try:
        for row in reader:
            line = reader.line_num
            raw_f, raw_t = row.get("frame"), row.get("timestamp_ns")
            vals = [str(v).strip() for v in (raw_f, raw_t)]
            if raw_f is None or raw_t is None or not all(is_int(v) for v in vals):
                raise InputError(
                    f"{where}, line {line}: frame and timestamp_ns must be integers "
                    f"(nanoseconds), got {brief(raw_f)}, {brief(raw_t)}"
                )
            frame, stamp = int(vals[0]), int(vals[1])
            if not -INT64_MAX - 1 <= stamp <= INT64_MAX:
                raise InputError(
                    f"{where}, line {line}: timestamp_ns {brief(vals[1])} is beyond the int64 "
                    "range of nanosecond stamps (|t| < 9.2e18, i.e. before the year 2262); "
                    "write the stamps in nanoseconds"
                )
            if not 0 <= frame <= INT64_MAX:
                raise InputError(
                    f"{where}, line {line}: frame {brief(vals[0])} is not a frame index "
                    "(0, 1, 2, ... one row per decoded frame)"
                )
            frames.append(frame)
            stamps.append(stamp)
            lines.append(line)
    except csv.Error as exc:
        raise InputError(f"{where}, line {reader.line_num}: not valid CSV ({exc})") from exc
    if not frames:
        raise InputError(f"{where} has no rows")
    f_arr = np.asarray(frames, dtype=np.int64)
    order = np.argsort(f_arr, kind="stable")
    f_arr = f_arr[order]
    t = np.asarray(stamps, dtype=np.int64)[order]
    ln = np.asarray(lines, dtype=np.int64)[order]
    n = len(f_arr)
    dup = np.flatnonzero(np.diff(f_arr) == 0)
    if dup.size:
        i = int(dup[0])
        raise InputError(
            f"{where}: frame {int(f_arr[i])} is listed twice (lines {int(ln[i])} and "
            f"{int(ln[i + 1])}); keep one row per decoded frame"
        )
    expected = np.arange(n, dtype=np.int64)
    if not np.array_equal(f_arr, expected):
        bad = int(np.flatnonzero(f_arr != expected)[0])
        raise InputError(
            f"{where}: frame indices must be 0..{n - 1}, each once; frame {bad} is missing "
            f"(line {int(ln[bad])} has frame {int(f_arr[bad])}; one row per decoded frame, "
            "counted from 0)"
        )
    d = np.diff(t)
    if np.any(d <= 0):
        i = int(np.flatnonzero(d <= 0)[0])
        how = "repeats" if d[i] == 0 else "is before"
        raise InputError(
            f"{where}: timestamps do not strictly increase with the frame index: line "
            f"{int(ln[i + 1])} (frame {i + 1}, {int(t[i + 1])} ns) {how} the stamp of line "
            f"{int(ln[i])} (frame {i}, {int(t[i])} ns); fix the file (one row per frame, in "
            "capture order)"
        )
    return t


# ----------------------------------------------------------------------------- frame sources


def image_files(d: Path) -> list[Path]:
    """The image files of the directory ``d`` (by suffix), sorted by name."""
    return sorted(
        (p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
        key=lambda p: p.name,
    )


_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_JPEG_SOI = b"\xff\xd8"


def image_problem(path: PathLike) -> str | None:
    """Why the image file ``path`` cannot be used (empty, truncated, corrupt), or None.

    PNG files are checked chunk by chunk (lengths, CRCs, IHDR first, IDAT, IEND) and JPEG
    files segment by segment up to the scan, which must be followed by the end-of-image
    marker: no pixel is decoded, so this costs about a tenth of decoding, and libpng /
    libjpeg print nothing to stderr. Other formats are decoded by OpenCV.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as exc:
        return f"unreadable ({exc.strerror or exc})"
    if not data:
        return "empty (0 bytes)"
    if data.startswith(_PNG_SIGNATURE):
        return _png_problem(memoryview(data))
    if data.startswith(_JPEG_SOI):
        return _jpeg_problem(data)
    suffix = p.suffix.lower()
    if suffix in (".png", ".jpg", ".jpeg"):
        kind = "PNG" if suffix == ".png" else "JPEG"
        return f"not a {kind} file (it starts with {brief(data[:8])})"
    import cv2

    try:
        img = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    except cv2.error:
        img = None
    return None if img is not None else "not an image OpenCV can decode"


def read_checked(path: Path, flags: int, what: str) -> Any:
    """``cv2.imread(path, flags)`` after :func:`image_problem`; an InputError "``what`` is
    <the problem>; remove or replace it" when the file is not a usable image."""
    import cv2

    problem = image_problem(path)
    img = None if problem else cv2.imread(str(path), flags)
    if img is None:
        raise InputError(
            f"{what} is {problem or 'not an image OpenCV can decode'}; remove or replace it"
        )
    return img


def _png_problem(b: memoryview) -> str | None:
    n = len(b)
    pos = len(_PNG_SIGNATURE)
    seen_idat = False
    while pos + 12 <= n:
        length = int.from_bytes(b[pos : pos + 4], "big")
        kind = bytes(b[pos + 4 : pos + 8]).decode("latin-1")
        end = pos + 12 + length
        if end > n:
            return f"truncated (chunk {kind!r} at byte {pos} runs past the end, {n} bytes)"
        crc = int.from_bytes(b[end - 4 : end], "big")
        if zlib.crc32(b[pos + 4 : end - 4]) != crc:
            return f"corrupt (chunk {kind!r} at byte {pos} fails its CRC check)"
        if pos == len(_PNG_SIGNATURE) and (
            kind != "IHDR"
            or length != 13
            or not int.from_bytes(b[pos + 8 : pos + 12], "big")
            or not int.from_bytes(b[pos + 12 : pos + 16], "big")
        ):
            return "corrupt (no valid IHDR header chunk)"
        if kind == "IDAT":
            seen_idat = True
        elif kind == "IEND":
            return None if seen_idat else "corrupt (no image data: no IDAT chunk)"
        pos = end
    return f"truncated (it ends after {n} bytes, before the PNG end chunk IEND)"


def _jpeg_problem(b: bytes) -> str | None:
    n = len(b)
    pos = 2
    frame = False
    while True:
        if pos + 2 > n:
            return f"truncated (it ends after {n} bytes, in the JPEG headers)"
        if b[pos] != 0xFF:
            return f"corrupt (no JPEG marker at byte {pos})"
        marker = b[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        if marker == 0xD9:
            return "corrupt (the JPEG ends before its image data)"
        length = int.from_bytes(b[pos + 2 : pos + 4], "big")
        if pos + 4 > n or length < 2 or pos + 2 + length > n:
            return f"truncated (it ends after {n} bytes, in the JPEG headers)"
        if 0xC0 <= marker <= 0xCF and marker not in (0xC4, 0xC8, 0xCC):
            frame = True
        if marker == 0xDA:  # start of scan: the entropy-coded data follows
            break
        pos += 2 + length
    if not frame:
        return "corrupt (no JPEG frame header)"
    # Data after the end-of-image marker (some cameras append their own) is allowed.
    if b.rfind(b"\xff\xd9") < pos:
        return f"truncated (it ends after {n} bytes, before the JPEG end-of-image marker)"
    return None


def frame_count_hint(path: PathLike) -> int | None:
    """The number of frames a video header declares, or of images in a directory."""
    p = Path(path)
    if p.is_dir():
        return len(image_files(p))
    import cv2

    cap = cv2.VideoCapture(str(p))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
    finally:
        cap.release()
    return n if n > 0 else None


def iter_frames(
    path: PathLike,
    *,
    times: IntArray | None = None,
    times_source: str = "the times array",
    prefetch: int = 3,
    grey: bool = False,
    decode_threads: int = 0,
) -> Generator[tuple[int, int, UInt8Array], None, None]:
    """Stream ``(frame_index, timestamp_ns, image)`` from a video file or an image directory.

    Timestamps come from ``times`` when given; else from the video's presentation times
    (exact for variable frame rates, unlike index / fps), or from the numeric file stems
    of an image directory (ns). Frames are yielded one at a time and never stored: a
    background thread decodes at most ``prefetch`` frames ahead (decoding releases the
    GIL, so it overlaps with the detection of the previous frame; 0 turns it off).
    With ``grey``, video frames may come as the decoder's luma plane (2-D) instead of BGR.
    ``decode_threads`` caps FFmpeg's decoding threads (0: its default, every core); the
    frames are the same whatever it is.
    ``times_source`` is how messages name ``times`` (e.g. ``times file T.csv``).

    Raises:
        InputError: unreadable or empty video, non-numeric image names without
            ``times``, a frame count that differs from ``times``, non-monotonic times.
    """
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p} does not exist; pass a video file or a directory of images")
    src = (
        _iter_dir(p, times, times_source)
        if p.is_dir()
        else _iter_video(p, times, times_source, grey=grey, threads=decode_threads)
    )
    frames = read_ahead(src, depth=prefetch) if prefetch > 0 else src
    with contextlib.closing(frames):  # stops the reader thread whatever happens here
        yield from _checked(frames, p, times, times_source)


def _checked(
    frames: Iterator[tuple[int, int, UInt8Array]],
    p: Path,
    times: IntArray | None,
    times_source: str,
) -> Iterator[tuple[int, int, UInt8Array]]:
    last: int | None = None
    for i, ts, img in frames:
        if last is not None and ts <= last:
            where = times_source if times is not None else str(p)
            fix = (
                "fix the times file"
                if times is not None
                else "pass times=CSV (frame,timestamp_ns) with the real capture times"
            )
            raise InputError(
                f"{where}: timestamps do not strictly increase (frame {i} at {ts} ns follows "
                f"frame {i - 1} at {last} ns); {fix}"
            )
        last = ts
        yield i, ts, np.asarray(img, dtype=np.uint8)


_DONE = object()
#: Live reader threads and their stop events: stopped at interpreter exit, so a reader
#: left running by an unclosed generator never dies inside the decoder.
_READERS: weakref.WeakKeyDictionary[threading.Thread, threading.Event] = weakref.WeakKeyDictionary()


@atexit.register
def _stop_readers() -> None:
    for worker, stop in list(_READERS.items()):
        stop.set()
        worker.join(timeout=2.0)


def read_ahead(
    source: Iterator[tuple[int, int, UInt8Array]], *, depth: int
) -> Generator[tuple[int, int, UInt8Array], None, None]:
    """Run ``source`` in a thread, at most ``depth`` items ahead; errors are re-raised here."""
    items: queue.Queue[Any] = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item: Any) -> bool:
        while not stop.is_set():
            try:
                items.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def produce() -> None:
        try:
            for item in source:
                if not put(item):
                    break
        except BaseException as exc:  # handed to the consumer, which re-raises it
            put(exc)
            return
        finally:
            close = getattr(source, "close", None)
            if close is not None:
                close()
        put(_DONE)

    worker = threading.Thread(target=produce, name="labeltools-frames", daemon=True)
    _READERS[worker] = stop
    worker.start()
    try:
        while True:
            item = items.get()
            if item is _DONE:
                return
            if isinstance(item, BaseException):
                raise item
            yield item
    finally:
        stop.set()
        # Unblock a producer waiting on a full queue, then wait for it to finish its read.
        with contextlib.suppress(queue.Empty):
            while True:
                items.get_nowait()
        worker.join()


def _times_mismatch(times_source: str, n_times: int, what: str, n: int) -> InputError:
    return InputError(
        f"{times_source} has {n_times} rows but {what} has {n} frames; "
        "the times file must have exactly one row per frame"
    )


def _iter_dir(
    d: Path, times: IntArray | None, times_source: str
) -> Generator[tuple[int, int, UInt8Array], None, None]:
    import cv2

    files = image_files(d)
    if not files:
        raise InputError(
            f"{d} contains no images ({', '.join(sorted(IMAGE_SUFFIXES))}); "
            "pass a video file or a directory of frames"
        )
    if times is not None:
        if len(times) != len(files):
            raise _times_mismatch(times_source, len(times), str(d), len(files))
        stamps = [int(t) for t in times]
    else:
        stamps = []
        for f in files:
            if not (f.stem.isascii() and f.stem.isdigit()):
                raise InputError(
                    f"{f.name} in {d} is not named by its timestamp in ns (e.g. "
                    "1700000000123456789.png); pass times=CSV (frame,timestamp_ns) "
                    "listing the images in name order"
                )
            ts = int(f.stem)
            if ts > INT64_MAX:
                raise InputError(
                    f"{f.name} in {d}: {len(f.stem)} digits is beyond the int64 range of "
                    "nanosecond stamps; name the images by their capture time in ns"
                )
            stamps.append(ts)
    shape: tuple[int, ...] | None = None
    for i, (f, ts) in enumerate(zip(files, stamps, strict=True)):
        img = read_checked(f, cv2.IMREAD_UNCHANGED, f"image {f} (frame {i})")
        if img.dtype != np.uint8:
            img = cv2.convertScaleAbs(img, alpha=255.0 / max(1, int(img.max())))
        if shape is None:
            shape = img.shape[:2]
        elif img.shape[:2] != shape:
            raise InputError(
                f"image {f} is {img.shape[1]}x{img.shape[0]} but the first image in {d} is "
                f"{shape[1]}x{shape[0]}; all frames must come from one camera setting"
            )
        yield i, ts, np.asarray(img, dtype=np.uint8)


#: Planar 8-bit YUV pixel formats (as FFmpeg reports them to OpenCV, fourcc) whose first
#: plane is the full-resolution luma.
_PLANAR_YUV = frozenset({"I420", "IYUV", "YV12", "J420", "NV12", "NV21", "Y42B", "444P", "J422"})


def _luma_only(cv2: Any, cap: Any) -> tuple[int, int] | None:
    """Ask FFmpeg for the decoded luma plane instead of a BGR conversion (when it is planar).

    Skipping the YUV -> BGR conversion saves about a third of the decoding time of a 720p
    H.264/MPEG-4 frame; the detector only needs grey levels (the luma differs from
    BGR2GRAY by an affine intensity change, which moves no edge). Returns the expected
    (height, width) of the luma frames, or None when the format is not planar YUV.
    """
    code = int(cap.get(cv2.CAP_PROP_CODEC_PIXEL_FORMAT))
    fourcc = code.to_bytes(4, "little").decode("latin-1") if code > 0 else ""
    w = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH))
    h = int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    if fourcc not in _PLANAR_YUV or w <= 0 or h <= 0:
        return None
    if not cap.set(cv2.CAP_PROP_CONVERT_RGB, 0):
        return None
    return (h, w)


def _open_video(p: Path, threads: int) -> Any:
    """``cv2.VideoCapture`` of ``p``; with ``threads`` > 0, FFmpeg decodes on that many
    (a file FFmpeg cannot open is opened as before, by whichever backend takes it; OpenCV's
    warning about the FFmpeg attempt is not printed: the caller says what is wrong)."""
    import cv2

    if threads > 0:
        level = cv2.utils.logging.getLogLevel()
        cv2.utils.logging.setLogLevel(min(level, cv2.utils.logging.LOG_LEVEL_ERROR))
        try:
            cap = cv2.VideoCapture(str(p), cv2.CAP_FFMPEG, [cv2.CAP_PROP_N_THREADS, threads])
        finally:
            cv2.utils.logging.setLogLevel(level)
        if cap.isOpened():
            return cap
        cap.release()
    return cv2.VideoCapture(str(p))


def _iter_video(
    p: Path, times: IntArray | None, times_source: str, *, grey: bool = False, threads: int = 0
) -> Generator[tuple[int, int, UInt8Array], None, None]:
    import cv2

    if not p.is_file():
        raise InputError(f"{p} is not a file")
    cap = _open_video(p, threads)
    luma: tuple[int, int] | None = None
    level = 0
    try:
        if not cap.isOpened():
            raise InputError(
                f"cannot open video {p}: not a format OpenCV/FFmpeg reads, or the file is "
                "truncated (an MP4 whose recording was cut short has no index); re-encode or "
                "repair it (e.g. ffmpeg -i in -c copy out.mkv), or pass a directory of frames"
            )
        declared = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        luma = _luma_only(cv2, cap) if grey else None
        i = 0
        if luma:
            # OpenCV warns (once, at the first read at warning level) that it passes the
            # planar frame through as 8UC1: that is what was asked for, so its log level
            # is raised while this video is read, and restored afterwards.
            level = cv2.utils.logging.getLogLevel()
            cv2.utils.logging.setLogLevel(min(level, cv2.utils.logging.LOG_LEVEL_ERROR))
        while True:
            ok, frame = cap.read()
            if not ok or frame is None:
                break
            if luma and frame.shape != luma:
                raise InputError(
                    f"video {p}: frame {i} decoded as {frame.shape} instead of the luma plane "
                    f"{luma}; pass grey=False (or convert the video)"
                )
            if times is not None:
                if i >= len(times):
                    more = f"{declared} frames" if declared > i else "more frames"
                    raise InputError(
                        f"{times_source} has {len(times)} rows but video {p} has {more}; "
                        "the times file must have exactly one row per frame"
                    )
                ts = int(times[i])
            else:
                pos_ms = float(cap.get(cv2.CAP_PROP_POS_MSEC))
                if not math.isfinite(pos_ms) or abs(pos_ms) > MAX_MS * 1e3:
                    raise InputError(
                        f"video {p}: frame {i} has no usable presentation time ({pos_ms!r} ms); "
                        "pass times=CSV (frame,timestamp_ns) with the capture times"
                    )
                ts = round(pos_ms * 1e6)
            yield i, ts, np.asarray(frame, dtype=np.uint8)
            i += 1
    finally:
        cap.release()
        if luma:
            cv2.utils.logging.setLogLevel(level)
    if i == 0:
        raise InputError(
            f"video {p} has no decodable frames (empty or corrupt); check it plays, or re-encode"
        )
    if times is not None and len(times) != i:
        raise _times_mismatch(times_source, len(times), f"video {p}", i)
    if declared > 0 and i < declared - 1:
        log.warning(
            "video %s: decoded %d of the %d frames its header declares; the file may be "
            "truncated (the missing frames are not tracked)",
            p,
            i,
            declared,
        )
