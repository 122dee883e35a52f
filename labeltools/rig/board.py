"""Calibration boards: the spec (``charuco:COLSxROWS:SQUARE:MARKER:DICT`` or
``chessboard:COLSxROWS:SQUARE``), its image for rendering and detection, and a print-ready
sheet of it at exact size (``labeltools markers --board``); the calibration itself is
:mod:`labeltools.rig.calibrate`.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TypeAlias

import numpy as np

from labeltools._typing import FloatArray, PathLike, UInt8Array
from labeltools.errors import ParameterError
from labeltools.rig.options import DEFAULT_PAGE, check_page

__all__ = [
    "BoardKind",
    "BoardSheet",
    "BoardSheetReport",
    "BoardSpec",
    "board_image",
    "board_sheet",
    "parse_board",
    "write_board_sheet",
]

log = logging.getLogger(__name__)

BoardKind: TypeAlias = Literal["charuco", "chessboard"]
SPEC_HELP = (
    "write charuco:COLSxROWS:SQUARE:MARKER:DICT (squares across x down, square and marker "
    "sides in mm, e.g. charuco:7x5:40:30:DICT_5X5_100) or chessboard:COLSxROWS:SQUARE "
    "(inner corners, square side in mm, e.g. chessboard:9x6:25)"
)


# ----------------------------------------------------------------------------- the board


@dataclass(frozen=True)
class BoardSpec:
    """A calibration board; lengths in millimetres.

    For ``charuco``, ``cols`` x ``rows`` counts squares (the corners are the
    ``(cols - 1) x (rows - 1)`` inner ones); for ``chessboard`` it counts inner corners.
    """

    kind: BoardKind
    cols: int
    rows: int
    square_mm: float
    marker_mm: float | None = None
    dictionary: str | None = None

    @property
    def text(self) -> str:
        """The spec as :func:`parse_board` reads it."""
        head = f"{self.kind}:{self.cols}x{self.rows}:{self.square_mm:g}"
        if self.kind == "charuco":
            return f"{head}:{self.marker_mm:g}:{self.dictionary}"
        return head

    @property
    def corner_grid(self) -> tuple[int, int]:
        """Corners across and down."""
        if self.kind == "charuco":
            return self.cols - 1, self.rows - 1
        return self.cols, self.rows

    @property
    def n_corners(self) -> int:
        c, r = self.corner_grid
        return c * r

    @property
    def size_mm(self) -> tuple[float, float]:
        """Width and height of the squares' area (a chessboard has one square more each way
        than inner corners)."""
        extra = 0 if self.kind == "charuco" else 1
        return (self.cols + extra) * self.square_mm, (self.rows + extra) * self.square_mm

    def object_points(self) -> FloatArray:
        """(n_corners, 3) board coordinates in mm, in corner id order (row by row).

        The origin is the outer top-left corner of the squares (as OpenCV's ChArUco boards
        have it), so the first inner corner is at (square, square) for both kinds.
        """
        c, r = self.corner_grid
        xs, ys = np.meshgrid(np.arange(1, c + 1), np.arange(1, r + 1))
        pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)]) * self.square_mm
        return np.asarray(pts, dtype=np.float64)

    def cv2_board(self) -> Any:
        """The ``cv2.aruco.CharucoBoard`` (ChArUco only)."""
        import cv2

        if self.kind != "charuco" or self.dictionary is None or self.marker_mm is None:
            raise ParameterError(f"board {self.text} is not a ChArUco board")
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_mm, self.marker_mm, d)


def _positive(text: str, what: str, spec: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and v > 0):
        raise ParameterError(f"board={spec!r}: {what} {text!r} is not a positive number of mm")
    return v


def parse_board(spec: str) -> BoardSpec:
    """Read ``charuco:COLSxROWS:SQUARE:MARKER:DICT`` or ``chessboard:COLSxROWS:SQUARE``.

    Raises:
        ParameterError: naming the part that is wrong and the form expected.
    """
    import cv2

    parts = spec.strip().split(":")
    kind = parts[0].lower()
    n_parts = {"charuco": 5, "chessboard": 3}.get(kind)
    if n_parts is None:
        raise ParameterError(f"board={spec!r} is not a board spec; {SPEC_HELP}")
    if len(parts) != n_parts:
        raise ParameterError(
            f"board={spec!r} has {len(parts)} ':'-separated parts, a {kind} spec has "
            f"{n_parts}; {SPEC_HELP}"
        )
    m = re.fullmatch(r"(\d+)[xX](\d+)", parts[1])
    if m is None:
        raise ParameterError(f"board={spec!r}: {parts[1]!r} is not COLSxROWS (e.g. 7x5)")
    cols, rows = int(m[1]), int(m[2])
    square = _positive(parts[2], "square side", spec)
    if kind == "chessboard":
        if cols < 3 or rows < 3 or cols == rows:
            raise ParameterError(
                f"board={spec!r}: a chessboard needs at least 3 x 3 inner corners, and "
                "different counts across and down (a square pattern has no orientation); "
                "e.g. chessboard:9x6:25"
            )
        return BoardSpec("chessboard", cols, rows, square)
    if cols < 3 or rows < 3:
        raise ParameterError(
            f"board={spec!r}: a ChArUco board needs at least 3 x 3 squares (it has "
            f"{cols} x {rows}); e.g. charuco:7x5:40:30:DICT_5X5_100"
        )
    marker = _positive(parts[3], "marker side", spec)
    if marker >= square:
        raise ParameterError(
            f"board={spec!r}: the marker side ({marker:g} mm) must be smaller than the square "
            f"side ({square:g} mm); measure both on the print (typically marker = 0.75 square)"
        )
    names = sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_") and n == n.upper())
    name = parts[4].upper()
    if name not in names or "APRILTAG" in name or "ARUCO_ORIGINAL" in name:
        usable = [n for n in names if "APRILTAG" not in n and "ORIGINAL" not in n]
        raise ParameterError(
            f"board={spec!r}: unknown ArUco dictionary {parts[4]!r}; use one of {', '.join(usable)}"
        )
    n_markers = (cols * rows) // 2
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))
    have = int(d.bytesList.shape[0])
    if n_markers > have:
        raise ParameterError(
            f"board={spec!r}: {cols} x {rows} squares hold {n_markers} markers but {name} has "
            f"only {have}; use a larger dictionary (e.g. {name.rsplit('_', 1)[0]}_1000)"
        )
    return BoardSpec("charuco", cols, rows, square, marker, name)


def board_image(
    board: BoardSpec, *, px_per_mm: float = 10.0, margin_mm: float = 10.0
) -> UInt8Array:
    """The board drawn flat (grey, uint8) at ``px_per_mm`` with a white margin.

    For a print at exact size use a vector sheet; this is for checks and screens.
    """
    w_mm, h_mm = board.size_mm
    m = round(margin_mm * px_per_mm)
    size = (round(w_mm * px_per_mm) + 2 * m, round(h_mm * px_per_mm) + 2 * m)
    if board.kind == "charuco":
        return np.asarray(board.cv2_board().generateImage(size, marginSize=m), dtype=np.uint8)
    img = np.full((size[1], size[0]), 255, dtype=np.uint8)
    cols, rows = board.cols + 1, board.rows + 1
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                x0, x1 = (round(m + k * board.square_mm * px_per_mm) for k in (c, c + 1))
                y0, y1 = (round(m + k * board.square_mm * px_per_mm) for k in (r, r + 1))
                img[y0:y1, x0:x1] = 0
    return img


# ----------------------------------------------------------------------------- printing


@dataclass(frozen=True)
class BoardSheet:
    """One page with ``board`` at exact size, drawn as :mod:`labeltools.rig.markers` draws
    (boxes and text lines in mm, y down), for its SVG and PDF writers."""

    board: BoardSpec
    page: str
    width_mm: float
    height_mm: float
    groups: tuple[Any, ...]
    """:class:`labeltools.rig.markers.Group` items, in drawing order."""
    origin_mm: tuple[float, float]
    """Where the board's top-left square corner is on the page."""


def _runs(bits: UInt8Array, x0: float, y0: float, side: float) -> list[Any]:
    """Black cells of a marker as boxes, each row's runs merged, on an exact grid."""
    from labeltools.rig.markers import Box

    n = int(bits.shape[0])
    edge = [side * k / n for k in range(n + 1)]
    boxes = []
    for r in range(n):
        c = 0
        while c < n:
            if not bits[r, c]:
                c += 1
                continue
            start = c
            while c < n and bits[r, c]:
                c += 1
            boxes.append(
                Box(x0 + edge[start], y0 + edge[r], edge[c] - edge[start], edge[r + 1] - edge[r])
            )
    return boxes


def board_sheet(board: str | BoardSpec, *, page: str = DEFAULT_PAGE) -> BoardSheet:
    """A print-ready page of ``board`` at exact size (portrait, or landscape when only that
    fits), with a label and the 100 mm ruler of the marker sheets.

    Raises:
        ParameterError: an unknown page, or a board larger than the page's printable area
            (naming a square side that would fit).
    """
    import cv2

    from labeltools.rig import markers as mk

    spec = parse_board(board) if isinstance(board, str) else board
    check_page(page)
    bw, bh = spec.size_mm
    label_mm = 2 * mk.LABEL_LEAD_MM
    pw, ph = mk.PAGE_SIZES_MM[page]
    fits = []
    for w, h in ((pw, ph), (ph, pw)):
        room_w = w - 2 * mk.MARGIN_MM
        room_h = h - 2 * mk.MARGIN_MM - mk.HEADER_MM - mk.RULER_BAND_MM - label_mm
        fits.append((bw <= room_w and bh <= room_h, w, h, min(room_w / bw, room_h / bh)))
    ok = [f for f in fits if f[0]]
    if not ok:
        best = max(f[3] for f in fits)
        raise ParameterError(
            f"board {spec.text} is {bw:g} x {bh:g} mm and does not fit on one "
            f"{page.upper() if page == 'a4' else page.title()} page, even in landscape; "
            f"use a square side of at most {math.floor(spec.square_mm * best):g} mm (with a "
            "proportionally smaller marker), fewer squares, or a print shop"
        )
    _, w, h, _ = ok[0]
    top = mk.MARGIN_MM + mk.HEADER_MM
    room_h = h - top - mk.MARGIN_MM - mk.RULER_BAND_MM - label_mm
    x0 = (w - bw) / 2
    y0 = top + (room_h - bh) / 2
    sq = spec.square_mm
    boxes: list[Any] = []
    if spec.kind == "chessboard":
        for r in range(spec.rows + 1):
            for c in range(spec.cols + 1):
                if (r + c) % 2 == 0:
                    boxes.append(mk.Box(x0 + c * sq, y0 + r * sq, sq, sq))
    else:
        cv_board = spec.cv2_board()
        dictionary = cv_board.getDictionary()
        cells = int(dictionary.markerSize) + 2
        holding: set[tuple[int, int]] = set()
        for marker_id, corners in zip(
            np.asarray(cv_board.getIds()).ravel(), cv_board.getObjPoints(), strict=True
        ):
            pts = np.asarray(corners, dtype=np.float64).reshape(4, 3)
            mx, my = float(pts[:, 0].min()), float(pts[:, 1].min())
            holding.add(
                (int((my + pts[:, 1].max()) / 2 // sq), int((mx + pts[:, 0].max()) / 2 // sq))
            )
            image = cv2.aruco.generateImageMarker(dictionary, int(marker_id), cells, borderBits=1)
            bits = (np.asarray(image) < 128).astype(np.uint8)
            boxes += _runs(bits, x0 + mx, y0 + my, float(pts[:, 0].max()) - mx)
        for r in range(spec.rows):
            for c in range(spec.cols):
                if (r, c) not in holding:
                    boxes.append(mk.Box(x0 + c * sq, y0 + r * sq, sq, sq))
    if spec.kind == "charuco":
        detail = f"squares {sq:g} mm, markers {spec.marker_mm:g} mm, {spec.dictionary}"
    else:
        detail = f"{spec.cols} x {spec.rows} inner corners, squares {sq:g} mm"
    label = mk.Text(x0, y0 + bh + mk.LABEL_LEAD_MM + 0.8 * mk.LABEL_MM, mk.LABEL_MM, spec.text)
    label2 = mk.Text(x0, label.y + mk.LABEL_LEAD_MM, mk.LABEL_MM, f"{detail}; measure a square")
    head = (
        "labeltools calibration board - print at 100 % (actual size), not fit to page; keep "
        "it flat (glue it to a rigid board)"
    )
    groups = (
        mk.Group("header", texts=(mk.Text(mk.MARGIN_MM, mk.MARGIN_MM + 3.0, 3.0, head),)),
        mk.Group("board", tuple(boxes), attrs=(("board", spec.text),)),
        mk.Group("label", texts=(label, label2)),
        mk.draw_ruler(h),
    )
    return BoardSheet(spec, page, w, h, groups, (x0, y0))


@dataclass(frozen=True)
class BoardSheetReport:
    """What :func:`write_board_sheet` wrote."""

    path: Path
    sheet: BoardSheet
    files: tuple[str, ...]
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        s = self.sheet
        orient = "portrait" if s.width_mm < s.height_mm else "landscape"
        w, h = s.board.size_mm
        return (
            f"Wrote the board {s.board.text} ({w:g} x {h:g} mm) on one {s.page.upper()} page "
            f"({orient}) to {self.path}: {', '.join(self.files)}. Print at 100 % (actual "
            "size), check the 100 mm ruler and measure a square before calibrating."
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "step": "board-sheet",
            "board": self.sheet.board.text,
            "page": self.sheet.page,
            "page_mm": [self.sheet.width_mm, self.sheet.height_mm],
            "origin_mm": list(self.sheet.origin_mm),
            "files": list(self.files),
            "warnings": list(self.warnings),
        }


def write_board_sheet(
    board: str | BoardSpec, out: PathLike, *, page: str = DEFAULT_PAGE, overwrite: bool = False
) -> tuple[Path, BoardSheetReport]:
    """Write ``board.pdf`` and ``board.svg`` (one page, exact size) into the folder ``out``
    (an ``export`` folder: atomic, refused if it exists unless ``overwrite``)."""
    from labeltools._io import atomic_dir
    from labeltools._version import __version__
    from labeltools.rig.markers import page_svg, sheets_pdf

    sheet = board_sheet(board, page=page)
    title = f"labeltools calibration board {sheet.board.text}"
    size = {"width_mm": sheet.width_mm, "height_mm": sheet.height_mm}
    pdf = sheets_pdf([sheet.groups], title=title, producer=f"labeltools {__version__}", **size)
    with atomic_dir(out, overwrite=overwrite, kind="export") as tmp:
        (tmp / "board.pdf").write_bytes(pdf)
        (tmp / "board.svg").write_text(
            page_svg(sheet.groups, title=title, **size), encoding="utf-8"
        )
    return Path(out), BoardSheetReport(Path(out), sheet, ("board.pdf", "board.svg"))
