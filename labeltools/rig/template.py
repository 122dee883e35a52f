"""``arena.toml`` template: a commented arena file to edit, readable by ``load_arena``."""

from __future__ import annotations

import contextlib
import os
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from labeltools._rename import move_noreplace
from labeltools._typing import PathLike, Units
from labeltools.errors import OutputError, OutputExistsError, ParameterError

__all__ = ["ArenaTemplateReport", "arena_template", "write_arena_template"]

#: The template's rig, in mm: a 1200 x 900 mm table, an anchor 60 mm in from each corner.
_TABLE = (1200.0, 900.0)
_ANCHORS = ((0, 60.0, 60.0), (1, 1140.0, 60.0), (2, 1140.0, 840.0), (3, 60.0, 840.0))
_ANCHOR_SIZE = 70.0
_ROBOT = {"id": 7, "size": 90.0, "height": 150.0}
_HEADER = "# labeltools arena file"

#: An existing file larger than this is no arena file: not read, not replaced.
_MAX_BYTES = 1 << 20


def _dictionary(name: str) -> str:
    """``name`` as the ``cv2.aruco`` constant ``load_arena`` accepts, or ParameterError."""
    import cv2

    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n == n.upper())
    if name.upper() not in names:
        raise ParameterError(
            f"dictionary={name!r} is not an ArUco dictionary; use one of {', '.join(names)}"
        )
    return name if hasattr(cv2.aruco, name) else name.upper()


def arena_template(*, dictionary: str = "DICT_4X4_50", units: Units = "mm") -> str:
    """The commented template (TOML) for ``dictionary`` with lengths in ``units``."""
    if units not in ("mm", "m"):
        raise ParameterError(f"units={units!r} must be 'mm' or 'm'")
    scale = 1.0 if units == "mm" else 1e-3

    def v(mm: float) -> str:
        text = f"{mm * scale:.6g}"
        return text if any(c in text for c in ".e") else text + ".0"

    anchors = []
    for marker_id, x, y in _ANCHORS:
        anchors += [
            "[[anchor]]",
            f"id = {marker_id}",
            f"x = {v(x)}",
            f"y = {v(y)}",
            f"size = {v(_ANCHOR_SIZE)}",
            "yaw = 0.0",
            "",
        ]
    return "\n".join(
        [
            f"{_HEADER} (written by `labeltools arena init`; edit it to match your rig).",
            "# Read by `labeltools aruco-track --arena` and `labeltools markers` (print-ready",
            "# sheets of these markers); docs/tracking.md describes every key.",
            "#",
            "# World frame: x and y on the floor, z up. Every length is in `units`, every angle",
            "# in degrees. A marker's `size` is the side of its black square as printed (the",
            "# white quiet zone around it not included): measure the print and write that.",
            "",
            "# The ArUco dictionary the markers are printed from (any cv2.aruco DICT_* name).",
            f'dictionary = "{_dictionary(dictionary)}"',
            '# Units of every length in this file: "mm" or "m".',
            f'units = "{units}"',
            "",
            "# Optional: the arena's size, for plots.",
            "[extent]",
            f"width = {v(_TABLE[0])}",
            f"height = {v(_TABLE[1])}",
            "",
            "# Fixed markers on the floor: at least 2, best 4 near the corners of the area the",
            "# camera sees. x, y: the marker's centre. yaw (optional, default 0): angle from",
            "# world +x to the marker's x-axis (its printed top edge, left to right); 0 when the",
            "# top of the marker faces world +y. Ids (the robot's too) must be unique and exist",
            "# in the dictionary.",
            *anchors,
            "# The marker on the robot.",
            "[robot]",
            f"id = {_ROBOT['id']}",
            f"size = {v(_ROBOT['size'])}",
            "# Height of the marker's face above the floor (tracked in the plane z = height).",
            f"height = {v(_ROBOT['height'])}",
            "# Robot heading = the marker's x-axis + yaw_offset (degrees).",
            "yaw_offset = 0.0",
            "# Optional: the robot's reference point (e.g. the axle centre) relative to the",
            "# marker's centre, in the marker's frame (x along its top edge), in `units`.",
            "# offset_x = 0.0",
            "# offset_y = 0.0",
            "#",
            "# Several robots: write every robot (this one too) as a [[robot]] table instead,",
            "# with the same keys and an optional name; the poses then get a robot column",
            "# and `labeltools sync --robot ID` picks one robot's poses:",
            "# [[robot]]",
            f"# id = {_ROBOT['id']}",
            f"# size = {v(_ROBOT['size'])}",
            f"# height = {v(_ROBOT['height'])}",
            '# name = "scout"',
            "# [[robot]]",
            f"# id = {_ROBOT['id'] + 1}",
            f"# size = {v(_ROBOT['size'])}",
            f"# height = {v(_ROBOT['height'])}",
            "",
        ]
    )


@dataclass(frozen=True)
class ArenaTemplateReport:
    """What :func:`write_arena_template` wrote (the step-report protocol)."""

    path: Path
    dictionary: str
    units: Units
    replaced: bool = False
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        scale = 1.0 if self.units == "mm" else 1e-3
        size = f"{_ANCHOR_SIZE * scale:g} {self.units}"
        robot = f"{_ROBOT['size'] * scale:g} {self.units}"
        return (
            f"Wrote the arena template {self.path} ({self.dictionary}, units {self.units}): "
            f"4 anchors (ids 0-3, {size}) and robot marker {_ROBOT['id']} ({robot}). Edit it "
            f"to match your rig, then print the markers: labeltools markers {self.path} "
            "-o markers/"
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "dictionary": self.dictionary,
            "units": self.units,
            "replaced": self.replaced,
        }


def _check_replaceable(p: Path) -> None:
    """Raise unless ``p`` is a regular file holding an arena file (what --overwrite may
    replace)."""
    if p.is_symlink():
        raise OutputError(
            f"{p} is a symbolic link; --overwrite does not replace links: remove it or choose "
            "another output"
        )
    if p.is_dir():
        raise OutputError(f"{p} is a folder; an arena file never replaces a folder")
    doc: object = None
    try:
        if p.stat().st_size <= _MAX_BYTES:
            doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        doc = None
    if not (isinstance(doc, dict) and {"dictionary", "anchor", "robot"} & doc.keys()):
        raise OutputError(
            f"{p} exists and is not an arena file (TOML with dictionary, [[anchor]], "
            "[robot]); --overwrite replaces only an arena file: choose another output"
        )


def _move_noreplace(tmp: Path, final: Path) -> None:
    """Rename ``tmp`` to ``final`` unless something appeared there meanwhile."""
    try:
        move_noreplace(tmp, final)  # renameat2 NOREPLACE where the system has it
    except FileExistsError:
        raise OutputExistsError(
            f"{final} appeared while this run was writing it; it was left as it is: choose "
            "another output or pass --overwrite"
        ) from None


def write_arena_template(
    path: PathLike,
    *,
    dictionary: str = "DICT_4X4_50",
    units: Units = "mm",
    overwrite: bool = False,
) -> tuple[Path, ArenaTemplateReport]:
    """Write :func:`arena_template` to ``path`` (atomically; checked with ``load_arena``).

    Raises:
        ParameterError: an unknown dictionary or units.
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
        OutputError: ``overwrite`` is given but ``path`` is a folder, a link, or a file that
            is not an arena file.
    """
    from labeltools.arena import load_arena

    final = Path(path)
    text = arena_template(dictionary=dictionary, units=units)
    replaced = final.exists() or final.is_symlink()
    if replaced and not overwrite:
        raise OutputExistsError(
            f"{final} already exists; choose another output or pass --overwrite"
        )
    if replaced:
        _check_replaceable(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
    tmp = Path(name)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)
        spec = load_arena(tmp)  # the template must read back; a failure here is a bug
        if overwrite:
            os.replace(tmp, final)
        else:
            _move_noreplace(tmp, final)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
    return final, ArenaTemplateReport(final, spec.dictionary, units, replaced=replaced)
