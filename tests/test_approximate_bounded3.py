"""The unrolled three-topic window walk (approximate_bounded3) against the event reference
and the N-topic walk, on seeded random streams: small queues, drop-heavy streams, cuts."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from labeltools._typing import IntArray
from labeltools.sync import approximate, approximate_bounded, approximate_bounded3
from labeltools.sync.approximate import approximate_time
from labeltools.sync.approximate_params import WalkParams
from tests.test_approximate_bounded import cam_odo, cases, params, ref_sets, resumed


def drop_heavy(rng: np.random.Generator) -> list[IntArray]:
    """Three topics, one much faster than the others, with bursts: a queue of 1-3 drops
    most of the fast topic's messages and searches are interrupted often."""
    span = int(rng.integers(150, 400))
    slow = [int(rng.integers(8, 20)), int(rng.integers(8, 20))]
    fast = int(rng.integers(1, 4))
    out = []
    for per in (slow[0], fast, slow[1]):
        m = span // per
        s = np.arange(m) * per + rng.integers(-(per // 2), per // 2 + 1, m)
        if rng.random() < 0.5:  # a burst of messages close together
            at = int(rng.integers(0, span))
            s = np.concatenate([s, at + np.arange(int(rng.integers(2, 8)))])
        out.append(np.sort(s).astype(np.int64))
    rng.shuffle(out)
    return out


def test_unrolled_walk_equals_reference_and_n_topic_walk() -> None:
    for stamps, qs, opts, flush in cases(21, 400, (3, 3)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(3, queue_size=qs, flush=flush, **opts)
        got, cut = approximate_bounded3.bounded3(stamps, p)
        assert cut is None
        assert got.tolist() == want, (stamps, qs, opts, flush)
        assert approximate_bounded.bounded(stamps, p)[0].tolist() == want


def test_unrolled_walk_in_the_drop_heavy_regime() -> None:
    rng = np.random.default_rng(22)
    drops = 0
    for i in range(150):
        stamps = drop_heavy(rng)
        qs = int(rng.choice([1, 2, 3]))
        opts = {
            "age_penalty": float(rng.choice([0.0, 0.1, 1.0])),
            "max_interval_ns": None if i % 3 else int(rng.integers(2, 15)),
        }
        flush = bool(i % 2)
        ref = approximate.ApproximateTime(3, queue_size=qs, **opts)
        want = approximate.run_reference(ref, stamps, flush=flush).tolist()
        drops += sum(ref.queue_drops)
        got, _ = approximate_bounded3.bounded3(
            stamps, params(3, queue_size=qs, flush=flush, **opts)
        )
        assert got.tolist() == want, (stamps, qs, opts, flush)
        assert approximate_time(stamps, queue_size=qs, flush=flush, **opts).tolist() == want
    assert drops > 3000  # the bound binds hard


def test_unrolled_walk_cuts_where_the_n_topic_walk_does() -> None:
    # The same cut as the N-topic walk; matching the rest from the cut on joins up.
    n_cuts = 0
    for stamps, qs, opts, flush in cases(23, 200, (3, 3)):
        want = ref_sets(stamps, flush=flush, queue_size=qs, **opts)
        p = params(3, queue_size=qs, flush=flush, **opts)
        for least in (1, 4, sum(s.size for s in stamps) // 2):
            head, cut = approximate_bounded3.bounded3(stamps, p, least=least)
            other, other_cut = approximate_bounded.bounded(stamps, p, least=least)
            assert (head.tolist(), cut) == (other.tolist(), other_cut)
            if cut is None:
                assert head.tolist() == want
                continue
            n_cuts += 1
            got = resumed(approximate_bounded3.bounded3, stamps, head, cut, p)
            assert got == want, (stamps, qs, opts, flush, least)
    assert n_cuts > 100


def test_unrolled_walk_with_lower_bounds_and_at_epoch_scale() -> None:
    rng = np.random.default_rng(24)
    for stamps, qs, _, flush in cases(25, 80, (3, 3)):
        big = [1_700_000_000 * 10**9 + s * 1_000_000 for s in stamps]
        lower = [int(np.diff(s).min()) if s.size > 1 else 0 for s in big]
        opts = {"lower_bounds_ns": lower, "age_penalty": float(rng.choice([0.0, 0.1, 0.5]))}
        want = ref_sets(big, flush=flush, queue_size=qs, **opts)
        got, _ = approximate_bounded3.bounded3(big, params(3, queue_size=qs, flush=flush, **opts))
        assert got.tolist() == want


@pytest.mark.parametrize("queue_size", [1, 3])
def test_three_topic_bounded_queue_takes_the_unrolled_walk(
    monkeypatch: pytest.MonkeyPatch, queue_size: int
) -> None:
    rng = np.random.default_rng(26)
    stamps = cam_odo(rng, 10, cams=2)
    calls: list[int] = []
    real = approximate_bounded3.bounded3

    def counting(topics: list[IntArray], p: WalkParams, **kwargs: Any) -> Any:
        calls.append(len(topics))
        return real(topics, p, **kwargs)

    monkeypatch.setattr(approximate_bounded3, "bounded3", counting)
    monkeypatch.setattr(approximate, "run_reference", lambda *a, **k: pytest.fail("reference"))
    for flush in (False, True):
        want = ref_sets(stamps, flush=flush, queue_size=queue_size)
        assert approximate_time(stamps, queue_size=queue_size, flush=flush).tolist() == want
    assert calls and set(calls) == {3}
    with pytest.raises(ValueError, match="three topics"):
        real(stamps[:2], params(2, queue_size=3))
