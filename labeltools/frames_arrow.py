"""Checks and summaries of a frames table in its Arrow form, for reading and writing
datasets without a pandas round trip: image paths that stay inside the dataset, the card's
counts, and the fingerprint computed beside a read.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from labeltools.errors import SchemaError

__all__ = [
    "Background",
    "bytes_found",
    "bytes_hold",
    "card_counts",
    "check_image_paths",
    "is_inside",
]


def is_inside(rel: str) -> bool:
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


class Background:
    """``fn(*args)`` run in a daemon thread; :meth:`result` waits and returns (or raises)."""

    def __init__(self, fn: Callable[..., str], *args: Any) -> None:
        self._out: list[str] = []
        self._err: list[BaseException] = []

        def run() -> None:
            try:
                self._out.append(fn(*args))
            except BaseException as exc:  # handed to result()
                self._err.append(exc)

        self._thread = threading.Thread(target=run, name="labeltools-fingerprint", daemon=True)
        self._thread.start()

    def result(self) -> str:
        self._thread.join()
        if self._err:
            raise self._err[0]
        return self._out[0]


def check_image_paths(
    table: pa.Table, frames_path: Path, *, roots: Iterable[str] | None = None
) -> None:
    """Refuse relative image paths that climb out of the dataset root (``../``).

    ``roots``: the names of the image roots the card (or the reader) defines; ``@NAME/...``
    paths must name one of them and stay inside it (:mod:`labeltools.image_roots`).
    """
    paths = table.column("image_path")
    # One pass over the bytes: only paths holding '..' or a backslash can climb out, only
    # paths holding '@' can name a root; look closer only at what is there.
    found = bytes_found(paths, (b"..", b"\\", b"@"))
    if b"@" in found:
        from labeltools.image_roots import check_named_paths

        check_named_paths(paths, table.column("frame_id"), source=frames_path, names=roots or ())
    if not found & {b"..", b"\\"}:
        return
    suspect = pc.or_(
        pc.match_substring(paths, ".."), pc.match_substring(paths, "\\")
    ).combine_chunks()
    for i in pc.indices_nonzero(suspect).to_pylist():
        rel = str(paths[i].as_py())
        if PurePosixPath(rel).is_absolute():
            continue
        if not is_inside(rel):
            frame = table.column("frame_id")[i].as_py()
            raise SchemaError(
                f"{frames_path}: row {i} (frame {frame}) has image_path "
                f"{rel!r}, which climbs out of the dataset folder; image paths are relative "
                "to the dataset root without '..' (or absolute for imported trees)"
            )


def bytes_hold(col: pa.ChunkedArray, needles: Sequence[bytes]) -> bool:
    """Whether the string data of ``col`` may hold one of ``needles`` (a quick pre-check).

    Searches the bytes of each chunk's values at once (a needle spanning two values can
    only give a false True, which the caller checks row by row).
    """
    return bool(bytes_found(col, needles, first=True))


def bytes_found(
    col: pa.ChunkedArray, needles: Sequence[bytes], *, first: bool = False
) -> set[bytes]:
    """The ``needles`` the string data of ``col`` may hold (see :func:`bytes_hold`);
    ``first``: stop at the first found."""
    found: set[bytes] = set()
    for chunk in col.chunks:
        _, offsets, data = chunk.buffers()
        if data is None or len(chunk) == 0:
            continue
        width = np.int64 if pa.types.is_large_string(chunk.type) else np.int32
        off = np.frombuffer(offsets, dtype=width)
        start, end = int(off[chunk.offset]), int(off[chunk.offset + len(chunk)])
        raw = data[start:end].to_pybytes()
        found.update(n for n in needles if n in raw)
        if found and (first or len(found) == len(needles)):
            break
    return found


def card_counts(table: pa.Table) -> dict[str, Any]:
    """The card's ``counts`` (as :meth:`Card.to_json` gives them) of a frames table."""
    counts: dict[str, Any] = {"frames": table.num_rows}
    for name in ("sequence", "split", "room", "zone", "fold"):
        if name not in table.column_names:
            continue
        col = table.column(name)
        if col.null_count == len(col):
            continue
        col = pc.drop_null(col)
        if pa.types.is_dictionary(col.type):
            col = col.cast(col.type.value_type)
        vc = pc.value_counts(col)
        per = {
            str(v): int(n)
            for v, n in zip(
                vc.field("values").to_pylist(), vc.field("counts").to_pylist(), strict=True
            )
        }
        counts[f"per_{name}"] = {k: per[k] for k in sorted(per)}
    return counts
