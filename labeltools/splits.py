"""Train/val/test and k-fold assignment that does not leak near-duplicate frames.

Consecutive frames are near duplicates, so frames are assigned in *groups*, never one by
one (unless asked): whole sequences (``by="sequence"``), time blocks of ``block_s``
seconds within a sequence (``by="block"``), or single frames (``by="random"``, which
leaks and says so). The exact rule (docs/splits.md):

1. **Group key.** ``random``: the frame_id. ``sequence``: the sequence name. ``block``:
   ``f"{sequence}#{k}"`` with ``k = floor((t - t_first) / block_s)``, ``t_first`` the first
   timestamp of the sequence. With ``stratify=COL`` the key is prefixed ``f"{value}|"``
   and each stratum (e.g. room) is assigned on its own.
2. **Hash.** ``h = blake2b(f"{seed}:{key}", digest_size=8)`` read as an unsigned
   big-endian integer; ``h / 2**64`` is uniform in [0, 1). Nothing else is random.
3. **Cut.** Within a stratum, groups are laid on a line in hash order and the parts are
   laid on the same line in order (test, val, train; or folds 0..K-1), each taking its
   fraction of the stratum's frames. A group goes to the part whose interval contains
   the group's cumulative midpoint. Each part is then within one group of its target.
4. **No empty part.** When a stratum has at least as many groups as parts with a
   positive fraction, each such part gets at least one group (the nearest cut moves).

A group's position on the line depends only on (seed, key), so adding sequences never
reorders existing groups: adding groups totalling ``s`` frames moves only existing
groups whose midpoint was within ``s`` frames of a cut. Same input + seed, same output.

``gap_s`` (block splits only) drops frames within ``gap_s`` seconds of a frame of the same
sequence in a different part, so no training frame is a near neighbour of a test frame.

Frames with a non-finite x, y or yaw are excluded and counted (they have no ground
truth), as in :mod:`labeltools.thinning`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, TypeAlias, TypedDict, Unpack

import numpy as np
import numpy.typing as npt

from labeltools._codes import ObjArray, dictionary_strings, str_codes, used_codes
from labeltools._records import attrs, resolved
from labeltools._typing import BoolArray, FloatArray, IntArray, PathLike
from labeltools.errors import InputError
from labeltools.grid import combine_keys, nearest_in_sequence, pose_arrays

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

    from labeltools.dataset import Dataset

__all__ = [
    "BLOCK_RULE",
    "DEFAULT_BLOCK_S",
    "DEFAULT_TEST",
    "DEFAULT_VAL",
    "SPLIT_ORDER",
    "Grouping",
    "GroupingParams",
    "SplitBy",
    "SplitReport",
    "SplitResult",
    "assign_folds",
    "assign_splits",
    "cut_groups",
    "default_block_s",
    "split_dataset",
    "stable_hash",
    "stable_uniform",
]

log = logging.getLogger(__name__)

SplitBy: TypeAlias = Literal["random", "sequence", "block"]

#: Order of the parts along the hash line.
SPLIT_ORDER: tuple[str, str, str] = ("test", "val", "train")
DEFAULT_BLOCK_S = 30.0
#: How many blocks the default block length aims for in the longest sequence.
BLOCKS_PER_SEQUENCE = 16
#: The default block length, in words (summaries and help).
BLOCK_RULE = (
    f"the longest sequence / {BLOCKS_PER_SEQUENCE}, rounded down to 1-2-5 s, "
    f"at most {DEFAULT_BLOCK_S:g} s"
)
#: Default fractions of the whole dataset: 20 % test, the rest 4:1 train:val.
DEFAULT_TEST = 0.2
DEFAULT_VAL = 0.16
_NS = 1_000_000_000
#: Longest block or gap accepted (about 31 years): beyond it int64 nanoseconds overflow.
MAX_SECONDS = 1e9
_BY_BLOCK = "by='block'"
_POSE = ("x", "y", "yaw")


def stable_hash(keys: Sequence[str], seed: int) -> npt.NDArray[np.uint64]:
    """``blake2b(f"{seed}:{key}", digest_size=8)`` of every key, as uint64."""
    out = np.empty(len(keys), dtype=np.uint64)
    for i, k in enumerate(keys):
        d = hashlib.blake2b(f"{seed}:{k}".encode(), digest_size=8).digest()
        out[i] = int.from_bytes(d, "big")
    return out


def stable_uniform(keys: Sequence[str], seed: int) -> FloatArray:
    """A number in [0, 1) per key that depends only on (seed, key): the split's randomness."""
    u: FloatArray = stable_hash(keys, seed).astype(np.float64) / 2.0**64
    return np.minimum(u, np.nextafter(1.0, 0.0))


def cut_groups(sizes: npt.ArrayLike, fractions: Sequence[float]) -> IntArray:
    """Part index of each group, groups given in line (hash) order.

    Parts take consecutive stretches of the line, part ``p`` the cumulative frame interval
    ``[N * sum(f[:p]), N * sum(f[:p+1]))``; a group goes to the part containing its
    cumulative midpoint. Then, if there are at least as many groups as parts with a
    positive fraction, each such part gets at least one group (cuts moved minimally).
    """
    s = np.asarray(sizes, dtype=np.float64)
    g = len(s)
    fr = np.asarray(fractions, dtype=np.float64)
    n_parts = len(fr)
    if g == 0:
        return np.zeros(0, dtype=np.int64)
    total = float(s.sum())
    mid = np.cumsum(s) - 0.5 * s
    targets = total * np.cumsum(fr)[:-1] / float(fr.sum())
    part = np.searchsorted(targets, mid, side="right")
    # b[p] = index of the first group of part p (b[0] = 0, b[n_parts] = g).
    b = np.searchsorted(part, np.arange(n_parts + 1), side="left").astype(np.int64)
    b[0], b[n_parts] = 0, g
    need = (fr > 0).astype(np.int64)
    if g >= int(need.sum()):
        for p in range(1, n_parts):
            b[p] = max(b[p], b[p - 1] + need[p - 1])
        for p in range(n_parts - 1, 0, -1):
            b[p] = min(b[p], b[p + 1] - need[p])
    out: IntArray = np.searchsorted(b[1:n_parts], np.arange(g), side="right").astype(np.int64)
    return out


# ----------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class SplitReport:
    """What :func:`assign_splits` / :func:`assign_folds` did (a
    :class:`~labeltools._typing.StepReport`): ``summary()`` is the printout, without the
    ``warnings`` (the CLI prints those first, as notes)."""

    column: Literal["split", "fold"]
    by: SplitBy
    seed: int
    block_s: float | None
    gap_s: float
    stratify: str | None
    targets: Mapping[str, float]
    """Part -> target fraction of the (finite-pose) frames."""
    frames_in: int
    nonfinite_dropped: int
    gap_dropped: Mapping[str, int]
    counts: Mapping[str, int]
    """Part -> frames in the output."""
    groups: Mapping[str, int]
    """Part -> groups assigned to it."""
    leakage_median_s: float | None
    """Median time from an evaluation frame (test; for folds: any) to the nearest frame of
    its sequence in a training part (train; for folds: another fold); None without times."""
    warnings: tuple[str, ...] = ()
    block_s_is_default: bool = False
    """``block_s`` was not given: :func:`default_block_s` chose it."""

    @property
    def frames_out(self) -> int:
        return int(sum(self.counts.values()))

    def to_json(self) -> dict[str, Any]:
        return {
            **attrs(self, "column frames_in frames_out"),
            "nonfinite_pose_dropped": self.nonfinite_dropped,
            **{k: dict(getattr(self, k)) for k in ("gap_dropped", "targets", "counts", "groups")},
            **attrs(self, "leakage_median_s block_s block_s_is_default"),
            "warnings": list(self.warnings),
        }

    def summary(self) -> str:
        usable = self.frames_in - self.nonfinite_dropped
        parts = []
        for name, target in self.targets.items():
            n = self.counts.get(name, 0)
            if target == 0 and n == 0:
                continue
            share = n / usable if usable else 0.0
            label = f"fold {name}" if self.column == "fold" else name
            parts.append(
                f"{label} {n:,} ({share:.1%}, target {target:.1%}, "
                f"{_plural(self.groups.get(name, 0), 'group')})"
            )
        default = f" (default: {BLOCK_RULE})" if self.block_s_is_default else ""
        how = {"random": "single frames", "sequence": "whole sequences"}.get(
            self.by, f"{self.block_s or 0:g} s blocks{default}"
        )
        strat = f", stratified by {self.stratify}" if self.stratify else ""
        what = "folds" if self.column == "fold" else "split"
        text = f"{what}: {self.frames_in:,} -> {self.frames_out:,} frames by {how}{strat}, "
        text += f"seed {self.seed}: " + "; ".join(parts) + "."
        gap = sum(self.gap_dropped.values())
        if self.gap_s > 0:
            text += f" {gap:,} frame(s) within {self.gap_s:g} s of another part dropped."
        if self.nonfinite_dropped:
            text += (
                f" {self.nonfinite_dropped:,} frame(s) with a non-finite x, y or yaw dropped "
                "(no ground truth)."
            )
        if self.leakage_median_s is not None:
            ref = "training frame" if self.column == "split" else "frame in another fold"
            src = "test frame" if self.column == "split" else "frame"
            text += (
                f" Median time from a {src} to the nearest {ref} of its sequence: "
                f"{_fmt_s(self.leakage_median_s)}."
            )
        return text


def _plural(n: int, word: str) -> str:
    return f"{n:,} {word}" + ("" if n == 1 else "s")


def _fmt_s(s: float) -> str:
    if math.isinf(s):
        return "never in the same sequence"
    return f"{s:.3g} s"


@dataclass(frozen=True)
class SplitResult:
    """Per input frame: the assigned value (None where dropped), the keep mask, the report."""

    values: ObjArray
    keep: BoolArray
    report: SplitReport

    def apply(self, frames: pd.DataFrame) -> pd.DataFrame:
        """The kept frames with the ``split`` (or ``fold``) column filled."""
        import pandas as pd

        out = frames[self.keep].reset_index(drop=True)
        vals = self.values[self.keep]
        if self.report.column == "split":
            out["split"] = pd.Series(list(vals), dtype="object").astype(str)
        else:
            out["fold"] = pd.array(list(vals), dtype="Int16")
        return out

    def arrow_columns(self) -> dict[str, pa.Array]:
        """The kept rows' ``split`` (dictionary strings) or ``fold`` (int16) column."""
        import pyarrow as pa

        kept = self.values[self.keep]
        if self.report.column == "split":
            return {"split": dictionary_strings(kept)}
        return {"fold": pa.array(kept.astype(np.int16), type=pa.int16())}


# ----------------------------------------------------------------------------- groups


@dataclass(frozen=True)
class _Groups:
    gid: IntArray  # per usable row
    keys: list[str]  # per group
    stratum: IntArray  # per group
    strata: list[str]
    sizes: IntArray  # per group


def _timestamps(frames: pd.DataFrame, rows: IntArray, why: str) -> IntArray:
    if "timestamp_ns" not in frames.columns:
        raise InputError(f"{why} needs timestamp_ns, but the frames have no such column")
    ts = frames["timestamp_ns"]
    sub = ts.iloc[rows]
    if sub.isna().any():
        first = frames["frame_id"].iloc[rows[np.flatnonzero(sub.isna().to_numpy())[0]]]
        raise InputError(
            f"{why} needs timestamp_ns, but {int(sub.isna().sum()):,} frame(s) have none "
            f"(e.g. {first}); use by='sequence'"
        )
    out: IntArray = sub.to_numpy(dtype=np.int64)
    return out


def _strata(frames: pd.DataFrame, stratify: str | None) -> tuple[IntArray, list[str]]:
    n = len(frames)
    if stratify is None:
        return np.zeros(n, dtype=np.int64), [""]
    if stratify not in frames.columns:
        raise InputError(
            f"cannot stratify by {stratify!r}: no such column; columns are "
            + ", ".join(map(str, frames.columns))
        )
    col = frames[stratify]
    if col.isna().all():
        raise InputError(
            f"cannot stratify by {stratify!r}: the column is empty (all null); "
            "fill it first (e.g. import with rooms, or split-rooms) or split without stratifying"
        )
    codes, names = str_codes(col, null="<null>")
    return codes, [str(v) for v in names]


def _groups(
    frames: pd.DataFrame,
    rows: IntArray,
    *,
    by: SplitBy,
    block_s: float,
    stratify: str | None,
    seq_all: tuple[IntArray, ObjArray],
) -> _Groups:
    """``seq_all``: :func:`str_codes` of the sequence column."""
    scode_all, strata = _strata(frames, stratify)
    scode = scode_all[rows]
    if by == "random":
        ids = frames["frame_id"].astype(str).to_numpy()[rows]
        gid = np.arange(len(rows), dtype=np.int64)
        first = gid
        base_keys = [str(k) for k in ids]
    else:
        seq_codes, seq_names = used_codes(seq_all[0][rows], seq_all[1])
        parts = [scode, seq_codes]
        if by == "block":
            t = _timestamps(frames, rows, _BY_BLOCK)
            # First timestamp of each sequence over all its frames (not only the usable
            # ones), so dropping a bad pose never moves the block boundaries.
            t_first = frames["timestamp_ns"].astype("Int64").groupby(seq_all[0]).min()
            used = np.flatnonzero(np.bincount(seq_all[0][rows], minlength=len(seq_all[1])))
            t0 = t_first.reindex(used).to_numpy(dtype=np.int64)
            block_ns = round(block_s * _NS)
            k = (t - t0[seq_codes]) // block_ns
            parts.append(k)
        key = combine_keys(*parts) if len(rows) else np.zeros(0, dtype=np.int64)
        _, first, gid = np.unique(key, return_index=True, return_inverse=True)
        gid = gid.astype(np.int64).reshape(-1)
        base_keys = []
        for i in first:
            name = str(seq_names[seq_codes[i]])
            base_keys.append(f"{name}#{int(parts[2][i])}" if by == "block" else name)
    gstratum = scode[first]
    if stratify is not None:
        keys = [f"{strata[s]}|{k}" for s, k in zip(gstratum, base_keys, strict=True)]
    else:
        keys = base_keys
    sizes = np.bincount(gid, minlength=len(keys)).astype(np.int64)
    return _Groups(gid, keys, gstratum.astype(np.int64), strata, sizes)


def _assign(groups: _Groups, fractions: Sequence[float], seed: int) -> tuple[IntArray, list[str]]:
    """Part per group, and warnings about strata too small to fill every part."""
    h = stable_hash(groups.keys, seed)
    part = np.zeros(len(groups.keys), dtype=np.int64)
    warnings: list[str] = []
    n_pos = sum(1 for f in fractions if f > 0)
    key_arr = np.asarray(groups.keys, dtype=str)
    for s, name in enumerate(groups.strata):
        idx = np.flatnonzero(groups.stratum == s)
        if len(idx) == 0:
            continue
        order = idx[np.lexsort((key_arr[idx], h[idx]))]
        part[order] = cut_groups(groups.sizes[order], fractions)
        if len(idx) < n_pos and len(groups.strata) > 1:
            warnings.append(
                f"{name} has only {len(idx)} group(s) for {n_pos} parts, so some parts have "
                f"no {name} frames."
            )
    return part, warnings


# ----------------------------------------------------------------------------- gaps


def _nearest_other(seq: IntArray, t: IntArray, label: IntArray) -> FloatArray:
    """Per row: time (ns) to the nearest row of the same sequence with another label."""
    n = len(t)
    dist = np.full(n, np.inf)
    if n == 0:
        return dist
    order = np.lexsort((t, seq))
    s, tt, lab = seq[order], t[order], label[order]
    new_run = np.concatenate(([True], (lab[1:] != lab[:-1]) | (s[1:] != s[:-1])))
    run = np.cumsum(new_run) - 1
    starts = np.flatnonzero(new_run)
    ends = np.append(starts[1:], n) - 1
    run_seq = s[starts]
    # Neighbouring runs of the same sequence always carry a different label. Differences
    # are taken in int64 ns, never through float epoch times.
    prev_ok = np.concatenate(([False], run_seq[1:] == run_seq[:-1]))[run]
    next_ok = np.append(run_seq[1:] == run_seq[:-1], False)[run]
    d_prev = (tt - tt[np.maximum(starts - 1, 0)][run]).astype(np.float64)
    d_next = (tt[np.minimum(ends + 1, n - 1)][run] - tt).astype(np.float64)
    d = np.minimum(np.where(prev_ok, d_prev, np.inf), np.where(next_ok, d_next, np.inf))
    dist[order] = d
    return dist


# ----------------------------------------------------------------------------- assignment


@dataclass(frozen=True)
class Grouping:
    """How frames are grouped and hashed, shared by splits and folds; validated once.

    The options of :func:`assign_splits`, :func:`assign_folds` and :func:`split_dataset`
    besides the parts (fractions or folds); the card's ``split`` step records them.
    """

    by: SplitBy = "block"
    """``"block"``, ``"sequence"`` or ``"random"`` (single frames: leaks; warned)."""
    block_s: float | None = None
    """Block length in seconds for ``by="block"``; None: :func:`default_block_s` of the
    frames (:data:`BLOCK_RULE`)."""
    gap_s: float = 0.0
    """Drop frames within this many seconds of another part (``by="block"``)."""
    stratify: str | None = None
    """A column (e.g. ``"room"``) whose values are split separately."""
    seed: int = 0
    """The only randomness: which groups land where."""

    def __post_init__(self) -> None:
        by, block_s, gap_s, seed = self.by, self.block_s, self.gap_s, self.seed
        if by not in ("random", "sequence", "block"):
            raise InputError(f"by must be 'random', 'sequence' or 'block', got {by!r}")
        if block_s is not None and not (math.isfinite(block_s) and 0 < block_s <= MAX_SECONDS):
            raise InputError(
                f"block_s must be a positive number of seconds up to {MAX_SECONDS:g}, "
                f"got {block_s!r}"
            )
        if not (math.isfinite(gap_s) and 0 <= gap_s <= MAX_SECONDS):
            raise InputError(f"gap_s must be between 0 and {MAX_SECONDS:g} seconds, got {gap_s!r}")
        if gap_s > 0 and by != "block":
            raise InputError(
                f"gap_s applies to block splits only ({_BY_BLOCK}); with by={by!r} there are "
                "no block boundaries to leave a gap at"
            )
        if isinstance(seed, bool) or int(seed) != seed:
            raise InputError(f"seed must be an integer, got {seed!r}")

    @property
    def shorter_blocks(self) -> str:
        """A block length to suggest: half of this one, as a parameter."""
        return f"block_s={(self.block_s or DEFAULT_BLOCK_S) / 2:g}"


class GroupingParams(TypedDict, total=False):
    """The fields of :class:`Grouping`, as single keywords of the split functions."""

    by: SplitBy
    block_s: float | None
    gap_s: float
    stratify: str | None
    seed: int


def _check_enough_groups(
    groups: _Groups, g: Grouping, column: str, names: Sequence[str], fractions: Sequence[float]
) -> None:
    n_pos = sum(1 for f in fractions if f > 0)
    if len(groups.keys) >= n_pos:
        return
    unit = {"random": "frame(s)", "sequence": "sequence(s)", "block": "time block(s)"}[g.by]
    hint = {
        "random": "",
        "sequence": f"; use {_BY_BLOCK}, or fewer parts",
        "block": f"; use shorter blocks ({g.shorter_blocks}), or fewer parts",
    }[g.by]
    wanted = [nm for nm, f in zip(names, fractions, strict=True) if f > 0]
    shown = ", ".join(wanted) if len(wanted) <= 6 else f"{wanted[0]}, ..., {wanted[-1]}"
    raise InputError(
        f"{len(groups.keys)} {unit} cannot fill {n_pos} {column} parts ({shown}){hint}"
    )


def _check_no_empty_part(
    keep_u: BoolArray,
    label: IntArray,
    g: Grouping,
    *,
    n_groups: int,
    column: str,
    names: Sequence[str],
    fractions: Sequence[float],
) -> None:
    empty = [
        nm
        for p, (nm, f) in enumerate(zip(names, fractions, strict=True))
        if f > 0 and not np.any(keep_u & (label == p))
    ]
    if not empty:
        return
    hints = [f"smaller groups ({_BY_BLOCK} with shorter blocks, e.g. {g.shorter_blocks})"]
    if g.gap_s > 0:
        hints.append(f"a smaller gap (e.g. gap_s={g.gap_s / 2:g})")
    if g.stratify:
        hints.append("no stratify")
    raise InputError(
        f"{column} part(s) {', '.join(empty)} got no frames "
        f"({n_groups} groups{', stratified by ' + g.stratify if g.stratify else ''}"
        f"{', after the gap' if g.gap_s > 0 else ''}); use " + ", or ".join(hints)
    )


def default_block_s(frames: pd.DataFrame, rows: IntArray | None = None) -> float:
    """The block length used when none is given: see :data:`BLOCK_RULE`.

    Long recordings get :data:`DEFAULT_BLOCK_S`; a 20 s session gets 1 s blocks, enough for
    three parts. Without timestamps :data:`DEFAULT_BLOCK_S` (the split then says what is
    missing).
    """
    if "timestamp_ns" not in frames.columns or "sequence" not in frames.columns:
        return DEFAULT_BLOCK_S
    sub = frames[["timestamp_ns", "sequence"]]
    sub = sub.iloc[rows] if rows is not None else sub
    t = sub["timestamp_ns"]
    if t.isna().all():
        return DEFAULT_BLOCK_S
    span_ns = t.groupby(str_codes(sub["sequence"])[0]).agg(lambda v: v.max() - v.min())
    span = float(span_ns.max()) / _NS / BLOCKS_PER_SEQUENCE
    if not math.isfinite(span) or span <= 0:
        return DEFAULT_BLOCK_S
    e = 10.0 ** math.floor(math.log10(span))
    nice = max(m * e for m in (1.0, 2.0, 5.0) if m * e <= span * (1 + 1e-12))
    return float(min(DEFAULT_BLOCK_S, nice))


def _row_times(frames: pd.DataFrame, rows: IntArray, g: Grouping) -> IntArray | None:
    """Timestamps of the usable rows: required for blocks and gaps, else if all present."""
    if g.gap_s > 0 or g.by == "block":
        return _timestamps(frames, rows, _BY_BLOCK)
    if "timestamp_ns" in frames.columns and not frames["timestamp_ns"].iloc[rows].isna().any():
        out: IntArray = frames["timestamp_ns"].iloc[rows].to_numpy(dtype=np.int64)
        return out
    return None


def _leakage_s(
    seq_codes: IntArray,
    t: IntArray,
    label: IntArray,
    keep_u: BoolArray,
    *,
    column: str,
    names: Sequence[str],
) -> float | None:
    """Median time (s) from an evaluation frame to the nearest training frame (see
    :attr:`SplitReport.leakage_median_s`), or None when there are no such frames."""
    if column == "split":
        test = names.index("test")
        train = names.index("train")
        d = nearest_in_sequence(seq_codes, t, keep_u & (label == test), keep_u & (label == train))
    else:
        d = _nearest_other(seq_codes[keep_u], t[keep_u], label[keep_u])
    return float(np.median(d)) / _NS if len(d) else None


def _far_from_targets(
    label: IntArray, n_rows: int, g: Grouping, names: Sequence[str], fractions: Sequence[float]
) -> str | None:
    far = [
        f"{nm} {np.sum(label == p) / n_rows:.0%} vs {f:.0%}"
        for p, (nm, f) in enumerate(zip(names, fractions, strict=True))
        if abs(np.sum(label == p) / n_rows - f) > 0.05
    ]
    if not far:
        return None
    return f"the groups are too few or too large to hit the targets ({'; '.join(far)}); " + (
        f"use shorter blocks (e.g. {g.shorter_blocks}) for closer fractions."
        if g.by == "block"
        else f"use {_BY_BLOCK} (time blocks, shorter ones for closer fractions)."
    )


def _run(
    frames: pd.DataFrame,
    g: Grouping,
    *,
    column: Literal["split", "fold"],
    names: Sequence[str],
    fractions: Sequence[float],
) -> SplitResult:
    for col in ("frame_id", "sequence"):
        if col not in frames.columns:
            raise InputError(f"frames have no {col!r} column")
    n = len(frames)
    _, _, _, finite = pose_arrays(frames)
    rows = np.flatnonzero(finite)
    block_default = g.by == "block" and g.block_s is None
    if block_default:
        g = dataclasses.replace(g, block_s=default_block_s(frames, rows))
    seq_all = str_codes(frames["sequence"])
    block_s = g.block_s or DEFAULT_BLOCK_S
    groups = _groups(frames, rows, by=g.by, block_s=block_s, stratify=g.stratify, seq_all=seq_all)
    _check_enough_groups(groups, g, column, names, fractions)
    gpart, warnings = _assign(groups, fractions, int(g.seed))
    label = gpart[groups.gid]  # per usable row

    keep_u = np.ones(len(rows), dtype=bool)
    seq_codes = used_codes(seq_all[0][rows], seq_all[1])[0]
    gap_dropped = dict.fromkeys(names, 0)
    t = _row_times(frames, rows, g)
    if g.gap_s > 0:
        assert t is not None
        near = _nearest_other(seq_codes, t, label)
        drop = near < g.gap_s * _NS
        keep_u &= ~drop
        for p, nm in enumerate(names):
            gap_dropped[nm] = int((drop & (label == p)).sum())
    _check_no_empty_part(
        keep_u, label, g, n_groups=len(groups.keys), column=column, names=names, fractions=fractions
    )
    leak = None
    if t is not None:
        leak = _leakage_s(seq_codes, t, label, keep_u, column=column, names=names)
    if g.by == "random":
        warnings.insert(
            0,
            "a random split puts near-duplicate neighbouring frames on both sides (leakage), "
            f"so test scores are optimistic; use {_BY_BLOCK} or by='sequence'.",
        )

    values = np.full(n, None, dtype=object)
    keep = np.zeros(n, dtype=bool)
    kept_rows = rows[keep_u]
    lab_kept = label[keep_u]
    if column == "split":
        values[kept_rows] = np.asarray(names, dtype=object)[lab_kept]
    else:
        values[kept_rows] = lab_kept.astype(object)
    keep[kept_rows] = True
    far = _far_from_targets(label, len(rows), g, names, fractions)
    if far is not None:
        warnings.append(far)
    report = SplitReport(
        column=column,
        by=g.by,
        seed=int(g.seed),
        block_s=float(g.block_s) if g.by == "block" and g.block_s is not None else None,
        block_s_is_default=block_default,
        gap_s=float(g.gap_s),
        stratify=g.stratify,
        targets={nm: float(f) for nm, f in zip(names, fractions, strict=True)},
        frames_in=n,
        nonfinite_dropped=int(n - len(rows)),
        gap_dropped=gap_dropped,
        counts={nm: int((lab_kept == p).sum()) for p, nm in enumerate(names)},
        groups={nm: int((gpart == p).sum()) for p, nm in enumerate(names)},
        leakage_median_s=leak,
        warnings=tuple(warnings),
    )
    return SplitResult(values, keep, report)


def assign_splits(
    frames: pd.DataFrame,
    *,
    test: float = DEFAULT_TEST,
    val: float = DEFAULT_VAL,
    grouping: Grouping | None = None,
    **overrides: Unpack[GroupingParams],
) -> SplitResult:
    """Assign every frame to train / val / test by groups (see the module docstring).

    Fractions are of the whole dataset (frames with a finite pose): the CNN-EKF work on
    Cambridge Landmarks used "20 % test, the rest 4:1 train:val", which is
    ``test=0.2, val=0.16`` (train gets 0.64), the defaults.

    Args:
        frames: a frames table (needs frame_id, sequence, x, y, yaw; timestamp_ns for
            ``by="block"`` and for the leakage figure).
        test, val: target fractions; ``test + val`` must be below 1.
        grouping: how frames are grouped (default: :class:`Grouping`'s defaults: time
            blocks, seed 0).
        **overrides: single fields of :class:`Grouping` (``by``, ``block_s``, ``gap_s``,
            ``stratify``, ``seed``), replacing those of ``grouping``.

    Raises:
        InputError: bad fractions, fewer groups than parts (e.g. 2 sequences for 3 parts),
            a missing or empty stratify column, missing timestamps for ``by="block"``.
    """
    for nm, f in (("test", test), ("val", val)):
        if not (isinstance(f, int | float) and math.isfinite(f) and 0 <= f < 1):
            raise InputError(f"{nm} fraction must be in [0, 1), got {f!r}")
    if test + val >= 1:
        raise InputError(
            f"test + val = {test + val:g} leaves nothing for train; fractions are of the whole "
            "dataset and must sum to less than 1 (e.g. test=0.2, val=0.16)"
        )
    if test + val == 0:
        raise InputError("test and val are both 0: nothing to split off")
    return _run(
        frames,
        resolved("assign_splits", Grouping, grouping, overrides),
        column="split",
        names=SPLIT_ORDER,
        fractions=(test, val, 1.0 - test - val),
    )


def assign_folds(
    frames: pd.DataFrame,
    *,
    folds: int,
    grouping: Grouping | None = None,
    **overrides: Unpack[GroupingParams],
) -> SplitResult:
    """Assign every frame a fold 0..folds-1 by groups (same rules as :func:`assign_splits`).

    Each fold takes 1/folds of the frames, within one group. Used for k-fold
    cross-validation, e.g. the 10-fold cross-validation of the small-dataset topological
    work: ``folds=10``.
    """
    if isinstance(folds, bool) or int(folds) != folds or folds < 2:
        raise InputError(f"folds must be an integer >= 2, got {folds!r}")
    g = resolved("assign_folds", Grouping, grouping, overrides)
    k = int(folds)
    return _run(frames, g, column="fold", names=[str(i) for i in range(k)], fractions=[1.0 / k] * k)


def split_dataset(
    dataset: PathLike | Dataset,
    output: PathLike,
    *,
    test: float = DEFAULT_TEST,
    val: float = DEFAULT_VAL,
    folds: int | None = None,
    grouping: Grouping | None = None,
    overwrite: bool = False,
    materialize: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
    **overrides: Unpack[GroupingParams],
) -> tuple[Path, SplitReport]:
    """Split a dataset directory into a new one (the ``labeltools split`` step).

    With ``folds`` the ``fold`` column is filled (``test``/``val`` ignored), otherwise the
    ``split`` column; ``grouping`` and ``overrides`` are those of :func:`assign_splits`. The
    output references the input's images unless ``materialize`` (see
    :func:`labeltools.dataset.write_derived`); ``image_roots`` overrides the input's named
    image roots. Returns the output path and the report (recorded in the card).
    """
    from labeltools.dataset import Dataset
    from labeltools.derived import deriving_source, write_kept

    g = resolved("split_dataset", Grouping, grouping, overrides)
    stratify = g.stratify
    with deriving_source(dataset, output, overwrite=overwrite, image_roots=image_roots) as src:
        if isinstance(src, Dataset):
            frames = src.frames
        else:
            # Only the columns the assignment reads (all of them when a stratify column is
            # missing, for the message); the output is written from Arrow.
            names = src.table.column_names
            strat = [stratify] if stratify in names else names if stratify is not None else []
            frames = src.kernel_frames(["frame_id", "sequence", "timestamp_ns", *_POSE, *strat])
        common = dataclasses.asdict(g)
        if folds is not None:
            result = assign_folds(frames, folds=folds, grouping=g)
            params: dict[str, Any] = {"folds": folds, **common}
        else:
            result = assign_splits(frames, test=test, val=val, grouping=g)
            params = {"test": test, "val": val, **common}
        del frames  # the assignment's columns are not needed for the write
        if g.by != "block":
            params.pop("block_s")
        else:
            params["block_s"] = result.report.block_s
        warnings = list(result.report.warnings)
        if isinstance(src, Dataset):
            replaced = "split" in src.frames.columns and src.frames["split"].notna().any()
        else:
            col = src.table.column("split") if "split" in src.table.column_names else None
            replaced = col is not None and col.null_count < len(col)
        if folds is None and replaced:
            warnings.append("the input's split column was replaced.")
        rep = result.report
        if len(warnings) != len(rep.warnings):
            rep = dataclasses.replace(rep, warnings=tuple(warnings))
        out = write_kept(
            src, result, output, "split", params, rep, overwrite=overwrite, materialize=materialize
        )
    log.info("%s", rep.summary())
    return out, rep
