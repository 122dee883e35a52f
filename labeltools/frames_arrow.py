"""Checks and summaries of a frames table in its Arrow form, for reading and writing
datasets without a pandas round trip: image paths that stay inside the dataset, the card's
counts, the rows a step keeps, and a read that fingerprints the bytes it read.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import numpy.typing as npt
import pyarrow as pa
import pyarrow.compute as pc

from labeltools.errors import SchemaError

__all__ = [
    "Background",
    "bytes_found",
    "bytes_hold",
    "card_counts",
    "check_image_paths",
    "derived_table",
    "is_inside",
    "read_hashed",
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


def read_hashed(path: Path) -> tuple[pa.Table, Background]:
    """The validated frames table of the Parquet file ``path`` and its fingerprint.

    Both come from one memory map of the file, so the fingerprint is of the very bytes
    the table was read from (a file replaced meanwhile changes neither), and the file is
    read from disk once. The hash starts once the table is read and checked, in a thread
    (hashing releases the GIL): it runs beside the step's single-threaded kernel instead
    of competing with the threaded Parquet read; an unreadable table starts none.
    """
    from labeltools.card import fingerprint_bytes
    from labeltools.errors import InputError
    from labeltools.tables import read_arrow

    try:
        mapped = pa.memory_map(str(path))
        data = mapped.read_buffer()
    except (OSError, pa.ArrowInvalid) as exc:
        if not path.exists():
            raise InputError(f"{path} does not exist") from exc
        raise InputError(f"{path} is not a readable Parquet file: {exc}") from exc
    table = read_arrow(path, kind="frames", data=data)
    return table, Background(fingerprint_bytes, memoryview(data))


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

    Searches the bytes of each chunk's values as one run of bytes (a needle spanning two
    values can only give a false True, which the caller checks row by row).
    """
    return bool(bytes_found(col, needles, first=True))


def bytes_found(
    col: pa.ChunkedArray, needles: Sequence[bytes], *, first: bool = False
) -> set[bytes]:
    """The ``needles`` the string data of ``col`` may hold (see :func:`bytes_hold`);
    ``first``: stop at the first found.

    The values' bytes are scanned in place (no copy), a block at a time so the comparisons
    stay in the cache; blocks overlap by a needle's length less one, so a needle is found
    wherever it lies."""
    found: set[bytes] = set()
    wanted = [n for n in dict.fromkeys(needles) if n]
    if not wanted:
        return found
    over = max(map(len, wanted)) - 1
    for chunk in col.chunks:
        _, offsets, data = chunk.buffers()
        if data is None or len(chunk) == 0:
            continue
        width = np.int64 if pa.types.is_large_string(chunk.type) else np.int32
        off = np.frombuffer(offsets, dtype=width)
        start, end = int(off[chunk.offset]), int(off[chunk.offset + len(chunk)])
        raw = np.frombuffer(data, dtype=np.uint8)
        for a in range(start, end, _SCAN_BLOCK):
            block = raw[a : min(a + _SCAN_BLOCK + over, end)]
            found.update(n for n in wanted if n not in found and _holds(block, n))
            if found and (first or len(found) == len(wanted)):
                return found
    return found


_SCAN_BLOCK = 1 << 18
"""Bytes compared at a time by :func:`bytes_found` (a few cache-sized temporaries): the
72 MB of 3M image paths in 0.05-0.09 s, where copying them into one ``bytes`` to search it
took 0.2-0.4 s."""


def _holds(block: npt.NDArray[np.uint8], needle: bytes) -> bool:
    """Whether ``needle`` occurs in ``block``."""
    n = len(block) - len(needle) + 1
    if n <= 0:
        return False
    hit = block[:n] == needle[0]
    for j in range(1, len(needle)):
        hit &= block[j : n + j] == needle[j]
    return bool(hit.any())


def card_counts(table: pa.Table) -> dict[str, Any]:
    """The card's ``counts`` (as :meth:`Card.to_json` gives them) of a frames table."""
    counts: dict[str, Any] = {"frames": table.num_rows}
    for name in ("sequence", "split", "room", "zone", "fold"):
        if name not in table.column_names:
            continue
        col = table.column(name)
        if col.null_count == len(col):
            continue
        # A dictionary column is counted by its codes (no string per row); equal values
        # under several codes (chunks with their own dictionaries) are summed.
        vc = pc.value_counts(pc.drop_null(col))
        per: dict[str, int] = {}
        values, numbers = vc.field("values").to_pylist(), vc.field("counts").to_pylist()
        for v, n in zip(values, numbers, strict=True):
            per[str(v)] = per.get(str(v), 0) + int(n)
        counts[f"per_{name}"] = {k: per[k] for k in sorted(per)}
    return counts


def derived_table(
    table: pa.Table, keep: npt.NDArray[np.bool_], replace: Mapping[str, pa.Array]
) -> pa.Table:
    """Rows ``keep`` of a validated frames table, with the ``replace`` columns set.

    Equal, column by column and chunk by chunk, to what the pandas path gives
    (``table_to_pandas``, row mask, column assignment, ``validate``), so frames.parquet keeps
    its bytes: one chunk per column, dictionaries unified, NaN (not null) in float columns
    (pandas holds a missing float as NaN). Extra columns take the pandas path itself,
    since their types may change in it.
    """
    from labeltools.schema import FRAMES, as_arrow_table
    from labeltools.tables import table_to_pandas

    keep = np.asarray(keep, dtype=bool)
    mask = None if keep.all() else pa.array(keep)
    n_out = int(keep.sum())
    names = table.column_names
    extras = [n for n in names if FRAMES.get(n) is None and n not in replace]
    pd_extras = None
    if extras:
        df = table_to_pandas(table.select(extras))
        pd_extras = as_arrow_table(df[np.asarray(keep, dtype=bool)].reset_index(drop=True))
    arrays: list[pa.ChunkedArray] = []
    for name in names:
        if name in replace:
            arrays.append(pa.chunked_array([replace[name]]))
            continue
        if name in extras:
            assert pd_extras is not None
            arrays.append(pd_extras.column(name))
            continue
        # One column at a time, so at most one column is copied twice at once.
        col = table.column(name)
        if col.null_count == len(col) and not pa.types.is_dictionary(col.type):
            # An unused optional column: nothing to filter (NaN in a float column).
            nan = pa.types.is_floating(col.type)
            arr = pa.array(np.full(n_out, np.nan), col.type) if nan else pa.nulls(n_out, col.type)
            arrays.append(pa.chunked_array([arr], type=arr.type))
            continue
        if pa.types.is_dictionary(col.type):
            col = pa.table({name: col}).unify_dictionaries().column(0)
        if mask is not None:
            col = col.filter(mask)
        if pa.types.is_floating(col.type) and col.null_count:
            col = pc.fill_null(col, float("nan"))
        if col.num_chunks == 1:
            arr = col.chunk(0)  # already one chunk: no copy
        else:
            arr = col.combine_chunks() if col.num_chunks else pa.array([], type=col.type)
        if pa.types.is_dictionary(arr.type) and len(arr.dictionary) == 0:
            arr = pa.nulls(len(arr), arr.type)  # pandas: an empty categorical
        arrays.append(pa.chunked_array([arr], type=arr.type))
    for name, arr in replace.items():  # a column the table lacks goes last, as in pandas
        if name not in names:
            arrays.append(pa.chunked_array([arr]))
            names = [*names, name]
    return pa.Table.from_arrays(arrays, names=names)
