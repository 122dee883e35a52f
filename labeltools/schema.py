"""Arrow schemas of every labeltools table, and validation against them.

Two tables exist (docs/formats.md): ``poses`` (a trajectory from a tracker or a pose topic) and
``frames`` (one row per labelled image; what training code reads). Each field carries
metadata (``unit``, ``doc``) that is written into Parquet files and into the JSON snapshot
in ``schemas/`` at the repository root (regenerate it with ``labeltools schemas export``).

:func:`validate` turns a DataFrame or Arrow table into a table that conforms to the
schema, or raises :class:`~labeltools.errors.SchemaError` naming every problem at once:
missing columns, wrong types, nulls in required columns and (when not allowed) unexpected
columns. Extra columns are kept, never silently dropped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pyarrow as pa
import pyarrow.compute as pc

from labeltools._typing import PathLike, TableKind
from labeltools.errors import SchemaError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "FRAMES",
    "POSES",
    "SCHEMA_VERSION",
    "FieldSpec",
    "TableSpec",
    "ValidationReport",
    "arrow_schema",
    "export_json",
    "spec",
    "validate",
]

#: Version of the table layouts. Bump the minor for added optional columns, the major for
#: anything a reader of the old version would misread.
SCHEMA_VERSION = "1.0"

METADATA_VERSION_KEY = b"labeltools.schema_version"
METADATA_KIND_KEY = b"labeltools.table"


@dataclass(frozen=True)
class FieldSpec:
    """One column of a table."""

    name: str
    type: pa.DataType
    required: bool
    nullable: bool
    doc: str
    unit: str | None = None

    def arrow_field(self) -> pa.Field:
        meta = {"doc": self.doc}
        if self.unit:
            meta["unit"] = self.unit
        return pa.field(self.name, self.type, nullable=self.nullable, metadata=meta)


@dataclass(frozen=True)
class TableSpec:
    """The declared columns of one table kind."""

    kind: TableKind
    doc: str
    fields: tuple[FieldSpec, ...]
    fill_optional: bool = field(default=False)
    """Add absent optional columns as all-null, so every file has the full layout."""

    def names(self) -> list[str]:
        return [f.name for f in self.fields]

    def get(self, name: str) -> FieldSpec | None:
        for f in self.fields:
            if f.name == name:
                return f
        return None


_DICT = pa.dictionary(pa.int32(), pa.string())
_F64 = pa.float64()

POSES = TableSpec(
    kind="poses",
    doc="A trajectory: one row per pose sample, from a tracker or a pose topic.",
    fields=(
        FieldSpec("timestamp_ns", pa.int64(), True, False, "sample time", "ns"),
        FieldSpec("x", _F64, True, False, "position along world +x (NaN where lost)", "length"),
        FieldSpec("y", _F64, True, False, "position along world +y (NaN where lost)", "length"),
        FieldSpec(
            "yaw",
            _F64,
            True,
            False,
            "heading, CCW from world +x, in (-pi, pi] (NaN where lost)",
            "rad",
        ),
        FieldSpec("z", _F64, False, True, "position along world +z (up)", "length"),
        FieldSpec("qw", _F64, False, True, "orientation quaternion w (w-first, w >= 0)"),
        FieldSpec("qx", _F64, False, True, "orientation quaternion x"),
        FieldSpec("qy", _F64, False, True, "orientation quaternion y"),
        FieldSpec("qz", _F64, False, True, "orientation quaternion z"),
    ),
)

FRAMES = TableSpec(
    kind="frames",
    doc="One row per labelled image: the table training code reads.",
    fill_optional=True,
    fields=(
        FieldSpec("frame_id", pa.string(), True, False, "unique id of the frame in the dataset"),
        FieldSpec("sequence", _DICT, True, False, "run / recording / sequence the frame is from"),
        FieldSpec("timestamp_ns", pa.int64(), False, True, "capture time", "ns"),
        FieldSpec(
            "image_path",
            pa.string(),
            True,
            False,
            "image file, relative to the dataset root (or absolute for imported trees)",
        ),
        FieldSpec("x", _F64, True, False, "ground-plane position along world +x", "length"),
        FieldSpec("y", _F64, True, False, "ground-plane position along world +y", "length"),
        FieldSpec("yaw", _F64, True, False, "heading, CCW from world +x, in (-pi, pi]", "rad"),
        FieldSpec("z", _F64, False, True, "height along world +z", "length"),
        FieldSpec("qw", _F64, False, True, "camera/robot orientation quaternion w (w >= 0)"),
        FieldSpec("qx", _F64, False, True, "orientation quaternion x"),
        FieldSpec("qy", _F64, False, True, "orientation quaternion y"),
        FieldSpec("qz", _F64, False, True, "orientation quaternion z"),
        FieldSpec("room", _DICT, False, True, "room label, e.g. COLD 'CR-A'"),
        FieldSpec("zone", pa.int32(), False, True, "sub-zone id within its room (split-rooms)"),
        FieldSpec("split", _DICT, False, True, "'train', 'val' or 'test'"),
        FieldSpec("fold", pa.int16(), False, True, "k-fold index"),
        FieldSpec(
            "pose_source",
            _DICT,
            True,
            False,
            "where the pose came from: 'aruco', 'bag:/odom', 'cold-filename', ...",
        ),
        FieldSpec(
            "pose_dt_ns",
            pa.int64(),
            False,
            True,
            "time distance to the nearest source pose (sync quality)",
            "ns",
        ),
    ),
)

_SPECS: dict[str, TableSpec] = {"poses": POSES, "frames": FRAMES}


def spec(kind: TableKind) -> TableSpec:
    """Return the :class:`TableSpec` of ``kind`` ('poses' or 'frames')."""
    try:
        return _SPECS[kind]
    except KeyError:
        raise ValueError(f"unknown table kind {kind!r}; expected one of {sorted(_SPECS)}") from None


def arrow_schema(kind: TableKind) -> pa.Schema:
    """The Arrow schema of all declared columns of ``kind``, with schema-level metadata."""
    s = spec(kind)
    return pa.schema(
        [f.arrow_field() for f in s.fields],
        metadata={METADATA_VERSION_KEY: SCHEMA_VERSION.encode(), METADATA_KIND_KEY: kind.encode()},
    )


@dataclass(frozen=True)
class ValidationReport:
    """What :func:`validate` found besides errors."""

    table: pa.Table
    extra_columns: tuple[str, ...]
    filled_columns: tuple[str, ...]


def _compatible(actual: pa.DataType, want: pa.DataType) -> bool:
    """Whether ``actual`` may be cast to ``want`` without changing meaning."""
    if actual.equals(want):
        return True
    if _all_null_type(actual):
        return True
    if pa.types.is_dictionary(want):
        base = actual.value_type if pa.types.is_dictionary(actual) else actual
        return bool(pa.types.is_string(base) or pa.types.is_large_string(base))
    if pa.types.is_string(want):
        return bool(pa.types.is_large_string(actual) or pa.types.is_string(actual)) or (
            pa.types.is_dictionary(actual) and pa.types.is_string(actual.value_type)
        )
    if pa.types.is_floating(want):
        return bool(pa.types.is_floating(actual) or pa.types.is_integer(actual))
    if pa.types.is_integer(want):
        return bool(pa.types.is_integer(actual))
    return False


def _all_null_type(t: pa.DataType) -> bool:
    return bool(
        pa.types.is_null(t) or (pa.types.is_dictionary(t) and pa.types.is_null(t.value_type))
    )


def as_arrow_table(data: pa.Table | pd.DataFrame) -> pa.Table:
    if isinstance(data, pa.Table):
        return data
    import numpy as np

    # No schema here on purpose: pyarrow would silently drop columns not in it.
    table = pa.Table.from_pandas(data, preserve_index=False)
    # from_pandas turns NaN into null; in a plain float column NaN is a value (a lost pose),
    # while pandas' nullable Float64 keeps its own NA -> null.
    for i, name in enumerate(table.column_names):
        col = data[name]
        if isinstance(col.dtype, np.dtype) and col.dtype.kind == "f":
            table = table.set_column(i, table.field(i), pa.array(col.to_numpy(), from_pandas=False))
    return table


def validate(
    data: pa.Table | pd.DataFrame,
    kind: TableKind,
    *,
    source: PathLike | None = None,
    allow_extra: bool = True,
    _unique_ids: bool = False,
) -> ValidationReport:
    """Check ``data`` against the ``kind`` schema and return a conforming Arrow table.

    Declared columns come first in schema order, cast to their declared types (safe casts
    only: int32 -> int64, float32 -> float64, string -> dictionary); extra columns follow
    unchanged. Optional columns of a table with ``fill_optional`` are added as nulls.

    Args:
        data: a pandas DataFrame or pyarrow Table.
        kind: 'poses' or 'frames'.
        source: file the data came from, named in error messages.
        allow_extra: when False, columns not in the schema are an error.
        _unique_ids: the caller knows frame ids are unique (rows of a validated table),
            so they are not hashed again.

    Raises:
        SchemaError: listing every missing column, wrong type, null in a required column,
            non-unique frame id and (with ``allow_extra=False``) unexpected column.
    """
    s = spec(kind)
    where = f"{source}: " if source is not None else ""
    table = as_arrow_table(data)
    problems: list[str] = []
    present = set(table.column_names)
    missing = [f.name for f in s.fields if f.required and f.name not in present]
    if missing:
        problems.append(f"missing required column(s) {', '.join(missing)}")
    extra = tuple(n for n in table.column_names if s.get(n) is None)
    if extra and not allow_extra:
        problems.append(f"unexpected column(s) {', '.join(extra)}")
    if len(set(table.column_names)) != len(table.column_names):
        problems.append("duplicate column names")

    arrays: list[pa.ChunkedArray] = []
    fields: list[pa.Field] = []
    filled: list[str] = []
    for f in s.fields:
        if f.name not in present:
            if not f.required and s.fill_optional:
                arrays.append(pa.chunked_array([pa.nulls(table.num_rows, f.type)]))
                fields.append(f.arrow_field())
                filled.append(f.name)
            continue
        col = table.column(f.name)
        if not _compatible(col.type, f.type):
            problems.append(f"column {f.name} has type {col.type}, expected {f.type}")
            continue
        if not f.nullable and col.null_count:
            first = _first_null(col)
            problems.append(
                f"column {f.name} has {col.null_count} null value(s) (first at row {first}) "
                "but is required"
            )
            continue
        if _all_null_type(col.type):
            col = pa.chunked_array([pa.nulls(table.num_rows, f.type)])
        try:
            col = col.cast(f.type, safe=True)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError) as exc:
            problems.append(f"column {f.name} cannot be stored as {f.type}: {exc}")
            continue
        arrays.append(col)
        fields.append(f.arrow_field())
    if kind == "frames" and "frame_id" in present and not problems and not _unique_ids:
        ids = table.column("frame_id")
        if not _ids_unique(ids):
            dup = _first_duplicate(ids)
            problems.append(f"frame_id is not unique (e.g. {dup!r} appears more than once)")
    if problems:
        raise SchemaError(
            f"{where}not a valid labeltools {kind} table: "
            + "; ".join(problems)
            + f" (schema version {SCHEMA_VERSION}; see docs/formats.md)"
        )
    for name in extra:
        arrays.append(table.column(name))
        fields.append(table.schema.field(name))
    meta = dict(arrow_schema(kind).metadata)
    out = pa.Table.from_arrays(arrays, schema=pa.schema(fields, metadata=meta))
    return ValidationReport(out, extra, tuple(filled))


def _ids_unique(ids: pa.ChunkedArray) -> bool:
    """Whether the (non-null) ``ids`` are unique.

    Ids written in order (``run01-000001``, ...) are strictly increasing, which one
    vectorised comparison shows; otherwise they are hashed (several times slower).
    """
    n = len(ids)
    if n < 2:
        return True
    if pc.all(pc.less(ids[:-1], ids[1:])).as_py():
        return True
    # unique() is cheaper than count_distinct() on strings (no nulls here: checked before).
    return len(pc.unique(ids)) == n


def _first_null(col: pa.ChunkedArray) -> int:
    idx = pc.indices_nonzero(pc.is_null(col))
    return int(idx[0].as_py()) if len(idx) else -1


def _first_duplicate(col: pa.ChunkedArray) -> Any:
    counts = pc.value_counts(col)
    for item in counts:
        if item["counts"].as_py() > 1:
            return item["values"].as_py()
    return None


def check_version(schema: pa.Schema, *, source: PathLike) -> None:
    """Raise SchemaError unless ``schema`` carries a readable labeltools schema version."""
    meta = schema.metadata or {}
    raw = meta.get(METADATA_VERSION_KEY)
    if raw is None:
        raise SchemaError(
            f"{source}: no labeltools schema version in the Parquet metadata; "
            "it was not written by labeltools (write it with labeltools.write_dataset)"
        )
    version = raw.decode()
    major = version.split(".")[0]
    if major != SCHEMA_VERSION.split(".", maxsplit=1)[0]:
        raise SchemaError(
            f"{source}: schema version {version} is not readable by this labeltools "
            f"(reads {SCHEMA_VERSION.split('.', maxsplit=1)[0]}.x); "
            "upgrade labeltools or re-create the dataset"
        )


def _type_json(t: pa.DataType) -> Any:
    if pa.types.is_dictionary(t):
        return {"dictionary": {"index": str(t.index_type), "value": str(t.value_type)}}
    return str(t)


def schema_json(kind: TableKind) -> dict[str, Any]:
    """The language-neutral JSON description of one table."""
    s = spec(kind)
    return {
        "table": kind,
        "schema_version": SCHEMA_VERSION,
        "doc": s.doc,
        "extra_columns": "allowed and kept",
        "fields": [
            {
                "name": f.name,
                "type": _type_json(f.type),
                "required": f.required,
                "nullable": f.nullable,
                "unit": f.unit,
                "doc": f.doc,
            }
            for f in s.fields
        ],
    }


def export_json(directory: PathLike) -> list[Path]:
    """Write ``<kind>.schema.json`` for every table into ``directory``; return the paths."""
    from labeltools._io import atomic_file

    out_dir = Path(directory)
    paths = []
    for kind in sorted(_SPECS):
        path = out_dir / f"{kind}.schema.json"
        text = json.dumps(schema_json(kind), indent=2, sort_keys=False) + "\n"  # type: ignore[arg-type]
        with atomic_file(path, overwrite=True, kind="schema") as tmp:
            tmp.write_text(text, encoding="utf-8")
        paths.append(path)
    return paths
