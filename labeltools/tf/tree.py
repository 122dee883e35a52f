"""The TF tree: building it from a bag's transforms, chains, lookups and summaries."""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from labeltools._text import counted
from labeltools._typing import BoolArray, FloatArray, IntArray
from labeltools.errors import InputError, ParameterError
from labeltools.tf.kernels import canonical, conj, qmul, rotate, slerp_exact
from labeltools.tf.records import (
    DEFAULT_MAX_GAP_NS,
    QUAT_TOLERANCE,
    EdgeKey,
    Missing,
    NonFinite,
    TfEdge,
    TfLookup,
    TfLookupError,
    TfReason,
    TfStep,
    duration_text,
    gap_value,
    listing_text,
    normalise_frame,
    stamp_values,
    unit_quaternions,
)

__all__ = ["TfTree"]


@dataclass(frozen=True)
class _Sample:
    q: FloatArray
    p: FloatArray
    ok: BoolArray
    reason: npt.NDArray[np.int8]
    dt: IntArray
    lo: IntArray
    hi: IntArray


def _sample(edge: TfEdge, t: IntArray, max_gap: int | None) -> _Sample:
    """The edge's transform at stamps ``t`` (1-D), (4, m) and (3, m), with validity.

    A stamp is covered when the edge has a transform at it, or lies between two that are
    less than ``max_gap`` apart (bag-extract's rule); never extrapolated.
    """
    m = t.shape[0]
    if edge.static:
        zero = np.zeros(m, dtype=np.int64)
        ok = np.ones(m, dtype=bool)
        return _Sample(edge._qt, edge._pt, ok, np.zeros(m, dtype=np.int8), zero, zero, zero)
    s = edge.stamps_ns
    n = s.shape[0]
    i = np.searchsorted(s, t, side="right") - 1  # last stamp <= t
    before = i < 0
    after = t > s[-1]
    lo = np.maximum(i, 0)
    hi = np.minimum(lo + 1, n - 1)
    tl, tr = s[lo], s[hi]
    exact = tl == t
    inside = ~before & ~after
    span = tr - tl
    ok = exact | inside if max_gap is None else exact | (inside & (span < max_gap))
    if ok.all():
        reason = np.zeros(m, dtype=np.int8)
    else:
        reason = np.select(
            [ok, before, after],
            [TfReason.OK, TfReason.BEFORE_START, TfReason.AFTER_END],
            TfReason.GAP,
        ).astype(np.int8)
    tc = np.clip(t, s[0], s[-1])  # keeps the differences below in range for any t
    w = np.clip((tc - tl) / np.where(span > 0, span, 1), 0.0, 1.0)
    q = slerp_exact(np.take(edge._qt, lo, axis=1), np.take(edge._qt, hi, axis=1), w)
    p0 = np.take(edge._pt, lo, axis=1)
    p = p0 + w * (np.take(edge._pt, hi, axis=1) - p0)
    dt = np.where(ok, np.minimum(tc - tl, tr - tc), -1).astype(np.int64)
    return _Sample(q, p, ok, reason, dt, lo, hi)


# ----------------------------------------------------------------------------- the tree


@dataclass(frozen=True, eq=False, repr=False)
class TfTree:
    """Every edge of a recording's TF topics, as a forest (each frame has one parent).

    Build one from a bag's transforms with :meth:`from_transforms`, then :meth:`lookup`.

    Raises:
        InputError: a frame has two parents, or the edges form a cycle.
    """

    edges: tuple[TfEdge, ...]
    _parent: dict[str, TfEdge] = field(init=False, repr=False)
    _children: dict[str, tuple[str, ...]] = field(init=False, repr=False)
    _by_key: dict[EdgeKey, TfEdge] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        edges = tuple(self.edges)
        parent: dict[str, TfEdge] = {}
        for e in edges:
            if not isinstance(e, TfEdge):
                raise ParameterError(f"TfTree takes TfEdge records; got {type(e).__name__}")
            if (old := parent.get(e.child)) is not None:
                raise InputError(
                    f"frame {e.child} has two parents in the TF tree: {old.parent} "
                    f"({_kind(old)}) and {e.parent} ({_kind(e)}); a TF tree gives each frame one "
                    f"parent: drop the transforms of {old.parent} -> {e.child} or of "
                    f"{e.parent} -> {e.child} (two publishers claim the frame)"
                )
            parent[e.child] = e
        state: dict[str, int] = {}  # 1 on the current walk, 2 done
        for start in parent:
            walk: list[str] = []
            f: str | None = start
            while f is not None and state.get(f, 0) == 0:
                state[f] = 1
                walk.append(f)
                pe = parent.get(f)
                f = pe.parent if pe else None
            if f is not None and state[f] == 1:
                cyc = walk[walk.index(f) :]
                path = " -> ".join([cyc[0], *reversed(cyc)])  # parent -> child order
                raise InputError(
                    f"the TF edges form a cycle: {path}; a TF tree has none: drop the "
                    "transforms of one of these edges"
                )
            for g in walk:
                state[g] = 2
        children: dict[str, list[str]] = {}
        for e in sorted(edges, key=lambda e: e.child):
            children.setdefault(e.parent, []).append(e.child)
        object.__setattr__(self, "edges", edges)
        object.__setattr__(self, "_parent", parent)
        object.__setattr__(self, "_children", {k: tuple(v) for k, v in children.items()})
        object.__setattr__(self, "_by_key", {e.key: e for e in edges})

    def __repr__(self) -> str:
        return f"TfTree({len(self.frames)} frames, {len(self.edges)} edges)"

    @classmethod
    def from_transforms(
        cls,
        parent: Sequence[str] | npt.ArrayLike,
        child: Sequence[str] | npt.ArrayLike,
        stamp_ns: npt.ArrayLike,
        translation: npt.ArrayLike,
        quaternion: npt.ArrayLike,
        *,
        static: bool | npt.ArrayLike = False,
        quat_tolerance: float = QUAT_TOLERANCE,
        nonfinite: NonFinite = "raise",
    ) -> TfTree:
        """A tree from flat transforms, one row per ``TransformStamped`` as a bag gives them.

        Rows are in recording order. Dynamic edges are sorted by stamp, and of transforms
        with the same stamp the last is kept; of a static edge's transforms the last wins.
        Frame names lose a leading ``/``.

        Args:
            parent: (n,) ``header.frame_id`` of each transform.
            child: (n,) ``child_frame_id``.
            stamp_ns: (n,) int64 ``header.stamp``.
            translation: (n, 3) ``transform.translation``.
            quaternion: (n, 4) ``transform.rotation`` **w-first** ``(w, x, y, z)`` (ROS
                messages store x, y, z, w: reorder when reading).
            static: True (or per row) for transforms from ``/tf_static``.
            quat_tolerance: largest ``|norm**2 - 1|`` normalised; beyond it is refused.
            nonfinite: ``raise`` on a NaN/inf transform, or ``drop`` it (counted per edge).

        Raises:
            InputError: a non-finite transform (with ``raise``), a quaternion beyond the
                tolerance, an edge both static and dynamic, an empty frame name, a frame with
                two parents, a cycle.
            ParameterError: mismatched shapes, non-integer stamps, bad options.
        """
        if nonfinite not in ("raise", "drop"):
            raise ParameterError(f"nonfinite must be 'raise' or 'drop'; got {nonfinite!r}")
        tol = float(quat_tolerance)
        if not 0.0 <= tol < 1.0:
            raise ParameterError(f"quat_tolerance must be in [0, 1); got {quat_tolerance!r}")
        s = stamp_values(stamp_ns, "stamp_ns")
        par = np.asarray(parent, dtype=object).reshape(-1)
        chi = np.asarray(child, dtype=object).reshape(-1)
        p = np.asarray(translation, dtype=np.float64)
        q = np.asarray(quaternion, dtype=np.float64)
        n = s.shape[0] if s.ndim == 1 else -1
        try:
            st = np.broadcast_to(np.asarray(static, dtype=bool), (max(n, 0),))
        except ValueError:
            raise ParameterError(
                f"static must be a bool or one per transform ({n}); got shape {np.shape(static)}"
            ) from None
        if par.shape != (n,) or chi.shape != (n,) or p.shape != (n, 3) or q.shape != (n, 4):
            raise ParameterError(
                f"parent {par.shape}, child {chi.shape}, stamp_ns {s.shape}, translation "
                f"{p.shape}, quaternion {q.shape} must be (n,), (n,), (n,), (n, 3), (n, 4)"
            )
        # Frames: normalise each distinct name once, then work on integer ids.
        uniq, inv = np.unique(np.concatenate([par, chi]).astype(str), return_inverse=True)
        normed = [normalise_frame(u) for u in uniq]
        names = sorted(set(normed))
        index = {f: i for i, f in enumerate(names)}
        ids = np.array([index[x] for x in normed], dtype=np.int64)[inv.reshape(-1)]
        pid, cid = ids[:n], ids[n:]
        if "" in index:
            k = int(np.flatnonzero((pid == index[""]) | (cid == index[""]))[0])
            raise InputError(
                f"transform {k} (stamp {int(s[k])} ns) has an empty frame name "
                f"({par[k]!r} -> {chi[k]!r}); every transform needs a parent and a child"
            )
        if (same := np.flatnonzero(pid == cid)).size:
            k = int(same[0])
            raise InputError(
                f"transform {k} (stamp {int(s[k])} ns) links frame {names[int(pid[k])]} to "
                f"itself ({same.size} such); a transform joins two different frames"
            )
        keys, group = np.unique(pid * len(names) + cid, return_inverse=True)
        order = np.argsort(group, kind="stable")
        bounds = np.searchsorted(group[order], np.arange(keys.size + 1))
        edges = []
        for g in range(keys.size):
            rows = order[bounds[g] : bounds[g + 1]]
            edges.append(_edge_from_rows(names, pid, cid, s, p, q, st, rows, tol, nonfinite))
        return cls(tuple(sorted(edges, key=lambda e: e.key)))

    # ------------------------------------------------------------------ structure

    @property
    def frames(self) -> tuple[str, ...]:
        """Every frame, sorted."""
        return tuple(sorted({f for e in self.edges for f in e.key}))

    @property
    def roots(self) -> tuple[str, ...]:
        """Frames without a parent, sorted: one per tree."""
        return tuple(sorted({e.parent for e in self.edges} - set(self._parent)))

    def edge(self, parent: str, child: str) -> TfEdge:
        """The edge ``parent -> child``.

        Raises:
            TfLookupError: there is no such edge.
        """
        key = (normalise_frame(parent), normalise_frame(child))
        if key not in self._by_key:
            have = [f"{p} -> {c}" for p, c in sorted(self._by_key)]
            raise TfLookupError(
                f"no TF edge {key[0]} -> {key[1]}; edges are: {listing_text(have)}",
                kind="unknown-frame",
                edge=key,
            )
        return self._by_key[key]

    def parent(self, frame: str) -> str | None:
        """The parent of ``frame``, None for a root."""
        e = self._parent.get(self._known(frame))
        return e.parent if e else None

    def root_of(self, frame: str) -> str:
        """The root of the tree ``frame`` is in."""
        f = self._known(frame)
        while (e := self._parent.get(f)) is not None:
            f = e.parent
        return f

    def components(self) -> dict[str, tuple[str, ...]]:
        """Root -> the frames of its tree (root first, then depth-first by name)."""
        return {r: tuple(self._subtree(r)) for r in self.roots}

    def connected(self, a: str, b: str) -> bool:
        """Whether ``a`` and ``b`` are in one tree (a lookup between them has a chain)."""
        return self.root_of(a) == self.root_of(b)

    def connected_pairs(self) -> tuple[EdgeKey, ...]:
        """Every unordered pair of different frames with a chain between them, sorted."""
        out = []
        for fs in self.components().values():
            s = sorted(fs)
            out += [(a, b) for i, a in enumerate(s) for b in s[i + 1 :]]
        return tuple(sorted(out))

    def chain(self, target_frame: str, source_frame: str) -> tuple[TfStep, ...]:
        """The steps whose product, in order, is ``T_target<-source``.

        Up from ``target`` to the common ancestor (edges inverted), then down to ``source``.

        Raises:
            TfLookupError: a frame is unknown, or the frames are in different trees.
        """
        target, source = self._known(target_frame), self._known(source_frame)
        up_t = self._ancestors(target)
        up_s = self._ancestors(source)
        at = {f: i for i, f in enumerate(up_t)}
        js = next((j for j, f in enumerate(up_s) if f in at), None)
        if js is None:
            raise self._not_connected(target, source)
        it = at[up_s[js]]
        steps = [TfStep(self._parent[up_t[k]], inverse=True) for k in range(it)]
        steps += [TfStep(self._parent[up_s[k]], inverse=False) for k in range(js - 1, -1, -1)]
        return tuple(steps)

    # ------------------------------------------------------------------ lookup

    def lookup(
        self,
        target_frame: str,
        source_frame: str,
        t_ns: npt.ArrayLike,
        *,
        max_gap_ns: int | None = DEFAULT_MAX_GAP_NS,
        edge_max_gap_ns: Mapping[EdgeKey, int | None] | None = None,
        missing: Missing = "raise",
    ) -> TfLookup:
        """``T_target<-source`` at ``t_ns``: the pose of ``source`` in ``target``.

        Each dynamic edge of the chain is interpolated at each stamp between its two
        bracketing transforms (translation linearly, rotation by slerp), when they are less
        than the edge's max gap apart, or taken as is at a stamp it has; stamps before its
        first or after its last transform are not covered (no extrapolation). Static edges
        hold at every time.

        Args:
            target_frame: the frame the result is expressed in.
            source_frame: the frame whose pose is returned.
            t_ns: int64 stamp(s), any shape.
            max_gap_ns: largest interval (exclusive) interpolated across on any dynamic edge;
                None for no limit.
            edge_max_gap_ns: ``{(parent, child): ns or None}`` overriding ``max_gap_ns`` per edge.
            missing: ``raise`` when a stamp is not covered, or ``nan``: NaN rows, ``valid``
                False, and which edge failed why.

        Returns:
            The transforms with validity, per-stamp sync distance and the chain.

        Raises:
            TfLookupError: unknown frame, frames not connected, or (with ``missing="raise"``)
                a stamp an edge does not cover, naming the edge, the stamp and the gap.
            ParameterError: non-integer stamps or bad options.
        """
        if missing not in ("raise", "nan"):
            raise ParameterError(f"missing must be 'raise' or 'nan'; got {missing!r}")
        t = stamp_values(t_ns, "t_ns")
        shape, flat = t.shape, t.reshape(-1)
        gaps = self._gaps(max_gap_ns, edge_max_gap_ns)
        target, source = self._known(target_frame), self._known(source_frame)
        steps = self.chain(target, source)
        m = flat.shape[0]
        samples = [_sample(st.edge, flat, gaps.get(st.edge.key)) for st in steps]
        failed = np.full(m, -1, dtype=np.int64)
        reason = np.zeros(m, dtype=np.int8)
        for k in range(len(steps) - 1, -1, -1):  # the first failing step wins
            bad = ~samples[k].ok
            failed[bad] = k
            reason[bad] = samples[k].reason[bad]
        valid = failed < 0
        if missing == "raise" and not valid.all():
            raise self._coverage_error(target, source, steps, samples, flat, failed, gaps)
        q: FloatArray = np.array([[1.0], [0.0], [0.0], [0.0]])
        p: FloatArray = np.zeros((3, 1))
        first = True
        for st, smp in zip(steps, samples, strict=True):
            qs, ps = smp.q, smp.p
            if st.inverse:
                qs = conj(qs)
                ps = -rotate(qs, ps)
            if first:  # the identity needs no product
                q, p, first = qs, ps, False
            else:
                p = p + rotate(q, ps)
                q = qmul(q, qs)
        q = np.array(np.broadcast_to(canonical(q), (4, m)).T, order="C")
        p = np.array(np.broadcast_to(p, (3, m)).T, order="C")
        q[~valid] = np.nan
        p[~valid] = np.nan
        dt = np.zeros(m, dtype=np.int64)
        for smp in samples:
            dt = np.maximum(dt, smp.dt)
        dt[~valid] = -1
        return TfLookup(
            target=target,
            source=source,
            stamps_ns=t,
            translation=p.reshape((*shape, 3)),
            quaternion=q.reshape((*shape, 4)),
            valid=valid.reshape(shape),
            reason=reason.reshape(shape),
            failed_step=failed.reshape(shape),
            dt_ns=dt.reshape(shape),
            chain=steps,
        )

    # ------------------------------------------------------------------ summaries

    def describe(self) -> str:
        """The tree as text: frames, edges (static, counts, rates, largest interval), and
        which frames are connected."""
        dyn = sum(not e.static for e in self.edges)
        comps = self.components()
        lines = [
            f"TF tree: {len(self.frames)} frames, {len(self.edges)} edges ({dyn} dynamic, "
            f"{len(self.edges) - dyn} static), {len(comps)} tree{'s' if len(comps) != 1 else ''}"
        ]
        for root in comps:
            lines.append(root)
            self._draw(root, "", lines)
        if len(comps) == 1:
            (fs,) = comps.values()
            lines.append(f"connected: all {len(fs)} frames (any two can be looked up)")
        else:
            for root, fs in comps.items():
                lines.append(f"connected: the {len(fs)} frames under {root}: {listing_text(fs)}")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        """Frames, roots, trees and edge summaries, for ``--json`` and cards."""
        return {
            "frames": list(self.frames),
            "roots": list(self.roots),
            "trees": {r: list(fs) for r, fs in self.components().items()},
            "edges": [e.to_json() for e in self.edges],
        }

    # ------------------------------------------------------------------ internals

    def _known(self, frame: str) -> str:
        f = normalise_frame(frame)
        if f in self._parent or f in self._children:
            return f
        frames = self.frames
        close = difflib.get_close_matches(f, frames, n=1, cutoff=0.6)
        hint = f"did you mean {close[0]}? " if close else ""
        raise TfLookupError(
            f"frame {f!r} is not in the TF tree; {hint}frames are: {listing_text(frames)}",
            kind="unknown-frame",
        )

    def _ancestors(self, frame: str) -> list[str]:
        out = [frame]
        while (e := self._parent.get(out[-1])) is not None:
            out.append(e.parent)
        return out

    def _subtree(self, root: str) -> list[str]:
        out, todo = [], [root]
        while todo:
            f = todo.pop()
            out.append(f)
            todo.extend(reversed(self._children.get(f, ())))
        return out

    def _draw(self, frame: str, indent: str, lines: list[str]) -> None:
        kids = self._children.get(frame, ())
        for i, c in enumerate(kids):
            last = i == len(kids) - 1
            lines.append(f"{indent}{'└── ' if last else '├── '}{c}  {_edge_text(self._parent[c])}")
            self._draw(c, indent + ("    " if last else "│   "), lines)

    def _gaps(
        self, max_gap_ns: int | None, per_edge: Mapping[EdgeKey, int | None] | None
    ) -> dict[EdgeKey, int | None]:
        default = gap_value(max_gap_ns, "max_gap_ns")
        out: dict[EdgeKey, int | None] = dict.fromkeys(self._by_key, default)
        for key, v in (per_edge or {}).items():
            try:
                parent, child = key
            except (TypeError, ValueError):
                raise ParameterError(
                    f"edge_max_gap_ns keys are (parent, child) pairs; got {key!r}"
                ) from None
            k = (normalise_frame(parent), normalise_frame(child))
            if k not in self._by_key:
                have = [f"({p!r}, {c!r})" for p, c in sorted(self._by_key)]
                raise ParameterError(
                    f"edge_max_gap_ns names {k[0]} -> {k[1]}, which is not a TF edge; edges "
                    f"are: {listing_text(have)}"
                )
            out[k] = gap_value(v, f"edge_max_gap_ns[{k!r}]")
        return out

    def _not_connected(self, target: str, source: str) -> TfLookupError:
        comps = self.components()
        rt, rs = self.root_of(target), self.root_of(source)
        return TfLookupError(
            f"no TF chain between {target} and {source}: they are in different trees. "
            f"{target} reaches the tree rooted at {rt}: {listing_text(comps[rt])}; {source} "
            f"reaches the tree rooted at {rs}: {listing_text(comps[rs])}. The tree's roots are: "
            f"{listing_text(self.roots)}. An edge joining the two is missing (was /tf_static "
            "recorded? is the publisher of that transform running?)",
            kind="not-connected",
        )

    def _coverage_error(
        self,
        target: str,
        source: str,
        steps: tuple[TfStep, ...],
        samples: list[_Sample],
        t: IntArray,
        failed: IntArray,
        gaps: Mapping[EdgeKey, int | None],
    ) -> TfLookupError:
        k = int(failed[failed >= 0].min())
        e, smp = steps[k].edge, samples[k]
        bad = np.flatnonzero(~smp.ok)
        i = int(bad[0])
        ti, r = int(t[i]), TfReason(int(smp.reason[i]))
        head = f"lookup {target} <- {source}: TF edge {e.parent} -> {e.child}"
        rng = f"its {e.count} transforms run from {e.start_ns} to {e.end_ns} ns"
        many = f"{bad.size} of {t.shape[0]} stamps fail on this edge"
        nan = "or pass missing='nan' for NaN rows and a mask"
        gap_ns = None
        if r is TfReason.BEFORE_START:
            text = (
                f"{head} does not cover t={ti} ns: {rng}, and t is "
                f"{duration_text(e.start_ns - ti)} "
                f"before the first (nothing is extrapolated); {many}. Look up stamps in that "
                f"range, {nan}"
            )
        elif r is TfReason.AFTER_END:
            text = (
                f"{head} does not cover t={ti} ns: {rng}, and t is {duration_text(ti - e.end_ns)} "
                f"after the last (nothing is extrapolated); {many}. Look up stamps in that "
                f"range, {nan}"
            )
        else:
            lo, hi = int(e.stamps_ns[smp.lo[i]]), int(e.stamps_ns[smp.hi[i]])
            gap_ns, limit = hi - lo, gaps[e.key]
            text = (
                f"{head} has a gap at t={ti} ns: its transforms around it, at {lo} and {hi} "
                f"ns, are {duration_text(gap_ns)} apart, not under max_gap_ns={limit} "
                f"({duration_text(limit or 0)});"
                f" {many}. Raise max_gap_ns, or for this edge only edge_max_gap_ns="
                f"{{({e.parent!r}, {e.child!r}): ...}}, {nan}"
            )
        return TfLookupError(text, kind=r.label, edge=e.key, stamp_ns=ti, gap_ns=gap_ns)


def _kind(e: TfEdge) -> str:
    return "static" if e.static else f"dynamic, {e.count} transforms"


def _edge_text(e: TfEdge) -> str:
    if e.static:
        text = "static"
    elif e.count == 1:
        text = f"dynamic, 1 transform at {e.start_ns} ns"
    else:
        text = (
            f"{e.count} transforms over {duration_text(e.end_ns - e.start_ns)}, "
            f"{e.rate_hz:.1f} Hz, "
            f"largest interval {duration_text(e.max_interval_ns or 0)}"
        )
    extra = counted(
        (
            (e.duplicates, "duplicates dropped"),
            (e.reordered, "out of order"),
            (e.dropped, "non-finite dropped"),
        )
    )
    return text + (f" ({extra})" if extra else "")


def _edge_from_rows(
    names: Sequence[str],
    pid: IntArray,
    cid: IntArray,
    s: IntArray,
    p: FloatArray,
    q: FloatArray,
    static: BoolArray,
    rows: IntArray,
    tol: float,
    nonfinite: NonFinite,
) -> TfEdge:
    """One edge from its rows (in input order): checked, sorted, deduplicated."""
    parent, child = names[int(pid[rows[0]])], names[int(cid[rows[0]])]
    where = f"TF edge {parent} -> {child}"
    st = static[rows]
    if st.any() and not st.all():
        raise InputError(
            f"{where} is both static ({int(st.sum())} transforms) and dynamic "
            f"({int((~st).sum())}); a frame's transform comes from /tf or /tf_static, not both: "
            "drop one of the two sources of it"
        )
    fin = np.isfinite(p[rows]).all(axis=1) & np.isfinite(q[rows]).all(axis=1)
    dropped = int(np.count_nonzero(~fin))
    if dropped and nonfinite == "raise":
        k = int(rows[np.flatnonzero(~fin)[0]])
        raise InputError(
            f"{where}: non-finite transform at stamp {int(s[k])} ns (translation "
            f"{tuple(float(v) for v in p[k])}, rotation {tuple(float(v) for v in q[k])}; "
            f"{dropped} of {rows.size} such); pass nonfinite='drop' to skip them"
        )
    rows = rows[fin]
    if rows.size == 0:
        raise InputError(f"{where}: all of its {dropped} transforms are non-finite")
    qs = unit_quaternions(q[rows], tol, where, s[rows])
    if st[0]:
        last = rows.size - 1  # the latest static transform wins
        return TfEdge(
            parent,
            child,
            s[rows[last:]],
            p[rows[last:]],
            qs[last:],
            static=True,
            duplicates=rows.size - 1,
            dropped=dropped,
        )
    sr = s[rows]
    reordered = int(np.count_nonzero(np.diff(sr) < 0))
    o = np.argsort(sr, kind="stable")
    so = sr[o]
    keep = np.append(so[1:] != so[:-1], True)  # of equal stamps, the last (in input order)
    o = o[keep]
    return TfEdge(
        parent,
        child,
        sr[o],
        p[rows][o],
        qs[o],
        duplicates=int(np.count_nonzero(~keep)),
        reordered=reordered,
        dropped=dropped,
    )
