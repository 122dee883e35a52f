"""ApproximateTime on any number of topics with unbounded queues: an offline sweep.

The event reference (:class:`labeltools.sync.approximate.ApproximateTime`) spends most of
its time on bookkeeping that exists only because messages arrive one by one: queues,
messages set aside and put back, processing triggered by arrivals. With every message
known in advance and unbounded queues, the same policy is a walk over per-topic index
pointers: per set, the candidate search is a merge of the topics from their fronts, and a
published set moves every front past its message. :func:`sweep` is that walk. It returns
exactly what the reference fed in stamp order returns (the differential tests check it).

Arrival times matter in one place only: at the end of a topic's input, when the search
must be proved optimal with the inter-message lower bounds; there the sweep sees the
queues as they were when the reference ran that step. With three topics, the searches are
mostly looked up in a table computed ahead with numpy (:mod:`.approximate_memo`).

For bounded queues, :func:`unbounded` also records the arrival that publishes each set,
from which :func:`first_overflow` finds where a queue of the unbounded run may first hold
more than a given size (before that, the bounded policy publishes the same sets) and
:func:`last_cut` where the input can be cut so that the rest is matched on its own.
"""

# The hot loops compare and assign instead of calling max(): a call costs more here.
# ruff: noqa: PLR1730

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labeltools._typing import IntArray
from labeltools.sync.approximate_memo import Memo, memo
from labeltools.sync.approximate_params import WalkParams

__all__ = [
    "Unbounded",
    "arrival_ranks",
    "first_overflow",
    "last_cut",
    "overflow_share",
    "sweep",
    "unbounded",
]

#: Stamp of the messages a flush feeds in: later than any stamp by more than any duration.
_FAR = 1 << 200
#: With a table of searches, the walk reads stamps through views, until this many sets
#: were not in the table; then it converts them to lists.
_LISTS_AFTER = 512


def arrival_ranks(topics: Sequence[IntArray]) -> list[IntArray]:
    """Per topic, each message's position in the stamp-order merge (ties: lower topic)."""
    order = np.argsort(np.concatenate(topics), kind="stable")
    rank = np.empty(order.size, dtype=np.int64)
    rank[order] = np.arange(order.size, dtype=np.int64)
    ends = np.cumsum([s.size for s in topics])
    return np.split(rank, ends[:-1])


class _Ints:
    """An int64 array read as Python ints, each converted when read, and optionally one
    more item after it: cheaper than a list where few items are read."""

    __slots__ = ("_a", "_n", "_tail")

    def __init__(self, a: IntArray, tail: int | None = None) -> None:
        self._a, self._n, self._tail = a, a.size, tail

    def __len__(self) -> int:
        return self._n + (self._tail is not None)

    def __getitem__(self, i: int) -> int:
        if i < 0:
            i += len(self)
        if 0 <= i < self._n:
            return int(self._a[i])
        if i == self._n and self._tail is not None:
            return self._tail
        raise IndexError(i)

    def tolist(self) -> list[int]:
        """All items, as a list."""
        out: list[int] = self._a.tolist()
        if self._tail is not None:
            out.append(self._tail)
        return out


def _run(s: Sequence[int] | _Ints, q: int, size: int, m: int, thr: int) -> tuple[int, int]:
    """Heads of one topic set aside in turn from ``q`` on, while below ``m`` (the least
    other head), with the latest head unchanged: the last of those heads, and the first
    head of its stamp if that stamp exceeds ``thr`` (then a better candidate), else -1.

    Each head in turn is a better candidate iff it starts later than the current one by
    more than the (scaled, unchanged) growth of the end; once one is, the end is the
    candidate's, so the later ones are iff strictly later: the last one wins, as the
    first of its stamp. Returns ``(q, -1)`` if the run is just the head at ``q``.
    """
    e = bisect_left(s, m, q + 1, size)
    if e <= q + 1:
        return q, -1
    x = s[e - 1]
    return e - 1, (bisect_left(s, x, q, e) if x > thr else -1)


def _follow(memo: Memo, row: int, out: list[int], seen: int) -> tuple[int, int, int, int]:
    """Follow the table of searches from ``row`` while the fronts after each set are in
    it, appending the rows to ``out``; returns the fronts after the last set and the
    latest arrival read so far (``seen``)."""
    rows, nk = memo.rows, memo.next_key
    begin = len(out)
    nxt: int | None = row
    while nxt is not None:
        out.append(nxt)
        nxt = rows.get(nk[nxt])
    top = int(memo.seen[np.array(out[begin:], dtype=np.int64)].max())
    f0, f1, f2 = memo.sets[out[-1]].tolist()
    return f0 + 1, f1 + 1, f2 + 1, max(seen, top)


def _assemble(
    out: list[int], own: list[list[int]], own_seen: list[int], memo: Memo
) -> tuple[IntArray, list[int]]:
    """The published sets, from ``out`` (rows of the table, or ~(row of ``own``)), and
    per set the arrival that publishes it (the latest read by then; ``own_seen`` for
    ``own``)."""
    which = np.array(out, dtype=np.int64)
    sets = np.empty((which.size, len(own)), dtype=np.int64)
    seen = np.empty(which.size, dtype=np.int64)
    ours = which < 0
    sets[ours] = np.array(own, dtype=np.int64).T.reshape(-1, len(own))[~which[ours]]
    seen[ours] = np.array(own_seen, dtype=np.int64)[~which[ours]]
    if not ours.all():
        sets[~ours] = memo.sets[which[~ours]]
        seen[~ours] = memo.seen[which[~ours]]
    out_seen: list[int] = np.maximum.accumulate(seen).tolist() if seen.size else []
    return sets, out_seen


class _Sweep:
    """State of the walk: stamps, arrival ranks and the policy's constants."""

    def __init__(
        self,
        stamps: list[list[int]] | list[_Ints],
        ranks: list[list[int]] | list[_Ints],
        params: WalkParams,
    ) -> None:
        self.s = stamps
        self.ranks = ranks
        self.n = len(stamps)
        self.sizes = [len(s) for s in stamps]
        self.num, self.den = params.k
        self.max_interval = params.max_interval
        self.lower = params.lower
        self.seen = -1  # arrival rank of the latest message the reference has processed
        self.memo: Memo | None = None  # searches run ahead (approximate_memo)
        # Per set published, the latest arrival read by then: the arrival that publishes it.
        self.published: list[int] = []

    def as_lists(self) -> tuple[list[list[int]], list[list[int]]]:
        """Stamps and ranks as lists from now on (cheaper to read than views)."""
        self.s = [x if isinstance(x, list) else x.tolist() for x in self.s]
        self.ranks = [x if isinstance(x, list) else x.tolist() for x in self.ranks]
        return self.s, self.ranks

    def scaled(self, d: int) -> int:
        """``d * (1 + age_penalty)`` truncated toward zero, exactly (as the reference)."""
        p = d * self.num
        if self.den == 1:
            return p
        return p // self.den if p >= 0 else -(-p // self.den)

    def proved(self, p: list[int], pt: int, cs: int, ce: int) -> bool:
        """The virtual search at the end of some topic's input, with pointers ``p``.

        A queue counts as empty when its head arrives after the step that emptied the
        exhausted topic (rank > ``seen``); the reference never processes again after an
        unproved search there, since that topic stays empty.
        """
        n, s, sizes, ranks, lower = self.n, self.s, self.sizes, self.ranks, self.lower
        q = list(p)
        seen = self.seen
        while True:
            end_t = start_t = 0
            start_i = 0
            for i in range(n):
                qi = q[i]
                if qi < sizes[i] and ranks[i][qi] <= seen:
                    t = s[i][qi]
                else:
                    bound = s[i][qi - 1] + lower[i]
                    t = bound if bound > pt else pt
                if i == 0:
                    end_t = start_t = t
                    continue
                if t > end_t:
                    end_t = t
                if t < start_t:
                    start_t, start_i = t, i
            scaled = self.scaled(end_t - ce)
            if scaled >= pt - cs:
                return True
            if scaled < start_t - cs:
                return False
            q[start_i] += 1

    def run(self) -> list[list[int]]:
        """All published sets, oldest first, as per-topic index lists.

        The hot loop of the N-topic path. Per step only the head set aside changes, so
        the latest head is updated with it and only the earliest is searched again.
        """
        n, s, sizes, ranks = self.n, self.s, self.sizes, self.ranks
        num, den, mi = self.num, self.den, self.max_interval
        rest = range(1, n)
        front = [0] * n
        out: list[list[int]] = []
        seen = -1
        while True:
            # Forming a candidate: the latest head is the pivot (ties: highest topic).
            for t in range(n):
                if front[t] >= sizes[t]:
                    return out
            h = [s[t][front[t]] for t in range(n)]
            end_t = start_t = h[0]
            end_i = start_i = 0
            if ranks[0][front[0]] > seen:
                seen = ranks[0][front[0]]
            for t in rest:
                x = h[t]
                if x >= end_t:
                    end_t, end_i = x, t
                if x < start_t:
                    start_t, start_i = x, t
                r = ranks[t][front[t]]
                if r > seen:
                    seen = r
            if mi is not None and end_t - start_t > mi:
                front[start_i] += 1  # deleted: no set this wide is formed
                continue
            pivot, pt = end_i, end_t
            cand, cs, ce = front, start_t, end_t
            p = list(front)
            while True:
                i = start_i
                pi = p[i] + 1  # the earliest head is set aside
                p[i] = pi
                if i == pivot:
                    break  # every candidate for this pivot has been seen
                # end_t >= ce, so floor division truncates as the reference does.
                if (end_t - ce) * num // den >= pt - cs:
                    break  # any later candidate is wider than the pivot already makes it
                if pi >= sizes[i]:
                    self.seen = seen
                    if self.proved(p, pt, cs, ce):
                        break
                    return out  # waits for input that never comes
                x = h[i] = s[i][pi]
                if x > end_t:
                    end_t = x
                r = ranks[i][pi]
                if r > seen:
                    seen = r
                start_t, start_i = h[0], 0
                for t in rest:
                    if h[t] < start_t:
                        start_t, start_i = h[t], t
                if (end_t - ce) * num // den < start_t - cs:
                    cand, cs, ce = list(p), start_t, end_t  # a better candidate
            out.append(cand)
            self.published.append(seen)
            front = [c + 1 for c in cand]

    def run3(self) -> IntArray:
        """:meth:`run` for exactly three topics (the common case: two cameras and odometry),
        unrolled: the same steps in the same order, ties written out (the latest head is
        the highest topic among equals, the earliest the lowest)."""
        s0, s1, s2 = self.s
        r0, r1, r2 = self.ranks
        n0, n1, n2 = self.sizes
        num, den, mi = self.num, self.den, self.max_interval
        own: list[list[int]] = [[], [], []]  # the sets found here, per topic
        o0, o1, o2 = own
        out: list[int] = []  # published sets: rows of the memo's table, or ~(one of ours)
        f0 = f1 = f2 = misses = 0
        seen = -1
        memo = self.memo if self.memo is not None else Memo.empty(3)
        rows, (x0, x1, _) = memo.rows, memo.radix
        while f0 < n0 and f1 < n1 and f2 < n2:
            row = rows.get(f0 * x0 + f1 * x1 + f2)
            if row is not None:  # searches run ahead with numpy (approximate_memo)
                f0, f1, f2, seen = _follow(memo, row, out, seen)
                continue
            misses += 1
            if misses == _LISTS_AFTER and isinstance(s0, _Ints):  # many misses: lists
                (s0, s1, s2), (r0, r1, r2) = self.as_lists()
            h0, h1, h2 = s0[f0], s1[f1], s2[f2]
            r = max(r0[f0], r1[f1], r2[f2])
            if r > seen:
                seen = r
            if h2 >= h1 and h2 >= h0:
                pt, pivot = h2, 2
            elif h1 >= h0:
                pt, pivot = h1, 1
            else:
                pt, pivot = h0, 0
            if h1 < h0:
                start_t, si = (h2, 2) if h2 < h1 else (h1, 1)
            else:
                start_t, si = (h2, 2) if h2 < h0 else (h0, 0)
            if mi is not None and pt - start_t > mi:  # the earliest head is deleted
                f0, f1, f2 = f0 + (si == 0), f1 + (si == 1), f2 + (si == 2)
                continue
            c0, c1, c2, cs, ce, end_t = f0, f1, f2, start_t, pt, pt
            p0, p1, p2 = f0, f1, f2
            ended = False
            while True:
                if si == 0:
                    p0 += 1
                    if pivot == 0 or (end_t - ce) * num // den >= pt - cs:
                        break
                    if p0 >= n0:
                        ended = True
                        break
                    h0 = s0[p0]
                    if h0 < h1 and h0 < h2:  # still the earliest: maybe a run
                        q, c = _run(s0, p0, n0, min(h1, h2), cs + (end_t - ce) * num // den)
                        if q > p0:
                            p0, h0 = q, s0[q]
                            if c >= 0:
                                c0, c1, c2, cs, ce = c, p1, p2, h0, end_t
                            seen = max(seen, r0[q])
                            continue
                    elif h0 > end_t:
                        end_t = h0
                    if r0[p0] > seen:
                        seen = r0[p0]
                elif si == 1:
                    p1 += 1
                    if pivot == 1 or (end_t - ce) * num // den >= pt - cs:
                        break
                    if p1 >= n1:
                        ended = True
                        break
                    h1 = s1[p1]
                    if h1 < h0 and h1 < h2:  # still the earliest: maybe a run
                        q, c = _run(s1, p1, n1, min(h0, h2), cs + (end_t - ce) * num // den)
                        if q > p1:
                            p1, h1 = q, s1[q]
                            if c >= 0:
                                c1, c0, c2, cs, ce = c, p0, p2, h1, end_t
                            seen = max(seen, r1[q])
                            continue
                    elif h1 > end_t:
                        end_t = h1
                    if r1[p1] > seen:
                        seen = r1[p1]
                else:
                    p2 += 1
                    if pivot == 2 or (end_t - ce) * num // den >= pt - cs:
                        break
                    if p2 >= n2:
                        ended = True
                        break
                    h2 = s2[p2]
                    if h2 < h0 and h2 < h1:  # still the earliest: maybe a run
                        q, c = _run(s2, p2, n2, min(h0, h1), cs + (end_t - ce) * num // den)
                        if q > p2:
                            p2, h2 = q, s2[q]
                            if c >= 0:
                                c2, c0, c1, cs, ce = c, p0, p1, h2, end_t
                            seen = max(seen, r2[q])
                            continue
                    elif h2 > end_t:
                        end_t = h2
                    if r2[p2] > seen:
                        seen = r2[p2]
                if h1 < h0:
                    start_t, si = (h2, 2) if h2 < h1 else (h1, 1)
                else:
                    start_t, si = (h2, 2) if h2 < h0 else (h0, 0)
                if (end_t - ce) * num // den < start_t - cs:
                    c0, c1, c2, cs, ce = p0, p1, p2, start_t, end_t  # a better candidate
            if ended:  # some topic's input ended during the search
                self.seen = seen
                if not self.proved([p0, p1, p2], pt, cs, ce):
                    break  # waits for input that never comes
            out.append(~len(o0))
            o0.append(c0)
            o1.append(c1)
            o2.append(c2)
            self.published.append(seen)
            f0, f1, f2 = c0 + 1, c1 + 1, c2 + 1
        sets, self.published = _assemble(out, own, self.published, memo)
        return sets


def _sweep_all(
    topics: Sequence[IntArray], params: WalkParams
) -> tuple[IntArray, list[IntArray], IntArray]:
    """The sets of :func:`sweep`, those with a flush message (index = topic size) kept,
    each message's position in arrival order (:func:`arrival_ranks`) and per set the
    arrival that publishes it."""
    n, flush = len(topics), params.flush
    rank_arrays = arrival_ranks(topics)
    total = sum(t.size for t in topics)
    k, mi = params.k, params.max_interval
    table = memo(topics, rank_arrays, k=k, max_interval=mi) if n == 3 else None
    stamps: list[list[int]] | list[_Ints]
    ranks: list[list[int]] | list[_Ints]
    if table is not None:  # few items are read: views (flush: one late message per topic)
        stamps = [_Ints(t, _FAR if flush else None) for t in topics]
        ranks = [_Ints(r, total + t if flush else None) for t, r in enumerate(rank_arrays)]
    else:  # flush: one late message per topic, fed after every real one, in topic order
        stamps = [t.tolist() + ([_FAR] if flush else []) for t in topics]
        ranks = [r.tolist() + ([total + t] if flush else []) for t, r in enumerate(rank_arrays)]
    walk = _Sweep(stamps, ranks, params)
    walk.memo = table
    sets = walk.run3() if n == 3 else np.array(walk.run(), dtype=np.int64).reshape(-1, n)
    return sets, rank_arrays, np.array(walk.published, dtype=np.int64)


def _real(sets: IntArray, topics: Sequence[IntArray]) -> IntArray:
    """``sets`` without those holding a flush message."""
    out: IntArray = np.ascontiguousarray(
        sets[(sets < np.array([t.size for t in topics])).all(axis=1)]
    )
    return out


def sweep(topics: Sequence[IntArray], params: WalkParams) -> IntArray:
    """ApproximateTime on sorted, non-empty topics with unbounded queues (any number;
    ``params.queue_size`` is not read).

    Same result as the event reference fed in stamp order (ties: lower topic first), for
    stamps that respect the lower bounds ``params.lower``. With ``params.flush``, one
    infinitely late message is appended to each topic and sets that contain one are left
    out, as :meth:`ApproximateTime.flush` does.
    """
    sets, _, _ = _sweep_all(topics, params)
    return _real(sets, topics) if params.flush else sets


@dataclass(frozen=True)
class Unbounded:
    """What the queue-bound certificate needs of an unbounded sweep.

    ``sets``: as published, those with a flush message (index = topic size) kept.
    ``ranks``: per topic, each message's position in arrival order (with ``flush``, the
    flush message's too). ``by``: per set, an arrival position by which it is published
    at the latest (non-decreasing). ``real``: how many messages are real.
    """

    topics: Sequence[IntArray]
    sets: IntArray
    ranks: list[IntArray]
    by: IntArray
    real: int
    flush: bool

    @property
    def real_sets(self) -> IntArray:
        """The sets without those holding a flush message."""
        return _real(self.sets, self.topics) if self.flush else self.sets

    def held(self, t: int) -> IntArray:
        """Per arrival of topic t (in its order), how many of its messages its queue may
        hold at most just after: those after its member of the last set published by then.
        """
        last = np.searchsorted(self.by, self.ranks[t], side="right") - 1
        if not self.sets.size:
            gone: IntArray | int = 0
        else:
            gone = np.where(last >= 0, self.sets[np.maximum(last, 0), t] + 1, 0)
        out: IntArray = np.arange(1, self.ranks[t].size + 1, dtype=np.int64) - gone
        return out


def unbounded(topics: Sequence[IntArray], params: WalkParams) -> Unbounded:
    """The sweep on ``topics`` with what the queue-bound certificate needs of it
    (``params.queue_size`` is not read).

    A set is published on the arrival of the latest message the policy has read by the
    end of its search: the processing that ends the search runs on an arrival into an
    empty queue, whose message it reads (the sweep reads the same messages).
    """
    flush = params.flush
    sets, rank_arrays, by = _sweep_all(topics, params)
    total = sum(t.size for t in topics)
    ranks = [np.append(r, total + t) if flush else r for t, r in enumerate(rank_arrays)]
    return Unbounded(
        topics=topics,
        sets=sets,
        ranks=ranks,
        by=np.maximum.accumulate(by) if by.size else by,
        real=total,
        flush=flush,
    )


def first_overflow(run: Unbounded, queue_size: int) -> int | None:
    """The first arrival position after which a queue of the unbounded ``run`` may hold
    more than ``queue_size`` messages, or None. Up to there the policy with that queue
    size drops nothing and publishes what ``run`` publishes; with None, exactly
    ``run.real_sets``. Conservative (None is a proof)."""
    first: int | None = None
    for t in range(len(run.topics)):
        over = np.flatnonzero(run.held(t) > queue_size)
        if over.size and (first is None or int(run.ranks[t][over[0]]) < first):
            first = int(run.ranks[t][over[0]])
    return first


def overflow_share(run: Unbounded, queue_size: int, *, before: int) -> float:
    """The share of the arrivals before ``before`` after which a queue of ``run`` may
    hold more than ``queue_size`` messages: how densely the bound binds."""
    n_over = sum(
        int(np.count_nonzero((run.held(t) > queue_size) & (run.ranks[t] < before)))
        for t in range(len(run.topics))
    )
    return n_over / max(before, 1)


def last_cut(run: Unbounded, before: int) -> int | None:
    """The last set published (at the latest) before arrival ``before`` after which the
    input can be cut, or None.

    Set s qualifies when, by the arrival that publishes it at the latest, no message of
    some topic after its member has arrived: then no search is under way (that queue is
    empty), a state a new policy reaches by being fed the messages after the set's, so
    the rest can be matched on its own (before the first possible overflow nothing was
    dropped).
    """
    sets, by = run.sets, run.by
    ok = (by < min(before, run.real)) & (sets < np.array([t.size for t in run.topics])).all(1)
    empty = np.zeros(by.size, dtype=bool)
    for t in range(len(run.topics)):
        empty |= np.searchsorted(run.ranks[t], by, side="right") == sets[:, t] + 1
    idx = np.flatnonzero(ok & empty)
    return int(idx[-1]) if idx.size else None
