"""Readable provenance: what each step of a dataset card did, in one line.

:func:`step_line` turns a :class:`~labeltools.card.Step` into one line of what it did and
dropped (``100 → 63 frames; 37 capped in 12 of 24 cells``); :func:`parameters_text` and
:func:`inputs_text` render its parameters (``k=v, ...``) and input fingerprints (short
form); :func:`tracking_line` the ``aruco-track`` report a card keeps under
``extra.tracking``. ``labeltools info`` and the HTML report use them.

Cards come from every labeltools version, so summaries may lack keys or hold unexpected
types: nothing here raises on a card's content; a step whose summary does not have what
its kind needs is rendered generically (its counts as ``k=v``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, TypeAlias

if TYPE_CHECKING:
    from labeltools.card import Step

__all__ = [
    "fingerprint_short",
    "inputs_text",
    "parameters_text",
    "step_line",
    "tracking_line",
    "value_text",
]

#: A value longer than this is cut (``...``) in parameters and generic summaries.
VALUE_LIMIT = 40
#: At most this many items of a list, or names of a count, are shown.
ITEMS_LIMIT = 4
#: A generic line is cut at this length.
LINE_LIMIT = 200
#: Hex digits of a fingerprint kept by :func:`fingerprint_short`.
HASH_DIGITS = 8

#: Renders a step's summary as its line; None when the summary lacks what it needs.
_Render: TypeAlias = Callable[[Mapping[str, Any]], str | None]

# Why sync left a frame unlabelled (SyncReport.dropped keys), in few words.
_SYNC_REASONS = {
    "before-start": "before the first pose",
    "after-end": "after the last pose",
    "gap": "in tracking gaps",
    "nan-neighbour": "next to lost poses",
    "no-poses": "no usable poses",
    "bad-image": "unreadable images",
}

# Import counts that describe the input rather than anything dropped or flagged.
_IMPORT_QUIET = frozenset({"lines", "blank_lines", "header_lines"})


# ----------------------------------------------------------------------------- values


def _int(d: Any, key: str) -> int | None:
    """``d[key]`` as an int when it is a whole finite number (not a bool), else None."""
    v = d.get(key) if isinstance(d, Mapping) else None
    if isinstance(v, bool) or not isinstance(v, int | float):
        return None
    if not math.isfinite(v) or v != int(v):
        return None
    return int(v)


def _float(d: Any, key: str) -> float | None:
    """``d[key]`` as a finite float (not a bool), else None."""
    v = d.get(key) if isinstance(d, Mapping) else None
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        return None
    return float(v)


def _counts(d: Any, key: str) -> dict[str, int]:
    """``d[key]`` as name -> count, keeping only the whole-number entries."""
    v = d.get(key) if isinstance(d, Mapping) else None
    if not isinstance(v, Mapping):
        return {}
    out: dict[str, int] = {}
    for k in v:
        n = _int(v, k)
        if n is not None:
            out[str(k)] = n
    return out


def _plural(n: int, word: str) -> str:
    return f"{n:,} {word if n == 1 else word + 's'}"


def _cut(text: str, limit: int) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _short_path(text: str) -> str:
    """A long path as its last two parts (``.../session/onboard``); other text as it is."""
    if len(text) <= 24 or not ("/" in text or "\\" in text):
        return text
    parts = [p for p in text.replace("\\", "/").split("/") if p]
    return ".../" + "/".join(parts[-2:]) if len(parts) > 2 else text


def value_text(v: Any, limit: int = VALUE_LIMIT) -> str:
    """A parameter or summary value, short: numbers ``%g``, long paths by their end,
    lists by their first items, mappings as ``(k=v, ...)``; at most about ``limit`` chars."""
    if v is None or isinstance(v, bool | int):
        return str(v)
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, str):
        return _cut(_short_path(v), limit)
    if isinstance(v, Mapping):
        items = list(v.items())
        shown = ", ".join(f"{k}={value_text(x, 16)}" for k, x in items[:ITEMS_LIMIT])
        more = f", ... ({len(items)})" if len(items) > ITEMS_LIMIT else ""
        return _cut(f"({shown}{more})", limit)
    if isinstance(v, list | tuple):
        shown = ", ".join(value_text(x, 24) for x in v[:ITEMS_LIMIT])
        more = f", ... ({len(v)})" if len(v) > ITEMS_LIMIT else ""
        return _cut(f"[{shown}{more}]", limit)
    return _cut(str(v), limit)


def _names(counts: Mapping[str, int]) -> str:
    """``a 1, b 2, ... (+3 more)``: the first :data:`ITEMS_LIMIT` name-count pairs."""
    items = list(counts.items())
    shown = ", ".join(f"{k} {n:,}" for k, n in items[:ITEMS_LIMIT])
    more = len(items) - ITEMS_LIMIT
    return shown + (f", ... (+{more} more)" if more > 0 else "")


def _dropped(counts: Mapping[str, int], labels: Mapping[str, str] | None = None) -> str:
    """``2 before the first pose, 1 gap``: the non-zero counts, by their label."""
    labels = labels or {}
    items = [
        (n, labels.get(k, k.replace("_", " ").replace("-", " "))) for k, n in counts.items() if n
    ]
    shown = ", ".join(f"{n:,} {what}" for n, what in items[:ITEMS_LIMIT])
    more = len(items) - ITEMS_LIMIT
    return shown + (f", ... (+{more} more)" if more > 0 else "")


# ----------------------------------------------------------------------------- per kind


def _sync(s: Mapping[str, Any]) -> str | None:
    n_in, n_out = _int(s, "n_frames"), _int(s, "n_labelled")
    if n_in is None or n_out is None:
        return None
    text = f"{n_in:,} frames in, {n_out:,} labelled, {n_in - n_out:,} dropped"
    why = _dropped(_counts(s, "dropped"), _SYNC_REASONS)
    if why:
        text += f" ({why})"
    poses = _int(s, "n_source_poses")
    med, mx = _float(s, "pose_dt_ms_median"), _float(s, "pose_dt_ms_max")
    more = []
    if poses is not None:
        more.append(f"from {_plural(poses, 'pose')}")
    if med is not None:
        more.append(
            f"pose_dt median {med:.1f} ms" + (f", max {mx:.1f} ms" if mx is not None else "")
        )
    return text + ("; " + ", ".join(more) if more else "")


def _thin(s: Mapping[str, Any]) -> str | None:
    before, after = _int(s, "frames_before"), _int(s, "frames_after")
    if before is None or after is None:
        return None
    text = f"{before:,} → {after:,} frames"
    capped, cells, occupied = (
        _int(s, "removed_by_cap"),
        _int(s, "cells_capped"),
        _int(s, "cells_occupied"),
    )
    if capped is not None:
        where = ""
        if cells is not None:
            of = f" of {occupied:,}" if occupied is not None else ""
            where = f" in {cells:,}{of} {'cell' if cells == 1 and not of else 'cells'}"
        text += f"; {capped:,} capped{where}"
    d0, d1 = _int(s, "max_density_before"), _int(s, "max_density_after")
    if d0 is not None and d1 is not None:
        text += f" (densest cell {d0:,} → {d1:,})"
    bad = _int(s, "nonfinite_pose_dropped")
    if bad:
        text += f"; {bad:,} dropped (non-finite pose)"
    return text


def _split(s: Mapping[str, Any]) -> str | None:
    n_in, n_out = _int(s, "frames_in"), _int(s, "frames_out")
    counts = _counts(s, "counts")
    if n_in is None or n_out is None or not counts:
        return None
    total = sum(counts.values())
    folds = s.get("column") == "fold"

    def part(name: str, n: int) -> str:
        share = f" ({n / total:.1%})" if total else ""
        return f"fold {name}: {n:,}{share}" if folds else f"{name} {n:,}{share}"

    text = f"{n_in:,} → {n_out:,} frames: " + ", ".join(part(k, n) for k, n in counts.items())
    gap = sum(_counts(s, "gap_dropped").values())
    if gap:
        text += f"; {gap:,} dropped in gaps between parts"
    bad = _int(s, "nonfinite_pose_dropped")
    if bad:
        text += f"; {bad:,} dropped (non-finite pose)"
    leak = _float(s, "leakage_median_s")
    if leak is not None:
        to = "nearest training frame" if not folds else "nearest other fold"
        text += f"; median {leak:.2f} s to the {to}"
    warnings = s.get("warnings")
    if isinstance(warnings, list) and warnings:
        text += f" ({_plural(len(warnings), 'warning')})"
    return text


def _split_rooms(s: Mapping[str, Any]) -> str | None:
    rooms = s.get("rooms")
    if not isinstance(rooms, Mapping):
        return None
    parts = []
    for name, r in list(rooms.items())[:ITEMS_LIMIT]:
        n, k = _int(r, "frames"), _int(r, "k")
        how = r.get("selected_by") if isinstance(r, Mapping) else None
        frames = _plural(n, "frame") if n is not None else "? frames"
        zones = _plural(k, "zone") if k is not None else "? zones"
        by = f" (by {how})" if isinstance(how, str) and how else ""
        parts.append(f"room {name}: {frames} in {zones}{by}")
    if len(rooms) > ITEMS_LIMIT:
        parts.append(f"... (+{len(rooms) - ITEMS_LIMIT} more rooms)")
    text = "; ".join(parts) or "no room zoned"
    left = s.get("unselected_rooms")
    if isinstance(left, list) and left:
        text += f"; not split: {value_text(left)}"
    return text


def _import(s: Mapping[str, Any]) -> str | None:
    frames = _int(s, "frames")
    if frames is None:
        return None
    seqs = _counts(s, "per_sequence")
    text = f"{_plural(frames, 'frame')} imported"
    if seqs:
        text += f" from {_plural(len(seqs), 'sequence')}"
    splits = _counts(s, "per_split")
    if splits:
        text += f" ({_names(splits)})"
    flagged = {k: n for k, n in _counts(s, "counts").items() if k not in _IMPORT_QUIET and n}
    skipped = s.get("skipped_lines")
    if isinstance(skipped, list) and skipped and "bad_lines_skipped" not in flagged:
        flagged["bad_lines_skipped"] = len(skipped)
    if flagged:
        text += "; " + _dropped(flagged)
    return text


def _bag_extract(s: Mapping[str, Any]) -> str | None:
    frames = _int(s, "frames")
    seqs = s.get("sequences")
    if frames is None or not isinstance(seqs, list):
        return None
    recs = [r for r in seqs if isinstance(r, Mapping)]
    images = sum(_int(r, "images") or 0 for r in recs)
    poses = sum(_int(r, "poses") or 0 for r in recs)
    text = f"{_plural(frames, 'frame')} from {_plural(len(seqs), 'recording')}"
    text += f" ({images:,} images, {poses:,} poses)"
    drop_img: dict[str, int] = {}
    drop_pose: dict[str, int] = {}
    for r in recs:
        for k, n in _counts(r, "dropped_images").items():
            drop_img[k] = drop_img.get(k, 0) + n
        for k, n in _counts(r, "dropped_poses").items():
            drop_pose[k] = drop_pose.get(k, 0) + n
    if any(drop_img.values()):
        text += f"; images dropped: {_dropped(drop_img)}"
    if any(drop_pose.values()):
        text += f"; poses dropped: {_dropped(drop_pose)}"
    logged = [str(r.get("sequence", "?")) for r in recs if r.get("time_base") == "log"]
    if logged:
        text += f"; matched on log times: {value_text(logged)}"
    return text


def tracking_line(t: Mapping[str, Any]) -> str | None:
    """One line of an ``aruco-track`` report (a card's ``extra.tracking``, or the summary
    of an ``aruco-track`` step); None when it has no frame counts."""
    n, tracked = _int(t, "n_frames"), _int(t, "n_tracked")
    if n is None or tracked is None:
        return None
    robots = [r for r in t.get("robots") or () if isinstance(r, Mapping)]
    if robots:  # several robots: the run's counts are summed over them (poses rows)
        text = f"{n:,} overhead frames, {len(robots)} robots"
    else:
        share = f" ({tracked / n:.1%})" if n else ""
        text = f"{tracked:,} of {n:,} overhead frames tracked{share}"
    src = t.get("source")
    if isinstance(src, str) and src:
        text += " in " + value_text(src.replace("\\", "/").rsplit("/", 1)[-1])
    if robots:
        text += ": " + ", ".join(_robot_counts(r, n) for r in robots)
    else:
        counts = [(_int(t, "n_interpolated"), "interpolated"), (_int(t, "n_lost"), "lost")]
        known = [f"{c:,} {what}" for c, what in counts if c is not None]
        if known:
            text += ", " + ", ".join(known)
    err = _float(t, "median_reproj_err_px")
    if err is not None:
        text += f"; marker reprojection median {err:.2f} px"
    focal = _float(t, "focal_px")
    if focal is not None:
        how = "estimated" if t.get("focal_estimated") is True else "camera file"
        text += f"; focal {focal:.1f} px ({how})"
    elif "focal_px" in t:  # NaN in the report, None once in JSON: the floor homography
        text += "; floor homography"
    height = _float(t, "marker_height")
    if t.get("height_estimated") is True and height is not None:
        text += f"; marker height {height:.1f} (measured from its size)"
    refined = t.get("refinement")
    if isinstance(refined, Mapping) and refined.get("used") is True:
        text += "; camera refined over anchors and robot"
    if t.get("naive_floor") is True:
        text += "; NAIVE floor homography"
    return text


def _robot_counts(r: Mapping[str, Any], n: int) -> str:
    """``robot 7 tracked in 35 (97.2%, 1 lost)``: one robot of a multi-robot report."""
    tracked, lost = _int(r, "n_tracked"), _int(r, "n_lost")
    text = f"robot {r.get('id', '?')}"
    if tracked is None:
        return text
    notes = [f"{tracked / n:.1%}"] if n else []
    if lost:
        notes.append(f"{lost:,} lost")
    return text + f" tracked in {tracked:,}" + (f" ({', '.join(notes)})" if notes else "")


_KINDS: dict[str, _Render] = {
    "sync": _sync,
    "aruco-track": tracking_line,
    "thin": _thin,
    "split": _split,
    "split-rooms": _split_rooms,
    "bag-extract": _bag_extract,
}


def _generic(s: Mapping[str, Any]) -> str:
    """The summary's values as ``k=v``: numbers, then maps of counts and short texts;
    lists by their length."""
    if not s:
        return "no summary recorded"
    nums, rest = [], []
    for k, v in s.items():
        if isinstance(v, int | float) and not isinstance(v, bool):
            nums.append(f"{k}={value_text(v)}")
        elif isinstance(v, Mapping) and v and all(_int(v, str(x)) is not None for x in v):
            rest.append(f"{k}={value_text(dict(v))}")
        elif isinstance(v, list | tuple):
            if v:
                rest.append(f"{k}: {len(v):,}")
        elif isinstance(v, str | bool) or v is None:
            rest.append(f"{k}={value_text(v, 24)}")
    return _cut(", ".join(nums + rest) or "no counts recorded", LINE_LIMIT)


# ----------------------------------------------------------------------------- public


def step_line(step: Step) -> str:
    """What ``step`` did and dropped, in one line (without the step's name).

    Known kinds (``sync``, ``aruco-track``, ``thin``, ``split`` and folds,
    ``split-rooms``, ``import cold/cambridge/7scenes``, ``bag-extract``) get their own
    line; any other step, or one whose summary lacks what its kind needs (an older card),
    gets the summary's counts as ``k=v``. Never raises on a card's content.
    """
    s = step.summary if isinstance(step.summary, Mapping) else {}
    name = str(step.step)
    render = _KINDS.get(name) or (_import if name.startswith("import ") else None)
    if render is not None:
        try:
            text = render(s)
        except (TypeError, ValueError, AttributeError, ArithmeticError):
            # A summary of an unexpected shape (another version): the generic line says
            # what is there instead.
            text = None
        if text:
            return text
    try:
        return _generic(s)
    except (TypeError, ValueError, AttributeError, ArithmeticError):
        return "summary not readable"


def parameters_text(step: Step) -> str:
    """The step's parameters as ``k=v, k=v`` (values shortened by :func:`value_text`;
    ``None`` shown; ``(default)`` after a value the summary marks ``<k>_is_default``)."""
    p = step.parameters if isinstance(step.parameters, Mapping) else {}
    s = step.summary if isinstance(step.summary, Mapping) else {}
    if not p:
        return "none recorded"
    parts = []
    for k, v in p.items():
        default = " (default)" if s.get(f"{k}_is_default") is True else ""
        parts.append(f"{k}={value_text(v)}{default}")
    return ", ".join(parts)


def fingerprint_short(fp: str) -> str:
    """``sha256:dc6bf65a`` of ``sha256:dc6bf65a9dc9...``: the kind and the first hex digits."""
    kind, sep, digest = str(fp).rpartition(":")
    if not sep:
        return _cut(digest, HASH_DIGITS + 4)
    return f"{kind}:{digest[:HASH_DIGITS]}"


def inputs_text(step: Step) -> str:
    """The step's inputs as ``name kind:digest, ...`` (names that are paths by their end)."""
    inputs = step.inputs if isinstance(step.inputs, Mapping) else {}
    if not inputs:
        return "none recorded"
    return ", ".join(
        f"{_short_path(str(k))} {fingerprint_short(str(v))}" for k, v in inputs.items()
    )
