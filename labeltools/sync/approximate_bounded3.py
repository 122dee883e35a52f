"""ApproximateTime with bounded queues on exactly three topics: the window walk, unrolled.

:func:`labeltools.sync.approximate_bounded.bounded` walks the queues of any number of
topics as index windows (``lo <= p <= hi`` per topic: the oldest message still held, the
head of the deque, how many have arrived) and jumps from one arrival that makes the
policy work to the next. :func:`bounded3` is the same walk for three topics (two cameras
and odometry), with every per-topic list written out as three scalars and every loop
over the topics unrolled: the same steps in the same order, ties written out (the latest
head is the highest topic among equals, the earliest the lowest), and the same shortcut
for a run of heads of one topic below every other head (see that module's docstring).

Invariants, as in the N-topic walk: with no search under way, ``lo == p`` on every topic;
during a search, exactly one queue is empty (``p == hi``) whenever the walk waits for an
arrival, and ``[lo, p)`` is what the search set aside. It returns exactly what the event
reference (:class:`labeltools.sync.approximate.ApproximateTime`) fed in stamp order
returns (ties: lower topic first), for stamps that respect the lower bounds; the
differential tests in ``tests/test_approximate_bounded3.py`` compare it with the
reference and with the N-topic walk on randomized streams.
"""

# The hot loops compare and assign instead of calling max(): a call costs more here.
# ruff: noqa: PLR1730

from __future__ import annotations

from bisect import bisect_left
from collections.abc import Sequence
from typing import NamedTuple, TypeAlias

import numpy as np

from labeltools._typing import IntArray
from labeltools.sync.approximate_bounded import arrived_before, bounded
from labeltools.sync.approximate_params import WalkParams

__all__ = ["bounded3", "window_walk"]

#: Stamp of the messages a flush feeds in (as the reference's): infinitely late.
_FAR = 1 << 200


class _Const(NamedTuple):
    """What the walk reads but never changes (the stamps, with the flush's if any), and
    the lists the published sets go to (per topic)."""

    s0: list[int]
    s1: list[int]
    s2: list[int]
    mi: int  # max_interval (huge for none)
    num: int  # 1 + age_penalty = num / 2**sh
    sh: int
    l0: int  # the lower bounds
    l1: int
    l2: int
    o0: list[int]
    o1: list[int]
    o2: list[int]


#: What :func:`_process` changes: per topic ``lo``, then ``p``, then the drop flags; the
#: pivot topic (-1: no search), its stamp, the candidate's start and end, the candidate.
_State: TypeAlias = tuple[
    int, int, int, int, int, int, bool, bool, bool, int, int, int, int, int, int, int
]
#: The state before the first arrival.
_START: _State = (0, 0, 0, 0, 0, 0, False, False, False, -1, 0, 0, 0, 0, 0, 0)


def _skip(s: list[int], q: int, hi: int, m: int, thr: int) -> tuple[int, int]:
    """The run of heads of one topic set aside in turn from ``q`` on, while below ``m``
    (the least other head), the latest head unchanged: the last head of the run, and the
    first message of its stamp if that stamp exceeds ``thr`` (then it is a better
    candidate), else -1 (module docstring of the N-topic walk). ``(q, -1)``: no run."""
    e = bisect_left(s, m, q + 1, hi)
    if e <= q + 1:
        return q, -1
    x = s[e - 1]
    return e - 1, (bisect_left(s, x, q, e) if x > thr else -1)


def _process(c: _Const, st: _State, hi0: int, hi1: int, hi2: int, over: int) -> _State:
    """The reference's processing loop on state ``st``, while every deque is non-empty
    (the N-topic walk's ``process``, unrolled): the state after it. With ``over >= 0``,
    that topic's queue first holds one message too many: everything set aside is put
    back, its oldest message dropped and, if a search was under way, processing restarts.
    """
    s0, s1, s2, mi, num, sh, _, _, _, o0, o1, o2 = c
    lo0, lo1, lo2, p0, p1, p2, d0, d1, d2, pivot, pt, cs, ce, c0, c1, c2 = st
    if over >= 0:
        if over == 0:
            lo0, d0 = lo0 + 1, True
        elif over == 1:
            lo1, d1 = lo1 + 1, True
        else:
            lo2, d2 = lo2 + 1, True
        p0, p1, p2 = lo0, lo1, lo2
        if pivot < 0:
            return lo0, lo1, lo2, p0, p1, p2, d0, d1, d2, pivot, pt, cs, ce, c0, c1, c2
        pivot = -1
    while p0 < hi0 and p1 < hi1 and p2 < hi2:
        h0, h1, h2 = s0[p0], s1[p1], s2[p2]
        waits = False
        while True:
            if h2 >= h1 and h2 >= h0:
                end_t, end_i = h2, 2
            elif h1 >= h0:
                end_t, end_i = h1, 1
            else:
                end_t, end_i = h0, 0
            if h1 < h0:
                if h2 < h1:
                    start_t, si = h2, 2
                else:
                    start_t, si = h1, 1
            elif h2 < h0:
                start_t, si = h2, 2
            else:
                start_t, si = h0, 0
            if d0 or d1 or d2:  # only the latest head's topic keeps its flag
                d0, d1, d2 = d0 and end_i == 0, d1 and end_i == 1, d2 and end_i == 2
            if pivot < 0:
                if end_t - start_t > mi or d0 or d1 or d2:  # deleted
                    if si == 0:
                        lo0 = p0 = p0 + 1
                        if p0 >= hi0:
                            break
                        h0 = s0[p0]
                    elif si == 1:
                        lo1 = p1 = p1 + 1
                        if p1 >= hi1:
                            break
                        h1 = s1[p1]
                    else:
                        lo2 = p2 = p2 + 1
                        if p2 >= hi2:
                            break
                        h2 = s2[p2]
                    continue
                cs, ce, pivot, pt, grown = start_t, end_t, end_i, end_t, 0
                c0, c1, c2 = lo0, lo1, lo2 = p0, p1, p2  # a new candidate
            else:
                # How much wider the scaled end grew: 0 for a better candidate (kept,
                # with the pivot); then the earliest head is set aside.
                grown = (end_t - ce) * num >> sh
                if grown < start_t - cs:
                    cs, ce, grown = start_t, end_t, 0
                    c0, c1, c2 = lo0, lo1, lo2 = p0, p1, p2
            if si == 0:
                p0 += 1
                if pivot == 0 or grown >= pt - cs or p0 >= hi0:
                    waits = p0 >= hi0 and pivot != 0 and grown < pt - cs
                    break
                h0 = s0[p0]
                if h0 < h1 and h0 < h2:  # maybe a run of heads of this topic
                    q, f = _skip(s0, p0, hi0, h1 if h1 < h2 else h2, cs + grown)
                    if q > p0:
                        p0, h0 = q, s0[q]
                        if f >= 0:
                            cs, ce = h0, end_t
                            c0, c1, c2 = lo0, lo1, lo2 = f, p1, p2
            elif si == 1:
                p1 += 1
                if pivot == 1 or grown >= pt - cs or p1 >= hi1:
                    waits = p1 >= hi1 and pivot != 1 and grown < pt - cs
                    break
                h1 = s1[p1]
                if h1 < h0 and h1 < h2:
                    q, f = _skip(s1, p1, hi1, h0 if h0 < h2 else h2, cs + grown)
                    if q > p1:
                        p1, h1 = q, s1[q]
                        if f >= 0:
                            cs, ce = h1, end_t
                            c0, c1, c2 = lo0, lo1, lo2 = p0, f, p2
            else:
                p2 += 1
                if pivot == 2 or grown >= pt - cs or p2 >= hi2:
                    waits = p2 >= hi2 and pivot != 2 and grown < pt - cs
                    break
                h2 = s2[p2]
                if h2 < h0 and h2 < h1:
                    q, f = _skip(s2, p2, hi2, h0 if h0 < h1 else h1, cs + grown)
                    if q > p2:
                        p2, h2 = q, s2[q]
                        if f >= 0:
                            cs, ce = h2, end_t
                            c0, c1, c2 = lo0, lo1, lo2 = p0, p1, f
        if waits and not _proved(c, p0, p1, p2, hi0, hi1, hi2, pt, cs, ce):
            break  # waits for the empty topic
        if pivot >= 0:  # publish: every queue restarts after the set
            o0.append(c0)
            o1.append(c1)
            o2.append(c2)
            lo0 = p0 = c0 + 1
            lo1 = p1 = c1 + 1
            lo2 = p2 = c2 + 1
            pivot = -1
    return lo0, lo1, lo2, p0, p1, p2, d0, d1, d2, pivot, pt, cs, ce, c0, c1, c2


def _proved(
    c: _Const, q0: int, q1: int, q2: int, hi0: int, hi1: int, hi2: int, pt: int, cs: int, ce: int
) -> bool:
    """The reference's virtual search from heads ``q``: is the candidate optimal, by the
    lower bounds of the empty queues? (It works on copies of the heads.)"""
    s0, s1, s2, _, num, sh, l0, l1, l2, _, _, _ = c
    while True:
        if q0 < hi0:
            t0 = s0[q0]
        else:
            t0 = s0[q0 - 1] + l0
            if t0 < pt:
                t0 = pt
        if q1 < hi1:
            t1 = s1[q1]
        else:
            t1 = s1[q1 - 1] + l1
            if t1 < pt:
                t1 = pt
        if q2 < hi2:
            t2 = s2[q2]
        else:
            t2 = s2[q2 - 1] + l2
            if t2 < pt:
                t2 = pt
        end_t = t0
        if t1 > end_t:
            end_t = t1
        if t2 > end_t:
            end_t = t2
        scaled = (end_t - ce) * num >> sh
        if scaled >= pt - cs:
            return True
        if t1 < t0:
            if t2 < t1:
                if scaled < t2 - cs:
                    return False
                q2 += 1
            else:
                if scaled < t1 - cs:
                    return False
                q1 += 1
        elif t2 < t0:
            if scaled < t2 - cs:
                return False
            q2 += 1
        else:
            if scaled < t0 - cs:
                return False
            q0 += 1


def _run(
    c: _Const, before: list[list[list[int]]], qs: int, least: int, real: int
) -> list[int] | None:
    """Feed every message in arrival order, jumping between the arrivals that matter (the
    N-topic walk's ``run``, unrolled). Returns None at the end of input, or, once
    ``least`` messages arrived (-1: never), the first point where a new policy could take
    over (no search, nothing dropped, a queue empty; ``real``: how many messages are not
    the flush's): per topic, the first message still held.

    Arrival order is stamp order, equal stamps lower topic first, so the walk compares
    stamps (``>=`` against a lower topic's, ``<`` against a higher one's); ``before`` (as
    :func:`~labeltools.sync.approximate_bounded.arrived_before`) tells how many messages
    of each topic have arrived by then.
    """
    s0, s1, s2 = c.s0, c.s1, c.s2
    n0, n1, n2 = len(s0), len(s1), len(s2)
    (_, b01, b02), (b10, _, b12), (b20, b21, _) = before
    hi0 = hi1 = hi2 = 0
    st = _START
    while True:
        lo0, lo1, lo2, p0, p1, p2, d0, d1, d2, pivot, pt, cs, ce, c0, c1, c2 = st
        at = e = over = -1
        if pivot < 0:  # no search: lo == p
            if least >= 0 and least <= hi0 + hi1 + hi2 <= real and not (d0 or d1 or d2):
                return [p0, p1, p2]
            # Queues fill (dropping their oldest when full) until the last empty one gets
            # a message; that arrival starts the processing.
            if p0 >= hi0:
                if hi0 >= n0:
                    return None  # that queue stays empty
                at, e = s0[hi0], 0
            if p1 >= hi1:
                if hi1 >= n1:
                    return None
                if e < 0 or s1[hi1] >= at:
                    at, e = s1[hi1], 1
            if p2 >= hi2:
                if hi2 >= n2:
                    return None
                if e < 0 or s2[hi2] >= at:
                    at, e = s2[hi2], 2
        else:
            # The search waits for the one empty queue; it goes on when that topic's next
            # message arrives, unless another queue overflows first (counting its
            # messages set aside).
            if p0 >= hi0:
                if hi0 < n0:
                    at, e = s0[hi0], 0
            elif lo0 + qs < n0:
                at, e, over = s0[lo0 + qs], 0, 0
            if p1 >= hi1:
                if hi1 < n1 and (e < 0 or s1[hi1] < at):
                    at, e, over = s1[hi1], 1, -1
            elif lo1 + qs < n1 and (e < 0 or s1[lo1 + qs] < at):
                at, e, over = s1[lo1 + qs], 1, 1
            if p2 >= hi2:
                if hi2 < n2 and (e < 0 or s2[hi2] < at):
                    at, e, over = s2[hi2], 2, -1
            elif lo2 + qs < n2 and (e < 0 or s2[lo2 + qs] < at):
                at, e, over = s2[lo2 + qs], 2, 2
            if e < 0:
                return None  # no more input
        if e == 0:
            x = hi0 if over < 0 else lo0 + qs
            hi0, hi1, hi2 = x + 1, b01[x], b02[x]
        elif e == 1:
            x = hi1 if over < 0 else lo1 + qs
            hi0, hi1, hi2 = b10[x], x + 1, b12[x]
        else:
            x = hi2 if over < 0 else lo2 + qs
            hi0, hi1, hi2 = b20[x], b21[x], x + 1
        if pivot < 0:  # full queues dropped their oldest on the way
            if hi0 - lo0 > qs or hi1 - lo1 > qs or hi2 - lo2 > qs:
                lo0, d0 = (hi0 - qs, True) if hi0 - lo0 > qs else (lo0, d0)
                lo1, d1 = (hi1 - qs, True) if hi1 - lo1 > qs else (lo1, d1)
                lo2, d2 = (hi2 - qs, True) if hi2 - lo2 > qs else (lo2, d2)
                st = (lo0, lo1, lo2, lo0, lo1, lo2, d0, d1, d2, pivot, pt, cs, ce, c0, c1, c2)
            st = _process(c, st, hi0, hi1, hi2, -1)
        elif over >= 0:
            st = _process(c, st, hi0, hi1, hi2, over)
        else:
            st = _process(c, st, hi0, hi1, hi2, -1)
            # The queue of the arrival that resumed the search may overflow now.
            if (hi0 if e == 0 else hi1 if e == 1 else hi2) - st[e] > qs:
                st = _process(c, st, hi0, hi1, hi2, e)


def bounded3(
    topics: Sequence[IntArray], params: WalkParams, *, least: int = -1
) -> tuple[IntArray, list[int] | None]:
    """:func:`~labeltools.sync.approximate_bounded.bounded` for exactly three topics,
    through the unrolled walk: same arguments, same result (the sets, and the cut where
    a new policy could take over once ``least`` messages arrived, or None)."""
    if len(topics) != 3:
        raise ValueError(f"bounded3 takes three topics; got {len(topics)}")
    qs, flush = params.bound(), params.flush
    stamps = [t.tolist() for t in topics]
    real = sum(len(x) for x in stamps)
    if flush:  # one late message per topic, after every real one, in topic order
        for x in stamps:
            x.append(_FAR)
    num, den = params.k
    mi = _FAR << 1 if params.max_interval is None else params.max_interval
    out: list[list[int]] = [[], [], []]
    # den is a power of two (the ratio of a double): 1 + age_penalty = num / 2**sh.
    (s0, s1, s2), (l0, l1, l2), (o0, o1, o2) = stamps, params.lower, out
    c = _Const(s0, s1, s2, mi, num, den.bit_length() - 1, l0, l1, l2, o0, o1, o2)
    cut = _run(c, arrived_before(topics, flush), qs, least, real)
    sets = np.array(out, dtype=np.int64).T.reshape(-1, 3)
    if flush and cut is None:
        sets = sets[(sets < np.array([t.size for t in topics])).all(axis=1)]
    return np.ascontiguousarray(sets), cut


def window_walk(
    topics: Sequence[IntArray], params: WalkParams, *, least: int = -1
) -> tuple[IntArray, list[int] | None]:
    """The window walk on any number of topics: :func:`bounded3` for three, otherwise
    :func:`~labeltools.sync.approximate_bounded.bounded` (same arguments, same result)."""
    walk = bounded3 if len(topics) == 3 else bounded
    return walk(topics, params, least=least)
