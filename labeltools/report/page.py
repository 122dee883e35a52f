"""The report's page: one self-contained ``index.html`` with every PNG embedded."""

from __future__ import annotations

import base64
import html
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from labeltools._version import __version__
from labeltools.dataset import Dataset
from labeltools.info import COUNT_TITLES, counts_text, dataset_summary
from labeltools.provenance import inputs_text, parameters_text, step_line, tracking_line
from labeltools.report._figures import DPI, Context, Fig, Section

__all__ = ["compact", "inline_code", "render_html", "table"]

_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:0;color:#222;
background:#fafafa}
main{max-width:1360px;margin:0 auto;padding:16px 24px}
h1{font-size:1.6em;margin:.2em 0}h2{border-bottom:2px solid #ddd;padding-bottom:4px;
margin-top:1.6em}h3{margin:.8em 0 .3em}
.grid{display:grid;grid-template-columns:repeat(auto-fill,minmax(620px,1fr));gap:16px;
grid-auto-flow:row dense}
figure{margin:0;background:#fff;border:1px solid #e3e3e3;border-radius:6px;padding:8px}
figure img{max-width:100%;height:auto;display:block;margin:auto}figure.wide{grid-column:1/-1}
figcaption{font-size:.85em;color:#444;margin-top:6px}figcaption b{color:#222}
table{border-collapse:collapse;font-size:.85em;background:#fff}
td,th{border:1px solid #ddd;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#f0f0f0}td.num{text-align:right}
.cards{display:flex;flex-wrap:wrap;gap:16px;align-items:flex-start}
.box{background:#fff;border:1px solid #e3e3e3;border-radius:6px;padding:8px 12px}
.skip{color:#8a6d3b;background:#fcf8e3;border:1px solid #faebcc;border-radius:4px;
padding:4px 8px;font-size:.85em;margin:6px 0}
.note{color:#31708f;background:#d9edf7;border:1px solid #bce8f1;border-radius:4px;
padding:4px 8px;font-size:.85em;margin:6px 0}
code{background:#eee;padding:0 3px;border-radius:3px}
nav a{margin-right:12px}
"""


def table(head: list[str], rows: list[list[str]]) -> str:
    """An HTML table of escaped text cells."""
    h = "".join(f"<th>{html.escape(c)}</th>" for c in head)
    body = "".join(
        "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in row) + "</tr>" for row in rows
    )
    return f"<table><tr>{h}</tr>{body}</table>"


def inline_code(text: str) -> str:
    """Escape text and render `backticked` parts as <code>."""
    parts = html.escape(text).split("`")
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def compact(obj: Any, limit: int = 300) -> str:
    """One-line JSON of ``obj`` for a table cell (anything else as ``str``), cut at ``limit``."""
    s = json.dumps(obj, sort_keys=True, default=str, separators=(", ", ": "))
    return s if len(s) <= limit else s[: limit - 3] + "..."


def _card_rows(ds: Dataset, compare: Dataset | None) -> list[list[str]]:
    s = dataset_summary(ds)
    rows: list[list[str]] = [["frames", f"{s['frames']:,}"], ["units", str(s["units"])]]
    if s.get("root"):
        rows.append(["directory", str(s["root"])])
    for key, title in COUNT_TITLES:
        if key in s:
            rows.append([f"{title} ({len(s[key])})", counts_text(s[key], thousands=True)])
    if s.get("extent"):
        rows.append(
            [
                "extent",
                ", ".join(f"{k} {lo:.4g} .. {hi:.4g}" for k, (lo, hi) in s["extent"].items()),
            ]
        )
    if "time" in s:
        rows.append(["time span", f"{s['time']['span_s']:.3f} s"])
    if "pose_dt_ms" in s:
        d = s["pose_dt_ms"]
        rows.append(["pose_dt", f"median {d['median']:.2f} ms, max {d['max']:.2f} ms"])
    if s.get("extra_columns"):
        rows.append(
            ["extra columns", "; ".join(f"{k}: {v}" for k, v in s["extra_columns"].items())]
        )
    if compare is not None:
        # Labelled with the CLI option that gives it (the page's wording).
        rows.append(
            ["--compare", f"{compare.card.name} ({len(compare.frames):,} frames, {compare.root})"]
        )
    return rows


def _header_html(ds: Dataset, compare: Dataset | None) -> str:
    card = (
        "<div class='box'><h3>Card</h3><table>"
        + "".join(
            f"<tr><th>{html.escape(a)}</th><td>{html.escape(b)}</td></tr>"
            for a, b in _card_rows(ds, compare)
        )
        + "</table></div>"
    )
    prov_rows = [
        [str(i + 1), st.step, step_line(st), parameters_text(st), inputs_text(st), st.version]
        for i, st in enumerate(ds.card.provenance)
    ]
    tracking = ds.card.extra.get("tracking")
    poses = tracking_line(tracking) if isinstance(tracking, Mapping) else None
    prov = (
        "<div class='box'><h3>Provenance</h3>"
        + (f"<p>Poses from aruco-track: {html.escape(poses)}</p>" if poses else "")
        + (
            table(["#", "step", "what it did", "parameters", "inputs", "version"], prov_rows)
            if prov_rows
            else "<p>no steps recorded</p>"
        )
        + "</div>"
    )
    return f"<div class='cards'>{card}{prov}</div>"


def _img_tag(out: Path, fig: Fig) -> str:
    raw = (out / fig.file).read_bytes()
    data = base64.b64encode(raw).decode("ascii")
    # Multi-panel and timeline figures (wider than ~9 inches) span the whole page width.
    cls = " class='wide'" if int.from_bytes(raw[16:20], "big") >= 9 * DPI else ""
    return (
        f"<figure id='{html.escape(fig.file)}'{cls}>"
        f"<img alt='{html.escape(fig.title)}' "
        f"src='data:image/png;base64,{data}'>"
        f"<figcaption><b>{html.escape(fig.title)}</b> ({html.escape(fig.file)}). "
        f"{inline_code(fig.caption)}</figcaption></figure>"
    )


def _nav_item(s: Section) -> str:
    """A link to a section with something in it; a section that only says what it skipped
    is named without a link (a link that jumps to nothing is a bug to the reader)."""
    if s.figures or s.html:
        return f"<a href='#{s.key}'>{html.escape(s.title)}</a>"
    return f"<span class='skip' title='skipped'>{html.escape(s.title)} (skipped)</span> "


def render_html(ds: Dataset, compare: Dataset | None, sections: list[Section], ctx: Context) -> str:
    # A section with nothing to show and nothing skipped does not apply to this dataset.
    sections = [s for s in sections if s.figures or s.html or s.skipped]
    """The whole page: header (card, provenance), notes, what was skipped, the sections."""
    name = ds.card.name or "dataset"
    parts = [
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>",
        f"<meta name='generator' content='labeltools {__version__}'>",
        "<meta name='viewport' content='width=device-width, initial-scale=1'>",
        f"<title>labeltools report: {html.escape(name)}</title>",
        f"<style>{_CSS}</style></head><body><main>",
        f"<h1>labeltools report: {html.escape(name)}</h1>",
        f"<p>labeltools {html.escape(__version__)}; {len(ctx.figures)} figures. "
        "Every image is embedded in this file (the PNGs beside it are the same images).</p>",
        _header_html(ds, compare),
        "<nav><b>Sections:</b> " + "".join(_nav_item(s) for s in sections) + "</nav>",
    ]
    for n in ctx.notes:
        parts.append(f"<p class='note'>Note: {inline_code(n)}</p>")
    skipped = [(s.title, what, why) for s in sections for what, why in s.skipped]
    if skipped:
        parts.append(f"<details open><summary><b>Skipped</b> ({len(skipped)})</summary><ul>")
        parts += [
            f"<li>{html.escape(what)} ({html.escape(t)}): {inline_code(why)}</li>"
            for t, what, why in skipped
        ]
        parts.append("</ul></details>")
    for s in sections:
        parts.append(f"<section id='{s.key}'><h2>{html.escape(s.title)}</h2>")
        for what, why in s.skipped:
            parts.append(f"<p class='skip'>Skipped {html.escape(what)}: {inline_code(why)}</p>")
        if s.figures:
            parts.append("<div class='grid'>")
            parts += [_img_tag(ctx.out, f) for f in s.figures]
            parts.append("</div>")
        parts += s.html
        parts.append("</section>")
    parts.append("</main></body></html>\n")
    return "\n".join(parts)
