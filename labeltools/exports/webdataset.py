"""WebDataset export: tar shards per split, for streaming training at scale.

The folder written by :func:`export_webdataset`::

    README.md              the card: counts, units, conventions, provenance, leakage
    export.json            machine-readable: splits -> shard files and brace URLs, units
    train-000000.tar       samples: <key>.png (or .jpg, ...) + <key>.json, in frame order
    train-000001.tar
    val-000000.tar
    test-000000.tar

A sample's key is its position in its split, zero-padded (``00000042``): frame ids may
hold dots and slashes, which WebDataset reads as extensions and folders, so the frame id
travels in the JSON instead. The JSON holds ``frame_id``, ``sequence``, ``timestamp_ns``,
``split``, ``units``, ``pose`` (``x``, ``y``, ``yaw``, ``z``, ``qw``..``qz``; null where
unknown or not finite), ``room``, ``zone``, ``fold``, ``pose_source``, ``pose_dt_ns``,
the original ``image_path`` and any extra columns. Writing needs only the standard
library; reading needs the ``webdataset`` package (``pip install 'labeltools[webdataset]'``).
"""

from __future__ import annotations

import io
import json
import math
import tarfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._typing import IntArray, PathLike
from labeltools._version import __version__
from labeltools.exports._common import (
    Export,
    ExportReport,
    ImageFiles,
    ShardFormat,
    ShardWriter,
    SplitExport,
    card_markdown,
    export_shards,
)

if TYPE_CHECKING:
    from typing import Unpack

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions, WebDatasetParams

__all__ = ["export_webdataset", "sample_json"]

POSE_KEYS = ("x", "y", "yaw", "z", "qw", "qx", "qy", "qz")
#: Tar bytes a sample costs besides its image: two 512-byte headers, padding, the JSON.
_SAMPLE_OVERHEAD = 2048
#: A tar file ends with two zero blocks and is padded to 10 kB records.
_FILE_OVERHEAD = tarfile.RECORDSIZE + 1024


def _clean(v: Any) -> Any:
    """A JSON value: numpy scalars to Python, NaN/inf and pandas NA to null."""
    if v is None:
        return None
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, int | float | str | bool):
        return v
    try:
        import pandas as pd

        if pd.isna(v):
            return None
    except (TypeError, ValueError):
        pass
    return str(v)


def sample_json(row: Mapping[str, Any], *, units: str) -> dict[str, Any]:
    """The ``<key>.json`` document of one frames row (a column -> value mapping)."""
    doc: dict[str, Any] = {
        "frame_id": _clean(row["frame_id"]),
        "sequence": _clean(row["sequence"]),
        "timestamp_ns": _clean(row.get("timestamp_ns")),
        "split": _clean(row.get("split")),
        "units": units,
        "pose": {k: _clean(row.get(k)) for k in POSE_KEYS},
    }
    for k in ("room", "zone", "fold", "pose_source", "pose_dt_ns", "image_path"):
        doc[k] = _clean(row.get(k))
    for k, v in row.items():
        if k not in doc and k not in POSE_KEYS:
            doc[k] = _clean(v)
    return doc


def _member(name: str, size: int) -> tarfile.TarInfo:
    # Fixed owner, mode and time: the same dataset gives the same bytes.
    info = tarfile.TarInfo(name)
    info.size = size
    info.mtime = 0
    info.mode = 0o644
    info.uid = info.gid = 0
    info.uname = info.gname = ""
    return info


def _write_shard(
    path: Path,
    ds: Dataset,
    images: ImageFiles,
    rows: IntArray,
    first_key: int,
    width: int,
    progress: Callable[[int], None] | None,
) -> None:
    records: list[dict[str, Any]] = ds.frames.iloc[rows].to_dict("records")  # type: ignore[assignment]
    with tarfile.open(path, "w", format=tarfile.USTAR_FORMAT) as tar:
        for n, (i, row) in enumerate(zip(rows.tolist(), records, strict=True)):
            key = f"{first_key + n:0{width}d}"
            data = images.read(i)
            tar.addfile(_member(f"{key}.{images.suffix(i) or 'img'}", len(data)), io.BytesIO(data))
            doc = json.dumps(sample_json(row, units=ds.card.units), allow_nan=False).encode()
            tar.addfile(_member(f"{key}.json", len(doc)), io.BytesIO(doc))
            if progress is not None and (n + 1) % 100 == 0:
                progress(100)
        if progress is not None and len(rows) % 100:
            progress(len(rows) % 100)


def _brace(name: str, n: int) -> str:
    return f"{name}-000000.tar" if n == 1 else f"{name}-{{000000..{n - 1:06d}}}.tar"


def export_webdataset(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[WebDatasetParams],
) -> tuple[Path, ExportReport]:
    """Write ``dataset`` as WebDataset tar shards, one shard set per split (see module doc).

    Takes ``unsplit_as``, ``overwrite``, ``progress``, ``max_shard_bytes`` (the bound of one
    tar file: images plus about 2 kB a sample) and ``max_shard_frames``, in ``options`` or
    as keywords: see :class:`~labeltools.exports.ShardOptions`. Return value and errors
    are those of :func:`~labeltools.exports.export_hf`.
    """
    return export_shards(_FORMAT, dataset, output, options, overrides)


def _shard_writer(job: Export, progress: Callable[[int], None] | None) -> ShardWriter:
    def shard(path: Path, rows: IntArray, start: int, total: int) -> None:
        width = max(8, len(str(total - 1)))
        _write_shard(path, job.ds, job.images, rows, start, width, progress)

    return shard


def _side_files(job: Export, splits: Mapping[str, SplitExport]) -> dict[str, str]:
    return {
        "export.json": json.dumps(_export_json(job.ds, splits), indent=2) + "\n",
        "README.md": _readme(job.ds, job.groups, splits, job.unsplit_as),
    }


_FORMAT = ShardFormat(
    name="webdataset",
    row_overhead=_SAMPLE_OVERHEAD,
    file_overhead=_FILE_OVERHEAD,
    shard_name=lambda split, k, n: f"{split}-{k:06d}.tar",
    shard_writer=_shard_writer,
    side_files=_side_files,
    frame_limit=True,
)


def _export_json(ds: Dataset, splits: Mapping[str, SplitExport]) -> dict[str, Any]:
    from labeltools.dataset import CONVENTIONS

    return {
        "format": "webdataset",
        "labeltools_version": __version__,
        "name": ds.card.name,
        "units": ds.card.units,
        "conventions": CONVENTIONS,
        "sample": {"image": "<key>.<png|jpg|...>", "json": "<key>.json"},
        "splits": {
            name: {"frames": s.frames, "shards": list(s.files), "url": _brace(name, len(s.files))}
            for name, s in splits.items()
        },
        "provenance": [
            {"step": st.step, "version": st.version, "parameters": dict(st.parameters)}
            for st in ds.card.provenance
        ],
    }


def _readme(
    ds: Dataset,
    groups: Mapping[str, IntArray],
    splits: Mapping[str, SplitExport],
    unsplit_as: str | None,
) -> str:
    first = next(iter(splits), "train")
    url = _brace(first, len(splits[first].files)) if splits else "train-000000.tar"
    loading = f"""
```python
import webdataset as wds

train = (
    wds.WebDataset("path/to/this/folder/{url}", shardshuffle=False)
    .decode("rgb8")              # <key>.png -> HxWx3 uint8; <key>.json -> dict
    .to_tuple("png;jpg", "json")
)
image, meta = next(iter(train))  # meta["frame_id"], meta["pose"]["x"], ...
```

`export.json` lists every split's shards and its brace URL. The sample key is the
frame's position in its split; the frame id is in the JSON.
"""
    return card_markdown(
        ds, groups, title="WebDataset export", loading=loading, unsplit_as=unsplit_as
    )
