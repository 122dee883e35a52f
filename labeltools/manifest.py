"""Many recordings: manifest files, globs expanded by labeltools, and shards of a job array.

A manifest lists one recording per row, with settings that differ between recordings.
CSV: a header row naming the columns, then one row per recording; lines starting with
``#`` and blank lines are skipped, an empty cell is "not given" (the command's option or
default applies), a cell holding a comma is quoted::

    # runs.csv
    path,sequence,arena,offset_ms,tf_frames
    bags/hall_*.bag,,arenas/hall.toml,,
    bags/lab.bag,lab_morning,arenas/lab.toml,12.5,"map,base_link"

TOML: one ``[[recording]]`` table per recording, with the same keys::

    # runs.toml
    [[recording]]
    path = "bags/hall_*.bag"
    arena = "arenas/hall.toml"

    [[recording]]
    path = ["bags/lab_0.bag", "bags/lab_1.bag"]   # one ROS1 recording in two parts
    sequence = "lab_morning"
    offset_ms = 12.5

Columns are :data:`MANIFEST_COLUMNS`. ``path`` is what the command reads as its input
(bag-extract: the bag; aruco-track: the overhead video or image folder; sync: the onboard
frames, unless ``frames`` is given). Relative paths in any column resolve against the
manifest's folder, never the working directory; ``~`` is the home folder.

``path`` may be a glob (``*``, ``?``, ``[...]``, ``**`` for any depth): each match, in
sorted order, is one recording with the row's settings. A recording of several files (a
ROS1 bag split in parts) is one ``path`` cell with parts separated by ``;`` in CSV, or an
array in TOML; each part may be a glob, and all matches are parts of the one recording
(``hall_*.bag;`` with a trailing ``;`` makes every match a part). A pattern naming an
existing file (``run[1].bag``) is taken literally.

Messages name the manifest and the row: in CSV the line number an editor shows, in TOML
the table's number (``runs.toml recording 3``).

- INVARIANT: every error reading a manifest is one line naming the manifest (and the row,
  column and value when it is about one) and saying what to do.
- INVARIANT: a manifest never gives the same file twice, nor the same sequence name twice.
- INVARIANT: relative paths in a manifest resolve against the manifest's folder.
- INVARIANT: glob matches are sorted; literal inputs keep the order given; an input given
  twice (resolved) is kept once, at its first position.
- INVARIANT: every item is in exactly one shard of any N, shard sizes differ by at most
  one, and which shard an item is in does not depend on the order items are given in.
"""

from __future__ import annotations

import csv
import glob
import itertools
import math
import os
import re
import tomllib
from collections.abc import Callable, Collection, Iterable, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, NamedTuple, TypeAlias, TypeVar

from labeltools._text import brief, read_text
from labeltools._typing import PathLike
from labeltools.errors import ConfigError, InputError, ParameterError

__all__ = [
    "MANIFEST_COLUMNS",
    "ManifestColumn",
    "Recording",
    "Shard",
    "check_columns",
    "expand_inputs",
    "parse_shard",
    "read_manifest",
]

T = TypeVar("T")
ColumnKind: TypeAlias = Literal["paths", "path", "name", "text", "frames", "ms"]


class ManifestColumn(NamedTuple):
    """One manifest column: its name (the :class:`Recording` field), kind, description."""

    name: str
    kind: ColumnKind
    description: str


#: Every manifest column, in the order docs and messages list them.
MANIFEST_COLUMNS: tuple[ManifestColumn, ...] = (
    ManifestColumn("path", "paths", "the recording: a file, folder or glob; parts split by ;"),
    ManifestColumn("sequence", "name", "sequence name [default: from the file name]"),
    ManifestColumn("image_topic", "text", "bag-extract: image topic"),
    ManifestColumn("pose_topic", "text", "bag-extract: pose topic"),
    ManifestColumn("tf_frames", "frames", "bag-extract: TARGET,SOURCE frames of the pose"),
    ManifestColumn("camera_frame", "text", "bag-extract: TF frame of the onboard camera"),
    ManifestColumn("body_frame", "text", "bag-extract: robot frame the camera mount is from"),
    ManifestColumn("camera_info_topic", "text", "bag-extract: CameraInfo topic"),
    ManifestColumn("arena", "path", "aruco-track: arena TOML file"),
    ManifestColumn("camera", "path", "aruco-track: overhead camera calibration file"),
    ManifestColumn("onboard_camera", "path", "bag-extract, sync: onboard camera file"),
    ManifestColumn("times", "path", "aruco-track: overhead frame times CSV (frame,timestamp_ns)"),
    ManifestColumn("onboard_times", "path", "sync: onboard frame times CSV, for a video"),
    ManifestColumn("offset_ms", "ms", "sync: onboard clock ahead of overhead clock, ms"),
    ManifestColumn("frames", "path", "sync: onboard frames (folder, CSV or video)"),
    ManifestColumn("poses", "path", "sync: poses table written by aruco-track"),
)
_COLUMNS = {c.name: c for c in MANIFEST_COLUMNS}
_KNOWN = ", ".join(_COLUMNS)
#: As the command line's --offset-ms: far beyond any clock offset, far from ns overflow.
_OFFSET_LIMIT_MS = 1e9
_SEQUENCE = re.compile(r"[A-Za-z0-9_+-][A-Za-z0-9._+-]*")
_MAGIC = re.compile(r"[*?[]")


@dataclass(frozen=True)
class Recording:
    """One recording and the settings its manifest row gives (None: not given).

    A recording is usually one file or folder; a ROS1 bag split in parts is several
    files, all in ``paths`` (``path`` is the first). Paths are absolute when read from a
    manifest.
    """

    paths: tuple[Path, ...]
    sequence: str | None = None
    """None: the command names the sequence after the file, as without a manifest."""
    image_topic: str | None = None
    pose_topic: str | None = None
    tf_frames: str | None = None
    camera_frame: str | None = None
    body_frame: str | None = None
    camera_info_topic: str | None = None
    arena: Path | None = None
    camera: Path | None = None
    onboard_camera: Path | None = None
    times: Path | None = None
    onboard_times: Path | None = None
    offset_ms: float | None = None
    frames: Path | None = None
    poses: Path | None = None
    row: int = 0
    """1-based line (CSV) or table number (TOML) in the manifest; 0 when not from one."""
    source: Path | None = None
    """The manifest the recording was read from."""

    @property
    def path(self) -> Path:
        """The recording's (first) file or folder."""
        return self.paths[0]

    @property
    def key(self) -> str:
        """What shards sort recordings by: the first path (unique within a manifest)."""
        return self.path.as_posix()

    @property
    def where(self) -> str:
        """``runs.csv line 4`` (for messages), or the path when not from a manifest."""
        if self.source is None:
            return str(self.path)
        return f"{self.source} {_row_word(self.source)} {self.row}"

    def settings(self) -> dict[str, Any]:
        """The per-recording settings given (not None), by column name."""
        skip = {"paths", "sequence", "row", "source"}
        return {
            f.name: v
            for f in fields(self)
            if f.name not in skip and (v := getattr(self, f.name)) is not None
        }


def _row_word(source: Path) -> str:
    return "recording" if source.suffix.lower() == ".toml" else "line"


def _row(rec: Recording) -> str:
    """``line 4`` (the manifest named once, earlier in the message)."""
    return rec.where if rec.source is None else f"{_row_word(rec.source)} {rec.row}"


# ----------------------------------------------------------------------------- reading


def read_manifest(
    path: PathLike, *, check_exists: bool | Iterable[str] = True
) -> tuple[Recording, ...]:
    """The recordings a CSV or TOML manifest lists, in its order (glob matches sorted).

    Args:
        check_exists: True: every path given must exist; False: none is checked (globs
            must still match); column names (``{"path", "arena"}``): only those columns'
            paths, e.g. to read a manifest whose ``poses`` an earlier step writes.

    Raises:
        ConfigError: the file is unreadable or not a manifest; an unknown column or key; a
            bad value; a path that does not exist; a glob matching nothing, or several
            files for a row naming its sequence; a file or sequence name given twice.
    """
    src = Path(path)
    kind = src.suffix.lower()
    if kind not in (".csv", ".toml"):
        raise ConfigError(
            f"manifest {src} is neither .csv nor .toml; write it as one of them (see "
            "labeltools.manifest) and name it so"
        )
    text = read_text(
        src, f"manifest {src}", fix="save it as UTF-8", error=ConfigError, encoding="utf-8-sig"
    )
    raw = _csv_rows(text, src) if kind == ".csv" else _toml_rows(text, src)
    if not raw:
        raise ConfigError(f"manifest {src} lists no recordings; add a row per recording")
    checked = set(_COLUMNS) if check_exists is True else set(check_exists or ())
    unknown = checked - set(_COLUMNS)
    if unknown:
        raise ParameterError(f"check_exists names unknown columns {sorted(unknown)}; use {_KNOWN}")
    base = src.absolute().parent
    recordings = [
        rec for row, values in raw for rec in _recordings(values, row, src, base, checked)
    ]
    _check_unique(recordings)
    return tuple(recordings)


def _csv_rows(text: str, src: Path) -> list[tuple[int, dict[str, Any]]]:
    # Comment lines go before parsing (a quote in one must not open a cell); they stay as
    # blank lines, which csv.reader counts, so messages give the lines an editor shows.
    lines = ["\n" if ln.lstrip().startswith("#") else ln for ln in text.splitlines(True)]
    reader = csv.reader(lines, strict=True)
    header: list[str] | None = None
    out: list[tuple[int, dict[str, Any]]] = []
    while True:
        start = reader.line_num + 1
        try:
            cells = next(reader, None)
        except csv.Error as exc:
            raise ConfigError(
                f"{src} line {start}: not valid CSV ({exc}); quote cells holding commas or "
                'quotes as "map,base_link"'
            ) from None
        if cells is None:
            return out
        cells = [c.strip() for c in cells]
        if not any(cells):
            continue
        if header is None:
            header = _header(cells, src, start)
            continue
        if len(cells) != len(header):
            raise ConfigError(
                f"{src} line {start}: {len(cells)} cells but the header names {len(header)} "
                'columns; quote cells holding commas ("map,base_link") and leave empty cells '
                "for settings not given"
            )
        out.append((start, {k: v for k, v in zip(header, cells, strict=True) if v}))


def _header(cells: list[str], src: Path, line: int) -> list[str]:
    for c in cells:
        if c not in _COLUMNS:
            raise ConfigError(
                f"{src} line {line}: unknown column {brief(c)} in the header (the first row names "
                f"the columns); columns are {_KNOWN}"
            )
    dup = next((c for c in cells if cells.count(c) > 1), None)
    if dup is not None:
        raise ConfigError(f"{src} line {line}: column {dup!r} is in the header twice; keep one")
    if "path" not in cells:
        raise ConfigError(
            f"{src} line {line}: the header has no 'path' column; the first row must name the "
            f"columns, e.g. path,sequence (columns are {_KNOWN})"
        )
    return cells


def _toml_rows(text: str, src: Path) -> list[tuple[int, dict[str, Any]]]:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"manifest {src} is not valid TOML: {exc}") from None
    extra = sorted(set(doc) - {"recording"})
    tables = doc.get("recording", [])
    if extra or not isinstance(tables, list):
        bad = extra[0] if extra else "recording"
        raise ConfigError(
            f"manifest {src}: unexpected top-level {bad!r}; a TOML manifest holds only "
            "[[recording]] tables (with keys path, sequence, ...)"
        )
    out: list[tuple[int, dict[str, Any]]] = []
    for i, table in enumerate(tables, start=1):
        if not isinstance(table, dict):
            raise ConfigError(f"{src} recording {i}: must be a [[recording]] table")
        for key in table:
            if key not in _COLUMNS:
                raise ConfigError(
                    f"{src} recording {i}: unknown key {brief(key)}; keys are {_KNOWN}"
                )
        out.append((i, {k: v for k, v in table.items() if v != ""}))
    return out


def _recordings(
    values: dict[str, Any], row: int, src: Path, base: Path, checked: set[str]
) -> list[Recording]:
    where = f"{src} {_row_word(src)} {row}"
    if "path" not in values:
        raise ConfigError(f"{where}: no path; give the recording's file or folder")
    settings: dict[str, Any] = {}
    for name, value in values.items():
        if name != "path":
            col, toml = _COLUMNS[name], src.suffix.lower() == ".toml"
            settings[name] = _value(col, value, where, base, check=name in checked, toml=toml)
    groups = _expand_path(values["path"], where, base, check="path" in checked)
    sequence = settings.get("sequence")
    if sequence is not None and len(groups) > 1:
        raise ConfigError(
            f"{where}: path {brief(values['path'])} matches {len(groups)} recordings but "
            f"sequence {sequence!r} names one; leave sequence empty to name each after its "
            "file, or list the parts of one recording separated by ';'"
        )
    return [Recording(paths=g, row=row, source=src, **settings) for g in groups]


def _value(
    col: ManifestColumn, value: Any, where: str, base: Path, *, check: bool, toml: bool
) -> Any:
    name = col.name
    if col.kind == "ms":
        shown, number = brief(value), value
        if isinstance(value, str) and not toml:
            try:
                number = float(value)
            except ValueError:
                number = None
        ok = isinstance(number, int | float) and not isinstance(number, bool)
        if not ok or not math.isfinite(number) or abs(number) > _OFFSET_LIMIT_MS:
            raise ConfigError(
                f"{where}: {name} {shown} is not a number of milliseconds; give one like 12.5 "
                "(at most 1e9 in size)"
                + (", written without quotes" if toml else " or leave it empty")
            )
        return float(number)
    if not isinstance(value, str):
        raise ConfigError(f"{where}: {name} must be text, got {brief(value)}")
    if col.kind == "path":
        p = _resolve(value, base)
        if check and not p.exists():
            raise ConfigError(
                f"{where}: {name} {brief(value)} does not exist (looked for {p}); fix the "
                "path (relative paths are read from the manifest's folder)"
            )
        return p
    if col.kind == "name" and not _SEQUENCE.fullmatch(value):
        raise ConfigError(
            f"{where}: {name} {brief(value)} may hold only letters, digits and . _ + - (not "
            f"first: .); rename it like {_safe_name(value)!r}"
        )
    if re.search(r"\s", value):
        raise ConfigError(f"{where}: {name} {brief(value)} holds a blank; ROS names have none")
    if col.kind == "frames" and len([f for f in re.split(r"[,:]", value) if f]) != 2:
        raise ConfigError(
            f"{where}: {name} {brief(value)} is not TARGET,SOURCE; give two frames like "
            '"map,base_link" (quoted in CSV) or map:base_link'
        )
    return value


def _safe_name(value: str) -> str:
    return re.sub(r"[^A-Za-z0-9._+-]", "_", value).lstrip(".") or "run1"


def _resolve(value: str, base: Path) -> Path:
    p = Path(value).expanduser()
    return p if p.is_absolute() else base / p


def _expand_path(value: Any, where: str, base: Path, *, check: bool) -> list[tuple[Path, ...]]:
    """The recordings of one ``path`` cell: one per glob match, or one of all the parts."""
    if isinstance(value, str):
        parts, multi = [p.strip() for p in value.split(";")], ";" in value
    elif isinstance(value, list) and value and all(isinstance(v, str) for v in value):
        parts, multi = [p.strip() for p in value], True
    else:
        raise ConfigError(
            f"{where}: path must be text or a list of texts (the parts), got {brief(value)}"
        )
    parts = [p for p in parts if p]
    if not parts:
        raise ConfigError(f"{where}: path is empty; give the recording's file or folder")
    found: list[Path] = []
    for part in parts:
        p = _resolve(part, base)
        if _MAGIC.search(part) and not p.exists():
            root, matches = _glob(part, base)
            if not matches:
                raise ConfigError(
                    f"{where}: path {brief(part)} matches nothing in {_folder(root)}; fix the "
                    "pattern or remove the row"
                )
            found += matches
        elif check and not p.exists():
            raise ConfigError(
                f"{where}: path {brief(part)} does not exist (looked for {p}); fix the path "
                "(relative paths are read from the manifest's folder) or remove the row"
            )
        else:
            found.append(p)
    return [tuple(found)] if multi else [(p,) for p in found]


def _glob(pattern: str, base: Path) -> tuple[Path, list[Path]]:
    """(the folder searched, the sorted matches) of ``pattern``, relative to ``base``.

    The folders before the first part with a wildcard, and ``base``, are taken literally
    (a manifest's folder may well be called ``run[1]``).
    """
    parts = Path(pattern).expanduser().parts
    n = next(i for i, part in enumerate(parts) if _MAGIC.search(part))
    root = base / Path(*parts[:n]) if n else base
    rest = os.path.join(*parts[n:])
    hits = glob.glob(os.path.join(glob.escape(str(root)), rest), recursive=True)
    return root, sorted(Path(h) for h in hits)


def _folder(root: Path) -> str:
    return str(root) if root.is_dir() else f"{root}, which is not a folder"


def _check_unique(recordings: Sequence[Recording]) -> None:
    files: dict[Path, tuple[Recording, Path]] = {}
    names: dict[str, Recording] = {}
    for rec in recordings:
        for p in rec.paths:
            key = p.resolve()
            if key in files:
                first, as_given = files[key]
                again = "" if as_given == p else f" as {as_given}"
                raise ConfigError(
                    f"{rec.where}: path {p} is given again ({_row(first)} has it{again}); "
                    "list each file once"
                )
            files[key] = (rec, p)
        if rec.sequence is not None:
            other = names.setdefault(rec.sequence, rec)
            if other is not rec:
                raise ConfigError(
                    f"{rec.where}: sequence {rec.sequence!r} is also {_row(other)}'s; "
                    "sequence names must be unique, so rename one"
                )


def check_columns(recordings: Iterable[Recording], *, used: Collection[str], command: str) -> None:
    """Refuse a manifest giving a setting ``command`` does not use (it would be ignored).

    Raises:
        ConfigError: naming the first row and column not in ``used``.
    """
    for rec in recordings:
        for name in rec.settings():
            if name not in used:
                takes = ", ".join(c for c in _COLUMNS if c in used or c in ("path", "sequence"))
                raise ConfigError(
                    f"{rec.where}: {command} does not use column {name!r}; remove it or run "
                    f"the command it is for ({command} takes {takes})"
                )


# ----------------------------------------------------------------------------- inputs


def expand_inputs(args: Sequence[str], *, what: str = "recording") -> tuple[Path, ...]:
    """Command-line inputs with globs expanded by labeltools, the same on every shell.

    ``*``, ``?``, ``[...]`` and ``**`` (any depth) are expanded, matches sorted; literal
    paths stay in the order given, and a literal path that does not exist is returned
    for the caller to report. An input given twice (the same resolved path) is kept at
    its first position.

    Raises:
        InputError: a pattern matches nothing (naming it and the folder searched).
    """
    out: dict[Path, Path] = {}
    for arg in args:
        p = Path(arg).expanduser()
        hits = [p]
        if _MAGIC.search(arg) and not p.exists():
            root, hits = _glob(arg, Path())
            if not hits:
                raise InputError(
                    f"no {what} matches {arg!r} (searched {_folder(root.absolute())}); check "
                    f"the pattern, or give the {what} paths"
                )
        for h in hits:
            out.setdefault(h.resolve(), h)
    return tuple(out.values())


# ----------------------------------------------------------------------------- shards


@dataclass(frozen=True)
class Shard:
    """Shard ``index`` of ``count`` (1-based): the part of the work one job of an array does.

    SLURM's ``$SLURM_ARRAY_TASK_ID`` is often 0-based (``--array=0-7``): pass
    ``--shard $((SLURM_ARRAY_TASK_ID+1))/8``.
    """

    index: int
    count: int

    def __post_init__(self) -> None:
        if self.count < 1:
            raise ParameterError(
                f"shard {self.index}/{self.count}: N is the number of jobs, at least 1 (1/1 is "
                "all the work in one job)"
            )
        if not 1 <= self.index <= self.count:
            n = self.count
            raise ParameterError(
                f"shard {self.index}/{n} does not exist; shards are numbered from 1, as "
                f"1/{n} .. {n}/{n}"
            )

    def __str__(self) -> str:
        return f"{self.index}/{self.count}"

    def select(self, items: Sequence[T], key: Callable[[T], str]) -> list[T]:
        """This shard's items: sorted by ``key``, every ``count``-th from ``index - 1``.

        Raises:
            ParameterError: two items have the same key (which shard each is in would then
                depend on the order they are given in).
        """
        keyed = sorted(((key(it), it) for it in items), key=lambda ki: ki[0])
        for (a, _), (b, _) in itertools.pairwise(keyed):
            if a == b:
                raise ParameterError(
                    f"two items have the shard key {a!r}; keys must be unique, so give each "
                    "item once"
                )
        return [it for _, it in keyed[self.index - 1 :: self.count]]


def parse_shard(text: str) -> Shard:
    """``"2/8"`` as ``Shard(2, 8)``: ``I/N`` with 1 <= I <= N.

    For a SLURM job array with 0-based task ids use
    ``--shard $((SLURM_ARRAY_TASK_ID+1))/N``.

    Raises:
        ParameterError: not ``I/N`` with whole numbers, or ``I`` outside 1..N.
    """
    m = re.fullmatch(r"\s*([0-9]+)\s*/\s*([0-9]+)\s*", text)
    if m is None:
        raise ParameterError(
            f"shard {brief(text)} is not I/N; give this job's number and the number of jobs, "
            "like 2/8"
        )
    index, count = int(m.group(1)), int(m.group(2))
    if count >= 1 and index == 0:
        raise ParameterError(
            f"shard {text.strip()!r}: shards are numbered from 1 (1/{count} .. {count}/{count}); "
            f"with a 0-based task id give $((SLURM_ARRAY_TASK_ID+1))/{count}"
        )
    return Shard(index, count)
