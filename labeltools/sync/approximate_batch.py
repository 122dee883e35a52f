"""ApproximateTime on whole arrays: the two-topic closed form and its queue-bound certificate.

:func:`labeltools.sync.approximate.approximate_time` dispatches here. Everything in this
module returns exactly what the event reference
(:class:`labeltools.sync.approximate.ApproximateTime`) returns on the same input; the
differential tests in ``tests/test_approximate_time.py`` hold them to that.

All times are int64 nanoseconds; decisions that could round are made with Python ints.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, TypeAlias

import numpy as np

from labeltools._typing import BoolArray, IntArray
from labeltools.sync.approximate_params import WalkParams

__all__ = [
    "TwoTopics",
    "first_overflow",
    "last_cut",
    "overflow_share",
    "queue_bound_holds",
    "scaled_less",
    "two_topics",
]

#: Stands for "never" among arrival positions (no deciding message in the input).
_NEVER: Final = np.iinfo(np.int64).max

_Seq: TypeAlias = "list[int] | IntArray"


def scaled_less(d1: IntArray, d2: IntArray, k: tuple[int, int]) -> BoolArray:
    """Elementwise ``d1 * k < d2`` exactly, for int64 ``d1 >= 0`` (others: unspecified).

    For ``d1 >= 0`` this equals ROS 2's ``trunc(d1 * k) < d2``, since ``d2`` is an integer.
    Decided in float64 where the margin is safely larger than the rounding error,
    otherwise with Python ints.
    """
    num, den = k
    if den == 1 and num <= 2:
        return d1 * num < d2  # exact: |d1| < 2**61
    f1 = d1.astype(np.float64)
    f1 *= num / den
    f2 = d2.astype(np.float64)
    res = f1 < f2
    # |error| <= ~2.3e-16 |d1 k| + 1.2e-16 |d2| (conversion and product): 1e-15 is safe.
    margin = np.abs(f1) + np.abs(f2)
    margin *= 1e-15
    unsure = np.flatnonzero(np.abs(f1 - f2) < margin)  # margin 0: both exactly 0
    for t in unsure.tolist():
        res[t] = int(d1[t]) * num < int(d2[t]) * den
    return res


def _first_equal(x: IntArray) -> IntArray:
    """Per element, the index of the first element with the same value (``x`` sorted)."""
    idx = np.arange(x.size, dtype=np.int64)
    new = np.ones(x.size, dtype=bool)
    new[1:] = x[1:] != x[:-1]
    out: IntArray = np.maximum.accumulate(np.where(new, idx, 0))
    return out


def _next_break(
    pick: IntArray,
    other_size: int,
    *,
    pivot_ok: BoolArray,
    within: BoolArray | None,
    pending: int,
) -> IntArray:
    """Per message k of one topic as pivot, where the run of same-pivot sets from k ends.

    A set with pivot message k and partner pick[k] is followed by the set (k + 1,
    pick[k + 1]) iff the partner's next message ``p = pick[k] + 1`` exists, message k + 1
    is again the pivot against it (``pivot_ok[k]``), ``pick[k + 1] >= p`` (no clipping),
    the last partner message on the near side of k + 1 is within ``max_interval`` of it
    (``within[k]``: deleting heads that are too far then stops at or before the pick, so
    it changes nothing), and k + 1 is not waiting for more input.
    Returns, per k, the smallest k' >= k where that fails (the last index always does).
    """
    n = pick.size
    nxt = pick[:-1] + 1
    cont = (nxt < other_size) & pivot_ok & (pick[1:] >= nxt)
    cont[max(pending - 1, 0) :] = False  # np.arange(1, n) < pending
    if within is not None:
        cont &= within
    idx = np.arange(n, dtype=np.int64)
    stop = np.full(n, n - 1, dtype=np.int64)
    stop[:-1] = np.where(cont, n - 1, idx[:-1])
    out: IntArray = np.minimum.accumulate(stop[::-1])[::-1]
    return out


def _expand_runs(lo: list[int], hi: list[int]) -> IntArray:
    """Concatenation of ``arange(lo[k], hi[k] + 1)`` over k, vectorised."""
    if not lo:
        return np.zeros(0, dtype=np.int64)
    los = np.array(lo, dtype=np.int64)
    lens = np.array(hi, dtype=np.int64) - los + 1
    starts = np.cumsum(lens) - lens
    out: IntArray = np.arange(int(lens.sum()), dtype=np.int64) + np.repeat(los - starts, lens)
    return out


@dataclass(frozen=True)
class TwoTopics:
    """The sets of :func:`two_topics` and what :func:`queue_bound_holds` needs of the walk.

    ``sets``: ``(n_sets, 2)`` int64 in publication order. ``pos_a`` / ``pos_b``: the
    arrival position of each message in the merged stamp order. ``m_a[i]``: the last B
    message before ``a_i`` in arrival order (-1: none); ``m_b[j]``: likewise, the last A
    message before ``b_j``.
    """

    sets: IntArray
    pos_a: IntArray
    pos_b: IntArray
    m_a: IntArray
    m_b: IntArray


def two_topics(a: IntArray, b: IntArray, params: WalkParams) -> TwoTopics:
    """ApproximateTime on two sorted, non-empty topics with unbounded queues, in closed form
    (``params.queue_size`` is not read).

    With topics A (0) and B (1) and heads ``a_i``, ``b_j``, the policy (in stamp order,
    bounds respected) reduces to this walk. If ``b_j >= a_i``, ``b_j`` is the pivot: the
    candidate runs through the A messages up to the last one ``<= b_j`` (keeping the first
    of equal stamps), and is replaced by the next A message ``a'`` iff
    ``(a' - b_j) * k < b_j - a_cand``; the set is published and the walk resumes after
    both messages. Symmetrically with A as pivot when ``a_i > b_j`` (B messages
    ``< a_i``). When the deciding message does not exist (end of input), the set is
    published iff the virtual search with the lower bound proves it optimal, or when
    flushing. With a ``max_interval``, heads too far apart are deleted first.

    What the walk needs per pivot is precomputed for every message from one merge of the
    two topics, and so is where a run of consecutive sets with the same pivot topic and no
    clipping ends (:func:`_next_break`); the walk (:func:`_walk`) then does O(1) work per
    run, which in real streams spans most of the input.
    """
    k, max_interval, flush = params.k, params.max_interval, params.flush
    na, nb = a.size, b.size
    # One stable merge gives the arrival order (equal stamps: A first) and from it, for
    # every message, how many of the other topic arrive before it.
    order = np.argsort(np.concatenate([a, b]), kind="stable")
    from_b = order >= na
    pos_a = np.flatnonzero(~from_b)
    pos_b = np.flatnonzero(from_b)
    # Pivot in B at j: A messages <= b_j, the last one m_b[j]. The A index of the set is
    # max(i, pick_b[j]): the replacing message m_b[j] + 1 (always > i), or the first A
    # message with the stamp of a[m_b[j]]. The decision is missing (end of input) from
    # j = pending_b on, since m_b is non-decreasing.
    m_b = pos_b - np.arange(1, nb + 1, dtype=np.int64)
    mbc = np.maximum(m_b, 0)
    rep_b = scaled_less(a[np.minimum(m_b + 1, na - 1)] - b, b - a[mbc], k) & (m_b + 1 < na)
    pick_b = np.where(rep_b, m_b + 1, _first_equal(a)[mbc])
    pending_b = int(np.searchsorted(m_b, na - 1, side="left"))
    # Pivot in A at i: B messages < a_i, the last one m_a[i].
    m_a = pos_a - np.arange(1, na + 1, dtype=np.int64)
    mac = np.maximum(m_a, 0)
    rep_a = scaled_less(b[np.minimum(m_a + 1, nb - 1)] - a, a - b[mac], k) & (m_a + 1 < nb)
    pick_a = np.where(rep_a, m_a + 1, _first_equal(b)[mac])
    pending_a = int(np.searchsorted(m_a, nb - 1, side="left"))
    if flush:
        pending_a, pending_b = na, nb  # the deciding message is infinitely late: keep
    # Runs: after (i, pick_a[i]) comes (i + 1, pick_a[i + 1]) unless i is a break.
    within_a = within_b = None
    if max_interval is not None:
        within_a = a[1:] - b[mac[1:]] <= max_interval
        within_b = b[1:] - a[mbc[1:]] <= max_interval
    nxt_b = b[np.minimum(pick_a[:-1] + 1, nb - 1)]
    brk_a = _next_break(pick_a, nb, pivot_ok=nxt_b < a[1:], within=within_a, pending=pending_a)
    nxt_a = a[np.minimum(pick_b[:-1] + 1, na - 1)]
    brk_b = _next_break(pick_b, na, pivot_ok=b[1:] >= nxt_a, within=within_b, pending=pending_b)

    walk = _Walk(a, b, params)
    walk.pending = (pending_a, pending_b)
    # Element access on arrays is slow and converting them to lists costs time linear in
    # their size: walk on the arrays while the walk is short compared to the input.
    if not walk.run(a, b, pick_a, pick_b, brk_a, brk_b, limit=(na + nb) // 8 + 64):
        al, bl = a.tolist(), b.tolist()
        walk.run(al, bl, pick_a.tolist(), pick_b.tolist(), brk_a.tolist(), brk_b.tolist())
    runs_a = _expand_runs(walk.run_a_lo, walk.run_a_hi)
    runs_b = _expand_runs(walk.run_b_lo, walk.run_b_hi)
    col_a = np.concatenate([np.array(walk.out_a, dtype=np.int64), runs_a, pick_b[runs_b]])
    col_b = np.concatenate([np.array(walk.out_b, dtype=np.int64), pick_a[runs_a], runs_b])
    # Sets never share or cross messages, so ordering by topic 0 is publication order.
    order = np.argsort(col_a, kind="stable")
    sets = np.stack([col_a[order], col_b[order]], axis=1)
    return TwoTopics(sets=sets, pos_a=pos_a, pos_b=pos_b, m_a=m_a, m_b=m_b)


class _Walk:
    """The sequential part of :func:`two_topics`: its state, and the walk itself."""

    def __init__(self, a: IntArray, b: IntArray, params: WalkParams) -> None:
        self.a, self.b = a, b
        self.k, self.max_interval, self.lower = params.k, params.max_interval, params.lower
        self.pending = (a.size, b.size)
        self.i = self.j = 0
        self.out_a: list[int] = []  # single sets
        self.out_b: list[int] = []
        self.run_a_lo: list[int] = []  # runs of sets (i, pick_a[i]) for i in [lo, hi]
        self.run_a_hi: list[int] = []
        self.run_b_lo: list[int] = []  # runs of sets (pick_b[j], j) for j in [lo, hi]
        self.run_b_hi: list[int] = []

    def _proved(self, pivot: int, last_other: int, bound: int) -> bool:
        # End of input with this pivot: the other topic is empty, the candidate ends at the
        # pivot and starts at the other topic's last message; its virtual next message:
        # max(last + bound, pivot).
        num, den = self.k
        v = max(last_other + bound, pivot)
        return (v - pivot) * num // den >= pivot - last_other

    def _delete_far(self, i: int, j: int, mi: int) -> tuple[int, int]:
        """No candidate yet: delete the earliest head while the two are too far apart."""
        a, b = self.a, self.b
        na, nb = a.size, b.size
        while i < na and j < nb:
            ai, bj = int(a[i]), int(b[j])
            if bj >= ai:
                if bj - ai <= mi:
                    break
                i = max(i, int(np.searchsorted(a, bj - mi, side="left")))
            elif ai - bj > mi:
                j = max(j, int(np.searchsorted(b, ai - mi, side="left")))
            else:
                break
        return i, j

    def run(
        self,
        al: _Seq,
        bl: _Seq,
        pick_al: _Seq,
        pick_bl: _Seq,
        brk_a: _Seq,
        brk_b: _Seq,
        *,
        limit: int = -1,
    ) -> bool:
        """Walk from the saved state; False if stopped after ``limit`` steps (-1: none).

        The documented hot loop of the two-topic path: sequences are lists or arrays
        (elements read through ``int()``, so both give Python ints).
        """
        na, nb = len(al), len(bl)
        mi = self.max_interval
        pending_a, pending_b = self.pending
        lower_a, lower_b = self.lower
        a_last, b_last = int(al[-1]), int(bl[-1])
        out_a, out_b = self.out_a, self.out_b
        i, j = self.i, self.j
        steps = 0
        while i < na and j < nb:
            if steps == limit:
                self.i, self.j = i, j
                return False
            steps += 1
            ai = int(al[i])
            bj = int(bl[j])
            if mi is not None and (bj - ai > mi or ai - bj > mi):
                i, j = self._delete_far(i, j, mi)
                if i == na or j == nb:
                    break
                ai, bj = int(al[i]), int(bl[j])
            if bj >= ai:
                if j >= pending_b and not self._proved(bj, a_last, lower_a):
                    break
                c = int(pick_bl[j])
                if c >= i:
                    r = int(brk_b[j])
                    if r > j:
                        self.run_b_lo.append(j)
                        self.run_b_hi.append(r)
                        i = int(pick_bl[r]) + 1
                        j = r + 1
                        continue
                else:
                    c = i
                out_a.append(c)
                out_b.append(j)
                i = c + 1
                j += 1
            else:
                if i >= pending_a and not self._proved(ai, b_last, lower_b):
                    break
                c = int(pick_al[i])
                if c >= j:
                    r = int(brk_a[i])
                    if r > i:
                        self.run_a_lo.append(i)
                        self.run_a_hi.append(r)
                        j = int(pick_al[r]) + 1
                        i = r + 1
                        continue
                else:
                    c = j
                out_a.append(i)
                out_b.append(c)
                i += 1
                j = c + 1
        self.i, self.j = i, j
        return True


def _published_by(res: TwoTopics) -> IntArray:
    """Per set, an arrival position by which the unbounded run has published it.

    A set is published at the latest on the arrival of its deciding message: the first
    message of the non-pivot topic past the pivot (a set's pivot being one of its two
    messages, the later of the two candidates is taken), and not before the set ahead of
    it. ``_NEVER``: not before the end of input.
    """
    sets, na, nb = res.sets, res.pos_a.size, res.pos_b.size
    c0, c1 = sets[:, 0], sets[:, 1]
    # Pivot b_{c1}: decided by a[m_b[c1] + 1]; pivot a_{c0}: by b[m_a[c0] + 1].
    da, db = res.m_b[c1] + 1, res.m_a[c0] + 1
    dec_a = np.where(da < na, res.pos_a[np.minimum(da, na - 1)], _NEVER)
    dec_b = np.where(db < nb, res.pos_b[np.minimum(db, nb - 1)], _NEVER)
    out: IntArray = np.maximum.accumulate(np.maximum(dec_a, dec_b))
    return out


def first_overflow(res: TwoTopics, queue_size: int, *, flush: bool) -> int | None:
    """The first arrival after which a queue of the unbounded run ``res`` may hold more
    than ``queue_size`` messages (the flush counting as arrival ``na + nb``), or None.

    Up to that arrival the bounded policy drops nothing and so publishes what ``res``
    publishes; with None, exactly ``res.sets``. Conservative (None is a proof): after
    the arrival of message k of a topic, that topic's queue holds at most its messages
    after the last one published so far (:func:`_published_by`).
    :meth:`ApproximateTime.flush` adds one message per topic.
    """
    sets, na, nb = res.sets, res.pos_a.size, res.pos_b.size
    if not sets.shape[0]:  # nothing published: every message stays queued
        first = [int(p[queue_size]) for p in (res.pos_a, res.pos_b) if p.size > queue_size]
        if first:
            return min(first)
        return na + nb if flush and max(na, nb) + 1 > queue_size else None
    published = _published_by(res)
    worst: int | None = None
    for col, pos in ((sets[:, 0], res.pos_a), (sets[:, 1], res.pos_b)):
        # The last set published by each arrival of this topic (-1: none yet).
        last = np.searchsorted(published, pos, side="right") - 1
        gone = np.where(last >= 0, col[np.maximum(last, 0)] + 1, 0)
        held = np.arange(1, pos.size + 1, dtype=np.int64) - gone
        over = np.flatnonzero(held > queue_size)
        if over.size:
            at = int(pos[over[0]])
            worst = at if worst is None else min(worst, at)
        elif flush and worst is None:
            final = int(np.searchsorted(published, _NEVER, side="left")) - 1
            done = int(col[final]) + 1 if final >= 0 else 0
            if pos.size + 1 - done > queue_size:
                worst = na + nb
    return worst


def overflow_share(res: TwoTopics, queue_size: int, *, before: int) -> float:
    """The share of the arrivals before ``before`` after which a queue of the unbounded
    run ``res`` may hold more than ``queue_size`` messages (as :func:`first_overflow`
    counts them): a measure of how densely a bounded queue binds, for choosing a path."""
    sets = res.sets
    if not sets.shape[0] or before <= 0:
        return 1.0
    published = _published_by(res)
    n_over = 0
    for col, pos in ((sets[:, 0], res.pos_a), (sets[:, 1], res.pos_b)):
        last = np.searchsorted(published, pos, side="right") - 1
        gone = np.where(last >= 0, col[np.maximum(last, 0)] + 1, 0)
        held = np.arange(1, pos.size + 1, dtype=np.int64) - gone
        n_over += int(np.count_nonzero((held > queue_size) & (pos < before)))
    return n_over / before


def queue_bound_holds(res: TwoTopics, queue_size: int, *, flush: bool) -> bool:
    """Whether no queue of the unbounded run ``res`` ever exceeds ``queue_size``; if so,
    the bounded policy never drops a message and publishes exactly ``res.sets``."""
    return first_overflow(res, queue_size, flush=flush) is None


def last_cut(res: TwoTopics, before: int) -> int | None:
    """The last set after which the input can be cut, published before arrival ``before``;
    None if there is none.

    Set (x, y) qualifies when, by the arrival that publishes it at the latest
    (:func:`_published_by`), no A message after x or no B message after y has arrived:
    then no search is under way and one queue is empty, a state a new policy reaches by
    being fed the messages from (x + 1, y + 1) on, so the rest can be matched on its own.
    """
    sets = res.sets
    if not sets.shape[0]:
        return None
    c0, c1 = sets[:, 0], sets[:, 1]
    at = _published_by(res)
    seen_a = np.searchsorted(res.pos_a, at, side="right")
    seen_b = np.searchsorted(res.pos_b, at, side="right")
    ok = np.flatnonzero(((seen_a == c0 + 1) | (seen_b == c1 + 1)) & (at < before))
    return int(ok[-1]) if ok.size else None
