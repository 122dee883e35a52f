"""Hugging Face export: per-split Parquet shards in the Hub layout, with a dataset card.

The folder written by :func:`export_hf` is what a Hub dataset repository holds::

    README.md                              YAML front matter (configs: split -> files) + card
    data/train-00000-of-00002.parquet      images embedded as bytes, one row per frame
    data/train-00001-of-00002.parquet
    data/val-00000-of-00001.parquet
    data/test-00000-of-00001.parquet

so ``datasets.load_dataset(DIR)`` (or the folder pushed to the Hub) gives a
``DatasetDict`` with one split per split of the dataset and an ``image`` column of the
``Image`` feature. Images are embedded, not referenced by path: the folder is
self-contained (it can be uploaded or moved as it is) and nothing resolves against the
working directory. Writing needs only pyarrow; :func:`to_hf` and loading need the
``datasets`` package (``pip install 'labeltools[hf]'``).

Columns: ``frame_id``, ``image`` (struct of ``bytes`` and ``path``, the original
dataset-relative image path), then every column of ``frames.parquet`` but ``image_path``
in its order (categorical columns as plain strings, NaN kept as NaN).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.parquet as pq

from labeltools._typing import IntArray, PathLike
from labeltools.errors import DependencyError
from labeltools.exports._common import (
    Export,
    ExportReport,
    ImageFiles,
    ShardFormat,
    ShardWriter,
    SplitExport,
    card_markdown,
    export_shards,
    image_files,
    plan_shards,
    prepare,
)

if TYPE_CHECKING:
    from typing import Unpack

    import datasets

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions, ShardParams

__all__ = ["export_hf", "to_hf"]

#: Rows per Parquet row group: what the Hub suggests for image datasets (the viewer and
#: streaming read one row group at a time) ...
ROW_GROUP = 100
#: ... and at most this many image bytes, which bounds the writer's memory (about ten
#: times this: 1,000 PNGs of 660 kB export in ~200 MB).
ROW_GROUP_BYTES = 16_000_000
#: Bytes a row costs besides its image (pose columns, ids; before compression).
_ROW_OVERHEAD = 512
#: Bytes a Parquet file costs besides its rows (footer, schema); kept out of the budget.
_FILE_OVERHEAD = 16_384
_VALUE_TYPES: dict[str, str] = {
    "string": "string",
    "large_string": "large_string",
    "bool": "bool",
    "int8": "int8",
    "int16": "int16",
    "int32": "int32",
    "int64": "int64",
    "uint8": "uint8",
    "uint16": "uint16",
    "uint32": "uint32",
    "uint64": "uint64",
    "halffloat": "float16",
    "float": "float32",
    "double": "float64",
}
_IMAGE_TYPE = pa.struct([("bytes", pa.binary()), ("path", pa.string())])


def _metadata_table(ds: Dataset) -> pa.Table:
    """The frames as Arrow (NaN kept, categories as strings), without ``image_path``."""
    from labeltools.schema import validate

    table = validate(ds.frames, "frames").table
    arrays, fields = [], []
    for f, col in zip(table.schema, table.columns, strict=True):
        if f.name == "image_path":
            continue
        plain = col.cast(f.type.value_type) if pa.types.is_dictionary(f.type) else col
        arrays.append(plain)
        fields.append(pa.field(f.name, plain.type, nullable=True, metadata=f.metadata))
    return pa.Table.from_arrays(arrays, schema=pa.schema(fields))


def _hf_schema(meta: pa.Schema, ds: Dataset) -> pa.Schema:
    """``frame_id``, ``image``, the rest; with the features ``datasets`` reads back."""
    fields = [meta.field("frame_id"), pa.field("image", _IMAGE_TYPE, nullable=True)]
    fields += [f for f in meta if f.name != "frame_id"]
    features: dict[str, Any] = {}
    for f in fields:
        if f.name == "image":
            features[f.name] = {"_type": "Image"}
        elif str(f.type) in _VALUE_TYPES:
            features[f.name] = {"dtype": _VALUE_TYPES[str(f.type)], "_type": "Value"}
        # Other (extra) column types are left to `datasets` to infer from Arrow.
    metadata = {
        b"huggingface": json.dumps({"info": {"features": features}}).encode(),
        b"labeltools.export": b"hf",
        b"labeltools.units": ds.card.units.encode(),
    }
    return pa.schema(fields, metadata=metadata)


def _image_path_field(ds: Dataset, i: int) -> str:
    rel = str(ds.frames["image_path"].iat[i])
    # An absolute path would publish the machine's folder layout: keep the file name.
    return os.path.basename(rel) if os.path.isabs(rel) else rel


def _batches(
    ds: Dataset,
    meta: pa.Table,
    schema: pa.Schema,
    images: ImageFiles,
    rows: IntArray,
    progress: Callable[[int], None] | None,
) -> Iterator[pa.Table]:
    groups = plan_shards(images.sizes[rows], max_bytes=ROW_GROUP_BYTES, max_frames=ROW_GROUP)
    for start, stop in groups:
        chunk = rows[start:stop]
        data = [images.read(i) for i in chunk.tolist()]
        names = [_image_path_field(ds, i) for i in chunk.tolist()]
        image = pa.StructArray.from_arrays(
            [pa.array(data, pa.binary()), pa.array(names, pa.string())],
            fields=list(_IMAGE_TYPE),
        )
        part = meta.take(pa.array(chunk))
        cols = [part.column("frame_id"), image]
        cols += [part.column(f.name) for f in schema if f.name not in ("frame_id", "image")]
        yield pa.Table.from_arrays(cols, schema=schema)
        if progress is not None:
            progress(len(chunk))


def _shard_name(split: str, k: int, n: int) -> str:
    return f"data/{split}-{k:05d}-of-{n:05d}.parquet"


def export_hf(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[ShardParams],
) -> tuple[Path, ExportReport]:
    """Write ``dataset`` as a Hugging Face dataset folder (see the module doc).

    Takes ``unsplit_as``, ``overwrite``, ``progress`` and ``max_shard_bytes`` (the bound of
    one Parquet file), in ``options`` or as keywords: see
    :class:`~labeltools.exports.ShardOptions`.

    Returns:
        The output path and an :class:`~labeltools.exports.ExportReport`.

    Raises:
        InputError: frames without a split (and no ``unsplit_as``), missing images.
        OutputError: ``output`` exists, is an input, or cannot be written.
    """
    return export_shards(_FORMAT, dataset, output, options, overrides)


def _shard_writer(job: Export, progress: Callable[[int], None] | None) -> ShardWriter:
    ds = job.ds
    meta = _metadata_table(ds)
    schema = _hf_schema(meta.schema, ds)
    # Min/max statistics of the image bytes would copy two whole images into every page
    # header and the footer, and a dictionary of images never pays; the other columns
    # keep both (readers filter on the statistics).
    stats = [f.name for f in schema if f.name != "image"] + ["image.path"]

    def shard(path: Path, rows: IntArray, start: int, total: int) -> None:
        # Fixed options, no clock: the same dataset gives the same bytes.
        with pq.ParquetWriter(
            path, schema, compression="zstd", use_dictionary=stats, write_statistics=stats
        ) as writer:
            for batch in _batches(ds, meta, schema, job.images, rows, progress):
                writer.write_table(batch, row_group_size=len(batch))

    return shard


def _side_files(job: Export, splits: Mapping[str, SplitExport]) -> dict[str, str]:
    return {"README.md": _readme(job.ds, job.groups, splits, unsplit_as=job.unsplit_as)}


_FORMAT = ShardFormat(
    name="hf",
    row_overhead=_ROW_OVERHEAD,
    file_overhead=_FILE_OVERHEAD,
    shard_name=_shard_name,
    shard_writer=_shard_writer,
    side_files=_side_files,
    folders=("data",),
)


def _yaml_str(s: str) -> str:
    # A JSON string is a valid double-quoted YAML scalar.
    return json.dumps(s, ensure_ascii=False)


def _readme(
    ds: Dataset,
    groups: Mapping[str, IntArray],
    splits: Mapping[str, SplitExport],
    *,
    unsplit_as: str | None,
) -> str:
    front = ["---", f"pretty_name: {_yaml_str(ds.card.name or 'labeltools dataset')}"]
    front += ["tags:", "- robotics", "- visual-localization", "- labeltools"]
    front += ["configs:", "- config_name: default", "  data_files:"]
    for name, s in splits.items():
        front += [f"  - split: {_yaml_str(name)}", "    path:"]
        front += [f"    - {_yaml_str(f)}" for f in s.files]
    front.append("---")
    first = next(iter(splits), "train")
    loading = f"""
```python
from datasets import load_dataset

dd = load_dataset("path/to/this/folder")   # or the Hub repository id
dd["{first}"][0]["image"]                    # a PIL image; poses in x, y, yaw, ...
```

Each split is its own set of files (listed in the YAML above). Do not load the files with
`load_dataset("parquet", data_files=...)` and one pattern: that puts every frame, test
included, into a single "train" split.
"""
    body = card_markdown(
        ds, groups, title="Hugging Face export", loading=loading, unsplit_as=unsplit_as
    )
    return "\n".join(front) + "\n\n" + body


def to_hf(dataset: Dataset | PathLike, *, unsplit_as: str | None = None) -> datasets.DatasetDict:
    """The dataset as an in-memory ``datasets.DatasetDict``: one split per split, images
    embedded (``Image`` feature), the same columns as :func:`export_hf` writes.

    Every image is held in memory; for big datasets write :func:`export_hf` and
    ``datasets.load_dataset(DIR)`` it (memory-mapped).

    Raises:
        DependencyError: the ``datasets`` package is not installed.
        InputError: frames without a split (and no ``unsplit_as``), missing images.
    """
    try:
        import datasets
    except ImportError:
        raise DependencyError(
            "to_hf needs the Hugging Face `datasets` package: pip install 'labeltools[hf]'"
        ) from None
    from labeltools.dataset import Dataset, read_dataset

    ds = dataset if isinstance(dataset, Dataset) else read_dataset(dataset)
    ds, groups, _ = prepare(ds, unsplit_as=unsplit_as)
    images = image_files(ds)
    meta = _metadata_table(ds)
    schema = _hf_schema(meta.schema, ds)
    features = datasets.Features.from_arrow_schema(schema)
    card = card_markdown(ds, groups, title="in memory", loading="`labeltools.exports.to_hf`")
    out = {}
    for name, rows in groups.items():
        parts = list(_batches(ds, meta, schema, images, rows, None))
        table = pa.concat_tables(parts) if parts else schema.empty_table()
        out[name] = datasets.Dataset.from_dict(
            {c: table.column(c) for c in table.column_names},
            info=datasets.DatasetInfo(description=card, features=features),
            split=datasets.NamedSplit(name),
        )
    return datasets.DatasetDict(out)
