"""labeltools' Parquet tables (poses, frames, predictions): validated on the way in and out,
written with fixed options so the same table always gives the same bytes."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from labeltools._io import atomic_file
from labeltools._typing import PathLike, TableKind
from labeltools.errors import InputError, SchemaError
from labeltools.schema import check_version, validate

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["read_table", "write_table"]


def write_table(
    data: pa.Table | pd.DataFrame,
    path: PathLike,
    *,
    kind: TableKind,
    overwrite: bool = False,
    metadata: Mapping[str, str] | None = None,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Validate ``data`` as a ``kind`` table and write it atomically as Parquet.

    ``inputs`` are the files the table was made from: the output may not be one of them
    (see :mod:`labeltools._io`).
    """
    report = validate(data, kind)
    with atomic_file(path, overwrite=overwrite, inputs=inputs, kind="poses") as tmp:
        write_parquet(report.table, tmp, metadata=metadata)
    return Path(path)


def write_parquet(table: pa.Table, path: Path, *, metadata: Mapping[str, str] | None) -> None:
    meta = dict(table.schema.metadata or {})
    for k, v in (metadata or {}).items():
        meta[k.encode()] = v.encode()
    table = table.replace_schema_metadata(meta)
    # Fixed options so the same table always gives the same bytes.
    pq.write_table(
        table,
        path,
        compression="zstd",
        use_dictionary=True,
        write_statistics=True,
        row_group_size=1 << 20,
        store_schema=True,
    )


def read_table(path: PathLike, *, kind: TableKind) -> pd.DataFrame:
    """Read and validate a ``kind`` Parquet table written by labeltools."""
    return table_to_pandas(read_arrow(path, kind=kind))


def read_arrow(path: PathLike, *, kind: TableKind, data: pa.Buffer | None = None) -> pa.Table:
    """:func:`read_table` before the pandas conversion: the validated Arrow table.

    ``data``: the file's bytes already in memory (e.g. a memory map of ``path``), parsed
    without reading the file again; ``path`` then only names it in messages.
    """
    p = Path(path)
    if data is None and not p.exists():
        raise InputError(f"{p} does not exist")
    try:
        # From memory: one file, no dataset discovery (nor the pyarrow.dataset import).
        table = pq.read_table(p) if data is None else pq.ParquetFile(pa.BufferReader(data)).read()
    except (pa.ArrowInvalid, OSError) as exc:
        raise InputError(f"{p} is not a readable Parquet file: {exc}") from exc
    check_version(table.schema, source=p)
    kind_meta = (table.schema.metadata or {}).get(b"labeltools.table")
    if kind_meta is not None and kind_meta.decode() != kind:
        raise SchemaError(f"{p} is a {kind_meta.decode()} table, expected a {kind} table")
    report = validate(table, kind, source=p)
    return report.table


def table_to_pandas(table: pa.Table) -> pd.DataFrame:
    import pandas as pd

    mapping = {
        pa.int64(): pd.Int64Dtype(),
        pa.int32(): pd.Int32Dtype(),
        pa.int16(): pd.Int16Dtype(),
    }
    df: pd.DataFrame = table.to_pandas(types_mapper=mapping.get)
    # Required int64 columns never hold nulls; keep them plain numpy int64.
    for name in df.columns:
        if isinstance(df[name].dtype, pd.Int64Dtype) and not df[name].isna().any():
            if name == "timestamp_ns" and table.schema.field(name).nullable:
                continue
            df[name] = df[name].astype("int64")
    return df
