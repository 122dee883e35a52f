"""Summaries of a dataset, for ``labeltools info`` and reports."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from labeltools.dataset import Dataset
from labeltools.provenance import step_line, tracking_line

__all__ = ["COUNT_TITLES", "counts_text", "dataset_summary", "format_summary"]

#: The per-column counts of :func:`dataset_summary` and their titles, in display order.
COUNT_TITLES = (
    ("per_sequence", "sequences"),
    ("per_split", "splits"),
    ("per_fold", "folds"),
    ("per_room", "rooms"),
    ("per_zone", "zones"),
    ("per_pose_source", "pose sources"),
)


def _counts(series: Any) -> dict[str, int]:
    s = series.dropna()
    if s.empty:
        return {}
    vc = s.astype(str).value_counts().sort_index()
    return {str(k): int(v) for k, v in vc.items()}


def dataset_summary(ds: Dataset) -> dict[str, Any]:
    """A JSON-serialisable summary: counts, extents, time span and provenance steps.

    Each provenance step has its ``line`` (:func:`~labeltools.provenance.step_line`);
    ``poses_from`` is the line of the ``aruco-track`` run the card records, if any.
    """
    f = ds.frames
    out: dict[str, Any] = {
        "name": ds.card.name,
        "root": str(ds.root) if ds.root else None,
        "frames": len(f),
        "units": ds.card.units,
    }
    for col in ("sequence", "split", "room", "zone", "fold", "pose_source"):
        c = _counts(f[col]) if col in f.columns else {}
        if c:
            out[f"per_{col}"] = c
    if len(f):
        ext = {}
        for col in (c for c in ("x", "y", "z") if c in f.columns):
            v = f[col].to_numpy(dtype=np.float64, na_value=np.nan)
            if np.isfinite(v).any():
                ext[col] = [float(np.nanmin(v)), float(np.nanmax(v))]
        out["extent"] = ext
        t = (
            f["timestamp_ns"].dropna().to_numpy(dtype=np.int64)
            if "timestamp_ns" in f.columns
            else np.empty(0, np.int64)
        )
        if len(t):
            t0, t1 = int(t.min()), int(t.max())
            out["time"] = {"first_ns": t0, "last_ns": t1, "span_s": (t1 - t0) / 1e9}
        if "pose_dt_ns" in f.columns and f["pose_dt_ns"].notna().any():
            dt = f["pose_dt_ns"].dropna().to_numpy(dtype=np.float64)
            out["pose_dt_ms"] = {
                "median": float(np.median(dt) / 1e6),
                "max": float(dt.max() / 1e6),
            }
    extra = [c for c in f.columns if c in ds.card.columns]
    if extra:
        out["extra_columns"] = {c: ds.card.columns[c] for c in extra}
    out["provenance"] = [
        {
            "step": s.step,
            "version": s.version,
            "parameters": dict(s.parameters),
            "line": step_line(s),
        }
        for s in ds.card.provenance
    ]
    tracking = ds.card.extra.get("tracking")
    poses = tracking_line(tracking) if isinstance(tracking, Mapping) else None
    if poses:
        out["poses_from"] = f"aruco-track: {poses}"
    return out


def counts_text(counts: Mapping[str, int], *, limit: int = 12, thousands: bool = False) -> str:
    """``name: count, ...`` of the first ``limit`` counts, then ``, ... (N in all)``.

    ``thousands`` writes counts with a thousands separator (``1,234``).
    """
    items = list(counts.items())
    spec = "," if thousands else ""
    shown = ", ".join(f"{k}: {v:{spec}}" for k, v in items[:limit])
    more = f", ... ({len(items)} in all)" if len(items) > limit else ""
    return shown + more


def format_summary(s: dict[str, Any]) -> str:
    """Human-readable text of :func:`dataset_summary`."""
    u = s["units"]
    lines = [f"Dataset {s['name']!r} at {s['root']}", f"  frames: {s['frames']}  (units: {u})"]
    for key, title in COUNT_TITLES:
        if key in s:
            lines.append(f"  {title}: {counts_text(s[key])}")
    if s.get("extent"):
        lines.append(
            "  extent: "
            + ", ".join(f"{k} {lo:.4g}..{hi:.4g} {u}" for k, (lo, hi) in s["extent"].items())
        )
    if "time" in s:
        lines.append(f"  time span: {s['time']['span_s']:.3f} s")
    if "pose_dt_ms" in s:
        d = s["pose_dt_ms"]
        lines.append(f"  pose_dt: median {d['median']:.2f} ms, max {d['max']:.2f} ms")
    if s.get("extra_columns"):
        lines.append("  extra columns: " + ", ".join(s["extra_columns"]))
    if s["provenance"] or s.get("poses_from"):
        lines.append("  provenance:")
        if s.get("poses_from"):
            lines.append(f"    poses from {s['poses_from']}")
        for i, p in enumerate(s["provenance"], 1):
            line = p.get("line")
            lines.append(f"    {i}. {p['step']} ({p['version']})" + (f": {line}" if line else ""))
    return "\n".join(lines)
