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
queues as they were when the reference ran that step.
"""

# The hot loops compare and assign instead of calling max(): a call costs more here.
# ruff: noqa: PLR1730

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from labeltools._typing import IntArray

__all__ = ["sweep"]


def _arrival_ranks(topics: Sequence[IntArray]) -> list[list[int]]:
    """Per topic, each message's position in the stamp-order merge (ties: lower topic)."""
    order = np.argsort(np.concatenate(topics), kind="stable")
    rank = np.empty(order.size, dtype=np.int64)
    rank[order] = np.arange(order.size, dtype=np.int64)
    ends = np.cumsum([s.size for s in topics])
    return [r.tolist() for r in np.split(rank, ends[:-1])]


class _Sweep:
    """State of the walk: stamps, arrival ranks and the policy's constants."""

    def __init__(
        self,
        stamps: list[list[int]],
        ranks: list[list[int]],
        *,
        k: tuple[int, int],
        max_interval: int | None,
        lower: Sequence[int],
    ) -> None:
        self.s = stamps
        self.ranks = ranks
        self.n = len(stamps)
        self.sizes = [len(s) for s in stamps]
        self.num, self.den = k
        self.max_interval = max_interval
        self.lower = list(lower)
        self.seen = -1  # arrival rank of the latest message the reference has processed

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
            front = [c + 1 for c in cand]

    def run3(self) -> IntArray:
        """:meth:`run` for exactly three topics, unrolled (locals instead of lists).

        Three topics are the common multi-topic case (two cameras and odometry); the same
        steps as :meth:`run`, in the same order, with the ties written out: the latest
        head is the highest topic among equals, the earliest the lowest.
        """
        s0, s1, s2 = self.s
        r0, r1, r2 = self.ranks
        n0, n1, n2 = self.sizes
        num, den, mi = self.num, self.den, self.max_interval
        o0: list[int] = []
        o1: list[int] = []
        o2: list[int] = []
        f0 = f1 = f2 = 0
        seen = -1
        while f0 < n0 and f1 < n1 and f2 < n2:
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
            if mi is not None and pt - start_t > mi:
                if si == 0:
                    f0 += 1
                elif si == 1:
                    f1 += 1
                else:
                    f2 += 1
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
                    if h0 > end_t:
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
                    if h1 > end_t:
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
                    if h2 > end_t:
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
            o0.append(c0)
            o1.append(c1)
            o2.append(c2)
            f0, f1, f2 = c0 + 1, c1 + 1, c2 + 1
        return np.array([o0, o1, o2], dtype=np.int64).T.reshape(-1, 3)


def sweep(
    topics: Sequence[IntArray],
    *,
    k: tuple[int, int],
    max_interval: int | None,
    lower: Sequence[int],
    flush: bool,
) -> IntArray:
    """ApproximateTime on sorted, non-empty topics with unbounded queues (any number).

    Same result as the event reference fed in stamp order (ties: lower topic first), for
    stamps that respect the lower bounds ``lower``. ``k`` is ``1 + age_penalty`` as an
    exact ratio; with ``flush``, one infinitely late message is appended to each topic and
    sets that contain one are left out, as :meth:`ApproximateTime.flush` does.
    """
    n = len(topics)
    stamps = [t.tolist() for t in topics]
    ranks = _arrival_ranks(topics)
    if flush:
        far = 1 << 200  # later than any stamp by more than any duration
        total = sum(len(r) for r in ranks)
        for t in range(n):  # fed after every real message, in topic order
            stamps[t].append(far)
            ranks[t].append(total + t)
    walk = _Sweep(stamps, ranks, k=k, max_interval=max_interval, lower=lower)
    sets = walk.run3() if n == 3 else np.array(walk.run(), dtype=np.int64).reshape(-1, n)
    if flush:  # leave out the sets with a late message
        sets = sets[(sets < np.array([t.size for t in topics])).all(axis=1)]
    out: IntArray = np.ascontiguousarray(sets)
    return out
