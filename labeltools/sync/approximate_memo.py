"""ApproximateTime with unbounded queues: the candidate searches of many fronts at once.

With unbounded queues, the set the policy publishes next depends only on where each
topic's queue starts (the *fronts*), as long as the search it runs stays inside the input:
the sweep (:mod:`labeltools.sync.approximate_sweep`) is the orbit ``fronts -> set -> set +
1``. :func:`memo` runs that search with numpy for many fronts at once, for fronts that
the orbit is likely to pass through (found by applying the search twice to a guess), and
returns a table from fronts to set; the sweep then looks each step up and runs the search
itself only where the table has no entry. Every entry is the result of the same search
the sweep runs (the differential tests compare the two paths with the event reference),
so the sets are exactly the reference's.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labeltools._typing import BoolArray, IntArray
from labeltools.sync.approximate_batch import scaled_less

__all__ = ["Memo", "memo"]

#: Search steps run with numpy; rows needing more go through the sweep's own search.
_MAX_STEPS = 12


@dataclass(frozen=True)
class Memo:
    """Fronts -> published set. ``rows`` maps a key of the fronts (:meth:`key`) to a row;
    ``sets[row, t]`` is topic t's message in the set; ``seen[row]`` is the latest arrival
    position among the messages that search reads."""

    rows: dict[int, int]
    sets: IntArray  # (rows, topics)
    seen: IntArray
    next_key: list[int]  # per row, the key of the fronts after its set
    radix: list[int]  # key = sum(front[t] * radix[t])

    @staticmethod
    def empty(n: int) -> Memo:
        """A table without entries, for ``n`` topics."""
        return Memo({}, np.zeros((0, n), dtype=np.int64), np.zeros(0, dtype=np.int64), [], [0] * n)

    def key(self, fronts: Sequence[int]) -> int:
        """The key of ``fronts`` in :attr:`rows`."""
        return sum(f * r for f, r in zip(fronts, self.radix, strict=True))


def _argmin(cols: list[IntArray]) -> tuple[IntArray, IntArray]:
    """Per row, the least of the columns and its column (ties: the first)."""
    best = cols[0].copy()
    arg = np.zeros(best.size, dtype=np.int64)
    for t in range(1, len(cols)):
        less = cols[t] < best
        arg[less] = t
        np.minimum(best, cols[t], out=best)
    return best, arg


def _argmax(cols: list[IntArray]) -> tuple[IntArray, IntArray]:
    """Per row, the greatest of the columns and its column (ties: the last)."""
    best = cols[0].copy()
    arg = np.zeros(best.size, dtype=np.int64)
    for t in range(1, len(cols)):
        arg[cols[t] >= best] = t
        np.maximum(best, cols[t], out=best)
    return best, arg


def _search(
    topics: Sequence[IntArray],
    fronts: list[IntArray],
    *,
    k: tuple[int, int],
    max_interval: int | None,
) -> tuple[BoolArray, list[IntArray], list[IntArray]]:
    """The sweep's search from many fronts at once (``fronts[t]``: topic t's, per row).

    Returns per row whether the search finished inside the input within the step limit,
    the set it publishes (per topic, a column) and per topic the last message it read.
    Rows that did not finish hold garbage. Each step runs on every row, masked by
    whether the row is still searching (a row that stops keeps its state unchanged).
    """
    n, m = len(topics), fronts[0].size
    sizes = [t.size for t in topics]
    p = [f.copy() for f in fronts]
    ok = np.ones(m, dtype=bool)
    for t in range(n):
        ok &= p[t] < sizes[t]
        p[t][~ok] = 0
    h = [topics[t][p[t]] for t in range(n)]
    if max_interval is not None:  # heads too far apart are deleted, earliest first
        for _ in range(_MAX_STEPS):
            lo, si = _argmin(h)
            far = ok & (_argmax(h)[0] - lo > max_interval)
            if not far.any():
                break
            for t in range(n):
                r = np.flatnonzero(far & (si == t))
                p[t][r] += 1
                ok[r[p[t][r] >= sizes[t]]] = False
                h[t][r] = topics[t][np.minimum(p[t][r], sizes[t] - 1)]
        else:
            ok &= _argmax(h)[0] - _argmin(h)[0] <= max_interval
    pt, pivot = _argmax(h)  # ties: the highest topic
    cs, si = _argmin(h)  # ties: the lowest topic
    # Dense steps: every row is computed and masked (``act``: still searching), which
    # costs less than gathering the active rows while most of them are.
    cand = [x.copy() for x in p]
    ce, end = pt.copy(), pt.copy()
    done = np.zeros(m, dtype=bool)
    act = ok.copy()
    for _ in range(_MAX_STEPS):
        if not act.any():
            break
        sel = [act & (si == t) for t in range(n)]
        for t in range(n):
            p[t] += sel[t]  # the earliest head is set aside
        fin = act & ((si == pivot) | ~_less(end - ce, pt - cs, act, k))
        done |= fin
        act &= ~fin
        for t in range(n):
            st = sel[t] & act
            act &= ~(st & (p[t] >= sizes[t]))  # the others reach the end of input: not here
            st &= act
            np.copyto(h[t], topics[t][np.minimum(p[t], sizes[t] - 1)], where=st)
            np.maximum(end, h[t], out=end)  # heads of inactive rows are <= their end
        start, si_now = _argmin(h)
        np.copyto(si, si_now, where=act)
        better = act & _less(end - ce, start - cs, act, k)
        for t in range(n):
            np.copyto(cand[t], p[t], where=better)
        np.copyto(cs, start, where=better)
        np.copyto(ce, end, where=better)
    read = [p[t] - (si == t) for t in range(n)]
    return done & ok, cand, read


def _less(d1: IntArray, d2: IntArray, act: BoolArray, k: tuple[int, int]) -> BoolArray:
    """:func:`scaled_less` on the rows of ``act`` (others: True, and decided cheaply);
    ``d1`` and ``d2`` are overwritten."""
    d1[~act] = 0
    d2[~act] = 1
    return scaled_less(d1, d2, k)


def _keys(cols: list[IntArray], radix: list[int]) -> IntArray:
    """Per row, the key of the fronts in ``cols`` (as :meth:`Memo.key`)."""
    out: IntArray = np.sum([c * r for c, r in zip(cols, radix, strict=True)], axis=0)
    return out


def _nearest(s: IntArray, x: IntArray) -> IntArray:
    """Per value of ``x``, the index of the message of ``s`` nearest to it (ties: earlier)."""
    j = np.searchsorted(s, x)
    j0, j1 = np.clip(j - 1, 0, s.size - 1), np.clip(j, 0, s.size - 1)
    out: IntArray = np.where(np.abs(s[j0] - x) <= np.abs(s[j1] - x), j0, j1)
    return out


def _guess(topics: Sequence[IntArray]) -> list[IntArray]:
    """Fronts the orbit likely passes through: one per message of the sparsest topic, just
    after the set likely to hold its predecessor (per topic, the message nearest to the
    middle of the messages nearest to the predecessor)."""
    sizes = [t.size for t in topics]
    a = int(np.argmin(sizes))
    sa = topics[a]
    near = [_nearest(s, sa) for s in topics]
    stamps = [s[i] for s, i in zip(topics, near, strict=True)]
    mid = np.min(stamps, axis=0) // 2 + np.max(stamps, axis=0) // 2
    fronts = []
    for t, s in enumerate(topics):
        f = (np.arange(sa.size, dtype=np.int64) if t == a else _nearest(s, mid)) + 1
        fronts.append(np.concatenate([[0], f[:-1]]).astype(np.int64))
    return fronts


def memo(
    topics: Sequence[IntArray],
    ranks: Sequence[IntArray],
    *,
    k: tuple[int, int],
    max_interval: int | None,
) -> Memo | None:
    """The table of searches for the sweep over the real messages of ``topics`` (sorted,
    non-empty), or None where keys would not fit in int64. ``ranks``: each message's
    position in arrival order."""
    n = len(topics)
    sizes = np.array([t.size for t in topics], dtype=np.int64)
    radix = [1] * n
    for t in range(n - 2, -1, -1):
        radix[t] = radix[t + 1] * (int(sizes[t + 1]) + 2)
    if radix[0] * (int(sizes[0]) + 2) >= 1 << 62:
        return None
    fronts = _guess(topics)
    ok, cand, read = _search(topics, fronts, k=k, max_interval=max_interval)
    found = [[f[ok] for f in fronts]], [[c[ok] for c in cand]], [[r[ok] for r in read]]
    # Where a set found does not lead to a guessed front, search from where it leads too.
    done = _keys([f[ok] for f in fronts], radix)
    nxt = [c[ok] + 1 for c in cand]
    want = _keys(nxt, radix)
    have = np.sort(done)
    at = np.minimum(np.searchsorted(have, want), max(have.size - 1, 0))
    new = have[at] != want if have.size else np.ones(want.size, dtype=bool)
    fronts = [f[new] for f in nxt]
    ok, cand, read = _search(topics, fronts, k=k, max_interval=max_interval)
    for part, cols in zip(found, (fronts, cand, read), strict=True):
        part.append([c[ok] for c in cols])
    fr, cd, rd = ([np.concatenate([x[t] for x in part]) for t in range(n)] for part in found)
    key = _keys(fr, radix)
    last = np.max([ranks[t][rd[t]] for t in range(n)], axis=0)
    rows = dict(zip(key.tolist(), range(key.size), strict=True))
    return Memo(
        rows=rows,
        sets=np.stack(cd, axis=1),
        seen=last,
        next_key=_keys([c + 1 for c in cd], radix).tolist(),
        radix=radix,
    )
