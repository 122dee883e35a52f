"""The window walks (bounded queues), the N-topic queue-bound certificate and the sweep's
table of searches, each against the event reference on seeded random inputs."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from labeltools._typing import IntArray
from labeltools.sync import approximate, approximate_bounded, approximate_memo, approximate_sweep
from labeltools.sync.approximate import ApproximateTime, approximate_time, run_reference
from labeltools.sync.approximate_params import WalkParams

S = 1_000_000_000
BASE = 1_700_000_000 * S


def ref_sets(stamps: list[IntArray], *, flush: bool, **opts: Any) -> list[list[int]]:
    """The event reference fed in stamp order (equal stamps: lower topic first)."""
    out: list[list[int]] = run_reference(
        ApproximateTime(len(stamps), **opts), stamps, flush=flush
    ).tolist()
    return out


def params(
    n: int, *, queue_size: int | None = None, flush: bool = False, **opts: Any
) -> WalkParams:
    """The parameters the paths take, as approximate_time derives them."""
    return ApproximateTime(n, queue_size=queue_size, **opts)._walk_params(flush=flush)


def constants(n: int, **opts: Any) -> dict[str, Any]:
    """The exact constants of :func:`params` as keyword arguments (the table of searches
    takes ``k`` and ``max_interval``)."""
    p = params(n, **opts)
    return {"k": p.k, "max_interval": p.max_interval, "lower": p.lower}


def messy(rng: np.random.Generator, n: int) -> list[IntArray]:
    """Short jittered periodic topics with gaps, equal stamps and bursts of duplicates."""
    out = []
    for _ in range(n):
        m, per = int(rng.integers(1, 30)), int(rng.integers(1, 12))
        s = np.arange(m) * per + rng.integers(-per, per + 1, m)
        s = s[rng.random(m) >= 0.2]
        if not s.size:
            s = np.array([int(rng.integers(0, 20))])
        if rng.random() < 0.3:  # a burst of duplicates
            s = np.concatenate([s, rng.choice(s, size=min(4, s.size))])
        out.append(np.sort(s).astype(np.int64))
    return out


def regular(rng: np.random.Generator, n: int) -> list[IntArray]:
    """Topics at different rates over the same span, where small queues bind now and then."""
    span = int(rng.integers(100, 300))
    out = []
    for _ in range(n):
        per = int(rng.integers(2, 12))
        m = span // per
        s = np.arange(m) * per + rng.integers(-(per // 2), per // 2 + 1, m)
        s = s[rng.random(m) >= float(rng.choice([0.0, 0.1, 0.3]))]
        out.append(np.sort(s if s.size else np.array([5])).astype(np.int64))
    return out


def options(rng: np.random.Generator, stamps: list[IntArray]) -> dict[str, Any]:
    """Random options; lower bounds, when given, respected by the stamps."""
    lower = None
    if rng.random() < 0.4:
        lower = [int(np.diff(s).min()) if s.size > 1 else int(rng.integers(0, 9)) for s in stamps]
    return {
        "age_penalty": float(rng.choice([0.0, 0.1, 0.25, 1.0, 1 / 3])),
        "max_interval_ns": None if rng.random() < 0.6 else int(rng.integers(0, 20)),
        "lower_bounds_ns": lower,
    }


def resumed(
    walk: Any, stamps: list[IntArray], head: IntArray, cut: list[int], p: WalkParams
) -> list[list[int]]:
    """The sets of ``head`` (matched up to ``cut``) and of ``walk`` run again from the cut,
    in the input's indices: what the whole input gives if the cut is sound."""
    rest, _ = walk([s[x:] for s, x in zip(stamps, cut, strict=True)], p)
    got = np.concatenate([head, rest + np.array(cut)]) if rest.size else head
    out: list[list[int]] = got.tolist()
    return out


def cases(seed: int, count: int, topics: tuple[int, int]) -> list[tuple[Any, ...]]:
    rng = np.random.default_rng(seed)
    out = []
    for i in range(count):
        n = int(rng.integers(topics[0], topics[1] + 1))
        stamps = messy(rng, n) if i % 2 else regular(rng, n)
        qs = int(rng.choice([1, 2, 3, 5, 10]))
        out.append((stamps, qs, options(rng, stamps), bool(rng.random() < 0.5)))
    return out


# ---- two topics: the unrolled window walk ----------------------------------------------


def test_pair_walk_equals_reference() -> None:
    for stamps, qs, opts, flush in cases(1, 700, (2, 2)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(2, queue_size=qs, flush=flush, **opts)
        got, cut = approximate_bounded.bounded_pair(*stamps, p)
        assert cut is None
        assert got.tolist() == want, (stamps, qs, opts, flush)
        assert approximate_time(stamps, queue_size=qs, flush=flush, **opts).tolist() == want


def test_pair_walk_cuts_where_a_new_policy_can_take_over() -> None:
    # Matching up to the cut, then the rest from the cut on, gives the whole result.
    n_cuts = 0
    for stamps, qs, opts, flush in cases(2, 300, (2, 2)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(2, queue_size=qs, flush=flush, **opts)
        a, b = stamps
        for least in (0, 3, (a.size + b.size) // 2):
            head, cut = approximate_bounded.bounded_pair(a, b, p, least=least)
            if cut is None:
                assert head.tolist() == want
                continue
            n_cuts += 1
            x, y = cut
            rest, _ = approximate_bounded.bounded_pair(a[x:], b[y:], p)
            got = np.concatenate([head, rest + np.array([x, y])]) if rest.size else head
            assert got.tolist() == want, (stamps, qs, opts, flush, least)
    assert n_cuts > 200


def cam_odo(rng: np.random.Generator, seconds: int, *, cams: int = 1) -> list[IntArray]:
    """The benchmark's streams, shorter: 30 Hz cameras (+-3 ms) and 100 Hz odometry."""
    nc, no = 30 * seconds, 100 * seconds
    cam = np.sort(BASE + np.arange(nc) * 33_333_333 + rng.integers(-3_000_000, 3_000_001, nc))
    odo = np.sort(BASE + np.arange(no) * 10_000_000 + rng.integers(-500_000, 500_001, no))
    out = [cam, odo]
    if cams == 2:
        out.append(np.sort(cam + rng.integers(5_000_000, 9_000_001, cam.size)))
    return out


def test_window_walks_on_realistic_streams(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(6)
    two, three = cam_odo(rng, 20), cam_odo(rng, 10, cams=2)
    want = {
        (n, q, f): ref_sets(s, flush=f, queue_size=q)
        for n, s in ((2, two), (3, three))
        for q in (1, 3, 10)
        for f in (False, True)
    }
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("reference"))
    for (n, q, f), sets in want.items():
        got = approximate_time(two if n == 2 else three, queue_size=q, flush=f)
        assert got.tolist() == sets, (n, q, f)
    r = ApproximateTime(2, queue_size=3)
    run_reference(r, two, flush=False)
    assert sum(r.queue_drops) > 10  # the bound binds


def test_dense_binding_takes_the_walk_and_sparse_binding_the_closed_form(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(7)
    a, b = cam_odo(rng, 60)
    calls: list[int] = []
    real = approximate.bounded_pair

    def counting(*args: Any, **kwargs: Any) -> Any:
        calls.append(kwargs.get("least", -1))
        return real(*args, **kwargs)

    monkeypatch.setattr(approximate, "bounded_pair", counting)
    want3 = ref_sets([a, b], flush=False, queue_size=3)
    assert approximate_time([a, b], queue_size=3).tolist() == want3
    assert calls == [-1]  # the whole input at once
    calls.clear()
    assert approximate_time([a, b], queue_size=10).tolist() == ref_sets(
        [a, b], flush=False, queue_size=10
    )
    assert calls == []  # proved not to bind


# ---- more topics: the N-topic window walk ----------------------------------------------


def test_n_topic_walk_equals_reference() -> None:
    for stamps, qs, opts, flush in cases(3, 500, (2, 4)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(len(stamps), queue_size=qs, flush=flush, **opts)
        got, cut = approximate_bounded.bounded(stamps, p)
        assert cut is None
        assert got.tolist() == want, (stamps, qs, opts, flush)
        assert approximate_time(stamps, queue_size=qs, flush=flush, **opts).tolist() == want


def test_n_topic_walk_at_epoch_scale() -> None:
    for stamps, qs, _, flush in cases(4, 60, (3, 4)):
        big = [BASE + s * 1_000_000 for s in stamps]
        want = ref_sets(big, flush=flush, queue_size=qs)
        got, _ = approximate_bounded.bounded(big, params(len(big), queue_size=qs, flush=flush))
        assert got.tolist() == want


# ---- more topics: the queue-bound certificate and the table of searches ---------------


def test_n_topic_walk_cuts_where_a_new_policy_can_take_over() -> None:
    n_cuts = 0
    for stamps, qs, opts, flush in cases(10, 200, (3, 4)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(len(stamps), queue_size=qs, flush=flush, **opts)
        for least in (1, 5, sum(s.size for s in stamps) // 2):
            head, cut = approximate_bounded.bounded(stamps, p, least=least)
            if cut is None:
                assert head.tolist() == want
                continue
            n_cuts += 1
            got = resumed(approximate_bounded.bounded, stamps, head, cut, p)
            assert got == want, (stamps, qs, opts, flush, least)
    assert n_cuts > 100


def test_n_topic_queue_bound_certificate_is_sound_and_sometimes_tight() -> None:
    n_holds = n_tight = n_cut = 0
    for stamps, _, opts, flush in cases(5, 250, (3, 4)):
        run = approximate_sweep.unbounded(stamps, params(len(stamps), flush=flush, **opts))
        for qs in range(2, 10):
            over = approximate_sweep.first_overflow(run, qs)
            want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
            if over is not None:
                # Up to the last cut before the first possible overflow, the same sets;
                # from there on, what a new policy fed the rest publishes.
                if (s := approximate_sweep.last_cut(run, over)) is not None:
                    n_cut += 1
                    assert run.sets[: s + 1].tolist() == want[: s + 1]
                    at = run.sets[s] + 1
                    rest = [t[x:] for t, x in zip(stamps, at.tolist(), strict=True)]
                    if all(t.size for t in rest):
                        more = ref_sets(rest, flush=flush, queue_size=qs, **opts)
                        assert (
                            np.array(more, dtype=np.int64).reshape(-1, len(stamps)) + at
                        ).tolist() == want[s + 1 :]
                continue
            n_holds += 1
            assert run.real_sets.tolist() == want, (stamps, qs, opts, flush)
            n_tight += ref_sets(stamps, flush=flush, queue_size=qs - 1, **opts) != want
            break
    assert n_holds > 30, n_holds
    assert n_tight >= 2, n_tight
    assert n_cut > 40, n_cut


def test_n_topic_bounded_queue_cuts_between_sweep_and_window_walk(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Regular streams with a few bursts: the bound binds only at the bursts, so the walk
    must run there and only there, and the parts must join up exactly."""
    rng = np.random.default_rng(12)
    walked: list[int] = []
    real = approximate.window_walk

    def counting(topics: list[IntArray], p: WalkParams, **kwargs: Any) -> Any:
        sets, cut = real(topics, p, **kwargs)
        walked.append(sum(t.size for t in topics) if cut is None else sum(cut))
        return sets, cut

    monkeypatch.setattr(approximate, "window_walk", counting)
    by_walk = total = 0
    for case in range(8):
        n = 1500
        a = np.sort(np.arange(n) * 10 + rng.integers(-3, 4, n))
        c = np.sort(np.arange(n) * 10 + 3 + rng.integers(-2, 3, n))
        bursts = [x + np.arange(6) for x in rng.integers(n * 3, n * 10, 2)]
        b = np.sort(np.concatenate([np.arange(n) * 10 + 5 + rng.integers(-3, 4, n), *bursts]))
        opts = {"queue_size": int(rng.integers(3, 5)), "max_interval_ns": None if case % 3 else 8}
        walked.clear()
        flush = bool(case % 2)
        got = approximate_time([a, b, c], flush=flush, **opts)
        assert got.tolist() == ref_sets([a, b, c], flush=flush, **opts)
        assert walked  # the bound binds somewhere
        by_walk += sum(walked)
        total += a.size + b.size + c.size
    assert by_walk < total // 2  # and most of the input went the sweep's way


def test_table_of_searches_is_used_and_equals_reference(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(8)
    stamps = cam_odo(rng, 10, cams=2)
    hits: list[int] = []
    real = approximate_memo.memo

    def counting(*args: Any, **kwargs: Any) -> Any:
        m = real(*args, **kwargs)
        hits.append(len(m.rows) if m else 0)
        return m

    monkeypatch.setattr(approximate_sweep, "memo", counting)
    for opts in ({}, {"max_interval_ns": 8_000_000}, {"age_penalty": 0.0}):
        for flush in (False, True):
            want = ref_sets(stamps, flush=flush, **opts)
            assert approximate_time(stamps, flush=flush, **opts).tolist() == want
    assert min(hits) > 150  # a table for most of the 300 sets (fewer with max_interval)


@pytest.mark.parametrize("lists_after", [1, 512])
def test_sweep_with_its_table_equals_reference_on_seeded_cases(
    monkeypatch: pytest.MonkeyPatch, lists_after: int
) -> None:
    monkeypatch.setattr(approximate_sweep, "_LISTS_AFTER", lists_after)
    for stamps, _, opts, flush in cases(9, 300, (3, 3)):
        want = ref_sets(stamps, flush=flush, **opts)
        assert approximate_time(stamps, flush=flush, **opts).tolist() == want, (
            stamps,
            opts,
            flush,
        )
