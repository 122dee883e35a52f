"""ApproximateTime: the ROS ``message_filters`` policy, as an event API and on whole arrays.

:class:`ApproximateTime` is the reference: a faithful re-implementation of the C++ policy,
fed one message at a time. :func:`approximate_time` matches whole streams, through paths
that return exactly what the reference returns (they are tested against each other) where
they apply (:func:`fast_path_applies`): two topics take the closed form of
:mod:`labeltools.sync.approximate_batch` (with a bounded queue, wherever the bound is
proved not to bind, and the window walk of :mod:`labeltools.sync.approximate_bounded`
around the places where it may, or everywhere where it binds densely); more topics take
the sweep of :mod:`labeltools.sync.approximate_sweep` (with a bounded queue, likewise:
the sweep where the bound is proved not to bind, the N-topic window walk around the
places where it may, or everywhere where it binds densely; for three topics the walk
unrolled in :mod:`labeltools.sync.approximate_bounded3`). Inputs the paths do not
cover (violated lower bounds, spans near the int64 range) run the reference itself
(:func:`run_reference`).

All times are int64 nanoseconds and all arithmetic on them is exact integer arithmetic.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import deque
from collections.abc import Sequence
from fractions import Fraction
from typing import Any, Final

import numpy as np
import numpy.typing as npt

from labeltools._typing import IntArray
from labeltools.errors import InputError, ParameterError
from labeltools.sync.approximate_batch import (
    TwoTopics,
    first_overflow,
    last_cut,
    overflow_share,
    queue_bound_holds,
    two_topics,
)
from labeltools.sync.approximate_bounded import bounded_pair
from labeltools.sync.approximate_bounded3 import window_walk
from labeltools.sync.approximate_params import WalkParams
from labeltools.sync.approximate_sweep import first_overflow as sweep_first_overflow
from labeltools.sync.approximate_sweep import last_cut as sweep_last_cut
from labeltools.sync.approximate_sweep import overflow_share as sweep_overflow_share
from labeltools.sync.approximate_sweep import sweep, unbounded
from labeltools.sync.stamps import (
    INT64_MAX,
    INT64_MIN,
    check_duration,
    check_int,
    first_unsorted,
    stamp_array,
)

__all__ = ["ApproximateTime", "approximate_time", "fast_path_applies", "run_reference"]

log = logging.getLogger(__name__)

#: Stamp of the messages :meth:`ApproximateTime.flush` feeds in: later than any int64
#: stamp by more than any int64 duration, so it behaves as "infinitely late".
_FAR_FUTURE: Final = 1 << 200
#: The fast two-topic path computes stamp differences in int64; inputs spanning more than
#: this go through the reference implementation (Python ints) instead.
_FAST_SPAN: Final = 1 << 61


# --------------------------------------------------------------------------------------
# ApproximateTime: the reference (event) implementation
# --------------------------------------------------------------------------------------


class ApproximateTime:
    """The ROS ``message_filters`` ApproximateTime policy, run offline.

    A faithful re-implementation of the C++ policy
    (``message_filters/sync_policies/approximate_time.h``, ROS 1 and ROS 2 alike), not
    the rospy "slop" heuristic. Messages are fed one at a time in arrival order; every
    set the policy publishes is returned, as a tuple holding, per topic, the 0-based index
    of the message within that topic's arrivals.

    The algorithm keeps one queue per topic. When every queue holds a message, the latest
    head becomes the *pivot* and the heads form a *candidate* set; candidates are then
    enumerated by retiring the earliest head, and a candidate spanning ``[start', end']``
    replaces the current ``[start, end]`` only if
    ``(end' - end) * (1 + age_penalty) < (start' - start)``. The best candidate is
    published once the pivot is the earliest head, or earlier once no future set can be
    better (using the inter-message lower bounds of topics whose queue is empty). Ties:
    the earliest head is the one of the lowest topic index, the latest head the one of the
    highest. Processing runs only when a queue goes from empty to non-empty, or after a
    queue overflow dropped a message.

    Example:
        >>> s = ApproximateTime(2)
        >>> for topic, stamp in [(0, 0), (1, 1), (0, 3), (1, 4), (0, 6), (1, 7)]:
        ...     for match in s.add(topic, stamp):
        ...         print(match)
        (0, 0)
        (1, 1)
        >>> s.flush()
        [(2, 2)]

    Args:
        n_topics: number of synchronised topics (at least 2, as in ROS).
        queue_size: maximum number of messages kept per topic, counting those set aside
            during the current candidate search; when exceeded, the oldest message of
            that topic is dropped, and the topic may not be the pivot until a processing
            step finds another topic's head to be the latest. ``None`` (the default) is
            unbounded, which ROS does not offer.
        age_penalty: weight of the age of a set against its width (>= 0; the C++ code
            defaults to 0.1, which is kept here; the ROS wiki documents 0).
        max_interval_ns: a set wider than this is never formed: a head that makes the
            first candidate wider is deleted. ``None``: no limit.
        lower_bounds_ns: minimum spacing of consecutive messages of each topic (one int
            for all topics, or one per topic), used to publish before the next message
            of a silent topic arrives. Default 0. A topic violating its bound is logged
            once and may yield a sub-optimal set, as in ROS.

    Arithmetic is exact: ``(end' - end) * (1 + age_penalty)`` is evaluated with the
    exact value of the double ``1 + age_penalty`` and truncated toward zero to an integer
    number of nanoseconds, as ROS 2 does (which rounds the product in long double first;
    ROS 1 rounds to the nearest ns instead). These can disagree only when the comparison
    is within 1 ns of equality.

    Raises:
        TypeError: an argument is of the wrong type.
        ParameterError: an argument is out of range (also a ``ValueError``).
    """

    __slots__ = (
        "_age_penalty",
        "_cand",
        "_cand_end",
        "_cand_start",
        "_closed",
        "_counts",
        "_deques",
        "_drops",
        "_has_dropped",
        "_k_den",
        "_k_num",
        "_last",
        "_lower",
        "_max_interval",
        "_n",
        "_num_non_empty",
        "_out",
        "_past",
        "_pivot",
        "_pivot_time",
        "_queue_size",
        "_warned",
    )

    def __init__(
        self,
        n_topics: int,
        *,
        queue_size: int | None = None,
        age_penalty: float = 0.1,
        max_interval_ns: int | None = None,
        lower_bounds_ns: int | Sequence[int] | None = None,
    ) -> None:
        n = check_int(n_topics, "n_topics", "")
        if n < 2:
            raise ParameterError(f"n_topics must be at least 2; got {n}")
        if queue_size is not None:
            queue_size = check_int(queue_size, "queue_size", "")
            if queue_size < 1:
                raise ParameterError(
                    f"queue_size must be >= 1 or None (unbounded); got {queue_size}"
                )
        if isinstance(age_penalty, bool) or not isinstance(age_penalty, int | float | np.number):
            raise TypeError(f"age_penalty must be a number; got {age_penalty!r}")
        ap = float(age_penalty)
        if not np.isfinite(ap) or ap < 0:
            raise ParameterError(f"age_penalty must be finite and >= 0; got {age_penalty!r}")
        if max_interval_ns is not None:
            max_interval_ns = check_duration(max_interval_ns, "max_interval_ns")
        if lower_bounds_ns is None:
            lower = [0] * n
        elif isinstance(lower_bounds_ns, Sequence):
            if len(lower_bounds_ns) != n:
                raise ParameterError(
                    f"lower_bounds_ns has {len(lower_bounds_ns)} entries for {n} topics"
                )
            lower = [
                check_duration(b, f"lower_bounds_ns[{t}]") for t, b in enumerate(lower_bounds_ns)
            ]
        else:
            lower = [check_duration(lower_bounds_ns, "lower_bounds_ns")] * n

        self._n = n
        self._queue_size = queue_size
        self._age_penalty = ap
        # The scale factor exactly as C++ computes it: the double (1 + age_penalty).
        self._k_num, self._k_den = Fraction(1.0 + ap).as_integer_ratio()
        self._max_interval = max_interval_ns
        self._lower = lower
        # Per topic: pending messages (stamp, index) and messages set aside during the
        # current candidate search ("past" in the C++ code).
        self._deques: list[deque[tuple[int, int]]] = [deque() for _ in range(n)]
        self._past: list[list[tuple[int, int]]] = [[] for _ in range(n)]
        self._counts = [0] * n
        self._drops = [0] * n
        self._last: list[int | None] = [None] * n
        self._warned = [False] * n
        self._has_dropped = [False] * n
        self._num_non_empty = 0
        self._pivot: int | None = None
        self._pivot_time = 0
        self._cand: tuple[int, ...] = ()
        self._cand_start = 0
        self._cand_end = 0
        self._out: list[tuple[int, ...]] = []
        self._closed = False

    # ---- public API -------------------------------------------------------------------

    @property
    def n_topics(self) -> int:
        """Number of synchronised topics."""
        return self._n

    @property
    def queue_drops(self) -> tuple[int, ...]:
        """Per topic, how many messages were dropped because its queue was full."""
        return tuple(self._drops)

    def add(
        self, topic: int | np.integer[Any], stamp_ns: int | np.integer[Any]
    ) -> list[tuple[int, ...]]:
        """Feed one message; return the sets published as a result (often none).

        Args:
            topic: 0-based topic index.
            stamp_ns: the message's header stamp, int nanoseconds (int64 range).

        Returns:
            The published sets, oldest first: per topic, the index of the message within
            that topic's arrivals (0 for its first message).

        Raises:
            TypeError: a topic index or stamp that is not an integer.
            ParameterError: a topic index or stamp out of range.
            RuntimeError: :meth:`flush` was already called.
        """
        if self._closed:
            raise RuntimeError("ApproximateTime.add() after flush(); create a new instance")
        t = check_int(topic, "topic", " (a topic index)")
        if not 0 <= t < self._n:
            raise ParameterError(f"topic must be in [0, {self._n}); got {t}")
        s = check_int(stamp_ns, "stamp_ns")
        if not INT64_MIN <= s <= INT64_MAX:
            raise ParameterError(f"stamp_ns must fit in int64; got {s}")
        return self._add(t, s)

    def flush(self) -> list[tuple[int, ...]]:
        """End of input: return the sets the policy would still publish.

        Deviation from ROS, which has no end of input and so never publishes these: the
        sets returned are those the policy would publish if every topic's next message
        came arbitrarily late. Precisely, one message infinitely far in the future is fed
        to each topic in topic order, and the sets published that contain none of those
        messages are returned (the late messages count toward ``queue_size`` as any other
        message would). The instance is closed afterwards.

        Raises:
            RuntimeError: :meth:`flush` was already called.
        """
        if self._closed:
            raise RuntimeError("ApproximateTime.flush() called twice")
        real = list(self._counts)
        out: list[tuple[int, ...]] = []
        for t in range(self._n):
            out.extend(self._add(t, _FAR_FUTURE))
        self._closed = True
        return [m for m in out if all(i < c for i, c in zip(m, real, strict=True))]

    # ---- the policy ---------------------------------------------------------------------

    def _cut(self) -> tuple[int, ...] | None:
        """Where a new instance could take over, if it can now: no search under way,
        nothing dropped, some queue empty. Then per topic the index of the oldest message
        still queued (or the next to come): fed those and the rest, a new instance
        publishes what this one would."""
        if self._pivot is not None or any(self._past) or any(self._has_dropped):
            return None
        if all(self._deques):
            return None
        return tuple(
            dq[0][1] if dq else c for dq, c in zip(self._deques, self._counts, strict=True)
        )

    def _walk_params(self, *, flush: bool) -> WalkParams:
        """This policy's options as the array walks take them (exact integers)."""
        k = (self._k_num, self._k_den)
        return WalkParams(self._queue_size, k, self._max_interval, tuple(self._lower), flush)

    def _add(self, i: int, stamp: int) -> list[tuple[int, ...]]:
        out = self._out = []
        idx = self._counts[i]
        self._counts[i] = idx + 1
        self._check_bound(i, stamp)
        dq = self._deques[i]
        dq.append((stamp, idx))
        if len(dq) == 1:
            self._num_non_empty += 1
            if self._num_non_empty == self._n:
                self._process()
        # During _process() the queue may have held queue_size + 1 messages.
        qs = self._queue_size
        if qs is not None and len(dq) + len(self._past[i]) > qs:
            self._recover_all()  # cancels the ongoing candidate search, if any
            dq.popleft()
            self._has_dropped[i] = True
            self._drops[i] += 1
            if self._pivot is not None:
                self._pivot = None
                self._cand = ()
                self._process()
        return out

    def _check_bound(self, i: int, stamp: int) -> None:
        last = self._last[i]
        self._last[i] = stamp
        if last is None or self._warned[i] or stamp >= _FAR_FUTURE:
            return
        if stamp < last:
            self._warned[i] = True
            log.warning(
                "messages of topic %d arrived out of order (%d ns after %d ns); "
                "will warn only once",
                i,
                stamp,
                last,
            )
        elif stamp - last < self._lower[i]:
            self._warned[i] = True
            log.warning(
                "messages of topic %d arrived %d ns apart, closer than its lower bound of "
                "%d ns; will warn only once",
                i,
                stamp - last,
                self._lower[i],
            )

    def _scaled(self, d: int) -> int:
        """``d * (1 + age_penalty)`` truncated toward zero, exactly."""
        p = d * self._k_num
        if self._k_den == 1:
            return p
        return p // self._k_den if p >= 0 else -(-p // self._k_den)

    def _delete_front(self, i: int) -> None:
        dq = self._deques[i]
        dq.popleft()
        if not dq:
            self._num_non_empty -= 1

    def _move_front_to_past(self, i: int) -> None:
        dq = self._deques[i]
        self._past[i].append(dq.popleft())
        if not dq:
            self._num_non_empty -= 1

    def _make_candidate(self) -> None:
        self._cand = tuple(dq[0][1] for dq in self._deques)
        for past in self._past:
            past.clear()  # a better candidate: nothing set aside can be used any more

    def _recover_all(self) -> None:
        self._num_non_empty = 0
        for dq, past in zip(self._deques, self._past, strict=True):
            if past:
                dq.extendleft(reversed(past))
                past.clear()
            if dq:
                self._num_non_empty += 1

    def _publish(self) -> None:
        self._out.append(self._cand)
        self._cand = ()
        self._pivot = None
        self._num_non_empty = 0
        for dq, past in zip(self._deques, self._past, strict=True):
            if past:
                dq.extendleft(reversed(past))
                past.clear()
            dq.popleft()  # the candidate's message
            if dq:
                self._num_non_empty += 1

    def _process(self) -> None:
        n = self._n
        deques = self._deques
        has_dropped = self._has_dropped
        while self._num_non_empty == n:
            end_t = start_t = deques[0][0][0]
            end_i = start_i = 0
            for i in range(1, n):
                t = deques[i][0][0]
                if t >= end_t:  # ties: the latest head is the highest topic index
                    end_t, end_i = t, i
                if t < start_t:  # ties: the earliest head is the lowest topic index
                    start_t, start_i = t, i
            for i in range(n):
                if i != end_i:
                    # No dropped message could have been better than the ones we have.
                    has_dropped[i] = False
            if self._pivot is None:
                if self._max_interval is not None and end_t - start_t > self._max_interval:
                    self._delete_front(start_i)
                    continue
                if has_dropped[end_i]:
                    self._delete_front(start_i)  # not a good pivot
                    continue
                self._make_candidate()
                self._cand_start, self._cand_end = start_t, end_t
                self._pivot, self._pivot_time = end_i, end_t
                self._move_front_to_past(start_i)
            elif self._scaled(end_t - self._cand_end) >= start_t - self._cand_start:
                self._move_front_to_past(start_i)  # not better than the candidate
            else:
                self._make_candidate()  # better: keep the pivot
                self._cand_start, self._cand_end = start_t, end_t
                self._move_front_to_past(start_i)
            if start_i == self._pivot:
                self._publish()  # every candidate for this pivot has been seen
            elif self._scaled(end_t - self._cand_end) >= self._pivot_time - self._cand_start:
                # Any future candidate contains [pivot_time, end_t], already too wide.
                self._publish()
            elif self._num_non_empty < n:
                self._virtual_search()

    def _virtual_search(self) -> None:
        """Try to prove the candidate optimal with the lower bounds of the empty queues."""
        n = self._n
        deques, past = self._deques, self._past
        pt, cs, ce = self._pivot_time, self._cand_start, self._cand_end
        moves = [0] * n
        while True:
            end_t = start_t = 0
            start_i = 0
            for i in range(n):
                dq = deques[i]
                if dq:
                    t = dq[0][0]
                else:
                    bound = past[i][-1][0] + self._lower[i]
                    t = bound if bound > pt else pt
                if i == 0:
                    end_t = start_t = t
                    continue
                end_t = max(end_t, t)  # which topic is latest does not matter here
                if t < start_t:
                    start_t, start_i = t, i
            scaled = self._scaled(end_t - ce)
            if scaled >= pt - cs:
                self._publish()  # proved optimal; also undoes the virtual moves
                return
            if scaled < start_t - cs:
                # An optimistic future candidate would be better: undo and wait.
                self._num_non_empty = 0
                for i in range(n):
                    dq, p = deques[i], past[i]
                    for _ in range(moves[i]):
                        dq.appendleft(p.pop())
                    if dq:
                        self._num_non_empty += 1
                return
            # start_t < pivot_time here, so start_i is a non-empty queue other than the pivot.
            self._move_front_to_past(start_i)
            moves[start_i] += 1


# --------------------------------------------------------------------------------------
# approximate_time: whole arrays
# --------------------------------------------------------------------------------------


def _check_sorted(s: IntArray, topic: int) -> None:
    if (k := first_unsorted(s)) is not None:
        raise InputError(
            f"stamps of topic {topic} decrease at index {k} ({int(s[k])} ns after "
            f"{int(s[k - 1])} ns); approximate_time needs each topic's stamps in "
            "non-decreasing order: sort them with np.argsort(stamps, kind='stable') and "
            "map the returned indices back through that order"
        )


def approximate_time(
    stamps_per_topic: Sequence[npt.ArrayLike] | npt.NDArray[np.integer[Any]],
    *,
    queue_size: int | None = None,
    age_penalty: float = 0.1,
    max_interval_ns: int | None = None,
    lower_bounds_ns: int | Sequence[int] | None = None,
    flush: bool = False,
) -> IntArray:
    """Match whole streams with the ROS ApproximateTime policy.

    The messages of all topics are fed to :class:`ApproximateTime` in arrival order,
    taken to be stamp order; messages with equal stamps arrive in topic order (lower
    topic first), and within a topic in array order. The options mean the same as there.

    Two topics go through a specialised path (vectorised precomputation, then one short
    step per run of consecutive sets with the same pivot topic); with a ``queue_size``,
    it is used where the queues provably never exceed it, and a walk over the queues as
    index windows runs around the places where they may (or on the whole input, where
    the bound binds densely). More topics go through an offline sweep, with a
    ``queue_size`` in the same way. All of them return exactly what the event
    implementation returns; inputs with violated lower bounds run the event
    implementation itself. To reproduce a live system's arrival order, which matters
    with a bounded queue, feed :class:`ApproximateTime` directly.

    Args:
        stamps_per_topic: one 1-D integer array of stamps (ns) per topic, each
            non-decreasing (or a 2-D array, one row per topic).
        queue_size, age_penalty, max_interval_ns, lower_bounds_ns: as in
            :class:`ApproximateTime`.
        flush: also return the sets :meth:`ApproximateTime.flush` returns (the sets
            ROS would publish if the streams went on with arbitrarily late messages).

    Returns:
        ``(n_sets, n_topics)`` int64: each row a published set, as indices into the
        caller's arrays, rows in publication order. Each column strictly increases.

    Raises:
        InputError: a topic's stamps decrease (the message names the topic and index).
        TypeError: stamps are not integers, or an option is of the wrong type.
        ParameterError: an option is out of range.
    """
    if isinstance(stamps_per_topic, np.ndarray) and stamps_per_topic.ndim != 1:
        stamps_per_topic = list(stamps_per_topic)
    topics = [stamp_array(s, f"stamps of topic {t}") for t, s in enumerate(stamps_per_topic)]
    n = len(topics)
    # Validates every option the same way the event API does.
    ref = ApproximateTime(
        n,
        queue_size=queue_size,
        age_penalty=age_penalty,
        max_interval_ns=max_interval_ns,
        lower_bounds_ns=lower_bounds_ns,
    )
    for t, s in enumerate(topics):
        _check_sorted(s, t)
    if any(s.size == 0 for s in topics):
        return np.zeros((0, n), dtype=np.int64)  # a set needs a message of every topic
    if not fast_path_applies(topics, ref._lower):
        return run_reference(ref, topics, flush=flush)
    params = ref._walk_params(flush=flush)
    qs = params.queue_size
    if n == 2 and qs is not None and _bound_binds_densely(topics, params):
        sets, _ = bounded_pair(topics[0], topics[1], params)
        return sets
    if n == 2:
        res = two_topics(topics[0], topics[1], params)
        if qs is None or queue_bound_holds(res, qs, flush=flush):
            return res.sets
        return _bounded_pair(topics[0], topics[1], params, first=res)
    if qs is None:
        return sweep(topics, params)
    return _bounded_many(topics, params)


def _bound_binds_densely(topics: Sequence[IntArray], params: WalkParams) -> bool:
    """Whether the queue bound may bind after more than 1% of the arrivals in the first
    half of a prefix of the input (:func:`overflow_share` on the closed form of its first
    1/64). If so, cutting between the closed form and the window walk cannot pay, and the
    walk takes the whole input; either way the result is the same."""
    a, b = topics
    n = max(256, (a.size + b.size) // 128)
    if a.size + b.size <= 4 * n:
        return True  # too short for cutting to pay
    t = min(int(a[min(n, a.size) - 1]), int(b[min(n, b.size) - 1]))
    pa, pb = a[: np.searchsorted(a, t, side="right")], b[: np.searchsorted(b, t, side="right")]
    res = two_topics(pa, pb, dataclasses.replace(params, flush=False))
    return overflow_share(res, params.bound(), before=(pa.size + pb.size) // 2) > 0.01


def _bounded_pair(a: IntArray, b: IntArray, params: WalkParams, *, first: TwoTopics) -> IntArray:
    """Two topics with a bounded queue: the unbounded closed form wherever the bound is
    proved not to bind (:func:`first_overflow`), the window walk
    (:func:`~labeltools.sync.approximate_bounded.bounded_pair`) around the places where
    it may.

    The input is cut where a new policy fed the rest would publish what the single run
    publishes (:func:`last_cut` on the closed-form side, the walk's own cut on the other,
    as :meth:`ApproximateTime._cut`); each part is matched as if by a new policy with
    the options ``params``. ``first``: the closed form on the whole input.
    """
    qs, flush = params.bound(), params.flush
    parts: list[IntArray] = []
    i0 = j0 = 0
    res: TwoTopics | None = first
    patience = 0
    while i0 < a.size and j0 < b.size:
        sa, sb = a[i0:], b[j0:]
        if res is None:
            res = two_topics(sa, sb, params)
        over = first_overflow(res, qs, flush=flush)
        if over is None:
            parts.append(res.sets + np.array([i0, j0]))
            break
        progress = 0
        if (s := last_cut(res, over)) is not None:
            x, y = (int(v) for v in res.sets[s])
            parts.append(res.sets[: s + 1] + np.array([i0, j0]))
            i0, j0, over, progress = i0 + x + 1, j0 + y + 1, over - x - y - 2, x + y + 2
        res = None
        # The walk runs past the possible overflow, and longer while cutting keeps failing
        # (a closed-form attempt costs about as much as the walk on 1/4 of the rest);
        # where the bound binds densely cutting cannot pay, so after two attempts in a
        # row that got nowhere the walk takes the rest.
        cost = (sa.size + sb.size) // 4
        patience = 0 if progress > cost else patience + 1
        least = max(over, 0) + 1 + (max(cost, 256) << patience)
        if patience > 1:
            least = -1
        sets, cut = bounded_pair(a[i0:], b[j0:], params, least=least)
        parts.append(sets + np.array([i0, j0]))
        if cut is None:
            break  # the walk reached the end of input
        i0, j0 = i0 + cut[0], j0 + cut[1]
    parts = [p for p in parts if p.size]
    return np.concatenate(parts) if parts else np.zeros((0, 2), dtype=np.int64)


def _bounded_many(topics: Sequence[IntArray], params: WalkParams) -> IntArray:
    """More topics with a bounded queue: the sweep wherever the bound is proved not to
    bind (:func:`~labeltools.sync.approximate_sweep.first_overflow`), the N-topic window
    walk around the places where it may, as :func:`_bounded_pair` does for two; where a
    probe on the first 1/64 of the input finds the bound binding densely, the walk takes
    everything."""
    qs, n = params.bound(), len(topics)
    size = max(256, sum(t.size for t in topics) // (64 * n))
    if any(t.size <= 2 * size for t in topics):
        dense = True  # too short for cutting to pay
    else:
        cut = min(int(t[size - 1]) for t in topics)
        head = [t[: np.searchsorted(t, cut, side="right")] for t in topics]
        probe = unbounded(head, dataclasses.replace(params, flush=False))
        dense = sweep_overflow_share(probe, qs, before=probe.real // 2) > 0.01
    parts: list[IntArray] = []
    at = np.zeros(n, dtype=np.int64)
    rest, patience = list(topics), 0
    while not dense and all(t.size for t in rest):
        run = unbounded(rest, params)
        over = sweep_first_overflow(run, qs)
        if over is None:
            parts.append(run.real_sets + at)
            return np.concatenate(parts)
        progress = 0
        if (s := sweep_last_cut(run, over)) is not None:
            parts.append(run.sets[: s + 1] + at)
            step = run.sets[s] + 1
            at, progress = at + step, int(step.sum())
            over -= progress
            rest = [t[x:] for t, x in zip(rest, step.tolist(), strict=True)]
        # As in _bounded_pair: the walk runs past the possible overflow, longer while
        # cutting keeps failing (a sweep costs about as much as the walk on 1/32 of the
        # rest), and takes the rest after three attempts in a row that got nowhere.
        cost = run.real // 32
        patience = 0 if progress > cost else patience + 1
        least = max(over, 0) + 1 + (max(cost, 256) << patience) if patience < 3 else -1
        sets, walked = window_walk(rest, params, least=least)
        parts.append(sets + at)
        if walked is None:
            break  # the walk reached the end of input
        at += walked
        rest = [t[x:] for t, x in zip(rest, walked, strict=True)]
    if dense:
        sets, _ = window_walk(topics, params)
        parts.append(sets)
    parts = [p for p in parts if p.size]
    return np.concatenate(parts) if parts else np.zeros((0, n), dtype=np.int64)


def run_reference(ref: ApproximateTime, topics: Sequence[IntArray], *, flush: bool) -> IntArray:
    """Feed sorted per-topic stamps to ``ref`` in stamp order; return the published sets.

    Equal stamps arrive lower topic first, then in array order (as :func:`approximate_time`
    promises). ``ref`` must be fresh; with ``flush`` it is flushed (and closed) at the end.
    """
    n = len(topics)
    stamps = np.concatenate(topics)
    topic_of = np.repeat(np.arange(n, dtype=np.int64), [s.size for s in topics])
    order = np.argsort(stamps, kind="stable")  # ties: lower topic first, then array order
    out: list[tuple[int, ...]] = []
    add = ref._add
    for t, s in zip(topic_of[order].tolist(), stamps[order].tolist(), strict=True):
        out.extend(add(t, s))
    if flush:
        out.extend(ref.flush())
    if not out:
        return np.zeros((0, n), dtype=np.int64)
    return np.array(out, dtype=np.int64).reshape(-1, n)


def fast_path_applies(topics: Sequence[IntArray], lower: Sequence[int]) -> bool:
    """Whether the two-topic path reproduces the event implementation on these stamps.

    It needs int64 differences that cannot overflow, and lower bounds the data respect
    (with a violated bound ROS may publish a set its own later messages would beat; the
    event implementation reproduces that).
    """
    lo = min(int(s[0]) for s in topics if s.size)
    hi = max(int(s[-1]) for s in topics if s.size)
    if hi - lo >= _FAST_SPAN:
        return False
    return all(
        b == 0 or s.size < 2 or int(np.diff(s).min()) >= b
        for s, b in zip(topics, lower, strict=True)
    )
