"""ApproximateTime with bounded queues, any number of topics: the queues as index windows.

The event reference (:class:`labeltools.sync.approximate.ApproximateTime`) keeps one deque
per topic and a list of the messages set aside during a candidate search. Fed whole sorted
arrays, every one of those is a contiguous run of a topic's messages, so the state is three
indices per topic: ``lo`` (the oldest message still held, set-aside ones included), ``p``
(the head of the deque; ``[lo, p)`` is set aside) and ``hi`` (how many have arrived).
Setting a head aside advances ``p``, putting everything back sets ``p = lo``, dropping the
oldest message advances ``lo``.

Most arrivals change nothing but ``hi`` (and ``lo``, when a full queue drops its oldest
message with no search under way). :func:`bounded` jumps from one arrival that makes the
policy work to the next: the one that makes the last empty queue non-empty, the one that
feeds the queue an interrupted search waits on, or the one that overflows a queue during a
search. There it runs the reference's processing step on the windows. It returns exactly
what the reference fed in stamp order returns (ties: lower topic first), for stamps that
respect the lower bounds; the differential tests hold it to that. :func:`bounded_pair` is
the same walk for two topics, unrolled, and
:func:`labeltools.sync.approximate_bounded3.bounded3` for three.

One shortcut: while the earliest head's topic has further heads below every other head,
the reference sets them aside one after another with the latest head unchanged; each one
is a better candidate iff it starts later than the candidate by more than the (scaled,
unchanged) growth of the end, and once one is, the end is the candidate's, so each later
one is iff it starts strictly later. Such a run is one step here (two bisections): the
last head of the run, taken at the first message of its stamp, if it passes the test.
"""

# The hot loops compare and assign instead of calling max(): a call costs more here.
# ruff: noqa: PLR1730

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from labeltools._typing import IntArray
from labeltools.sync.approximate_params import WalkParams
from labeltools.sync.approximate_sweep import arrival_ranks

__all__ = ["arrived_before", "bounded", "bounded_pair"]

#: Stamp of the messages a flush feeds in (as the reference's): infinitely late.
_FAR = 1 << 200


def arrived_before(topics: Sequence[IntArray], flush: bool) -> list[list[list[int]]]:
    """``before[t][u][k]``: how many messages of topic u arrive before message k of
    topic t (equal stamps: lower topic first); with ``flush``, for the late messages too
    (one per topic after the input, in topic order). ``before[t][t]`` is empty."""
    out: list[list[list[int]]] = []
    for t, st in enumerate(topics):
        row: list[list[int]] = []
        for u, su in enumerate(topics):
            if u == t:
                row.append([])
                continue
            cnt = np.searchsorted(su, st, side="right" if u < t else "left").tolist()
            if flush:
                cnt.append(su.size + (u < t))
            row.append(cnt)
        out.append(row)
    return out


class _Windows:
    """The reference's state as index windows, and its processing step on them."""

    def __init__(self, stamps: list[list[int]], params: WalkParams) -> None:
        n = len(stamps)
        self.s = stamps
        self.n = n
        self.qs = params.bound()
        self.num, den = params.k
        self.shift = den.bit_length() - 1  # den is a power of two (the ratio of a double)
        self.mi = _FAR << 1 if params.max_interval is None else params.max_interval
        self.lower = params.lower
        self.lo = [0] * n
        self.p = [0] * n
        self.hi = [0] * n
        self.dropped = [False] * n  # "has dropped" of the reference
        self.pivot = -1  # -1: no candidate search under way
        self.pt = self.cs = self.ce = 0
        self.cand: list[int] = []
        self.out: list[list[int]] = []

    def process(self) -> None:
        """The reference's processing loop, while every deque is non-empty; the hot loop
        of the N-topic path. Runs of steps that set aside heads of one topic below every
        other head go in one step (see the module docstring)."""
        n, s, lo, p, hi, dropped = self.n, self.s, self.lo, self.p, self.hi, self.dropped
        mi, num, sh = self.mi, self.num, self.shift
        pivot, pt, cs, ce, cand = self.pivot, self.pt, self.cs, self.ce, self.cand
        rest = range(1, n)
        while True:
            for t in range(n):
                if p[t] >= hi[t]:
                    self.pivot, self.pt, self.cs, self.ce, self.cand = pivot, pt, cs, ce, cand
                    return
            h = [s[t][p[t]] for t in range(n)]
            while True:
                end_t = start_t = h[0]
                end_i = start_i = 0
                for t in rest:
                    x = h[t]
                    if x >= end_t:  # ties: the latest head is the highest topic index
                        end_t, end_i = x, t
                    if x < start_t:  # ties: the earliest head is the lowest topic index
                        start_t, start_i = x, t
                if True in dropped:
                    d = dropped[end_i]
                    dropped[:] = [False] * n
                    dropped[end_i] = d
                if pivot < 0:
                    if end_t - start_t > mi or dropped[end_i]:
                        lo[start_i] = q = p[start_i] + 1  # deleted
                        p[start_i] = q
                        if q >= hi[start_i]:
                            break
                        h[start_i] = s[start_i][q]
                        continue
                    cand = list(p)
                    lo[:] = p  # a new candidate: what was set aside is gone
                    cs, ce, pivot, pt = start_t, end_t, end_i, end_t
                elif (end_t - ce) * num >> sh < start_t - cs:
                    cand = list(p)  # a better candidate: keep the pivot
                    lo[:] = p
                    cs, ce = start_t, end_t
                p[start_i] = q = p[start_i] + 1  # the earliest head is set aside
                if start_i == pivot or (end_t - ce) * num >> sh >= pt - cs:
                    break  # published below
                if q >= hi[start_i]:
                    self.pivot, self.pt, self.cs, self.ce, self.cand = pivot, pt, cs, ce, cand
                    if not self.proved():
                        return  # waits for topic start_i
                    break
                x = h[start_i] = s[start_i][q]
                if x > end_t:
                    continue
                m = _FAR
                for t in range(n):
                    if t != start_i and h[t] < m:
                        m = h[t]
                if x < m:  # maybe a run of heads of this topic, each the earliest in turn
                    si = s[start_i]
                    e = bisect_left(si, m, q + 1, hi[start_i])
                    if e > q + 1:
                        x = h[start_i] = si[e - 1]
                        if (end_t - ce) * num >> sh < x - cs:
                            cand = list(p)
                            cand[start_i] = bisect_left(si, x, q, e)
                            lo[:] = cand
                            cs, ce = x, end_t
                        p[start_i] = e - 1
            if pivot >= 0:  # publish: every queue restarts after the set
                self.out.append(cand)
                lo[:] = p[:] = [c + 1 for c in cand]
                pivot = -1

    def proved(self) -> bool:
        """The reference's virtual search: is the candidate optimal, by the lower bounds
        of the empty queues? Works on a copy of the heads (the reference undoes its moves)."""
        n, s, hi, lower = self.n, self.s, self.hi, self.lower
        pt, cs, ce = self.pt, self.cs, self.ce
        q = list(self.p)
        while True:
            end_t = start_t = 0
            start_i = 0
            for i in range(n):
                qi = q[i]
                if qi < hi[i]:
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
            scaled = (end_t - ce) * self.num >> self.shift
            if scaled >= pt - cs:
                return True
            if scaled < start_t - cs:
                return False
            q[start_i] += 1

    def run(
        self, ranks: list[list[int]], before: list[list[list[int]]], *, least: int, real: int
    ) -> list[int] | None:
        """Feed every message in arrival order, jumping between the arrivals that matter;
        the sets go to :attr:`out`. Returns None at the end of input, or, once ``least``
        messages arrived (-1: never), the first point where a new policy could take over
        (no search, nothing dropped, a queue empty; ``real``: how many messages are not
        the flush's): per topic, the first message still held."""
        n, qs, s = self.n, self.qs, self.s
        sizes = [len(x) for x in s]
        hi, dropped = self.hi, self.dropped
        while True:
            lo, p = self.lo, self.p
            at = e = -1
            if self.pivot < 0:
                if least >= 0 and least <= sum(hi) <= real and True not in dropped:
                    return list(p)
                # Queues fill (dropping their oldest when full) until the last empty one
                # gets a message; that arrival starts the processing.
                for t in range(n):
                    if p[t] >= hi[t]:
                        if hi[t] >= sizes[t]:
                            return None  # that queue stays empty
                        if ranks[t][hi[t]] > at:
                            at, e = ranks[t][hi[t]], t
                over = -1
            else:
                # The search waits for the one empty queue; it goes on when that topic's
                # next message arrives, unless another queue overflows first (counting
                # its messages set aside).
                w = next(t for t in range(n) if p[t] >= hi[t])
                if hi[w] < sizes[w]:
                    at, e = ranks[w][hi[w]], w
                over = -1
                for t in range(n):
                    if t != w and lo[t] + qs < sizes[t] and (at < 0 or ranks[t][lo[t] + qs] < at):
                        at, e, over = ranks[t][lo[t] + qs], t, t
                if at < 0:
                    return None  # no more input
            k = hi[e] if over < 0 else lo[e] + qs
            row = before[e]
            for t in range(n):
                hi[t] = k + 1 if t == e else row[t][k]
            if self.pivot < 0:
                for t in range(n):
                    if hi[t] - lo[t] > qs:
                        lo[t] = p[t] = hi[t] - qs
                        dropped[t] = True
                self.process()
                continue
            if over < 0:
                self.process()
                if hi[e] - self.lo[e] <= qs:
                    continue
            self.overflow(e)

    def overflow(self, t: int) -> None:
        """Topic t holds one message too many: everything set aside is put back, its
        oldest message dropped and, if a search was under way, processing starts over."""
        lo = self.lo
        lo[t] += 1
        self.p[:] = lo
        self.dropped[t] = True
        if self.pivot >= 0:
            self.pivot = -1
            self.process()


@dataclass
class _Pair:
    """Inputs and constants of :func:`_pair_run` (two topics, A and B)."""

    a: list[int]  # stamps (with the flush message, if any)
    b: list[int]
    m_a: list[int]  # m_a[i]: how many B messages arrive before a[i]
    m_b: list[int]  # m_b[j]: how many A messages arrive before b[j]
    real: int  # how many of the messages are real (not the flush's)
    qs: int
    num: int
    shift: int  # 1 + age_penalty = num / 2**shift
    mi: int  # max_interval (huge for none)
    lower: tuple[int, ...]  # per topic (two)
    least: int  # cut the input once this many messages have arrived (-1: never)


def _pair_run(c: _Pair) -> tuple[list[int], list[int], tuple[int, int] | None]:
    """The window walk for two topics, unrolled: the documented hot loop of the path.

    State: A's window ``la <= pa <= ha``, B's, the drop flags, the pivot topic (-1: no
    search) and the candidate. The inner loop is the reference's processing step; the
    outer one finds the next arrival that matters. Returns the published sets and, if
    ``least`` messages arrived and then a new policy could take over (no search, nothing
    dropped, a queue empty), where: per topic, the first message still held.
    """
    a, b, m_a, m_b, qs, num, sh, mi = c.a, c.b, c.m_a, c.m_b, c.qs, c.num, c.shift, c.mi
    na, nb, least, (low_a, low_b) = len(a), len(b), c.least, c.lower
    la = pa = ha = lb = pb = hb = 0
    da = db = False
    pivot = check = -1  # check: the topic whose arrival resumed a search
    pt = cs = ce = ca = cb = 0
    out_a: list[int] = []
    out_b: list[int] = []
    while True:
        while pa < ha and pb < hb:
            x, y = a[pa], b[pb]
            if pivot < 0:  # a new search; its first run of steps in one go (module docstring)
                if y >= x:  # B is the latest head (ties: B): the pivot, unless dropped
                    da = False
                    if db or y - x > mi:
                        pa = la = pa + 1  # deleted
                        continue
                    e = bisect_left(a, y, pa, ha)
                    if e < ha and a[e] == y:
                        ca, cb = e, pb  # as wide as it gets: published at once
                    else:
                        ca = la = bisect_left(a, a[e - 1], pa, e)
                        cb, lb, cs, ce, pivot, pt, pa = pb, pb, a[ca], y, 1, y, e
                        if pa < ha:
                            continue
                        v = a[pa - 1] + low_a  # A is empty: the virtual search
                        if ((v if v > pt else pt) - ce) * num >> sh < pt - cs:
                            break
                else:
                    db = False
                    if da or x - y > mi:
                        pb = lb = pb + 1
                        continue
                    e = bisect_left(b, x, pb, hb)
                    cb = lb = bisect_left(b, b[e - 1], pb, e)
                    ca, la, cs, ce, pivot, pt, pb = pa, pa, b[cb], x, 0, x, e
                    if pb < hb:
                        continue
                    v = b[pb - 1] + low_b
                    if ((v if v > pt else pt) - ce) * num >> sh < pt - cs:
                        break
            elif y >= x:  # B is the latest head (ties: B), A the earliest
                da = False
                if (y - ce) * num >> sh < x - cs:
                    ca, cb, la, lb, cs, ce = pa, pb, pa, pb, x, y  # a better candidate
                pa += 1
                if pivot == 1 and (y - ce) * num >> sh < pt - cs:
                    if pa < ha:
                        continue
                    v = a[pa - 1] + low_a
                    if ((v if v > pt else pt) - ce) * num >> sh < pt - cs:
                        break
            else:  # A is the latest head, B the earliest
                db = False
                if (x - ce) * num >> sh < y - cs:
                    ca, cb, la, lb, cs, ce = pa, pb, pa, pb, y, x
                pb += 1
                if pivot == 0 and (x - ce) * num >> sh < pt - cs:
                    if pb < hb:
                        continue
                    v = b[pb - 1] + low_b
                    if ((v if v > pt else pt) - ce) * num >> sh < pt - cs:
                        break
            out_a.append(ca)  # publish: both queues restart after the set
            out_b.append(cb)
            la, pa, lb, pb, pivot = ca + 1, ca + 1, cb + 1, cb + 1, -1
        if check >= 0:  # the queue of the arrival that resumed the search may overflow
            over, check = check, -1
            if (ha - la if over == 0 else hb - lb) > qs:
                pa, pb = la, lb  # put back what was set aside, drop the oldest
                if over == 0:
                    la, pa, da = la + 1, la + 1, True
                else:
                    lb, pb, db = lb + 1, lb + 1, True
                if pivot >= 0:
                    pivot = -1
                    continue
        if pivot < 0:  # the next arrival into an empty queue, once none is empty
            if least >= 0 and ha + hb >= least and not (da or db) and ha + hb <= c.real:
                return out_a, out_b, (pa, pb)
            if (ha >= na) if pa >= ha else (hb >= nb):
                break  # the empty queue stays empty
            # If both are empty, the later of their next messages.
            if pa >= ha and (pb < hb or hb >= nb or m_a[ha] > hb):
                hb, ha = m_a[ha], ha + 1  # B's queue fills meanwhile, dropping when full
                if hb - lb > qs:
                    lb, pb, db = hb - qs, hb - qs, True
            else:
                ha, hb = m_b[hb], hb + 1
                if ha - la > qs:
                    la, pa, da = ha - qs, ha - qs, True
        elif pivot == 1:  # waits for A, unless B's queue overflows first
            if ha < na and (lb + qs >= nb or m_a[ha] <= lb + qs):
                hb, ha, check = m_a[ha], ha + 1, 0
            elif lb + qs < nb:  # put back what was set aside, drop B's oldest
                ha, hb = m_b[lb + qs], lb + qs + 1
                pa, lb, pb, pivot, db = la, lb + 1, lb + 1, -1, True
            else:
                break
        elif hb < nb and (la + qs >= na or m_b[hb] <= la + qs):
            ha, hb, check = m_b[hb], hb + 1, 1
        elif la + qs < na:
            hb, ha = m_a[la + qs], la + qs + 1
            pb, la, pa, pivot, da = lb, la + 1, la + 1, -1, True
        else:
            break
    return out_a, out_b, None


def bounded(
    topics: Sequence[IntArray], params: WalkParams, *, least: int = -1
) -> tuple[IntArray, list[int] | None]:
    """ApproximateTime on sorted, non-empty topics with a bounded queue (any number).

    Same result as the event reference fed in stamp order (ties: lower topic first), for
    stamps that respect the lower bounds ``params.lower`` (``params.queue_size`` must not
    be None). With ``params.flush``, one infinitely late message is fed to each topic
    after the input, in topic order, and sets that contain one are left out, as
    :meth:`ApproximateTime.flush` does. With ``least >= 0``, stops at the first point,
    once ``least`` messages have arrived, where a new policy fed the messages from there
    on would publish what this one publishes, and returns it (per topic, the index of
    the first message still held) as the second value; None: matched to the end.
    """
    flush = params.flush
    n = len(topics)
    stamps = [t.tolist() for t in topics]
    ranks = [r.tolist() for r in arrival_ranks(topics)]
    real = sum(len(r) for r in ranks)
    if flush:
        for t in range(n):
            stamps[t].append(_FAR)
            ranks[t].append(real + t)
    w = _Windows(stamps, params)
    cut = w.run(ranks, arrived_before(topics, flush), least=least, real=real)
    sets = np.array(w.out, dtype=np.int64).reshape(-1, n)
    if flush and cut is None:
        sets = sets[(sets < np.array([t.size for t in topics])).all(axis=1)]
    out: IntArray = np.ascontiguousarray(sets)
    return out, cut


def bounded_pair(
    a: IntArray, b: IntArray, params: WalkParams, *, least: int = -1
) -> tuple[IntArray, tuple[int, int] | None]:
    """:func:`bounded` for two topics, through the unrolled walk :func:`_pair_run`.

    With ``least >= 0``, stops at the first point, once ``least`` messages have arrived,
    where a new policy fed the messages from there on would publish what this one
    publishes (as :meth:`ApproximateTime._cut`), and returns it as the second value
    (per topic, the index of the first message still held); None: matched to the end
    (and flushed, with ``params.flush``).
    """
    flush, max_interval = params.flush, params.max_interval
    num, den = params.k
    shift = den.bit_length() - 1
    if den != 1 << shift:  # the ratio of a double always has a power-of-two denominator
        raise ValueError(f"1 + age_penalty = {num}/{den}: not a dyadic ratio")
    m_a = np.searchsorted(b, a, side="left")  # equal stamps: A arrives first
    m_b = np.searchsorted(a, b, side="right")
    c = _Pair(
        a=a.tolist(),
        b=b.tolist(),
        m_a=m_a.tolist(),
        m_b=m_b.tolist(),
        real=a.size + b.size,
        qs=params.bound(),
        num=num,
        shift=shift,
        mi=_FAR << 1 if max_interval is None else max_interval,
        lower=params.lower,
        least=least,
    )
    if flush:  # A's late message arrives after every real one, then B's
        c.a.append(_FAR)
        c.m_a.append(b.size)
        c.b.append(_FAR)
        c.m_b.append(a.size + 1)
    out_a, out_b, cut = _pair_run(c)
    sets = np.array([out_a, out_b], dtype=np.int64).T.reshape(-1, 2)
    if flush and cut is None:
        sets = sets[(sets[:, 0] < a.size) & (sets[:, 1] < b.size)]
    return np.ascontiguousarray(sets), cut
