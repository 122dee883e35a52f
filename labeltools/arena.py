"""Arena (TOML) and camera (OpenCV FileStorage) files: what the tracker knows of the rig.

An arena file declares the ArUco dictionary, the world units, the fixed anchor markers
on the floor and the robot's marker (its height above the floor and heading offset)::

    dictionary = "DICT_4X4_50"
    units = "mm"
    [[anchor]]
    id = 0
    x = 60.0
    y = 60.0
    size = 70.0
    yaw = 0.0          # optional, degrees
    [robot]
    id = 7
    size = 90.0
    height = 150.0
    yaw_offset = 0.0   # degrees
    offset_x = 0.0     # optional: robot reference point in the marker frame, world units
    offset_y = 0.0

Several robots are an array of tables instead, each with its own marker (and an optional
``name``); the first is :attr:`ArenaSpec.robot`::

    [[robot]]
    id = 7
    size = 90.0
    height = 150.0
    name = "scout"     # optional
    [[robot]]
    id = 8
    size = 90.0
    height = 120.0

Marker corners follow OpenCV's order (top-left, top-right, bottom-right, bottom-left as
printed); "top" points to world +y when yaw = 0, so corner 0 -> 1 runs along +x.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from labeltools._text import brief, read_text
from labeltools._typing import FloatArray, PathLike, Units
from labeltools.errors import ConfigError

__all__ = [
    "AnchorSpec",
    "ArenaSpec",
    "CameraSpec",
    "RobotSpec",
    "load_arena",
    "load_camera",
    "marker_corners",
    "save_arena",
    "save_camera",
]


def marker_corners(x: float, y: float, size: float, yaw: float, z: float = 0.0) -> FloatArray:
    """World corners (4, 3) of a square marker centred at (x, y, z), in OpenCV order.

    ``yaw`` (radians) is the angle of the marker's x-axis (corner 0 -> 1) from world +x.
    """
    h = size / 2.0
    local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]], dtype=np.float64)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s], [s, c]])
    xy = local @ rot.T + np.array([x, y])
    return np.column_stack([xy, np.full(4, z)])


@dataclass(frozen=True)
class AnchorSpec:
    """A fixed marker on the floor."""

    id: int
    x: float
    y: float
    size: float
    yaw: float = 0.0
    """Radians (the file says degrees)."""

    def corners(self) -> FloatArray:
        return marker_corners(self.x, self.y, self.size, self.yaw)


@dataclass(frozen=True)
class RobotSpec:
    """The marker on the robot."""

    id: int
    size: float
    height: float = 0.0
    yaw_offset: float = 0.0
    """Radians: robot heading = marker x-axis + yaw_offset."""
    offset_x: float = 0.0
    offset_y: float = 0.0
    """Robot reference point relative to the marker centre, in the marker frame."""
    name: str | None = None
    """Optional name (``[[robot]] name``), for summaries and plot legends."""

    @property
    def label(self) -> str:
        """``robot 7`` or ``robot 7 (scout)``."""
        return f"robot {self.id}" + (f" ({self.name})" if self.name else "")


@dataclass(frozen=True)
class ArenaSpec:
    """Everything the tracker needs to know about the arena.

    ``robots`` are every robot of the arena (a ``[[robot]]`` array of tables), ``robot``
    the first (the only one of a ``[robot]`` table); ``robots`` defaults to ``(robot,)``,
    and its first entry is always ``robot`` (a different one is replaced by it).
    """

    dictionary: str
    units: Units
    anchors: tuple[AnchorSpec, ...]
    robot: RobotSpec
    width: float | None = None
    height: float | None = None
    """Optional arena extent (world units), for plots."""
    source: str | None = field(default=None, compare=False)
    robots: tuple[RobotSpec, ...] = ()

    def __post_init__(self) -> None:
        # ``robot`` wins: ``dataclasses.replace(arena, robot=r)`` (what single-robot code
        # does) replaces the first robot. Give both to replace the robots.
        if self.robots[:1] != (self.robot,):
            object.__setattr__(self, "robots", (self.robot, *self.robots[1:]))

    @property
    def multi_robot(self) -> bool:
        """Whether the arena has several robots (poses then carry a ``robot`` column)."""
        return len(self.robots) > 1

    def robot_by_id(self, marker_id: int) -> RobotSpec | None:
        for r in self.robots:
            if r.id == marker_id:
                return r
        return None

    def with_robot(self, robot: RobotSpec) -> ArenaSpec:
        """This arena with ``robot`` as its only robot (what one robot's tracking sees)."""
        return replace(self, robot=robot, robots=(robot,))

    def anchor(self, marker_id: int) -> AnchorSpec | None:
        for a in self.anchors:
            if a.id == marker_id:
                return a
        return None

    def known_ids(self) -> set[int]:
        return {a.id for a in self.anchors} | {r.id for r in self.robots}


def _num(d: dict[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in d:
        if default is None:
            raise ConfigError(f"{where}: missing '{key}' (a number)")
        return default
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where}: '{key}' must be a finite number, got {brief(v)}")
    return float(v)


def _int(d: dict[str, Any], key: str, where: str) -> int:
    if key not in d:
        raise ConfigError(f"{where}: missing '{key}' (the marker id, an integer)")
    v = d[key]
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise ConfigError(
            f"{where}: '{key}' must be a non-negative integer marker id, got {brief(v)}"
        )
    return v


def _table(doc: dict[str, Any], key: str, where: str) -> dict[str, Any] | None:
    v = doc.get(key)
    if v is None or isinstance(v, dict):
        return v
    raise ConfigError(f"{where}: '{key}' must be a table ([{key}]), got {brief(v)}")


#: Plausible sizes in metres: a printed ArUco marker (a detector needs a few pixels per
#: module, so smaller ones are not seen; larger ones are not printed), and the span of
#: the anchors (one overhead camera covers a room, not a car park).
_MARKER_M = (0.005, 2.0)
_SPAN_M = (0.05, 50.0)
_PER_M = {"m": 1.0, "mm": 1000.0}


def load_arena(path: PathLike) -> ArenaSpec:
    """Read and check an arena TOML file.

    Raises:
        ConfigError: unreadable TOML, missing keys or values of the wrong type, unknown
            dictionary, duplicate or out-of-range ids, non-positive sizes, fewer than two
            anchors, sizes implausible in the declared units.
    """
    p = Path(path)
    fix = "write it as TOML (see docs/tracking.md)"
    text = read_text(p, f"arena file {p}", fix=fix, error=ConfigError)
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        if _both_robot_forms(text):
            raise ConfigError(
                f"arena file {p} has both a [robot] table and [[robot]] tables; write one "
                "robot as [robot], or every robot (the first included) as [[robot]]"
            ) from exc
        raise ConfigError(f"arena file {p} is not valid TOML: {exc}") from exc
    return _arena_from_dict(doc, f"arena file {p}")


def _both_robot_forms(text: str) -> bool:
    """Whether ``text`` declares the robot both as a table and as an array of tables."""
    import re

    single = re.search(r"^\s*\[\s*robot\s*\]", text, flags=re.MULTILINE)
    many = re.search(r"^\s*\[\[\s*robot\s*\]\]", text, flags=re.MULTILINE)
    return single is not None and many is not None


def _arena_from_dict(doc: dict[str, Any], where: str) -> ArenaSpec:
    import cv2

    dictionary = doc.get("dictionary")
    # Every predefined dictionary, once (OpenCV also has lower-case AprilTag aliases).
    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n == n.upper())
    if dictionary is None:
        raise ConfigError(
            f"{where}: missing 'dictionary' (e.g. dictionary = \"DICT_4X4_50\", the family the "
            "markers were printed from)"
        )
    if not isinstance(dictionary, str) or dictionary.upper() not in names:
        raise ConfigError(
            f"{where}: unknown ArUco dictionary {brief(dictionary)}; use one of {', '.join(names)}"
        )
    dictionary = dictionary if hasattr(cv2.aruco, dictionary) else dictionary.upper()
    n_ids = int(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList.shape[0]
    )
    units = doc.get("units", "mm")
    if units not in ("m", "mm"):
        raise ConfigError(f"{where}: units must be 'm' or 'mm', got {brief(units)}")
    raw_anchors = doc.get("anchor", [])
    if not isinstance(raw_anchors, list) or len(raw_anchors) < 2:
        raise ConfigError(f"{where}: needs at least 2 [[anchor]] tables (4 recommended)")
    anchors = []
    for w, a in _array_tables(raw_anchors, f"{where}: anchor", "[[anchor]] with id, x, y, size"):
        size = _num(a, "size", w)
        if size <= 0:
            raise ConfigError(f"{w}: size must be positive, got {size}")
        anchors.append(
            AnchorSpec(
                id=_int(a, "id", w),
                x=_num(a, "x", w),
                y=_num(a, "y", w),
                size=size,
                yaw=math.radians(_num(a, "yaw", w, 0.0)),
            )
        )
    robots = _robots(doc, where)
    ids = [a.id for a in anchors] + [r.id for r in robots]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ConfigError(f"{where}: duplicate marker id(s) {dup}; every marker needs its own id")
    big = [i for i in ids if i >= n_ids]
    if big:
        raise ConfigError(f"{where}: id(s) {big} do not exist in {dictionary} (ids 0..{n_ids - 1})")
    extent = _table(doc, "extent", where) or {}
    width = height = None
    if extent:
        w = f"{where}: [extent]"
        width, height = _num(extent, "width", w), _num(extent, "height", w)
        if width <= 0 or height <= 0:
            raise ConfigError(f"{w}: width and height must be positive, got {width}, {height}")
    _check_scale(anchors, robots, units, where)
    return ArenaSpec(
        dictionary=dictionary,
        units=units,
        anchors=tuple(anchors),
        robot=robots[0],
        width=width,
        height=height,
        source=where.removeprefix("arena file "),
        robots=tuple(robots),
    )


def _robots(doc: dict[str, Any], where: str) -> list[RobotSpec]:
    """The robots of a ``[robot]`` table (one) or a ``[[robot]]`` array of tables (several).

    TOML itself refuses a file with both forms (a table defined twice); that error is
    reworded by :func:`load_arena`.
    """
    raw = doc.get("robot")
    if raw is None:
        raise ConfigError(
            f"{where}: missing [robot] table (id, size, height), or [[robot]] tables for "
            "several robots"
        )
    if isinstance(raw, dict):
        return [_robot(raw, f"{where}: [robot]")]
    if not isinstance(raw, list) or not raw:
        raise ConfigError(
            f"{where}: 'robot' must be a [robot] table or [[robot]] tables, got {brief(raw)}"
        )
    tables = _array_tables(raw, f"{where}: robot", "[[robot]] with id, size, height")
    return [_robot(r, w) for w, r in tables]


def _array_tables(raw: list[Any], what: str, form: str) -> Iterator[tuple[str, dict[str, Any]]]:
    """``(where, table)`` for each table of a TOML array of tables ``raw``, where is
    ``"<what> #<n>"``; a ConfigError naming the ``form`` for an entry that is not a table."""
    for i, t in enumerate(raw):
        w = f"{what} #{i + 1}"
        if not isinstance(t, dict):
            raise ConfigError(f"{w} must be a table ({form}), got {brief(t)}")
        yield w, t


def _robot(d: dict[str, Any], w: str) -> RobotSpec:
    name = d.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise ConfigError(f"{w}: 'name' must be a non-empty string, got {brief(name)}")
    robot = RobotSpec(
        id=_int(d, "id", w),
        size=_num(d, "size", w),
        height=_num(d, "height", w, 0.0),
        yaw_offset=math.radians(_num(d, "yaw_offset", w, 0.0)),
        offset_x=_num(d, "offset_x", w, 0.0),
        offset_y=_num(d, "offset_y", w, 0.0),
        name=name,
    )
    if robot.size <= 0:
        raise ConfigError(f"{w}: size must be positive, got {robot.size}")
    return robot


def _check_scale(
    anchors: list[AnchorSpec], robots: list[RobotSpec], units: str, where: str
) -> None:
    """Refuse sizes that make no sense in ``units`` (millimetre numbers with units = "m")."""
    per_m = _PER_M[units]
    sizes = [a.size for a in anchors] + [r.size for r in robots]
    xs = [a.x for a in anchors]
    ys = [a.y for a in anchors]
    span = max(max(xs) - min(xs), max(ys) - min(ys))
    lo, hi = min(sizes) / per_m, max(sizes) / per_m
    too_big = hi > _MARKER_M[1] or span / per_m > _SPAN_M[1]
    too_small = lo < _MARKER_M[0] or (span > 0 and span / per_m < _SPAN_M[0])
    if not (too_big or too_small):
        return
    other = "mm" if units == "m" else "m"
    what = "large" if too_big else "small"
    raise ConfigError(
        f'{where}: units? units = "{units}" but the markers are {min(sizes):g}..{max(sizes):g} '
        f"{units} across and the anchors span {span:g} {units}, implausibly {what}; if the "
        f'numbers are in {other}, set units = "{other}"'
    )


def save_arena(arena: ArenaSpec, path: PathLike) -> None:
    """Write ``arena`` as TOML (the layout :func:`load_arena` reads); a plain write, callers
    own atomicity."""
    lines = [f'dictionary = "{arena.dictionary}"', f'units = "{arena.units}"', ""]
    if arena.width is not None and arena.height is not None:
        lines += ["[extent]", f"width = {arena.width!r}", f"height = {arena.height!r}", ""]
    for a in arena.anchors:
        lines += [
            "[[anchor]]",
            f"id = {a.id}",
            f"x = {a.x!r}",
            f"y = {a.y!r}",
            f"size = {a.size!r}",
            f"yaw = {math.degrees(a.yaw)!r}",
            "",
        ]
    header = "[[robot]]" if arena.multi_robot else "[robot]"
    for k, r in enumerate(arena.robots):
        lines += [
            *([""] if k else []),
            header,
            f"id = {r.id}",
            f"size = {r.size!r}",
            f"height = {r.height!r}",
            f"yaw_offset = {math.degrees(r.yaw_offset)!r}",
        ]
        if r.offset_x or r.offset_y:
            lines += [f"offset_x = {r.offset_x!r}", f"offset_y = {r.offset_y!r}"]
        if r.name is not None:
            lines.append(f"name = {json.dumps(r.name)}")
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole intrinsics and OpenCV distortion coefficients."""

    camera_matrix: FloatArray
    dist_coeffs: FloatArray
    image_width: int | None = None
    image_height: int | None = None

    @property
    def focal(self) -> float:
        return float(0.5 * (self.camera_matrix[0, 0] + self.camera_matrix[1, 1]))


#: Larger than any calibration file (they are a few hundred bytes): not read.
_CAMERA_MAX_BYTES = 1 << 20


def load_camera(path: PathLike) -> CameraSpec:
    """Read an OpenCV FileStorage camera file (YAML/XML/JSON).

    ``camera_matrix`` and ``distortion_coefficients`` may be OpenCV matrices
    (``!!opencv-matrix``) or, as in ROS ``camera_info`` YAML files, maps with ``rows``,
    ``cols`` and ``data``.

    Raises:
        ConfigError: unreadable, empty or not a FileStorage file; missing or malformed
            ``camera_matrix``, ``distortion_coefficients`` or image size.
    """
    import cv2

    p = Path(path)
    _precheck_camera(p)
    fix = (
        "write it with cv2.FileStorage (keys camera_matrix, distortion_coefficients) as "
        "calibration tools do"
    )
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        # OpenCV 5 raises SystemError with the parser's cv2.error chained to it.
        raise ConfigError(
            f"camera file {p} is not an OpenCV FileStorage file (YAML/XML/JSON): "
            f"{_parse_error(exc)}; {fix}"
        ) from exc
    try:
        if not fs.isOpened():
            raise ConfigError(f"camera file {p} cannot be opened as OpenCV FileStorage; {fix}")
        k = _matrix(fs.getNode("camera_matrix"), "camera_matrix", p)
        if k is None:
            raise ConfigError(f"camera file {p} has no 'camera_matrix'; {fix}")
        if (
            k.shape not in ((3, 3), (9,), (1, 9), (9, 1))
            or not np.all(np.isfinite(k))
            or k.reshape(3, 3)[0, 0] <= 0
            or k.reshape(3, 3)[1, 1] <= 0
        ):
            raise ConfigError(
                f"camera file {p}: camera_matrix must be a finite 3x3 matrix with fx, fy > 0"
            )
        d = _matrix(fs.getNode("distortion_coefficients"), "distortion_coefficients", p)
        dist = np.zeros(5) if d is None else d.ravel()
        if dist.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(dist)):
            raise ConfigError(
                f"camera file {p}: distortion_coefficients has {dist.size} values"
                + ("" if np.all(np.isfinite(dist)) else " (not all finite)")
                + "; OpenCV takes 4, 5, 8, 12 or 14 finite numbers"
            )
        return CameraSpec(
            camera_matrix=k.reshape(3, 3),
            dist_coeffs=dist,
            image_width=_size(fs.getNode("image_width"), "image_width", p),
            image_height=_size(fs.getNode("image_height"), "image_height", p),
        )
    finally:
        fs.release()


def _precheck_camera(p: Path) -> None:
    """Refuse what OpenCV's parser would choke on (it raises SystemError on an empty file)."""
    if not p.is_file():
        raise ConfigError(f"camera file {p} does not exist")
    try:
        size = p.stat().st_size
        if size > _CAMERA_MAX_BYTES:
            raise ConfigError(
                f"camera file {p} is {size} bytes, too large for a calibration file; "
                "pass the OpenCV YAML/XML/JSON file with camera_matrix"
            )
        raw = p.read_bytes()
    except OSError as exc:
        raise ConfigError(f"camera file {p} cannot be read: {exc.strerror or exc}") from exc
    if not raw.strip():
        raise ConfigError(
            f"camera file {p} is empty; pass the calibration file (camera_matrix, "
            "distortion_coefficients) or leave the camera file out"
        )
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"camera file {p} is not text (byte {exc.start + 1} is "
            f"{raw[exc.start : exc.start + 1]!r}); pass an OpenCV YAML/XML/JSON camera file"
        ) from None
    if b"\0" in raw:
        raise ConfigError(f"camera file {p} is not text (it holds NUL bytes)")


def _parse_error(exc: BaseException) -> str:
    """The parser's own words from a cv2.error, e.g. ``camera.yaml(3): Invalid input``."""
    import re

    import cv2

    err = exc if isinstance(exc, cv2.error) else (exc.__cause__ or exc.__context__)
    text = str(err or exc)
    m = re.search(r"in function '(.*)'", text, flags=re.DOTALL)
    msg = (m.group(1) if m else text).strip().splitlines()
    line = msg[0] if msg else "unreadable"
    return line if len(line) <= 120 else line[:117] + "..."


def _matrix(node: Any, name: str, p: Path) -> FloatArray | None:
    """A FileStorage node as a float array: an OpenCV matrix, a rows/cols/data map or a list."""
    import cv2

    if node.empty():
        return None
    try:
        if node.isMap() and not node.getNode("dt").empty():
            m = node.mat()
            return None if m is None else np.asarray(m, dtype=np.float64)
        data = node.getNode("data") if node.isMap() else node
        if not data.isSeq():
            raise ConfigError(
                f"camera file {p}: '{name}' must be a matrix (!!opencv-matrix, or rows, "
                "cols and data)"
            )
        values = []
        for i in range(data.size()):
            v = data.at(i)
            if not (v.isInt() or v.isReal()):
                raise ConfigError(f"camera file {p}: '{name}' item {i + 1} is not a number")
            values.append(v.real())
        arr = np.asarray(values, dtype=np.float64)
        if node.isMap():
            rows, cols = int(node.getNode("rows").real()), int(node.getNode("cols").real())
            if rows * cols != arr.size:
                raise ConfigError(
                    f"camera file {p}: '{name}' declares {rows}x{cols} but holds {arr.size} values"
                )
            arr = arr.reshape(rows, cols)
        return arr
    except cv2.error as exc:
        raise ConfigError(
            f"camera file {p}: '{name}' is not a valid !!opencv-matrix (its data must hold "
            "rows x cols numbers of type dt)"
        ) from exc


def _size(node: Any, name: str, p: Path) -> int | None:
    if node.empty():
        return None
    v = node.real() if node.isInt() or node.isReal() else math.nan
    if not (math.isfinite(v) and v == int(v) and 0 < v <= 100_000):
        raise ConfigError(f"camera file {p}: '{name}' must be a positive integer (pixels)")
    return int(v)


def save_camera(camera: CameraSpec, path: PathLike) -> None:
    """Write ``camera`` as an OpenCV FileStorage file (format from the suffix)."""
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        if camera.image_width is not None:
            fs.write("image_width", int(camera.image_width))
        if camera.image_height is not None:
            fs.write("image_height", int(camera.image_height))
        fs.write("camera_matrix", np.asarray(camera.camera_matrix, dtype=np.float64))
        fs.write(
            "distortion_coefficients",
            np.asarray(camera.dist_coeffs, dtype=np.float64).reshape(1, -1),
        )
    finally:
        fs.release()
