"""Onboard frames as ``sync`` reads them: a folder of images named by their ns stamp, a
CSV ``image,timestamp_ns``, or a video with a times file (:func:`read_onboard`)."""

from __future__ import annotations

import csv
import io
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from labeltools._text import brief, read_text
from labeltools._typing import IntArray, PathLike
from labeltools.errors import InputError
from labeltools.tracking.frames import (
    IMAGE_SUFFIXES,
    INT64_MAX,
    image_files,
    is_int,
    read_times_csv,
)

__all__ = ["OnboardFrames", "read_onboard"]


@dataclass(frozen=True)
class OnboardFrames:
    """Onboard frames and their stamps (onboard clock), sorted by stamp."""

    kind: Literal["dir", "csv", "video"]
    source: Path
    timestamps_ns: IntArray
    names: tuple[str, ...]
    """File name each frame gets under ``images/`` (also its frame id, without suffix)."""
    paths: tuple[Path, ...] = ()
    """Image files (dir / csv); empty for a video."""
    video_index: IntArray | None = None
    """Frame index in the video of each entry (video only)."""

    def __len__(self) -> int:
        return len(self.timestamps_ns)


def read_onboard(src: PathLike, *, times: PathLike | None = None) -> OnboardFrames:
    """List onboard frames from a directory, a CSV ``image,timestamp_ns`` or a video + times.

    Raises:
        InputError: no images, names that are not ns stamps, missing files in the CSV,
            a video without ``times``.
    """
    p = Path(src)
    if not p.exists():
        raise InputError(f"{p} does not exist; pass a folder of images, a CSV or a video")
    if p.is_dir():
        return _read_dir(p)
    if p.suffix.lower() == ".csv":
        return _read_csv(p)
    if times is None:
        raise InputError(
            f"{p} is a video: pass times=CSV (frame,timestamp_ns) with the onboard capture "
            "stamp of every frame"
        )
    # Strictly increasing (read_times_csv checks it), so the names are unique.
    t = read_times_csv(times)
    names = tuple(f"{int(s)}.png" for s in t)
    return OnboardFrames("video", p, t, names, video_index=np.arange(len(t), dtype=np.int64))


def _read_dir(d: Path) -> OnboardFrames:
    files = image_files(d)
    if not files:
        raise InputError(f"{d} contains no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
    bad = [f.name for f in files if not (f.stem.isascii() and f.stem.isdigit())]
    if bad:
        raise InputError(
            f"{len(bad)} image(s) in {d} are not named by their timestamp in ns (e.g. "
            f"{bad[0]!r}; expected like 1700000000123456789.png); rename them or pass a CSV "
            "with columns image,timestamp_ns"
        )
    big = [f.name for f in files if int(f.stem) > INT64_MAX]
    if big:
        raise InputError(
            f"{big[0]} in {d}: the stamp is beyond the int64 range of nanoseconds (at most 19 "
            "digits, before the year 2262); name the images by their capture time in ns"
        )
    stamps = np.array([int(f.stem) for f in files], dtype=np.int64)
    order = np.argsort(stamps, kind="stable")
    files = [files[i] for i in order]
    stamps = stamps[order]
    dup = np.flatnonzero(np.diff(stamps) == 0)
    if dup.size:
        i = int(dup[0])
        raise InputError(
            f"{files[i].name} and {files[i + 1].name} in {d} have the same timestamp; "
            "keep one image per stamp"
        )
    return OnboardFrames("dir", d, stamps, tuple(f.name for f in files), paths=tuple(files))


def _read_csv(p: Path) -> OnboardFrames:
    rows: list[tuple[Path, int, str]] = []
    fix = "it must be a CSV with columns image,timestamp_ns"
    text = read_text(p, str(p), fix=fix, encoding="utf-8-sig")
    reader = csv.DictReader(io.StringIO(text, newline=""))
    try:
        cols = [c.strip() for c in (reader.fieldnames or [])]
        if "image" not in cols or "timestamp_ns" not in cols:
            found = ", ".join(brief(c) for c in cols[:8]) or "no header"
            raise InputError(f"{p} needs a header with columns image,timestamp_ns (found {found})")
        reader.fieldnames = cols
        for row in reader:
            line = reader.line_num
            img = str(row.get("image") or "").strip()
            raw = str(row.get("timestamp_ns") or "").strip()
            if not is_int(raw):
                raise InputError(
                    f"{p}, line {line}: timestamp_ns must be an integer (ns), "
                    f"got {brief(row.get('timestamp_ns'))}"
                )
            ts = int(raw)
            if not -INT64_MAX - 1 <= ts <= INT64_MAX:
                raise InputError(
                    f"{p}, line {line}: timestamp_ns {brief(raw)} is beyond the int64 range "
                    "of nanosecond stamps (before the year 2262); write the stamps in ns"
                )
            if not img:
                raise InputError(f"{p}, line {line}: empty image path")
            path = Path(img) if Path(img).is_absolute() else p.parent / img
            if not path.is_file():
                raise InputError(f"{p}, line {line}: image {path} does not exist")
            rel = Path(img)
            name = (
                rel.as_posix()
                if not rel.is_absolute() and ".." not in rel.parts
                else f"{ts}{rel.suffix}"
            )
            rows.append((path, ts, name))
    except csv.Error as exc:
        raise InputError(f"{p}, line {reader.line_num}: not valid CSV ({exc})") from exc
    if not rows:
        raise InputError(f"{p} lists no images")
    rows.sort(key=lambda r: r[1])
    names = [r[2] for r in rows]
    dups = [n for n, c in Counter(names).items() if c > 1]
    if dups:
        raise InputError(f"{p} lists image {brief(dups[0])} more than once")
    stamps = np.array([r[1] for r in rows], dtype=np.int64)
    return OnboardFrames("csv", p, stamps, tuple(names), paths=tuple(r[0] for r in rows))
