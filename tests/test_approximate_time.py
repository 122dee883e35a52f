"""ApproximateTime: the upstream C++ test suite, properties, and the fast path vs the reference.

The upstream cases are those of ``message_filters/test/test_approximate_time_policy.cpp``
(identical in ros/ros_comm and ros2/message_filters): inputs are (time in seconds, topic)
in arrival order, outputs the stamps of each published set.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
from collections.abc import Sequence

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeltools.errors import InputError, ParameterError
from labeltools.sync import (
    ApproximateTime,
    MatchFields,
    MatchOptions,
    approximate,
    approximate_batch,
    approximate_time,
)
from labeltools.sync.options import match_options

S = 1_000_000_000  # one second in ns

Arrivals = Sequence[tuple[float, int]]
Sets = list[tuple[float, ...]]


def run_upstream(
    arrivals: Arrivals, n_topics: int, queue_size: int | None, **options: object
) -> Sets:
    """Feed (seconds, topic) arrivals; return the published sets as stamps in seconds."""
    s = ApproximateTime(n_topics, queue_size=queue_size, **options)  # type: ignore[arg-type]
    stamps: list[list[int]] = [[] for _ in range(n_topics)]
    out: Sets = []
    for sec, topic in arrivals:
        ns = round(sec * S)
        stamps[topic].append(ns)
        for match in s.add(topic, ns):
            out.append(tuple(stamps[t][i] / S for t, i in enumerate(match)))
    return out


def run_array(arrivals: Arrivals, n_topics: int, queue_size: int | None, **options: object) -> Sets:
    """The same through approximate_time (arrival order = stamp order, lower topic first)."""
    stamps = [[round(sec * S) for sec, t in arrivals if t == k] for k in range(n_topics)]
    idx = approximate_time(stamps, queue_size=queue_size, **options)  # type: ignore[arg-type]
    return [tuple(stamps[t][i] / S for t, i in enumerate(row)) for row in idx.tolist()]


def in_stamp_order(arrivals: Arrivals) -> bool:
    return list(arrivals) == sorted(arrivals)


# ---- upstream cases -------------------------------------------------------------------

EXACT_MATCH = [(0, 0), (0, 1), (3, 0), (3, 1), (6, 0), (6, 1)]
PERFECT_MATCH = [(0, 0), (1, 1), (3, 0), (4, 1), (6, 0), (7, 1)]
IMPERFECT_MATCH = [(0, 0), (1, 1), (2, 0), (3, 0), (5, 1), (6, 0), (7, 1)]
ACCELERATION = [(0, 0), (7, 1), (12, 0), (15, 1), (17, 0), (18, 1)]
DROPPED = [(0, 0), (1, 1), (3, 1), (4, 0), (7, 1), (8, 0), (10, 0), (11, 1), (13, 0), (14, 1)]
LONG_QUEUE = [(float(t), 0) for t in range(9)] + [(3, 1)]
LONG_QUEUE += [(9, 0), (10, 0), (11, 0), (12, 0), (10, 1), (13, 0)]
DOUBLE_PUBLISH = [(0, 0), (1, 1), (3, 1), (3, 0)]
FOUR_TOPICS = [(0, 0), (1, 1), (2, 2), (3, 3), (5, 0), (5, 3), (6, 1), (6, 2)]
FOUR_TOPICS += [(8, 0), (9, 1), (10, 2), (11, 3), (10, 0), (13, 0), (14, 1)]
EARLY_PUBLISH = [(0, 0), (1, 1), (2, 2), (3, 3), (7, 0)]
RATE_INPUT = PERFECT_MATCH

UPSTREAM: list[tuple[str, Arrivals, int, int, dict[str, object], Sets]] = [
    ("ExactMatch", EXACT_MATCH, 2, 10, {}, [(0, 0), (3, 3), (6, 6)]),
    ("PerfectMatch", PERFECT_MATCH, 2, 10, {}, [(0, 1), (3, 4)]),
    ("ImperfectMatch", IMPERFECT_MATCH, 2, 10, {}, [(0, 1), (6, 5)]),
    ("Acceleration", ACCELERATION, 2, 10, {}, [(12, 7), (17, 18)]),
    ("DroppedMessages-queue1", DROPPED, 2, 1, {}, [(4, 3), (10, 11)]),
    ("DroppedMessages-queue2", DROPPED, 2, 2, {}, [(0, 1), (4, 3), (8, 7), (10, 11)]),
    ("LongQueue", LONG_QUEUE, 2, 5, {}, [(10, 10)]),
    ("DoublePublish", DOUBLE_PUBLISH, 2, 10, {}, [(0, 1), (3, 3)]),
    ("FourTopics", FOUR_TOPICS, 4, 10, {}, [(0, 1, 2, 3), (5, 6, 6, 5), (10, 9, 10, 11)]),
    ("EarlyPublish", EARLY_PUBLISH, 4, 10, {}, [(0, 1, 2, 3)]),
    ("RateBound-A1.5", RATE_INPUT, 2, 10, {"lower_bounds_ns": [int(1.5 * S), 0]}, [(0, 1), (3, 4)]),
    (
        "RateBound-A2",
        RATE_INPUT,
        2,
        10,
        {"lower_bounds_ns": [2 * S, 0]},
        [(0, 1), (3, 4), (6, 7)],
    ),
    ("RateBoundAll-none", RATE_INPUT, 2, 10, {}, [(0, 1), (3, 4)]),
    ("RateBoundAll-2", RATE_INPUT, 2, 10, {"lower_bounds_ns": 2 * S}, [(0, 1), (3, 4), (6, 7)]),
]


@pytest.mark.parametrize(
    ("arrivals", "n", "queue_size", "options", "expected"),
    [case[1:] for case in UPSTREAM],
    ids=[case[0] for case in UPSTREAM],
)
def test_upstream_case(
    arrivals: Arrivals, n: int, queue_size: int, options: dict[str, object], expected: Sets
) -> None:
    want = [tuple(float(v) for v in row) for row in expected]
    assert run_upstream(arrivals, n, queue_size, **options) == want
    if in_stamp_order(arrivals):
        # The array API feeds the same arrivals when they already are in stamp order.
        assert run_array(arrivals, n, queue_size, **options) == want


@pytest.mark.parametrize(
    ("arrivals", "n", "options", "expected"),
    [case[1:2] + case[2:3] + case[4:] for case in UPSTREAM if case[3] == 10],
    ids=[case[0] for case in UPSTREAM if case[3] == 10],
)
def test_upstream_case_unbounded(
    arrivals: Arrivals, n: int, options: dict[str, object], expected: Sets
) -> None:
    """Queue 10 never overflows in these cases, so an unbounded queue gives the same."""
    want = [tuple(float(v) for v in row) for row in expected]
    assert run_upstream(arrivals, n, None, **options) == want
    if in_stamp_order(arrivals):
        assert run_array(arrivals, n, None, **options) == want  # 2 topics: the fast path


def test_flush_publishes_what_a_late_message_would() -> None:
    # PerfectMatch leaves (c, C) pending: ROS would publish it on the next, later message.
    s = ApproximateTime(2)
    for sec, t in PERFECT_MATCH:
        s.add(t, sec * S)
    assert s.flush() == [(2, 2)]
    with pytest.raises(RuntimeError, match="after flush"):
        s.add(0, 10 * S)
    with pytest.raises(RuntimeError, match="twice"):
        s.flush()
    stamps = [[0, 3 * S, 6 * S], [S, 4 * S, 7 * S]]
    assert approximate_time(stamps, flush=True).tolist() == [[0, 0], [1, 1], [2, 2]]
    assert approximate_time(stamps).tolist() == [[0, 0], [1, 1]]


def test_flush_with_a_single_sided_tail() -> None:
    # Nothing can pair with the trailing messages of topic 0.
    assert approximate_time([[0, 10, 20, 30], [1]], flush=True).tolist() == [[0, 0]]
    assert approximate_time([[], [1, 2]], flush=True).shape == (0, 2)


def test_age_penalty_default_is_the_code_s() -> None:
    # Candidate (a=0, B=10) is replaced by (a'=19, B=10) iff (19 - 10) * (1 + p) < 10 - 0.
    assert approximate_time([[0, 19], [10]], flush=True).tolist() == [[1, 0]]  # 9.9 < 10
    assert approximate_time([[0, 21], [10]], flush=True).tolist() == [[0, 0]]  # 12.1
    assert approximate_time([[0, 20], [10]], flush=True, age_penalty=0.0).tolist() == [[0, 0]]
    assert approximate_time([[0, 19], [10]], flush=True, age_penalty=0.2).tolist() == [[0, 0]]


def test_double_publish_through_the_array_api() -> None:
    # Upstream feeds B (3 s) before b (3 s); the array API feeds b first: same sets here.
    assert approximate_time([[0, 3 * S], [S, 3 * S]]).tolist() == [[0, 0], [1, 1]]


def test_equal_stamps_arrive_lower_topic_first() -> None:
    # With a queue of 1 the arrival order of equal stamps matters: topic 0's second
    # message (1 ns) arrives before topic 1's first (1 ns) and pushes out the first one.
    a, b = [1, 1], [1, 3]
    assert approximate_time([a, b], queue_size=1).tolist() == [[1, 0]]
    s = ApproximateTime(2, queue_size=1)
    out = [m for t, v in [(0, 1), (1, 1), (0, 1), (1, 3)] for m in s.add(t, v)]
    assert out == [(0, 0)]  # the other order


def test_indices_refer_to_caller_arrays_with_duplicate_stamps() -> None:
    a = np.array([5, 5, 5, 9], dtype=np.int64)
    b = np.array([5, 9, 9], dtype=np.int64)
    got = approximate_time([a, b], flush=True).tolist()
    assert got == reference([a.tolist(), b.tolist()], flush=True)
    assert got[0] == [0, 0]


def test_queue_drops_are_counted() -> None:
    s = ApproximateTime(2, queue_size=1)
    for sec, t in DROPPED:
        s.add(t, sec * S)
    assert sum(s.queue_drops) > 0
    assert ApproximateTime(2).queue_drops == (0, 0)


def test_out_of_order_and_bound_violations_are_logged_once(
    caplog: pytest.LogCaptureFixture,
) -> None:
    s = ApproximateTime(2, lower_bounds_ns=[0, 5])
    with caplog.at_level(logging.WARNING, logger="labeltools.sync"):
        for t, stamp in [(0, 10), (0, 5), (0, 3), (1, 0), (1, 2), (1, 3)]:
            s.add(t, stamp)
    messages = [r.getMessage() for r in caplog.records]
    assert sum("out of order" in m for m in messages) == 1
    assert sum("lower bound" in m for m in messages) == 1


# ---- validation -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"n_topics": 1}, ValueError, "at least 2"),
        ({"n_topics": 2.0}, TypeError, "n_topics"),
        ({"n_topics": 2, "queue_size": 0}, ValueError, "queue_size"),
        ({"n_topics": 2, "age_penalty": -0.1}, ValueError, "age_penalty"),
        ({"n_topics": 2, "age_penalty": float("nan")}, ValueError, "age_penalty"),
        ({"n_topics": 2, "age_penalty": "0.1"}, TypeError, "age_penalty"),
        ({"n_topics": 2, "max_interval_ns": -1}, ValueError, "max_interval_ns"),
        ({"n_topics": 2, "max_interval_ns": 0.5}, TypeError, "max_interval_ns"),
        ({"n_topics": 2, "lower_bounds_ns": [1]}, ValueError, "2 topics"),
        ({"n_topics": 2, "lower_bounds_ns": [0, -1]}, ValueError, r"lower_bounds_ns\[1\]"),
    ],
)
def test_bad_options(kwargs: dict[str, object], error: type[Exception], match: str) -> None:
    with pytest.raises(error, match=match):
        ApproximateTime(**kwargs)  # type: ignore[arg-type]


def test_bad_messages() -> None:
    s = ApproximateTime(3)
    with pytest.raises(ValueError, match=r"topic must be in \[0, 3\); got 3"):
        s.add(3, 0)
    with pytest.raises(ValueError, match="topic"):
        s.add(-1, 0)
    with pytest.raises(TypeError, match="topic"):
        s.add(True, 0)
    with pytest.raises(TypeError, match="stamp_ns must be an integer"):
        s.add(0, 1.5)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="stamp_ns"):
        s.add(0, False)
    with pytest.raises(ValueError, match="int64"):
        s.add(0, 1 << 63)
    assert s.add(0, np.int64(7)) == []  # numpy integers are fine


def test_array_api_rejects_unsorted_and_float_stamps() -> None:
    with pytest.raises(InputError, match=r"topic 1 decrease at index 2 \(3 ns after 5 ns\)"):
        approximate_time([[0, 1, 2], [4, 5, 3]])
    with pytest.raises(TypeError, match="integer nanoseconds"):
        approximate_time([[0.0, 1.0], [0, 1]])
    with pytest.raises(ValueError, match="1-D"):
        approximate_time([[[0, 1]], [0, 1]])
    with pytest.raises(ValueError, match="at least 2"):
        approximate_time([[0, 1]])
    with pytest.raises(ValueError, match="queue_size"):
        approximate_time([[0], [0]], queue_size=0)


def test_bad_values_are_parameter_errors() -> None:
    # Out-of-range values are ParameterError (still ValueError); wrong types stay TypeError.
    for kwargs in (
        {"n_topics": 1},
        {"n_topics": 2, "queue_size": 0},
        {"n_topics": 2, "age_penalty": -1.0},
    ):
        with pytest.raises(ParameterError):
            ApproximateTime(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="topic must be in"):
        ApproximateTime(2).add(2, 0)
    with pytest.raises(ParameterError, match="1-D"):
        approximate_time([[[0, 1]], [0, 1]])
    with pytest.raises(TypeError):
        ApproximateTime(2.0)  # type: ignore[arg-type]


# ---- MatchOptions -----------------------------------------------------------------------


def test_match_options_defaults_and_fields() -> None:
    m = MatchOptions()
    assert dataclasses.asdict(m) == {
        "mode": "approx",
        "age_penalty": 0.1,
        "max_interval_ns": 100_000_000,
        "queue_size": None,
        "flush": False,
        "max_gap_ns": 200_000_000,
    }
    # The keyword form names exactly the fields.
    assert set(MatchFields.__annotations__) == {f.name for f in dataclasses.fields(MatchOptions)}
    assert match_options() == m
    assert match_options(m) is m
    assert match_options(m, mode="interpolate", max_gap_ns=5) == MatchOptions(
        mode="interpolate", max_gap_ns=5
    )
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.mode = "interpolate"  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"mode": "nearest"}, "unknown match mode 'nearest'"),
        ({"age_penalty": float("inf")}, "age_penalty must be a finite number >= 0"),
        ({"age_penalty": True}, "age_penalty must be a finite number >= 0"),
        ({"max_interval_ns": -1}, r"max_interval_ns must be an integer in \[0, \d+\] or None"),
        ({"queue_size": 0}, r"queue_size must be an integer in \[1, \d+\] or None"),
        ({"max_gap_ns": None}, r"max_gap_ns must be an integer in \[1, \d+\]; got None"),
        ({"max_gap_ns": 1.0}, r"max_gap_ns must be an integer"),
    ],
)
def test_match_options_are_validated_once_made(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        MatchOptions(**kwargs)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match=match):
        match_options(MatchOptions(), **kwargs)  # type: ignore[arg-type]


def test_array_api_accepts_a_2d_array_and_empty_topics() -> None:
    got = approximate_time(np.array([[0, 10, 20], [1, 11, 21]]), flush=True)
    assert got.dtype == np.int64
    assert got.tolist() == [[0, 0], [1, 1], [2, 2]]
    assert approximate_time([[], []]).shape == (0, 2)
    assert approximate_time([[1, 2], [], [3]], flush=True).shape == (0, 3)


# ---- fast path vs reference -------------------------------------------------------------


def reference(
    stamps: Sequence[Sequence[int]], *, flush: bool = False, **options: object
) -> list[list[int]]:
    """The event implementation fed in stamp order, equal stamps lower topic first."""
    s = ApproximateTime(len(stamps), **options)  # type: ignore[arg-type]
    events = sorted((v, t, k) for t, arr in enumerate(stamps) for k, v in enumerate(arr))
    out = [list(m) for v, t, _ in events for m in s.add(t, v)]
    if flush:
        out += [list(m) for m in s.flush()]
    return out


small_topic = st.lists(st.integers(0, 40), max_size=14).map(sorted)
wide_topic = st.lists(st.integers(0, 10**6), max_size=14).map(sorted)
topic = st.one_of(small_topic, wide_topic)
age = st.sampled_from([0.0, 0.1, 0.5, 1.0, 1 / 3, 2.5])
maybe_interval = st.none() | st.integers(0, 50) | st.integers(0, 10**6)
bounds = st.none() | st.lists(st.integers(0, 15), min_size=2, max_size=2)


@given(topic, topic, age, maybe_interval, bounds, st.booleans())
def test_fast_two_topic_path_equals_reference(
    a: list[int],
    b: list[int],
    age_penalty: float,
    max_interval: int | None,
    lower: list[int] | None,
    flush: bool,
) -> None:
    opts: dict[str, object] = {
        "age_penalty": age_penalty,
        "max_interval_ns": max_interval,
        "lower_bounds_ns": lower,
    }
    got = approximate_time([a, b], flush=flush, **opts)  # type: ignore[arg-type]
    assert got.tolist() == reference([a, b], flush=flush, **opts)


@given(
    st.lists(st.integers(-(10**6), 10**6), min_size=1, max_size=30).map(sorted),
    st.lists(st.integers(-(10**6), 10**6), min_size=1, max_size=30).map(sorted),
    st.integers(0, 2),
    st.booleans(),
)
def test_fast_path_at_epoch_scale(a: list[int], b: list[int], scale: int, flush: bool) -> None:
    # Stamps near 1.7e18 ns (beyond float64 precision) and a spread up to 1e6 s.
    base = 1_700_000_000 * S
    a2 = [base + v * 10 ** (3 * scale) for v in a]
    b2 = [base + v * 10 ** (3 * scale) for v in b]
    assert approximate_time([a2, b2], flush=flush).tolist() == reference([a2, b2], flush=flush)


def test_fast_path_on_realistic_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(3)
    base = 1_700_000_000 * S
    img = np.sort(base + np.arange(300) * 33_333_333 + rng.integers(-3_000_000, 3_000_000, 300))
    odo = np.sort(base + np.arange(1000) * 10_000_000 + rng.integers(-500_000, 500_000, 1000))
    want = reference([img.tolist(), odo.tolist()], flush=True)
    # Make sure the fast path (not the reference fallback) produced the result.
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("slow path"))
    assert approximate_time([img, odo], flush=True).tolist() == want
    narrow = approximate_time([img, odo], flush=True, max_interval_ns=5_000_000)
    assert narrow.tolist() == reference(
        [img.tolist(), odo.tolist()], flush=True, max_interval_ns=5_000_000
    )


def test_fast_path_equals_reference_on_many_seeded_cases() -> None:
    """A deterministic sweep on top of hypothesis: ties, bounds, intervals, flush."""
    rng = np.random.default_rng(20240611)
    n_fast = 0
    for _ in range(1500):
        hi = int(rng.choice([4, 12, 60, 10**5]))
        a = np.sort(rng.integers(0, hi, int(rng.integers(1, 12)))).tolist()
        b = np.sort(rng.integers(0, hi, int(rng.integers(1, 12)))).tolist()
        opts: dict[str, object] = {
            "age_penalty": float(rng.choice([0.0, 0.1, 0.25, 1.0, 3.0])),
            "max_interval_ns": None if rng.random() < 0.5 else int(rng.integers(0, hi)),
            "lower_bounds_ns": [int(v) for v in rng.integers(0, hi // 4 + 1, 2)]
            if rng.random() < 0.5
            else None,
        }
        flush = bool(rng.random() < 0.5)
        lower = opts["lower_bounds_ns"] or [0, 0]
        n_fast += approximate.fast_path_applies([np.array(a), np.array(b)], lower)  # type: ignore[arg-type]
        got = approximate_time([a, b], flush=flush, **opts)  # type: ignore[arg-type]
        assert got.tolist() == reference([a, b], flush=flush, **opts), (a, b, opts, flush)
    assert n_fast > 750  # most cases exercise the fast path


def test_violated_lower_bound_falls_back_to_reference() -> None:
    # Topic 0 promises 4 ns spacing but has two messages 1 ns apart: ROS publishes early.
    a, b = [0, 1, 10], [5]
    lower = [4, 0]
    assert approximate_time([a, b], lower_bounds_ns=lower).tolist() == reference(
        [a, b], lower_bounds_ns=lower
    )


def test_huge_span_falls_back_to_reference() -> None:
    a = [-(1 << 62), 0, 1 << 62]
    b = [1, 1 << 62]
    assert approximate_time([a, b], flush=True).tolist() == reference([a, b], flush=True)


# ---- bounded queues: the certified two-topic path vs the reference ----------------------


def periodic(rng: np.random.Generator, n: int, period: int, *, drop: float = 0.0) -> list[int]:
    """A jittered periodic stream (jitter up to one period), some messages dropped."""
    s = np.arange(n) * period + rng.integers(-period, period + 1, n)
    out: list[int] = np.sort(s[rng.random(n) >= drop]).tolist()
    return out


@given(topic, topic, st.integers(1, 8), age, maybe_interval, bounds, st.booleans())
def test_bounded_two_topic_path_equals_reference(
    a: list[int],
    b: list[int],
    queue_size: int,
    age_penalty: float,
    max_interval: int | None,
    lower: list[int] | None,
    flush: bool,
) -> None:
    opts: dict[str, object] = {
        "queue_size": queue_size,
        "age_penalty": age_penalty,
        "max_interval_ns": max_interval,
        "lower_bounds_ns": lower,
    }
    got = approximate_time([a, b], flush=flush, **opts)  # type: ignore[arg-type]
    assert got.tolist() == reference([a, b], flush=flush, **opts)


def test_queue_bound_certificate_is_used_and_sound_on_seeded_streams() -> None:
    """Periodic streams with drops: the certificate must hold often, and sometimes with no
    room to spare (one slot less changes the reference's sets), and always be right."""
    rng = np.random.default_rng(20261217)
    n_holds = n_tight = 0
    for _ in range(400):
        m = int(rng.integers(5, 40))
        pa, pb = int(rng.integers(2, 10)), int(rng.integers(2, 10))
        drop = float(rng.choice([0.0, 0.1, 0.3]))
        a = periodic(rng, m, pa, drop=drop)
        b = periodic(rng, m * pa // pb + 1, pb, drop=drop)
        if not a or not b:
            continue
        q = int(rng.integers(1, 7))
        opts: dict[str, object] = {
            "age_penalty": float(rng.choice([0.0, 0.1, 0.5])),
            "max_interval_ns": None if rng.random() < 0.6 else int(rng.integers(0, 3 * pa)),
        }
        flush = bool(rng.random() < 0.5)
        want = reference([a, b], flush=flush, queue_size=q, **opts)
        got = approximate_time([a, b], flush=flush, queue_size=q, **opts)  # type: ignore[arg-type]
        assert got.tolist() == want, (a, b, q, opts, flush)
        ref = ApproximateTime(2, **opts)  # type: ignore[arg-type]
        res = approximate_batch.two_topics(np.array(a), np.array(b), ref._walk_params(flush=flush))
        if approximate_batch.queue_bound_holds(res, q, flush=flush):
            n_holds += 1
            assert res.sets.tolist() == want
            if q > 1:
                smaller = reference([a, b], flush=flush, queue_size=q - 1, **opts)
                n_tight += smaller != want
    assert n_holds > 80
    assert n_tight > 5


def test_bounded_queue_takes_the_fast_path_on_realistic_streams(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(4)
    base = 1_700_000_000 * S
    img = np.sort(base + np.arange(300) * 33_333_333 + rng.integers(-3_000_000, 3_000_000, 300))
    odo = np.sort(base + np.arange(1000) * 10_000_000 + rng.integers(-500_000, 500_000, 1000))
    stamps = [img.tolist(), odo.tolist()]
    want = {q: reference(stamps, flush=True, queue_size=q) for q in (1, 10)}
    assert approximate_time([img, odo], flush=True, queue_size=1).tolist() == want[1]
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("slow path"))
    assert approximate_time([img, odo], flush=True, queue_size=10).tolist() == want[10]
    monkeypatch.setattr(approximate, "bounded_pair", lambda *a, **k: pytest.fail("ref"))
    with pytest.raises(pytest.fail.Exception, match="ref"):
        approximate_time([img, odo], queue_size=1)  # the bound binds: not certified


def test_queue_bound_certificate_counts_the_flush_message() -> None:
    # (1, 0) waits for a later message of topic 1; the flush's late message of topic 0
    # arrives first and, with a queue of 1, pushes message 1 ns out.
    a, b = [1], [0]
    assert reference([a, b], flush=True, queue_size=1) == []
    assert reference([a, b], flush=True) == [[0, 0]]
    for q in (1, 2):
        got = approximate_time([a, b], flush=True, queue_size=q).tolist()
        assert got == reference([a, b], flush=True, queue_size=q)


def test_bounded_queue_cuts_between_closed_form_and_window_walk(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Regular streams with a few bursts: the queue bound binds only at the bursts, so the
    window walk must run there and only there, and the parts must join up exactly."""
    rng = np.random.default_rng(8)
    stretches: list[int] = []
    real = approximate.bounded_pair

    def counting(*args: object, **kwargs: object) -> object:
        sets, cut = real(*args, **kwargs)  # type: ignore[arg-type]
        stretches.append(-1 if cut is None else sum(cut))
        return sets, cut

    monkeypatch.setattr(approximate, "bounded_pair", counting)
    by_walk = total = 0
    for case in range(16):
        n = 1200
        a = np.sort(np.arange(n) * 10 + rng.integers(-3, 4, n))
        bursts = [c + np.arange(6) for c in rng.integers(0, n * 10, 3)]
        b = np.sort(np.concatenate([np.arange(n) * 10 + 5 + rng.integers(-3, 4, n), *bursts]))
        opts: dict[str, object] = {
            "queue_size": int(rng.integers(2, 5)),
            "max_interval_ns": None if case % 3 else 8,
            "age_penalty": float(rng.choice([0.0, 0.1])),
        }
        stretches.clear()
        flush = bool(case % 2)
        got = approximate_time([a, b], flush=flush, **opts)  # type: ignore[arg-type]
        assert got.tolist() == reference([a.tolist(), b.tolist()], flush=flush, **opts)
        assert stretches  # the bound binds somewhere
        by_walk += sum(v for v in stretches if v > 0)
        total += a.size + b.size
    assert by_walk < total // 2  # and most of the input went the closed-form way


def test_reference_cut_points() -> None:
    s = ApproximateTime(2, queue_size=2, age_penalty=0.5)
    assert s._cut() == (0, 0)
    s.add(1, 0)
    assert s._cut() == (0, 0)  # topic 0 empty: a new instance fed b_0 is in this state
    s.add(0, 5)  # candidate (0, 0) waits for topic 1's next message
    assert s._cut() is None
    assert s.add(1, 9) == [(0, 0)]  # (9 - 5) * 1.5 >= 5 - 0: not replaced
    assert s._cut() == (1, 1)  # b_1 (9 ns) still queued
    s.add(1, 10)
    s.add(1, 11)  # queue 1 overflows: b_1 is dropped
    assert s.queue_drops == (0, 1)
    assert s._cut() is None  # a new instance would not know of the drop


# ---- more than two topics: the sweep vs the reference ----------------------------------


@given(
    st.lists(topic, min_size=3, max_size=4),
    age,
    maybe_interval,
    st.none() | st.integers(0, 15),
    st.booleans(),
)
def test_sweep_equals_reference(
    stamps: list[list[int]],
    age_penalty: float,
    max_interval: int | None,
    lower: int | None,
    flush: bool,
) -> None:
    opts: dict[str, object] = {
        "age_penalty": age_penalty,
        "max_interval_ns": max_interval,
        "lower_bounds_ns": lower,
    }
    got = approximate_time(stamps, flush=flush, **opts)  # type: ignore[arg-type]
    assert got.tolist() == reference(stamps, flush=flush, **opts)


def test_sweep_equals_reference_on_seeded_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    """Jitter, drops, bursts of duplicates, ties, bounds, intervals, flush; 3-5 topics."""
    rng = np.random.default_rng(20261218)
    cases = []
    for _ in range(500):
        n = int(rng.integers(3, 6))
        stamps = []
        for _ in range(n):
            s = periodic(rng, int(rng.integers(1, 30)), int(rng.integers(1, 12)), drop=0.2)
            if s and rng.random() < 0.3:
                s = sorted(s + rng.choice(s, size=min(4, len(s))).tolist())  # a burst
            stamps.append(s)
        opts: dict[str, object] = {
            "age_penalty": float(rng.choice([0.0, 0.1, 0.25, 1.0])),
            "max_interval_ns": None if rng.random() < 0.5 else int(rng.integers(0, 20)),
            "lower_bounds_ns": None if rng.random() < 0.5 else [0] * n,
        }
        flush = bool(rng.random() < 0.5)
        cases.append((stamps, opts, flush, reference(stamps, flush=flush, **opts)))
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("slow path"))
    for stamps, opts, flush, want in cases:
        got = approximate_time(stamps, flush=flush, **opts)  # type: ignore[arg-type]
        assert got.tolist() == want, (stamps, opts, flush)


@given(
    st.lists(
        st.lists(st.integers(-(10**6), 10**6), min_size=1, max_size=20).map(sorted),
        min_size=2,
        max_size=3,
    ),
    st.none() | st.integers(1, 4),
    st.booleans(),
)
def test_new_paths_at_epoch_scale(
    stamps: list[list[int]], queue_size: int | None, flush: bool
) -> None:
    # Bounded two-topic and unbounded three-topic inputs near 1.7e18 ns, spread to 1e3 s.
    base = 1_700_000_000 * S
    big = [[base + v * 1_000_000 for v in s] for s in stamps]
    if len(big) == 3:
        queue_size = None
    got = approximate_time(big, queue_size=queue_size, flush=flush).tolist()
    assert got == reference(big, queue_size=queue_size, flush=flush)


def test_sweep_sees_the_queues_as_they_were_at_the_end_of_input() -> None:
    # Topic 0 ends at 1 ns. When the reference sets it aside, topic 1's next message (11 ns)
    # has not arrived, and with its virtual stand-in the set (1, 1, 3) is not proved
    # optimal; with the real message it would be.
    stamps, lower = [[1], [1, 11], [3]], [2, 0, 2]
    assert reference(stamps, lower_bounds_ns=lower) == []
    assert approximate_time(stamps, lower_bounds_ns=lower).tolist() == []
    assert approximate_time(stamps, lower_bounds_ns=lower, flush=True).tolist() == reference(
        stamps, lower_bounds_ns=lower, flush=True
    )


def test_sweep_on_realistic_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(5)
    base = 1_700_000_000 * S
    cam = np.sort(base + np.arange(300) * 33_333_333 + rng.integers(-3_000_000, 3_000_000, 300))
    odo = np.sort(base + np.arange(1000) * 10_000_000 + rng.integers(-500_000, 500_000, 1000))
    cam2 = cam + rng.integers(5_000_000, 9_000_000, 300)
    stamps = [cam.tolist(), odo.tolist(), np.sort(cam2).tolist()]
    want = reference(stamps, flush=True)
    narrow = reference(stamps, max_interval_ns=8_000_000)
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("slow path"))
    assert approximate_time(stamps, flush=True).tolist() == want
    assert approximate_time(stamps, max_interval_ns=8_000_000).tolist() == narrow
    assert len(want) > 250


def test_sweep_is_not_used_where_it_does_not_apply(monkeypatch: pytest.MonkeyPatch) -> None:
    # Bounded queues take the certified sweep or the window walk, violated lower bounds
    # the reference: never the unbounded sweep.
    stamps = [[0, 1, 10], [5], [6]]
    monkeypatch.setattr(approximate, "sweep", lambda *a, **k: pytest.fail("sweep"))
    for opts in ({"queue_size": 1}, {"lower_bounds_ns": [4, 0, 0]}):
        got = approximate_time(stamps, **opts)
        assert got.tolist() == reference(stamps, **opts)
    with pytest.raises(pytest.fail.Exception, match="sweep"):
        approximate_time(stamps)


# ---- properties of the policy ---------------------------------------------------------


@st.composite
def arrivals_strategy(
    draw: st.DrawFn, *, sorted_topics: bool = True
) -> tuple[int, list[int], list[int]]:
    """(n_topics, topic of each arrival, stamp of each arrival), any interleaving."""
    n = draw(st.integers(2, 4))
    per_topic = []
    for _ in range(n):
        stamps = draw(st.lists(st.integers(0, 30), max_size=10))
        per_topic.append(sorted(stamps) if sorted_topics else stamps)
    order = draw(st.permutations([t for t in range(n) for _ in per_topic[t]]))
    pos = [0] * n
    stamps_out = []
    for t in order:
        stamps_out.append(per_topic[t][pos[t]])
        pos[t] += 1
    return n, list(order), stamps_out


def feed(
    n: int, topics: list[int], stamps: list[int], *, flush: bool, **options: object
) -> list[tuple[int, ...]]:
    s = ApproximateTime(n, **options)  # type: ignore[arg-type]
    out = [m for t, v in zip(topics, stamps, strict=True) for m in s.add(t, v)]
    return out + s.flush() if flush else out


@given(
    arrivals_strategy(sorted_topics=False),
    st.none() | st.integers(1, 4),
    age,
    maybe_interval,
    st.booleans(),
)
def test_messages_are_used_once_and_sets_never_cross(
    arr: tuple[int, list[int], list[int]],
    queue_size: int | None,
    age_penalty: float,
    max_interval: int | None,
    flush: bool,
) -> None:
    n, topics, stamps = arr
    out = feed(
        n,
        topics,
        stamps,
        flush=flush,
        queue_size=queue_size,
        age_penalty=age_penalty,
        max_interval_ns=max_interval,
    )
    counts = [topics.count(t) for t in range(n)]
    for col in range(n):
        used = [m[col] for m in out]
        assert all(0 <= i < counts[col] for i in used)
        assert all(x < y for x, y in itertools.pairwise(used))  # once, in order


@given(arrivals_strategy(), age, maybe_interval)
def test_unbounded_output_is_independent_of_cross_topic_arrival_order(
    arr: tuple[int, list[int], list[int]],
    age_penalty: float,
    max_interval: int | None,
) -> None:
    n, topics, stamps = arr
    per_topic = [[v for t, v in zip(topics, stamps, strict=True) if t == k] for k in range(n)]
    opts = {"age_penalty": age_penalty, "max_interval_ns": max_interval}
    canonical = reference(per_topic, flush=True, **opts)
    flushed = feed(n, topics, stamps, flush=True, **opts)
    assert [list(m) for m in flushed] == canonical
    # Without flush, only how far the last pending sets got differs: always a prefix.
    partial = [list(m) for m in feed(n, topics, stamps, flush=False, **opts)]
    assert partial == canonical[: len(partial)]


@given(arrivals_strategy(), st.none() | st.integers(1, 4), age, st.integers(0, 30), st.booleans())
def test_every_set_obeys_max_interval(
    arr: tuple[int, list[int], list[int]],
    queue_size: int | None,
    age_penalty: float,
    max_interval: int,
    flush: bool,
) -> None:
    n, topics, stamps = arr
    per_topic = [[v for t, v in zip(topics, stamps, strict=True) if t == k] for k in range(n)]
    out = feed(
        n,
        topics,
        stamps,
        flush=flush,
        queue_size=queue_size,
        age_penalty=age_penalty,
        max_interval_ns=max_interval,
    )
    for m in out:
        vals = [per_topic[t][i] for t, i in enumerate(m)]
        assert max(vals) - min(vals) <= max_interval
