"""Print-ready sheets of an arena's markers: exact-size PDF and SVG pages.

Every anchor and every robot's marker of an arena file is drawn at its physical size (the
arena's ``size`` is the side of the black square, as the tracker assumes) with a white
quiet zone, cut marks at the quiet zone's corners and a label below (role, id, side,
dictionary). Each page carries a 100 mm ruler to check that the printer did not scale it.

Geometry is laid out once, in millimetres with y down (:func:`layout_sheets`), drawn once
as filled boxes and text lines (:func:`draw_page`), and written twice from that drawing:
SVG (:func:`page_svg`, one file per page, ``viewBox`` in mm) and PDF (:func:`sheets_pdf`,
all pages, a small writer of our own: filled rectangles and Helvetica text, nothing else).
The marker cells are vector rectangles, never a raster. OpenCV is imported only to make
the marker bits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeAlias
from xml.sax.saxutils import escape, quoteattr

from labeltools._typing import PathLike, UInt8Array
from labeltools.arena import ArenaSpec
from labeltools.errors import ParameterError
from labeltools.rig.options import (
    DEFAULT_PAGE,
    DEFAULT_QUIET_ZONE,
    PAGE_SIZES_MM,
    PageName,
    check_page,
)

__all__ = [
    "PAGE_SIZES_MM",
    "Box",
    "Group",
    "MarkerSheetsReport",
    "Placement",
    "SheetLayout",
    "SheetMarker",
    "Text",
    "draw_page",
    "draw_ruler",
    "layout_sheets",
    "page_svg",
    "sheet_markers",
    "sheets_pdf",
    "svg_names",
    "write_marker_sheets",
]

Role: TypeAlias = Literal["anchor", "robot"]
_PAGE_TITLES = {"a4": "A4", "letter": "Letter"}

MARGIN_MM = 10.0
"""Blank border of every page: printers cannot print the outer 3-6 mm."""
HEADER_MM = 7.0
RULER_BAND_MM = 16.0
CUT_GAP_MM = 1.0
"""Cut marks start this far outside the quiet zone (so they never touch it)..."""
CUT_LEN_MM = 4.0
"""...and run this long, along the quiet zone's edges."""
CUT_WIDTH_MM = 0.2
GUTTER_MM = 2.0
LABEL_MM = 2.8
LABEL_LEAD_MM = 3.6
RULER_MM = 100
TICK_WIDTH_MM = 0.15
#: Helvetica advance widths (1/1000 em) used for layout: every digit is 556 wide, so
#: numbers can be centred exactly; other text uses a generous mean width.
_DIGIT_EM = 0.556
_MEAN_EM = 0.62
_PT_PER_MM = 72.0 / 25.4
_LABEL_BLOCK_MM = 1.0 + 0.8 * LABEL_MM + LABEL_LEAD_MM + 0.3 * LABEL_MM


# ----------------------------------------------------------------------------- markers


@dataclass(frozen=True)
class SheetMarker:
    """One marker to print: its role, id, side of the black square (mm) and bits."""

    role: Role
    id: int
    side_mm: float
    dictionary: str
    bits: UInt8Array = field(compare=False, repr=False)
    """(cells, cells), 1 where the marker is black; the one-cell black border included."""

    @property
    def cells(self) -> int:
        """Cells across the black square (the dictionary's bits + 2 border cells)."""
        return int(self.bits.shape[0])

    @property
    def cell_mm(self) -> float:
        return self.side_mm / self.cells

    @property
    def name(self) -> str:
        return f"{self.role}-{self.id}"

    def label_lines(self) -> tuple[str, str]:
        return f"{self.role} id {self.id}, {self.side_mm:g} mm", self.dictionary


def sheet_markers(arena: ArenaSpec) -> tuple[SheetMarker, ...]:
    """The arena's anchors (in file order) then its robots' markers, sides in millimetres."""
    import cv2
    import numpy as np

    per_mm = {"mm": 1.0, "m": 1000.0}[arena.units]
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, arena.dictionary))
    cells = int(dictionary.markerSize) + 2

    def one(role: Role, marker_id: int, size: float) -> SheetMarker:
        # One pixel per cell: generateImageMarker's own bit layout, no resampling.
        image = cv2.aruco.generateImageMarker(dictionary, marker_id, cells, borderBits=1)
        bits = (np.asarray(image) < 128).astype(np.uint8)
        return SheetMarker(role, marker_id, size * per_mm, arena.dictionary, bits)

    anchors = [one("anchor", a.id, a.size) for a in arena.anchors]
    return (*anchors, *(one("robot", r.id, r.size) for r in arena.robots))


# ----------------------------------------------------------------------------- layout


@dataclass(frozen=True)
class Placement:
    """Where a marker goes: page (0-based) and the black square's top-left corner, in mm
    from the page's top-left corner."""

    marker: SheetMarker
    page: int
    x_mm: float
    y_mm: float
    quiet_mm: float


@dataclass(frozen=True)
class SheetLayout:
    """Every marker placed on pages of one size."""

    page: PageName
    width_mm: float
    height_mm: float
    quiet_zone: float
    """Quiet zone in cells of each marker."""
    placements: tuple[Placement, ...]
    n_pages: int
    title: str = ""

    def on_page(self, page: int) -> tuple[Placement, ...]:
        return tuple(p for p in self.placements if p.page == page)


def _text_width(text: str, size: float) -> float:
    if text.isdigit():
        return len(text) * _DIGIT_EM * size
    return len(text) * _MEAN_EM * size


def _slot(m: SheetMarker, quiet_zone: float) -> tuple[float, float]:
    """Width and height a marker needs: quiet zone, cut marks and label."""
    pad = CUT_GAP_MM + CUT_LEN_MM
    outer = m.side_mm + 2 * quiet_zone * m.cell_mm
    label = max(_text_width(t, LABEL_MM) for t in m.label_lines())
    return max(outer + 2 * pad, pad + label), outer + 2 * pad + _LABEL_BLOCK_MM


def _content_box(page: str) -> tuple[float, float, float, float]:
    w, h = PAGE_SIZES_MM[page]
    return MARGIN_MM, MARGIN_MM + HEADER_MM, w - MARGIN_MM, h - MARGIN_MM - RULER_BAND_MM


def _too_big(m: SheetMarker, page: str, quiet_zone: float) -> ParameterError:
    x0, y0, x1, y1 = _content_box(page)
    sw, sh = _slot(m, quiet_zone)
    outer = m.side_mm + 2 * quiet_zone * m.cell_mm
    fixes = []
    q = math.ceil(quiet_zone * 4) / 4 - 0.25  # the widest zone in quarter cells that fits
    while q >= 0:
        qw, qh = _slot(m, q)
        if qw <= x1 - x0 and qh <= y1 - y0:
            light = " (a light floor must then frame it)" if q < 1 else ""
            fixes.append(f"quiet_zone={q:g} makes it fit{light}")
            break
        q -= 0.25
    for other in PAGE_SIZES_MM:
        ox0, oy0, ox1, oy1 = _content_box(other)
        if other != page and sw <= ox1 - ox0 and sh <= oy1 - oy0:
            fixes.append(f"page='{other}' fits it")
    fixes.append("or give it a smaller size in the arena file")
    return ParameterError(
        f"{m.role} marker {m.id} ({m.side_mm:g} mm, {outer:.1f} mm with its {quiet_zone:g}-cell "
        f"quiet zone) does not fit on one {_PAGE_TITLES[page]} page: with cut marks and label it "
        f"needs {sw:.1f} x {sh:.1f} mm and the printable area is {x1 - x0:g} x {y1 - y0:g} mm; "
        + ", ".join(fixes)
    )


@dataclass
class _Shelf:
    """A row being filled: its page, top, height and the left of its free space."""

    page: int
    y: float
    height: float
    x: float
    items: list[tuple[int, float]] = field(default_factory=list)


def layout_sheets(
    markers: Sequence[SheetMarker],
    *,
    page: PageName = DEFAULT_PAGE,
    quiet_zone: float = DEFAULT_QUIET_ZONE,
    title: str = "",
) -> SheetLayout:
    """Place ``markers`` in rows on pages, tallest first, each where it first fits.

    The placements come back in the order of ``markers``.

    Args:
        markers: what to print (:func:`sheet_markers`).
        page: ``"a4"`` or ``"letter"`` (portrait).
        quiet_zone: white border around each black square, in that marker's cells.
        title: shown in each page's header (the arena file's name).

    Raises:
        ParameterError: an unknown page, a negative or non-finite quiet zone, no markers,
            or a marker that does not fit the printable area (naming it and what would fit).
    """
    check_page(page)
    if not math.isfinite(quiet_zone) or quiet_zone < 0:
        raise ParameterError(f"quiet_zone={quiet_zone} must be a finite number of cells >= 0")
    if not markers:
        raise ParameterError("no markers to lay out")
    x0, y0, x1, y1 = _content_box(page)
    for m in markers:
        sw, sh = _slot(m, quiet_zone)
        if sw > x1 - x0 or sh > y1 - y0:
            raise _too_big(m, page, quiet_zone)
    # Shelf packing, first fit by decreasing height: each marker goes on the first row (of
    # any page) with room for it, else opens a row on the first page with room below.
    slots = [_slot(m, quiet_zone) for m in markers]
    order = sorted(range(len(markers)), key=lambda i: -slots[i][1])
    shelves: list[_Shelf] = []
    page_used: list[float] = []  # per page: where the next row would start
    for i in order:
        sw, sh = slots[i]
        shelf = next((s for s in shelves if s.x + sw <= x1 and sh <= s.height), None)
        if shelf is None:
            page_i = next((p for p, y in enumerate(page_used) if y + sh <= y1), None)
            if page_i is None:
                page_i = len(page_used)
                page_used.append(y0)
            shelf = _Shelf(page_i, page_used[page_i], sh, x0)
            page_used[page_i] += sh + GUTTER_MM
            shelves.append(shelf)
        shelf.items.append((i, shelf.x))
        shelf.x += sw + GUTTER_MM
    pad = CUT_GAP_MM + CUT_LEN_MM
    placed: dict[int, Placement] = {}
    for shelf in shelves:
        shift = (x1 - shelf.x + GUTTER_MM) / 2  # centre the row on the page
        for i, left in shelf.items:
            m = markers[i]
            q = quiet_zone * m.cell_mm
            placed[i] = Placement(m, shelf.page, left + shift + pad + q, shelf.y + pad + q, q)
    w, h = PAGE_SIZES_MM[page]
    return SheetLayout(
        page=page,
        width_mm=w,
        height_mm=h,
        quiet_zone=quiet_zone,
        placements=tuple(placed[i] for i in range(len(markers))),
        n_pages=len(page_used),
        title=title,
    )


# ----------------------------------------------------------------------------- drawing


@dataclass(frozen=True)
class Box:
    """A filled rectangle: top-left corner, width and height in mm (y down)."""

    x: float
    y: float
    w: float
    h: float


@dataclass(frozen=True)
class Text:
    """One line of Helvetica: left end of its baseline (mm, y down) and size (mm)."""

    x: float
    y: float
    size: float
    text: str


@dataclass(frozen=True)
class Group:
    """Boxes and text of one colour and purpose (``marker``, ``quiet-zone``, ``cut-marks``,
    ``label``, ``ruler``, ``header``); ``attrs`` name the marker it belongs to."""

    kind: str
    boxes: tuple[Box, ...] = ()
    texts: tuple[Text, ...] = ()
    white: bool = False
    attrs: tuple[tuple[str, str], ...] = ()


def _cells(m: SheetMarker, x0: float, y0: float) -> tuple[Box, ...]:
    """The black cells of ``m``, each row's runs merged, edges at exact fractions of the side."""
    n = m.cells
    edges = [m.side_mm * k / n for k in range(n + 1)]
    boxes = []
    for r in range(n):
        row = m.bits[r]
        c = 0
        while c < n:
            if not row[c]:
                c += 1
                continue
            start = c
            while c < n and row[c]:
                c += 1
            boxes.append(
                Box(
                    x0 + edges[start],
                    y0 + edges[r],
                    edges[c] - edges[start],
                    edges[r + 1] - edges[r],
                )
            )
    return tuple(boxes)


def _cut_marks(x0: float, y0: float, x1: float, y1: float) -> tuple[Box, ...]:
    """Crop marks continuing the edges of the rectangle outwards from each corner."""
    g, n, t = CUT_GAP_MM, CUT_LEN_MM, CUT_WIDTH_MM
    boxes = []
    for cx, dx in ((x0, -1), (x1, 1)):
        for cy, dy in ((y0, -1), (y1, 1)):
            hx = cx + g if dx > 0 else cx - g - n
            vy = cy + g if dy > 0 else cy - g - n
            boxes.append(Box(hx, cy - t / 2, n, t))  # along the horizontal edge
            boxes.append(Box(cx - t / 2, vy, t, n))  # along the vertical edge
    return tuple(boxes)


def _draw_marker(p: Placement) -> list[Group]:
    m = p.marker
    q = p.quiet_mm
    attrs = (
        ("role", m.role),
        ("id", str(m.id)),
        ("dictionary", m.dictionary),
        ("side", _n(m.side_mm)),
    )
    qx0, qy0 = p.x_mm - q, p.y_mm - q
    qx1, qy1 = p.x_mm + m.side_mm + q, p.y_mm + m.side_mm + q
    top = qy1 + CUT_GAP_MM + CUT_LEN_MM + 1.0
    first = top + 0.8 * LABEL_MM
    lines = m.label_lines()
    return [
        Group("quiet-zone", (Box(qx0, qy0, qx1 - qx0, qy1 - qy0),), white=True, attrs=attrs),
        Group("marker", _cells(m, p.x_mm, p.y_mm), attrs=attrs),
        Group("cut-marks", _cut_marks(qx0, qy0, qx1, qy1), attrs=attrs),
        Group(
            "label",
            texts=tuple(
                Text(qx0, first + i * LABEL_LEAD_MM, LABEL_MM, t) for i, t in enumerate(lines)
            ),
            attrs=attrs,
        ),
    ]


def draw_ruler(page_h: float) -> Group:
    """A 100 mm ruler with mm ticks (longer every 5 and 10 mm) and its caption."""
    x0 = MARGIN_MM
    caption_y = page_h - MARGIN_MM - 0.6
    base = caption_y - 4.0
    tw = TICK_WIDTH_MM
    boxes = [Box(x0 - tw / 2, base - 0.25, RULER_MM + tw, 0.25)]
    texts = []
    size = 2.5
    for i in range(RULER_MM + 1):
        length = 5.0 if i % 10 == 0 else 3.5 if i % 5 == 0 else 2.0
        boxes.append(Box(x0 + i - tw / 2, base - length, tw, length))
        if i % 10 == 0:
            label = str(i)
            texts.append(Text(x0 + i - _text_width(label, size) / 2, base - 6.0, size, label))
    texts.append(
        Text(
            x0,
            caption_y,
            size,
            f"Ruler: {RULER_MM} mm from 0 to {RULER_MM}. If it measures otherwise, the page was "
            "scaled: print at 100 % (actual size).",
        )
    )
    return Group("ruler", tuple(boxes), tuple(texts))


def draw_page(layout: SheetLayout, page: int) -> tuple[Group, ...]:
    """Everything on page ``page`` (0-based) of ``layout``, in drawing order."""
    title = layout.title if len(layout.title) <= 48 else layout.title[:45] + "..."
    head = (
        f"labeltools markers{' for ' + title if title else ''} - page {page + 1} of "
        f"{layout.n_pages} - print at 100 % (actual size), not fit to page"
    )
    groups = [Group("header", texts=(Text(MARGIN_MM, MARGIN_MM + 3.0, 3.0, head),))]
    for p in layout.on_page(page):
        groups += _draw_marker(p)
    groups.append(draw_ruler(layout.height_mm))
    return tuple(groups)


# ----------------------------------------------------------------------------- SVG


def _n(v: float) -> str:
    """A coordinate in mm: nanometre resolution, no trailing zeros."""
    s = f"{v:.9f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def page_svg(groups: Sequence[Group], *, width_mm: float, height_mm: float, title: str) -> str:
    """One page as an SVG document whose user unit is the millimetre."""
    w, h = _n(width_mm), _n(height_mm)
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<svg xmlns="http://www.w3.org/2000/svg" version="1.1" width="{w}mm" height="{h}mm" '
        f'viewBox="0 0 {w} {h}" font-family="Helvetica, Arial, sans-serif">',
        f"<title>{escape(title)}</title>",
        f'<rect class="page" x="0" y="0" width="{w}" height="{h}" fill="#fff"/>',
    ]
    for g in groups:
        attrs = "".join(f" data-{k}={quoteattr(v)}" for k, v in g.attrs)
        if g.kind == "marker":
            name = dict(g.attrs)
            attrs = f' id="{name["role"]}-{name["id"]}" shape-rendering="crispEdges"{attrs}'
        fill = "#fff" if g.white else "#000"
        out.append(f'<g class="{g.kind}" fill="{fill}"{attrs}>')
        out += [
            f'<rect x="{_n(b.x)}" y="{_n(b.y)}" width="{_n(b.w)}" height="{_n(b.h)}"/>'
            for b in g.boxes
        ]
        out += [
            f'<text x="{_n(t.x)}" y="{_n(t.y)}" font-size="{_n(t.size)}">{escape(t.text)}</text>'
            for t in g.texts
        ]
        out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- PDF


def _pdf_string(text: str) -> bytes:
    """A PDF literal string in WinAnsi (cp1252), kept 7-bit with octal escapes."""
    out = bytearray(b"(")
    for byte in text.encode("cp1252", "replace"):
        if byte in b"()\\":
            out += b"\\" + bytes([byte])
        elif 32 <= byte < 127:
            out.append(byte)
        else:
            out += f"\\{byte:03o}".encode("ascii")
    return bytes(out + b")")


def _page_content(groups: Sequence[Group], height_mm: float) -> bytes:
    """A page's content stream. The first ``cm`` makes the user unit 1 mm (y up), so every
    coordinate is the SVG's, with y flipped."""
    k = repr(_PT_PER_MM)
    ops = [f"{k} 0 0 {k} 0 0 cm".encode()]
    for g in groups:
        props = b"".join(b"/" + key.encode() + b" " + _pdf_string(v) for key, v in g.attrs)
        ops.append(b"/LabeltoolsGroup << /Kind " + _pdf_string(g.kind) + props + b" >> BDC")
        ops.append(b"q " + (b"1 g" if g.white else b"0 g"))
        if g.boxes:
            # One path for the group: the cells of a marker fill as one shape, so no
            # renderer can leave hairline seams between touching cells.
            ops += [
                f"{_n(b.x)} {_n(height_mm - b.y - b.h)} {_n(b.w)} {_n(b.h)} re".encode()
                for b in g.boxes
            ]
            ops.append(b"f")
        for t in g.texts:
            ops.append(
                f"BT /F1 {_n(t.size)} Tf 1 0 0 1 {_n(t.x)} {_n(height_mm - t.y)} Tm ".encode()
                + _pdf_string(t.text)
                + b" Tj ET"
            )
        ops.append(b"Q EMC")
    return b"\n".join(ops) + b"\n"


def sheets_pdf(
    pages: Sequence[Sequence[Group]],
    *,
    width_mm: float,
    height_mm: float,
    title: str,
    producer: str = "labeltools",
) -> bytes:
    """All ``pages`` as one PDF (1.6): MediaBox in points, Helvetica, uncompressed.

    The catalog asks viewers to print without scaling (``/PrintScaling /None``); the file
    is deterministic (no dates, no ids).
    """
    w_pt, h_pt = _n(width_mm * _PT_PER_MM), _n(height_mm * _PT_PER_MM)
    n = len(pages)
    first_page = 5  # 1 catalog, 2 pages, 3 font, 4 info; then page, content pairs
    kids = " ".join(f"{first_page + 2 * i} 0 R" for i in range(n))
    objects: list[bytes] = [
        b"<< /Type /Catalog /Pages 2 0 R /ViewerPreferences << /PrintScaling /None >> >>",
        f"<< /Type /Pages /Kids [{kids}] /Count {n} >>".encode(),
        b"<< /Type /Font /Subtype /Type1 /BaseFont /Helvetica /Encoding /WinAnsiEncoding >>",
        b"<< /Title " + _pdf_string(title) + b" /Producer " + _pdf_string(producer) + b" >>",
    ]
    for i, groups in enumerate(pages):
        content = _page_content(groups, height_mm)
        objects.append(
            f"<< /Type /Page /Parent 2 0 R /MediaBox [0 0 {w_pt} {h_pt}] /Resources << /Font "
            f"<< /F1 3 0 R >> >> /Contents {first_page + 2 * i + 1} 0 R >>".encode()
        )
        objects.append(f"<< /Length {len(content)} >>\nstream\n".encode() + content + b"endstream")
    out = bytearray(b"%PDF-1.6\n%\xe2\xe3\xcf\xd3\n")
    offsets = []
    for number, body in enumerate(objects, start=1):
        offsets.append(len(out))
        out += f"{number} 0 obj\n".encode() + body + b"\nendobj\n"
    xref = len(out)
    out += f"xref\n0 {len(objects) + 1}\n0000000000 65535 f \n".encode()
    out += b"".join(f"{o:010d} 00000 n \n".encode() for o in offsets)
    out += (
        f"trailer\n<< /Size {len(objects) + 1} /Root 1 0 R /Info 4 0 R >>\n"
        f"startxref\n{xref}\n%%EOF\n"
    ).encode()
    return bytes(out)


# ----------------------------------------------------------------------------- the step


@dataclass(frozen=True)
class MarkerSheetsReport:
    """What :func:`write_marker_sheets` wrote (the step-report protocol)."""

    path: Path
    layout: SheetLayout
    files: tuple[str, ...]
    arena: str | None = None
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        placed = self.layout.placements
        anchors = sum(p.marker.role == "anchor" for p in placed)
        robots = len(placed) - anchors
        pages = self.layout.n_pages
        svgs = [f for f in self.files if f.endswith(".svg")]
        svg_text = svgs[0] if len(svgs) == 1 else f"{svgs[0]} .. {svgs[-1]}"
        return (
            f"Wrote {len(placed)} marker{'s' if len(placed) != 1 else ''} ({anchors} "
            f"anchor{'s' if anchors != 1 else ''}, {robots} robot{'s' if robots != 1 else ''}) on "
            f"{pages} "
            f"page{'s' if pages != 1 else ''} ({_PAGE_TITLES[self.layout.page]}) to {self.path}: "
            f"markers.pdf, {svg_text} (one SVG per page). Print at 100 % (actual size) and "
            "check the 100 mm ruler before cutting."
        )

    def to_json(self) -> dict[str, Any]:
        lay = self.layout
        return {
            "path": str(self.path),
            "arena": self.arena,
            "page": lay.page,
            "page_mm": [lay.width_mm, lay.height_mm],
            "quiet_zone_cells": lay.quiet_zone,
            "pages": lay.n_pages,
            "files": list(self.files),
            "markers": [
                {
                    "role": p.marker.role,
                    "id": p.marker.id,
                    "dictionary": p.marker.dictionary,
                    "side_mm": p.marker.side_mm,
                    "page": p.page + 1,
                    "x_mm": p.x_mm,
                    "y_mm": p.y_mm,
                    "quiet_zone_mm": p.quiet_mm,
                }
                for p in lay.placements
            ],
            "warnings": list(self.warnings),
        }


def svg_names(n_pages: int) -> tuple[str, ...]:
    """``markers-1.svg``, ... (zero-padded when there are ten pages or more)."""
    width = len(str(n_pages))
    return tuple(f"markers-{i + 1:0{width}d}.svg" for i in range(n_pages))


def write_marker_sheets(
    arena: PathLike | ArenaSpec,
    out: PathLike,
    *,
    page: PageName = DEFAULT_PAGE,
    quiet_zone: float = DEFAULT_QUIET_ZONE,
    overwrite: bool = False,
) -> tuple[Path, MarkerSheetsReport]:
    """Write print-ready sheets of every marker of ``arena`` to the folder ``out``.

    The folder gets ``markers.pdf`` (all pages) and ``markers-N.svg`` (one per page).

    Args:
        arena: an arena file, or a loaded :class:`~labeltools.arena.ArenaSpec`.
        out: the folder to write (refused if it exists unless ``overwrite``).
        page: ``"a4"`` or ``"letter"``.
        quiet_zone: white border around each marker, in cells (one cell is the side / (bits
            + 2)); below 1 is allowed but warned about.

    Raises:
        ConfigError: the arena file is invalid.
        ParameterError: see :func:`layout_sheets` (a marker too large for the page).
        OutputError: ``out`` exists (without ``overwrite``) or is not replaceable.
    """
    from labeltools._io import atomic_dir
    from labeltools._version import __version__
    from labeltools.arena import load_arena

    spec = arena if isinstance(arena, ArenaSpec) else load_arena(arena)
    source = spec.source if isinstance(arena, ArenaSpec) else str(arena)
    inputs = [source] if source else []
    title = Path(source).name if source else ""
    layout = layout_sheets(sheet_markers(spec), page=page, quiet_zone=quiet_zone, title=title)
    warnings = []
    if quiet_zone < 1:
        warnings.append(
            f"quiet_zone={quiet_zone:g} is less than one cell: the detector needs white around "
            "each black square, so lay the markers on a light surface"
        )
    pages = [draw_page(layout, i) for i in range(layout.n_pages)]
    size = {"width_mm": layout.width_mm, "height_mm": layout.height_mm}
    doc_title = f"labeltools markers{' for ' + title if title else ''}"
    pdf = sheets_pdf(pages, title=doc_title, producer=f"labeltools {__version__}", **size)
    names = svg_names(layout.n_pages)
    with atomic_dir(out, overwrite=overwrite, inputs=inputs, kind="export") as tmp:
        (tmp / "markers.pdf").write_bytes(pdf)
        for i, (name, groups) in enumerate(zip(names, pages, strict=True)):
            text = page_svg(groups, title=f"{doc_title}, page {i + 1}", **size)
            (tmp / name).write_text(text, encoding="utf-8")
    report = MarkerSheetsReport(
        path=Path(out),
        layout=layout,
        files=("markers.pdf", *names),
        arena=source,
        warnings=tuple(warnings),
    )
    return Path(out), report
