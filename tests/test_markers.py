"""``labeltools markers`` / ``arena init``: sheets at exact size that decode, and the template.

The SVG is read with xml.etree and the PDF with the small parser below (xref, objects,
content-stream operators), so both files are measured as written, not as laid out.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labeltools.arena import load_arena
from labeltools.cli import COMMANDS
from labeltools.errors import OutputExistsError, ParameterError
from labeltools.rig.markers import (
    PAGE_SIZES_MM,
    SheetMarker,
    layout_sheets,
    sheet_markers,
    write_marker_sheets,
)
from labeltools.rig.template import arena_template, write_arena_template
from tests.factories.cli import run_cli as _run_cli

SVG = "{http://www.w3.org/2000/svg}"
PX_PER_MM = 10
TOL = 1e-6  # mm
MM_PER_PT = 25.4 / 72


def run_cli(*args: object) -> tuple[int, str, str]:
    return _run_cli(*map(str, args))


@pytest.fixture(autouse=True)
def _commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # The command slots belong to labeltools/cli/__init__.py; make sure they are there.
    monkeypatch.setitem(COMMANDS, "markers", "markers:markers")
    monkeypatch.setitem(COMMANDS, "arena", "markers:arena_group")


def write_arena(
    path: Path,
    *,
    sizes_mm: tuple[float, ...] = (70.0, 70.0, 70.0, 70.0),
    robot_mm: float = 90.0,
    units: str = "mm",
    dictionary: str = "DICT_4X4_50",
    robot_id: int = 7,
) -> Path:
    """An arena file with anchors of ``sizes_mm`` (ids 0..), written in ``units``."""
    k = 1.0 if units == "mm" else 1e-3
    lines = [f'dictionary = "{dictionary}"', f'units = "{units}"', ""]
    for i, size in enumerate(sizes_mm):
        lines += ["[[anchor]]", f"id = {i}", f"x = {i * 300 * k!r}", f"y = {i % 2 * 400 * k!r}"]
        lines += [f"size = {size * k!r}", ""]
    lines += ["[robot]", f"id = {robot_id}", f"size = {robot_mm * k!r}", f"height = {150 * k!r}"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- readers


@dataclass
class Drawn:
    """One group of a page as read back: kind, marker attributes, filled boxes (mm, y down)."""

    kind: str
    attrs: dict[str, str]
    white: bool
    boxes: list[tuple[float, float, float, float]] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)


@dataclass
class Page:
    width_mm: float
    height_mm: float
    groups: list[Drawn]

    def markers(self) -> list[Drawn]:
        return [g for g in self.groups if g.kind == "marker"]


def read_svg(path: Path) -> Page:
    root = ET.parse(path).getroot()
    w, h = root.get("width", ""), root.get("height", "")
    assert w.endswith("mm") and h.endswith("mm"), (w, h)
    vb = [float(v) for v in root.get("viewBox", "").split()]
    assert vb == [0.0, 0.0, float(w[:-2]), float(h[:-2])]  # user unit = 1 mm
    groups = []
    for g in root.findall(f"{SVG}g"):
        attrs = {k.removeprefix("data-"): v for k, v in g.attrib.items() if k.startswith("data-")}
        d = Drawn(g.get("class", ""), attrs, g.get("fill") == "#fff")
        for r in g.findall(f"{SVG}rect"):
            bx, by, bw, bh = (float(r.get(a, "nan")) for a in ("x", "y", "width", "height"))
            d.boxes.append((bx, by, bw, bh))
        d.texts = [t.text or "" for t in g.findall(f"{SVG}text")]
        groups.append(d)
    return Page(float(w[:-2]), float(h[:-2]), groups)


_TOKEN = re.compile(
    rb"""\s+|%[^\r\n]*
    |(?P<str>\((?:\\[0-7]{1,3}|\\.|[^\\()])*\))
    |(?P<dict><<|>>)|(?P<arr>[\[\]])
    |(?P<name>/[^\s/\[\]()<>{}%]+)
    |(?P<num>[+-]?(?:\d+\.?\d*|\.\d+))
    |(?P<op>[A-Za-z'"*]+)""",
    re.X | re.S,
)


def _unescape(raw: bytes) -> str:
    body = raw[1:-1]
    out = re.sub(rb"\\([0-7]{1,3}|.)", lambda m: _esc(m.group(1)), body, flags=re.S)
    return out.decode("cp1252")


def _esc(b: bytes) -> bytes:
    return bytes([int(b, 8)]) if b[:1].isdigit() else b


def _tokens(data: bytes) -> list[Any]:
    """PDF tokens: floats, '/names', strings, dicts (as Python dicts), lists, operators."""
    stack: list[list[Any]] = [[]]
    pos = 0
    while pos < len(data):
        m = _TOKEN.match(data, pos)
        assert m, f"unparsable PDF at {pos}: {data[pos : pos + 30]!r}"
        pos = m.end()
        if m["str"] is not None:
            stack[-1].append(_unescape(m["str"]))
        elif m["dict"] == b"<<" or m["arr"] == b"[":
            stack.append([])
        elif m["dict"] == b">>":
            items = stack.pop()
            stack[-1].append(dict(zip(items[::2], items[1::2], strict=True)))
        elif m["arr"] == b"]":
            items = stack.pop()
            stack[-1].append(items)
        elif m["name"] is not None:
            stack[-1].append(m["name"].decode())
        elif m["num"] is not None:
            stack[-1].append(float(m["num"]))
        elif m["op"] == b"R":  # an indirect reference N 0 R
            generation, number = stack[-1].pop(), stack[-1].pop()
            assert generation == 0.0
            stack[-1].append(("ref", int(number)))
        elif m["op"] is not None:
            stack[-1].append(("op", m["op"].decode()))
    assert len(stack) == 1
    return stack[0]


def _objects(pdf: bytes) -> dict[int, tuple[Any, bytes | None]]:
    """Every object through the xref table: (its dictionary, its stream or None)."""
    assert pdf.startswith(b"%PDF-1.")
    assert pdf.rstrip().endswith(b"%%EOF")
    start = int(re.search(rb"startxref\s+(\d+)\s+%%EOF\s*$", pdf)[1])  # type: ignore[index]
    assert pdf[start:].startswith(b"xref")
    head = re.match(rb"xref\s+0 (\d+)\s*\n", pdf[start:])
    assert head
    n = int(head[1])
    rows = pdf[start + head.end() : start + head.end() + 20 * n]
    objs: dict[int, tuple[Any, bytes | None]] = {}
    for number in range(1, n):
        row = rows[20 * number : 20 * number + 20]
        assert row.endswith(b" n \n"), row  # fixed 20-byte entries
        offset = int(row[:10])
        prefix = f"{number} 0 obj\n".encode()
        assert pdf[offset:].startswith(prefix), f"xref offset of object {number} is wrong"
        body = pdf[offset + len(prefix) :]
        stream = None
        if b"\nstream\n" in body.split(b"endobj", 1)[0]:
            dict_part, rest = body.split(b"\nstream\n", 1)
            (meta,) = _tokens(dict_part)
            assert isinstance(meta, dict)
            length = int(meta["/Length"])
            stream = rest[:length]
            assert rest[length:].startswith(b"endstream"), "stream /Length is wrong"
            objs[number] = (meta, stream)
        else:
            (value,) = _tokens(body.split(b"\nendobj", 1)[0])
            objs[number] = (value, None)
    return objs


def _ref(value: object) -> int:
    assert isinstance(value, tuple) and value[0] == "ref", value
    return int(value[1])


def read_pdf(path: Path) -> tuple[dict[str, Any], list[Page]]:
    """The catalog and every page, with its groups' boxes in mm from the top-left corner."""
    pdf = path.read_bytes()
    objs = _objects(pdf)
    trailer = _tokens(pdf.rsplit(b"trailer", 1)[1].split(b"startxref")[0])[0]
    assert isinstance(trailer, dict)
    catalog = objs[_ref(trailer["/Root"])][0]
    assert isinstance(catalog, dict) and catalog["/Type"] == "/Catalog"
    pages_node = objs[_ref(catalog["/Pages"])][0]
    assert isinstance(pages_node, dict)
    kids = [_ref(k) for k in pages_node["/Kids"]]
    assert pages_node["/Count"] == len(kids)
    pages = []
    for kid in kids:
        page, _ = objs[kid]
        assert isinstance(page, dict) and page["/Type"] == "/Page"
        assert page["/Resources"] == {"/Font": {"/F1": ("ref", 3)}}
        box = page["/MediaBox"]
        assert isinstance(box, list) and box[:2] == [0.0, 0.0]
        w_mm, h_mm = box[2] * MM_PER_PT, box[3] * MM_PER_PT
        _, content = objs[_ref(page["/Contents"])]
        assert content is not None
        pages.append(Page(w_mm, h_mm, _interpret(content, h_mm)))
    font = objs[3][0]
    assert isinstance(font, dict) and font["/BaseFont"] == "/Helvetica"
    return catalog, pages


def _interpret(content: bytes, h_mm: float) -> list[Drawn]:
    """Run the content stream's operators: q/Q, cm, g, re, f, BDC/EMC, BT..Tj..ET."""
    ctm: tuple[float, ...] = (1.0, 0.0, 0.0, 1.0, 0.0, 0.0)
    saved: list[tuple[tuple[float, ...], float]] = []
    gray = 0.0
    path: list[tuple[float, float, float, float]] = []
    groups: list[Drawn] = []
    current: Drawn | None = None
    args: list[Any] = []
    for tok in _tokens(content):
        if not (isinstance(tok, tuple) and tok[0] == "op"):
            args.append(tok)
            continue
        op = tok[1]
        if op == "q":
            saved.append((ctm, gray))
        elif op == "Q":
            ctm, gray = saved.pop()
        elif op == "cm":
            a, b, c, d, e, f = (float(v) for v in args)
            A, B, C, D, E, F = ctm
            ctm = (a * A + b * C, a * B + b * D, c * A + d * C, c * B + d * D,
                   e * A + f * C + E, e * B + f * D + F)  # fmt: skip
        elif op == "g":
            gray = float(args[0])
        elif op == "re":
            x, y, w, h = (float(v) for v in args)
            a, b, c, d, e, f = ctm
            assert b == 0 and c == 0, "rotated boxes are not expected"
            # to points, then to mm from the top-left corner
            x0, y0 = (a * x + e) * MM_PER_PT, (d * y + f) * MM_PER_PT
            x1, y1 = (a * (x + w) + e) * MM_PER_PT, (d * (y + h) + f) * MM_PER_PT
            path.append((min(x0, x1), h_mm - max(y0, y1), abs(x1 - x0), abs(y1 - y0)))
        elif op == "f":
            assert current is not None, "a fill outside a labeltools group"
            assert current.white == (gray == 1.0)
            current.boxes += path
            path = []
        elif op == "BDC":
            tag, props = args
            assert tag == "/LabeltoolsGroup" and isinstance(props, dict)
            attrs = {k[1:]: str(v) for k, v in props.items() if k != "/Kind"}
            current = Drawn(str(props["/Kind"]), attrs, False)
        elif op == "EMC":
            assert current is not None
            groups.append(current)
            current = None
        elif op == "Tj":
            assert current is not None
            current.texts.append(str(args[0]))
        args = []
        if current is not None and op == "g":
            current.white = gray == 1.0
    return groups


# ----------------------------------------------------------------------------- checks


def _bbox(boxes: list[tuple[float, float, float, float]]) -> tuple[float, float, float, float]:
    x0 = min(b[0] for b in boxes)
    y0 = min(b[1] for b in boxes)
    x1 = max(b[0] + b[2] for b in boxes)
    y1 = max(b[1] + b[3] for b in boxes)
    return x0, y0, x1, y1


def _check_marker_squares(page: Page, cells: dict[int, int], quiet_zone: float) -> None:
    """Each marker's black cells span exactly side x side mm, on an exact grid, inside a
    quiet zone of ``quiet_zone`` cells."""
    quiet = {g.attrs["id"]: g for g in page.groups if g.kind == "quiet-zone"}
    for g in page.markers():
        side = float(g.attrs["side"])
        n = cells[int(g.attrs["id"])]
        x0, y0, x1, y1 = _bbox(g.boxes)
        assert x1 - x0 == pytest.approx(side, abs=TOL), g.attrs
        assert y1 - y0 == pytest.approx(side, abs=TOL), g.attrs
        cell = side / n
        for x, y, w, h in g.boxes:  # every box is whole cells of the grid
            for v in ((x - x0) / cell, (y - y0) / cell, w / cell, h / cell):
                assert v == pytest.approx(round(v), abs=TOL / cell)
        # The border row and column are all black: the outer square is closed.
        assert any(
            b[1] == pytest.approx(y0, abs=TOL) and b[2] == pytest.approx(side, abs=TOL)
            for b in g.boxes
        )
        (qx, qy, qw, qh) = quiet[g.attrs["id"]].boxes[0]
        q = quiet_zone * cell
        assert qx == pytest.approx(x0 - q, abs=TOL) and qy == pytest.approx(y0 - q, abs=TOL)
        assert qw == pytest.approx(side + 2 * q, abs=TOL) and qh == pytest.approx(qw, abs=TOL)


def _rasterise(page: Page) -> np.ndarray:
    """The page's boxes at PX_PER_MM, white page, in drawing order (text is left out)."""
    img = np.full(
        (round(page.height_mm * PX_PER_MM), round(page.width_mm * PX_PER_MM)), 255, np.uint8
    )
    for g in page.groups:
        for x, y, w, h in g.boxes:
            r0, r1 = round(y * PX_PER_MM), round((y + h) * PX_PER_MM)
            c0, c1 = round(x * PX_PER_MM), round((x + w) * PX_PER_MM)
            # hairlines (ticks, cut marks) get at least one pixel
            img[r0 : max(r1, r0 + 1), c0 : max(c1, c0 + 1)] = 255 if g.white else 0
    return img


def _detect(img: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    corners, ids, _ = cv2.aruco.ArucoDetector(d, cv2.aruco.DetectorParameters()).detectMarkers(img)
    return (
        {}
        if ids is None
        else {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners, strict=True)}
    )


def _check_decodes(page: Page, dictionary: str) -> None:
    """Every marker of the page decodes to its id, upright, where and as large as drawn."""
    found = _detect(_rasterise(page), dictionary)
    drawn = {int(g.attrs["id"]): g for g in page.markers()}
    assert set(found) == set(drawn)
    for marker_id, corners in found.items():
        x0, y0, x1, y1 = _bbox(drawn[marker_id].boxes)
        # corner 0 is the top-left as printed: the page is not mirrored or turned
        want = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]) * PX_PER_MM
        np.testing.assert_allclose(corners, want, atol=1.5)


# ----------------------------------------------------------------------------- tests

SIZES = (70.0, 52.5, 41.3, 33.333)


@pytest.fixture(scope="module")
def sheets(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """Sheets of an arena with four anchor sizes and a 90 mm robot marker (A4)."""
    base = tmp_path_factory.mktemp("markers")
    arena = write_arena(base / "arena.toml", sizes_mm=SIZES)
    out, report = write_marker_sheets(arena, base / "sheets")
    assert out == base / "sheets" and not report.warnings
    return arena, out


def _cells(arena: Path) -> dict[int, int]:
    return {m.id: m.cells for m in sheet_markers(load_arena(arena))}


def test_svg_pages_and_marker_squares_measure_exactly(sheets: tuple[Path, Path]) -> None:
    arena, out = sheets
    svgs = sorted(out.glob("markers-*.svg"))
    assert [p.name for p in svgs] == [f"markers-{i}.svg" for i in range(1, len(svgs) + 1)]
    seen = {}
    for p in svgs:
        page = read_svg(p)
        assert (page.width_mm, page.height_mm) == (210.0, 297.0)
        root = ET.parse(p).getroot()
        assert (root.get("width"), root.get("height")) == ("210mm", "297mm")
        _check_marker_squares(page, _cells(arena), quiet_zone=1.0)
        for g in page.markers():
            seen[(g.attrs["role"], int(g.attrs["id"]))] = float(g.attrs["side"])
        # a 100 mm ruler: 101 ticks whose centres run from 0 to exactly 100 mm
        ruler = next(g for g in page.groups if g.kind == "ruler")
        ticks = sorted(b[0] + b[2] / 2 for b in ruler.boxes[1:])
        assert len(ticks) == 101
        assert ticks[-1] - ticks[0] == pytest.approx(100.0, abs=TOL)
        np.testing.assert_allclose(np.diff(ticks), 1.0, atol=TOL)
    want = {("anchor", i): s for i, s in enumerate(SIZES)} | {("robot", 7): 90.0}
    assert seen == pytest.approx(want, abs=TOL)


def test_pdf_pages_and_marker_squares_measure_exactly(sheets: tuple[Path, Path]) -> None:
    arena, out = sheets
    catalog, pages = read_pdf(out / "markers.pdf")
    assert catalog["/ViewerPreferences"] == {"/PrintScaling": "/None"}
    svgs = [read_svg(p) for p in sorted(out.glob("markers-*.svg"))]
    assert len(pages) == len(svgs) >= 2
    for page, svg in zip(pages, svgs, strict=True):
        assert page.width_mm == pytest.approx(210.0, abs=TOL)
        assert page.height_mm == pytest.approx(297.0, abs=TOL)
        _check_marker_squares(page, _cells(arena), quiet_zone=1.0)
        # the PDF draws what the SVG draws, box for box
        assert [(g.kind, g.attrs) for g in page.groups] == [(g.kind, g.attrs) for g in svg.groups]
        for pg, sg in zip(page.groups, svg.groups, strict=True):
            np.testing.assert_allclose(pg.boxes, sg.boxes, atol=TOL) if pg.boxes else None
            assert pg.texts == sg.texts
    labels = [t for p in pages for g in p.groups if g.kind == "label" for t in g.texts]
    assert "anchor id 1, 52.5 mm" in labels and "robot id 7, 90 mm" in labels
    assert labels.count("DICT_4X4_50") == 5


def test_rasterised_pages_decode_to_the_right_ids(sheets: tuple[Path, Path]) -> None:
    _, out = sheets
    _, pdf_pages = read_pdf(out / "markers.pdf")
    for page in pdf_pages + [read_svg(p) for p in sorted(out.glob("markers-*.svg"))]:
        _check_decodes(page, "DICT_4X4_50")


@pytest.mark.parametrize(
    ("dictionary", "robot_id"), [("DICT_APRILTAG_36h11", 500), ("DICT_7X7_1000", 999)]
)
def test_other_dictionaries_decode(tmp_path: Path, dictionary: str, robot_id: int) -> None:
    arena = write_arena(
        tmp_path / "a.toml", sizes_mm=(40.0, 40.0), robot_mm=55.0, dictionary=dictionary,
        robot_id=robot_id,
    )  # fmt: skip
    _, report = write_marker_sheets(arena, tmp_path / "out", page="letter", quiet_zone=1.5)
    assert report.layout.n_pages == 1
    (svg,) = [read_svg(p) for p in (tmp_path / "out").glob("*.svg")]
    _, (pdf,) = read_pdf(tmp_path / "out" / "markers.pdf")
    for page in (svg, pdf):
        assert (page.width_mm, page.height_mm) == pytest.approx((215.9, 279.4), abs=TOL)
        _check_marker_squares(page, _cells(arena), quiet_zone=1.5)
        _check_decodes(page, dictionary)
    assert {int(g.attrs["id"]) for g in svg.markers()} == {0, 1, robot_id}


def test_metre_arenas_are_drawn_in_millimetres(tmp_path: Path) -> None:
    mm = write_arena(tmp_path / "mm" / "arena.toml", sizes_mm=SIZES)
    m = write_arena(tmp_path / "m" / "arena.toml", sizes_mm=SIZES, units="m")
    assert load_arena(m).anchors[1].size == pytest.approx(0.0525)
    a = [read_svg(p) for p in sorted(write_marker_sheets(mm, tmp_path / "a")[0].glob("*.svg"))]
    b = [read_svg(p) for p in sorted(write_marker_sheets(m, tmp_path / "b")[0].glob("*.svg"))]
    # the files are deterministic (no dates or ids): the same arena gives the same bytes
    again = write_marker_sheets(m, tmp_path / "c")[0]
    for name in ("markers.pdf", "markers-1.svg"):
        assert (again / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    for pa, pb in zip(a, b, strict=True):
        for ga, gb in zip(pa.groups, pb.groups, strict=True):
            assert (ga.kind, ga.texts) == (gb.kind, gb.texts)
            np.testing.assert_allclose(ga.boxes, gb.boxes, atol=TOL) if ga.boxes else None


@pytest.mark.skipif(
    not (shutil.which("pdftoppm") and shutil.which("rsvg-convert")),
    reason="poppler's pdftoppm and librsvg's rsvg-convert are not installed",
)
def test_real_renderers_print_them_at_size(sheets: tuple[Path, Path], tmp_path: Path) -> None:
    _, out = sheets
    dpi = str(25.4 * PX_PER_MM)  # 10 px per mm
    subprocess.run(
        ["pdftoppm", "-r", dpi, "-gray", "-f", "1", "-l", "1", out / "markers.pdf", tmp_path / "p"],
        check=True,
    )
    svg_png = tmp_path / "s.png"
    subprocess.run(
        ["rsvg-convert", "-d", dpi, "-p", dpi, "-o", svg_png, out / "markers-1.svg"], check=True
    )
    page = read_svg(out / "markers-1.svg")
    for png in (next(tmp_path.glob("p*.pgm")), svg_png):
        img = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE)
        assert img is not None
        assert abs(img.shape[0] - 2970) <= 1 and img.shape[1] == 2100
        found = _detect(img, "DICT_4X4_50")
        assert set(found) == {int(g.attrs["id"]) for g in page.markers()}
        for g in page.markers():
            side = np.linalg.norm(np.diff(found[int(g.attrs["id"])], axis=0), axis=1)
            np.testing.assert_allclose(side, float(g.attrs["side"]) * PX_PER_MM, atol=2.0)


def test_too_large_marker_is_refused_by_name(tmp_path: Path) -> None:
    arena = write_arena(tmp_path / "arena.toml", robot_mm=150.0)
    out = tmp_path / "out"
    with pytest.raises(ParameterError) as info:
        write_marker_sheets(arena, out)
    msg = str(info.value)
    assert msg.startswith("robot marker 7 (150 mm, 200.0 mm with its 1-cell quiet zone)")
    assert "does not fit on one A4 page" in msg and "190 x 254 mm" in msg
    assert "quiet_zone=0.5 makes it fit" in msg
    assert not out.exists()
    # with the quiet zone it suggests, it fits (and the narrower zone is warned about)
    _, report = write_marker_sheets(arena, out, quiet_zone=0.5)
    assert report.warnings and "less than one cell" in report.warnings[0]


def test_layout_refuses_bad_parameters() -> None:
    m = SheetMarker("anchor", 0, 50.0, "DICT_4X4_50", np.ones((6, 6), np.uint8))
    with pytest.raises(ParameterError, match="a4, letter"):
        layout_sheets([m], page="a3")  # type: ignore[arg-type]
    for bad in (-1.0, float("nan")):
        with pytest.raises(ParameterError, match="quiet_zone"):
            layout_sheets([m], quiet_zone=bad)
    with pytest.raises(ParameterError, match="no markers"):
        layout_sheets([])


@settings(max_examples=40, deadline=None)
@given(
    sides=st.lists(st.floats(5.0, 120.0), min_size=1, max_size=14),
    quiet=st.floats(0.0, 3.0),
    page=st.sampled_from(sorted(PAGE_SIZES_MM)),
)
def test_layout_keeps_order_and_never_overlaps(sides: list[float], quiet: float, page: str) -> None:
    bits = np.ones((6, 6), np.uint8)
    ms = [SheetMarker("anchor", i, s, "DICT_4X4_50", bits) for i, s in enumerate(sides)]
    try:
        lay = layout_sheets(ms, page=page, quiet_zone=quiet)  # type: ignore[arg-type]
    except ParameterError as exc:
        assert "does not fit" in str(exc)
        return
    assert [p.marker.id for p in lay.placements] == list(range(len(sides)))
    pages = [p.page for p in lay.placements]
    assert set(pages) == set(range(lay.n_pages))
    w, h = PAGE_SIZES_MM[page]
    reach = 5.0  # cut marks reach this far beyond the quiet zone
    spans: list[tuple[int, tuple[float, float, float, float]]] = []
    for p in lay.placements:
        q = p.quiet_mm + reach
        box = (p.x_mm - q, p.y_mm - q, p.x_mm + p.marker.side_mm + q, p.y_mm + p.marker.side_mm + q)
        assert box[0] >= 10 - TOL and box[2] <= w - 10 + TOL and box[1] >= 17 - TOL
        assert box[3] <= h - 26 - TOL
        for other_page, other in spans:
            if other_page == p.page:
                apart = box[2] <= other[0] or other[2] <= box[0]
                assert apart or box[3] <= other[1] or other[3] <= box[1]
        spans.append((p.page, box))


def test_cli_writes_sheets_and_refuses_with_one_error_line(tmp_path: Path) -> None:
    arena = write_arena(tmp_path / "arena.toml")
    out = tmp_path / "sheets"
    code, stdout, err = run_cli("markers", arena, "-o", out)
    assert code == 0, err
    assert stdout.startswith("Wrote 5 markers (4 anchors, 1 robot) on 3 pages (A4) to ")
    assert "markers.pdf, markers-1.svg .. markers-3.svg (one SVG per page)" in stdout
    assert sorted(p.name for p in out.iterdir()) == [
        ".labeltools", "markers-1.svg", "markers-2.svg", "markers-3.svg", "markers.pdf",
    ]  # fmt: skip
    code, _, err = run_cli("markers", arena, "-o", out)
    assert code == 1 and "already exists" in err
    code, stdout, err = run_cli("markers", arena, "-o", out, "--page", "letter", "--overwrite",
                                "--quiet-zone", "0.5")  # fmt: skip
    assert code == 0 and "on 2 pages (Letter)" in stdout
    assert err.strip() == (
        "warning: --quiet-zone 0.5 is less than one cell: the detector needs white around each "
        "black square, so lay the markers on a light surface"
    )
    assert sorted(p.name for p in out.glob("*.svg")) == ["markers-1.svg", "markers-2.svg"]

    big = write_arena(tmp_path / "big.toml", robot_mm=150.0)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, stdout, err = run_cli("markers", big, "-o", tmp_path / "big")
    lines = err.strip().splitlines()
    assert code == 1 and stdout == "" and len(lines) == 1, err
    assert lines[0].startswith("error: robot marker 7 (150 mm")
    assert "--quiet-zone 0.5 makes it fit" in lines[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # nothing written, no leftovers

    code, _, err = run_cli("markers", tmp_path / "nope.toml", "-o", tmp_path / "x")
    assert code == 1 and err.startswith("error: arena file") and len(err.splitlines()) == 1
    code, _, err = run_cli("markers", arena, "-o", tmp_path / "y", "--page", "a3")
    assert code == 2 and not (tmp_path / "y").exists()


def test_arena_init_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "rig" / "arena.toml"
    code, stdout, err = run_cli("arena", "init", "-o", path)
    assert code == 0, err
    assert stdout.startswith(f"Wrote the arena template {path} (DICT_4X4_50, units mm)")
    text = path.read_text()
    assert text.startswith("# labeltools arena file") and text.count("\n#") >= 15
    arena = load_arena(path)
    assert [a.id for a in arena.anchors] == [0, 1, 2, 3] and arena.robot.id == 7
    assert arena.units == "mm" and arena.robot.size == 90.0 and arena.width == 1200.0
    assert not [p for p in path.parent.iterdir() if p.name != "arena.toml"]  # no temp left

    path.write_text(text + "# my edits\n")
    code, _, err = run_cli("arena", "init", "-o", path)
    assert code == 1 and err.strip() == (
        f"error: {path} already exists; choose another output or pass --overwrite"
    )
    assert path.read_text().endswith("# my edits\n")
    code, _, err = run_cli("arena", "init", "-o", path, "--overwrite", "--units", "m",
                           "--dictionary", "dict_5x5_100")  # fmt: skip
    assert code == 0, err
    arena = load_arena(path)
    assert (arena.units, arena.dictionary) == ("m", "DICT_5X5_100")
    assert arena.anchors[2].x == pytest.approx(1.14) and arena.robot.height == 0.15
    # and the template prints: 70 mm anchors, in millimetres
    _, report = write_marker_sheets(path, tmp_path / "sheets")
    sides = sorted({round(p.marker.side_mm, 9) for p in report.layout.placements})
    assert sides == [70.0, 90.0]


def test_arena_init_refuses_what_it_must_not_replace(tmp_path: Path) -> None:
    other = tmp_path / "pyproject.toml"
    other.write_text('[project]\nname = "x"\n')
    code, _, err = run_cli("arena", "init", "-o", other, "--overwrite")
    assert code == 1 and "is not an arena file" in err and len(err.splitlines()) == 1
    assert other.read_text() == '[project]\nname = "x"\n'
    code, _, err = run_cli("arena", "init", "-o", tmp_path, "--overwrite")
    assert code == 1 and "is a folder" in err
    code, _, err = run_cli("arena", "init", "-o", tmp_path / "a.toml", "--dictionary", "DICT_9X9")
    assert code == 1 and err.startswith("error: --dictionary DICT_9X9 is not an ArUco dictionary")
    assert not (tmp_path / "a.toml").exists()
    with pytest.raises(OutputExistsError):
        write_arena_template(other)
    assert arena_template(units="m").count("size = 0.07") == 4


def test_help_stays_light() -> None:
    code = (
        "import sys\n"
        "from labeltools.cli import COMMANDS, cli\n"
        "COMMANDS['markers'] = 'markers:markers'\n"
        "COMMANDS['arena'] = 'markers:arena_group'\n"
        "import labeltools.rig\n"
        "for args in (['markers', '--help'], ['arena', 'init', '--help']):\n"
        "    try:\n        cli(args, prog_name='labeltools')\n"
        "    except SystemExit:\n        pass\n"
        "print([m for m in ('cv2', 'matplotlib', 'labeltools.rig.markers') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
    assert "Example" in out.stdout


def test_an_arena_file_that_appears_while_the_template_is_written_is_kept(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The template lands with a rename that never replaces: a file someone else wrote at
    the same path meanwhile stays as it is, and no temporary is left."""
    import labeltools.arena

    out = tmp_path / "arena.toml"
    real = labeltools.arena.load_arena

    def checked_while_someone_writes(path: Any) -> Any:
        out.write_text("theirs\n")
        return real(path)

    monkeypatch.setattr(labeltools.arena, "load_arena", checked_while_someone_writes)
    with pytest.raises(OutputExistsError, match="appeared while this run was writing it"):
        write_arena_template(out)
    assert out.read_text() == "theirs\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["arena.toml"]
