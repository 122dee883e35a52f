"""The sweep's table of searches (approximate_memo, dense numpy steps): every entry against
the event reference started at the entry's fronts, on seeded random streams."""

from __future__ import annotations

import numpy as np

from labeltools.sync import approximate_memo, approximate_sweep
from labeltools.sync.approximate import ApproximateTime, run_reference
from tests.test_approximate_bounded import cam_odo, cases, constants


def first_set(stamps: list[np.ndarray], fronts: list[int], **opts: object) -> list[int] | None:
    """The first set the event reference publishes fed the messages from ``fronts`` on."""
    rest = [s[f:] for s, f in zip(stamps, fronts, strict=True)]
    sets = run_reference(ApproximateTime(len(stamps), **opts), rest, flush=False)
    return (sets[0] + np.array(fronts)).tolist() if sets.size else None


def check_table(
    stamps: list[np.ndarray], rng: np.random.Generator, count: int, **opts: object
) -> int:
    """Compare up to ``count`` entries of the table for ``stamps`` with the reference;
    returns how many."""
    c = constants(len(stamps), **opts)
    ranks = approximate_sweep.arrival_ranks(stamps)
    table = approximate_memo.memo(stamps, ranks, k=c["k"], max_interval=c["max_interval"])
    assert table is not None
    radix = table.radix
    rows = list(table.rows.items())
    picked = rng.choice(len(rows), size=min(count, len(rows)), replace=False) if rows else []
    for i in picked:
        key, row = rows[int(i)]
        fronts = [key // radix[0], key % radix[0] // radix[1], key % radix[1]]
        assert table.key(fronts) == key
        got = table.sets[row].tolist()
        assert got == first_set(stamps, fronts, **opts), (stamps, opts, fronts)
        # The search reads at least the set's own messages.
        assert int(table.seen[row]) >= max(int(ranks[t][g]) for t, g in enumerate(got))
    return len(picked)


def test_table_entries_equal_reference_on_seeded_cases() -> None:
    rng = np.random.default_rng(31)
    checked = 0
    for stamps, _, options, _ in cases(32, 120, (3, 3)):
        opts = {k: v for k, v in options.items() if k != "lower_bounds_ns"}
        checked += check_table(stamps, rng, 20, **opts)
    assert checked > 1000


def test_table_entries_equal_reference_on_realistic_streams() -> None:
    rng = np.random.default_rng(33)
    stamps = cam_odo(rng, 10, cams=2)
    for opts in ({}, {"max_interval_ns": 8_000_000}, {"age_penalty": 0.0}, {"age_penalty": 1.0}):
        assert check_table(stamps, rng, 40, **opts) == 40
