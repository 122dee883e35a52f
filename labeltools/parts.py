"""The parts layout: one ``frames/part-<sequence>.parquet`` per recording.

A dataset made of many recordings (one per worker of a cluster job, one per session) may
keep its frames as one Parquet file per sequence instead of one ``frames.parquet``::

    dataset/
      frames/part-run1.parquet   the frames of sequence run1 (the same columns in every part)
      frames/part-run2.parquet
      dataset.json               the card: "layout": "parts" and the parts in order
      images/run1/...            images, as in the single-file layout

The folder is not hive-partitioned (``frames/sequence=run1/``): hive drops the
``sequence`` column from each file and Hugging Face ``datasets`` does not put it back.

Workers write their parts with :func:`write_part` into the output's temporary folder
(:attr:`labeltools.dataset.DatasetWriter.tmp`, a plain path they can be given), and the
coordinator calls :meth:`~labeltools.dataset.DatasetWriter.finish_parts`, which checks
the parts and writes the card; the output then appears by one rename, as every output.

Part names (:func:`part_file_name`) percent-encode, as ``%XX`` per UTF-8 byte, ``%``
itself, ``/``, ``\\``, control characters (NUL included), the characters Windows
forbids (``: * ? " < > |``), a leading ``.`` and a trailing ``.`` or space; every other
character is kept. The encoding is reversible (:func:`part_sequence`), so two sequences
never get the same name. Names that differ only in letter case would be one file on a
case-insensitive filesystem (macOS, Windows): :func:`write_part` refuses to replace a part
whose name differs from its own only by case, and :func:`finish_parts` refuses a parts
dataset with two such sequences (the single-file layout can hold them).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import secrets
import shutil
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from labeltools._typing import PathLike, Units
from labeltools.card import PARTS_DIR, Card, Step
from labeltools.errors import InputError, ParameterError, SchemaError
from labeltools.frames_arrow import card_counts
from labeltools.schema import check_version, validate

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.dataset import DatasetWriter

__all__ = [
    "LAYOUT_PARTS",
    "PARTS_DIR",
    "PartInfo",
    "card_parts",
    "finish_parts",
    "part_file_name",
    "part_sequence",
    "part_steps",
    "read_layout",
    "read_parts",
    "write_part",
]

log = logging.getLogger(__name__)

#: The card's ``layout`` value of a parts dataset (a card without ``layout`` is single-file).
LAYOUT_PARTS = "parts"
_PREFIX = "part-"
_SUFFIX = ".parquet"
_UNSAFE = frozenset('%/\\:*?"<>|\x7f')
_NAME_MAX = 255  # bytes: the limit of ext4, XFS, APFS and NTFS


def _escape(ch: str) -> str:
    return "".join(f"%{b:02X}" for b in ch.encode("utf-8"))


def part_file_name(sequence: str) -> str:
    """``part-<sequence>.parquet``, with unsafe characters percent-encoded (module doc).

    Raises:
        ParameterError: ``sequence`` is empty, not text, or its name would exceed 255 bytes.
    """
    if not isinstance(sequence, str) or not sequence:
        raise ParameterError(f"a part's sequence must be a non-empty string, got {sequence!r}")
    chars = [_escape(c) if c in _UNSAFE or ord(c) < 0x20 else c for c in sequence]
    if sequence[0] == ".":
        chars[0] = _escape(".")
    if sequence[-1] in ". " and (len(sequence) > 1 or sequence[0] != "."):
        chars[-1] = _escape(sequence[-1])
    name = _PREFIX + "".join(chars) + _SUFFIX
    if len(name.encode("utf-8")) > _NAME_MAX:
        raise ParameterError(
            f"sequence {sequence[:40]!r}... is too long for a part file name "
            f"({len(name.encode('utf-8'))} bytes, at most {_NAME_MAX}); shorten the sequence name"
        )
    return name


def part_sequence(file_name: str) -> str:
    """The sequence of a part file name: the inverse of :func:`part_file_name`.

    Raises:
        ValueError: ``file_name`` is not a name :func:`part_file_name` gives.
    """
    if not (file_name.startswith(_PREFIX) and file_name.endswith(_SUFFIX)):
        raise ValueError(f"{file_name!r} is not a part file name (part-<sequence>.parquet)")
    body = file_name[len(_PREFIX) : -len(_SUFFIX)]
    out = bytearray()
    i = 0
    while i < len(body):
        if body[i] == "%":
            try:
                out.append(int(body[i + 1 : i + 3], 16))
            except ValueError:
                raise ValueError(f"{file_name!r} holds a bad escape at {i}") from None
            i += 3
        else:
            out += body[i].encode("utf-8")
            i += 1
    try:
        sequence = out.decode("utf-8")
        canonical = part_file_name(sequence)
    except (UnicodeDecodeError, ParameterError):
        raise ValueError(f"{file_name!r} is not a part file name labeltools writes") from None
    if canonical != file_name:
        raise ValueError(f"{file_name!r} is not the canonical part name {canonical!r}")
    return sequence


def _case_clashes(sequences: Iterable[str]) -> tuple[str, str] | None:
    seen: dict[str, str] = {}
    for s in sequences:
        key = part_file_name(s).casefold()
        if key in seen and seen[key] != s:
            return seen[key], s
        seen.setdefault(key, s)
    return None


@dataclass(frozen=True)
class PartInfo:
    """One written part: what :func:`write_part` returns and the card lists."""

    sequence: str
    file: str
    """Path inside the dataset, ``frames/part-<...>.parquet``."""
    rows: int
    sha256: str
    """Hex sha256 of the file's bytes."""
    extra_columns: tuple[str, ...] = ()
    """Columns beyond the frames schema, in file order."""

    def __post_init__(self) -> None:
        # A PartInfo rebuilt from JSON (``PartInfo(**record)``) gets a list here.
        object.__setattr__(self, "extra_columns", tuple(self.extra_columns))

    def to_json(self) -> dict[str, Any]:
        """The card's entry of this part."""
        return {"sequence": self.sequence, "file": self.file, "rows": self.rows,
                "sha256": self.sha256}  # fmt: skip


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_part(
    root: Path,
    sequence: str,
    frames: pd.DataFrame | pa.Table,
    *,
    units: Units,
    provenance: Sequence[Step] = (),
) -> PartInfo:
    """Validate the frames of one ``sequence`` and write them as ``root/frames/part-...``.

    ``root`` is the dataset being built (the temporary folder of
    :func:`~labeltools.dataset.open_writer`); this needs only the path, so it runs in a
    worker process. The file is written under a hidden temporary name and renamed, so a
    killed worker never leaves a part that looks finished. The Parquet options and
    metadata are those of ``frames.parquet`` (``provenance``: the steps that made these
    frames), so identical frames give identical bytes.

    Raises:
        SchemaError: the frames do not match the frames schema, or a row has another
            sequence.
        OutputError: a part whose name differs only by letter case exists (module doc).
    """
    from labeltools.dataset import PROVENANCE_KEY
    from labeltools.tables import write_parquet

    name = part_file_name(sequence)
    report = validate(frames, "frames")
    table = report.table
    seq = table.column("sequence")
    if seq.type != pa.string():
        seq = seq.cast(pa.string())
    others = pc.filter(seq, pc.not_equal(seq, sequence))
    if len(others):
        raise SchemaError(
            f"part {name}: {len(others):,} row(s) have sequence {others[0].as_py()!r}, not "
            f"{sequence!r}; a part holds the frames of one sequence: write one part per sequence"
        )
    if not Path(root).is_dir():
        raise InputError(
            f"{root} is not a folder; give write_part the folder of the dataset being built "
            "(DatasetWriter.tmp of open_writer)"
        )
    folder = Path(root) / PARTS_DIR
    folder.mkdir(exist_ok=True)
    final = folder / name
    rand = "".join(secrets.choice("abcdefghijklmnopqrstuvwxyz0123456789") for _ in range(8))
    tmp = folder / f".{name}.{rand}.tmp"
    prov = json.dumps([s.to_json() for s in provenance], sort_keys=True, default=str)
    try:
        write_parquet(
            table, tmp, metadata={PROVENANCE_KEY.decode(): prov, "labeltools.units": units}
        )
        digest = _sha256(tmp)
        _commit_part(tmp, final)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return PartInfo(
        sequence=sequence,
        file=f"{PARTS_DIR}/{name}",
        rows=table.num_rows,
        sha256=digest,
        extra_columns=tuple(report.extra_columns),
    )


def _commit_part(tmp: Path, final: Path) -> None:
    from labeltools._rename import move_noreplace
    from labeltools.errors import OutputError

    try:
        move_noreplace(tmp, final)
    except FileExistsError:
        if final.name not in os.listdir(final.parent):
            clash = next(
                n for n in os.listdir(final.parent) if n.casefold() == final.name.casefold()
            )
            raise OutputError(
                f"part {final.name} would replace {clash}: their sequences differ only in "
                "letter case and this filesystem ignores case; rename one sequence"
            ) from None
        os.replace(tmp, final)  # the same sequence written again (a retried worker)


def _diff_schemas(a: pa.Schema, b: pa.Schema) -> str:
    fa, fb = {f.name: f for f in a}, {f.name: f for f in b}
    only_a = [n for n in fa if n not in fb]
    only_b = [n for n in fb if n not in fa]
    typed = [f"{n} ({fa[n].type} vs {fb[n].type})" for n in fa if n in fb and fa[n] != fb[n]]
    said = []
    if only_a:
        said.append("only the first has " + ", ".join(only_a))
    if only_b:
        said.append("only the second has " + ", ".join(only_b))
    if typed:
        said.append("types differ: " + ", ".join(typed))
    if not said and a.names != b.names:
        said.append("the columns are in another order")
    return "; ".join(said) or "the schemas differ"


def _concat(tables: Sequence[pa.Table], names: Sequence[str]) -> pa.Table:
    """The part tables, in order, as one table; their schemas must agree."""
    bare = [t.replace_schema_metadata(None) for t in tables]
    for t, name in zip(bare[1:], names[1:], strict=True):
        if not t.schema.equals(bare[0].schema):
            raise SchemaError(
                f"parts {names[0]} and {name} do not have the same columns "
                f"({_diff_schemas(bare[0].schema, t.schema)}); every part of a dataset holds "
                "the same columns: write them from frames of the same form"
            )
    return pa.concat_tables(bare)


def _empty() -> pa.Table:
    from labeltools.schema import arrow_schema

    return validate(arrow_schema("frames").empty_table(), "frames").table


def finish_parts(
    writer: DatasetWriter,
    card: Card,
    parts: Sequence[PartInfo],
    *,
    layout: Literal["parts", "single"] = "parts",
    allow_empty: bool = False,
) -> None:
    """:meth:`labeltools.dataset.DatasetWriter.finish_parts` (see there)."""
    if layout not in ("parts", "single"):
        raise ParameterError(f"layout must be 'parts' or 'single', got {layout!r}")
    folder = writer.tmp / PARTS_DIR
    seqs = [p.sequence for p in parts]
    dup = next((s for i, s in enumerate(seqs) if s in seqs[:i]), None)
    if dup is not None:
        raise ParameterError(f"sequence {dup!r} is given as two parts; give each part once")
    for p in parts:
        if p.file != f"{PARTS_DIR}/{part_file_name(p.sequence)}":
            raise ParameterError(f"part {p.file} is not the file of sequence {p.sequence!r}")
    clash = _case_clashes(seqs) if layout == "parts" else None
    if clash is not None:
        raise InputError(
            f"sequences {clash[0]!r} and {clash[1]!r} differ only in letter case, so their "
            "parts would be one file on a case-insensitive filesystem; rename one, or pass "
            "layout='single'"
        )
    on_disk = set(os.listdir(folder)) if folder.is_dir() else set()
    for stale in sorted(n for n in on_disk if n.startswith(".") and n.endswith(".tmp")):
        log.info("removing %s, left by a worker that stopped", stale)
        (folder / stale).unlink()
        on_disk.discard(stale)
    want = {Path(p.file).name for p in parts}
    missing = sorted(want - on_disk)
    if missing:
        raise InputError(
            f"part {folder / missing[0]} is missing ({len(missing)} of {len(parts)} parts "
            "given are not on disk); write every part with write_part before finish_parts"
        )
    extra = sorted(on_disk - want)
    if extra:
        raise InputError(
            f"{folder / extra[0]} is not one of the {len(parts)} parts given "
            f"({len(extra)} more file(s) than parts); pass every part written, or remove it"
        )
    tables = []
    for p in parts:
        path = writer.tmp / p.file
        if _sha256(path) != p.sha256:
            raise InputError(
                f"part {path} changed after write_part returned (its sha256 is not the one "
                "given); write each sequence once, or pass the PartInfo of its last write"
            )
        table = pq.read_table(path)
        if table.num_rows != p.rows:
            raise ParameterError(f"part {p.file} holds {table.num_rows:,} rows, not {p.rows:,}")
        tables.append(table)
    total = sum(p.rows for p in parts)
    if total == 0 and not allow_empty:
        writer.finish(pa.table({}), card)  # raises: nothing kept
    if layout == "single":
        table = _concat(tables, [p.file for p in parts]) if tables else _empty()
        writer.finish(table, card, allow_empty=allow_empty)
        if folder.is_dir():
            shutil.rmtree(folder)
        return
    folder.mkdir(exist_ok=True)  # also when empty: frames/ is what marks the layout
    table = _concat(tables, [p.file for p in parts]) if tables else None
    extras: tuple[str, ...] = ()
    if table is not None:
        # Frame ids must stay unique across parts.
        report = validate(table, "frames")
        extras = tuple(report.extra_columns)
        counts = card_counts(report.table)
    else:
        counts = {"frames": 0}
    writer._write_card(
        card,
        extras,
        counts,
        {"layout": LAYOUT_PARTS, "parts": [p.to_json() for p in parts]},
    )


# ----------------------------------------------------------------------------- reading


def card_parts(card_path: PathLike) -> list[PartInfo] | None:
    """The parts a card lists, in order; None for a single-file card (no ``layout``).

    Raises:
        SchemaError: the card's ``layout`` or ``parts`` is not one labeltools writes.
    """
    p = Path(card_path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None  # read_card says what is wrong with it
    if not isinstance(doc, dict) or doc.get("layout") in (None, "single"):
        return None
    if doc["layout"] != LAYOUT_PARTS:
        raise SchemaError(
            f"{p}: layout {doc['layout']!r} is not 'parts' or 'single'; this labeltools "
            "reads those two: upgrade labeltools or re-create the dataset"
        )
    entries = doc.get("parts")
    out: list[PartInfo] = []
    try:
        if not isinstance(entries, list):
            raise TypeError(entries)
        for e in entries:
            out.append(
                PartInfo(str(e["sequence"]), str(e["file"]), int(e["rows"]), str(e["sha256"]))
            )
    except (KeyError, TypeError, ValueError):
        raise SchemaError(
            f"{p}: 'parts' is not a list of {{sequence, file, rows, sha256}} objects; restore "
            "the card or re-create the dataset"
        ) from None
    return out


def read_layout(root: Path, card_path: Path) -> pa.Table | None:
    """The frames of a parts dataset (:func:`read_parts`); None for a single-file card."""
    from labeltools.card import FRAMES_NAME

    parts = card_parts(card_path)
    if parts is None and not (root / FRAMES_NAME).is_file():
        raise InputError(
            f"{root} is not a labeltools dataset: {FRAMES_NAME} is missing (its card does not "
            f"say layout 'parts', so {PARTS_DIR}/ is not read)"
        )
    return None if parts is None else read_parts(root, parts, card_path)


def read_parts(root: Path, parts: Sequence[PartInfo], card_path: Path) -> pa.Table:
    """The frames of a parts dataset, in the card's part order, checked against the card.

    Raises:
        InputError: a part is missing, modified (sha256), or not listed in the card.
        SchemaError: a part is not a labeltools frames table, or the parts disagree.
    """
    from labeltools.card import FRAMES_NAME

    folder = root / PARTS_DIR
    fix = "restore it, or re-create the dataset with the step that wrote it"
    if (root / FRAMES_NAME).exists():
        raise InputError(
            f"{root} holds both {FRAMES_NAME} and the {PARTS_DIR}/ its card lists; one "
            f"dataset has one layout: remove {FRAMES_NAME} or re-create the dataset"
        )
    listed = {Path(p.file).name for p in parts}
    for p in parts:
        if p.file != f"{PARTS_DIR}/{Path(p.file).name}" or "/" in Path(p.file).name:
            raise SchemaError(f"{card_path}: part file {p.file!r} is not inside {PARTS_DIR}/")
    on_disk = sorted(os.listdir(folder)) if folder.is_dir() else []
    extra = [n for n in on_disk if n not in listed]
    if extra:
        raise InputError(
            f"{folder / extra[0]} is not a part listed in {card_path.name}; remove it, or "
            "re-create the dataset to include it"
        )
    tables: list[pa.Table] = []
    for p in parts:
        path = root / p.file
        try:
            data = path.read_bytes()
        except FileNotFoundError:
            raise InputError(f"part {path} listed in {card_path.name} is missing; {fix}") from None
        except OSError as exc:
            raise InputError(f"part {path} cannot be read ({exc}); {fix}") from exc
        if hashlib.sha256(data).hexdigest() != p.sha256:
            raise InputError(
                f"part {path} was modified after the dataset was written (its sha256 is not "
                f"the one in {card_path.name}); {fix}"
            )
        try:
            table = pq.read_table(pa.BufferReader(data))
        except (pa.ArrowInvalid, OSError) as exc:
            raise InputError(f"part {path} is not a readable Parquet file: {exc}") from exc
        check_version(table.schema, source=path)
        if table.num_rows != p.rows:
            raise SchemaError(
                f"part {path} holds {table.num_rows:,} rows, {card_path.name} says {p.rows:,}; "
                f"{fix}"
            )
        tables.append(table)
    if not tables:
        return _empty()
    table = _concat(tables, [p.file for p in parts])
    return validate(table, "frames", source=folder).table


def part_steps(root: Path, part: PartInfo) -> list[Mapping[str, Any]]:
    """The provenance kept in a part's Parquet metadata (the steps that made its frames)."""
    from labeltools.dataset import PROVENANCE_KEY

    meta = pq.read_schema(root / part.file).metadata or {}
    raw = meta.get(PROVENANCE_KEY)
    doc = json.loads(raw) if raw else []
    return list(doc) if isinstance(doc, list) else []
