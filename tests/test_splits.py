"""Splits and folds: partition, determinism, grouping, fractions, stability, gaps, errors."""

from __future__ import annotations

import hashlib

import numpy as np
import pandas as pd
import pytest
from hypothesis import assume, event, given
from hypothesis import strategies as st

from labeltools.errors import InputError
from labeltools.splits import (
    SPLIT_ORDER,
    Grouping,
    assign_folds,
    assign_splits,
    cut_groups,
    stable_uniform,
)
from tests.factories.frames import make_frames

NS = 10**9


def _frames(sizes, *, period_s=0.1, rooms=None, seed=0):
    """A small frames table: sequences of the given sizes, frames period_s apart."""
    rng = np.random.default_rng(seed)
    parts = []
    for i, n in enumerate(sizes):
        seq = f"s{i}"
        t = 10**18 + i * 10**13 + np.arange(n, dtype=np.int64) * round(period_s * NS)
        parts.append(
            pd.DataFrame(
                {
                    "frame_id": [f"{seq}-{j}" for j in range(n)],
                    "sequence": seq,
                    "timestamp_ns": t,
                    "x": rng.uniform(0, 10, n),
                    "y": rng.uniform(0, 10, n),
                    "yaw": rng.uniform(-np.pi, np.pi, n),
                    "room": rng.choice(rooms, n) if rooms else None,
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def _group_of(frames, by, block_s, stratify=None):
    if by == "random":
        key = frames["frame_id"]
    elif by == "sequence":
        key = frames["sequence"]
    else:
        t0 = frames.groupby("sequence")["timestamp_ns"].transform("min")
        k = (frames["timestamp_ns"] - t0) // round(block_s * NS)
        key = frames["sequence"] + "#" + k.astype(str)
    if stratify:
        key = frames[stratify].astype(str) + "|" + key
    return key


split_cases = st.fixed_dictionaries(
    {
        "sizes": st.lists(st.integers(1, 120), min_size=1, max_size=6),
        "by": st.sampled_from(["block", "sequence", "random"]),
        "test": st.sampled_from([0.1, 0.2, 0.25, 0.3]),
        "val": st.sampled_from([0.0, 0.1, 0.16, 0.2]),
        "block_s": st.sampled_from([0.5, 1.0, 3.0]),
        "seed": st.integers(0, 10),
    }
)


def _run(case, **kw):
    frames = _frames(case["sizes"])
    try:
        res = assign_splits(
            frames,
            test=case["test"],
            val=case["val"],
            by=case["by"],
            block_s=case["block_s"],
            seed=case["seed"],
            **kw,
        )
    except InputError as exc:
        # Only legitimate refusals: too few groups for the parts asked for, or a part
        # that cannot get frames.
        assert "cannot fill" in str(exc) or "got no frames" in str(exc)
        why = "cannot fill" if "cannot fill" in str(exc) else "empty part"
        event(f"refused (by={case['by']}): {why}")
        return frames, None
    return frames, res


@given(split_cases)
def test_splits_are_a_deterministic_disjoint_partition_of_whole_groups(case):
    frames, res = _run(case)
    # A refused case checks only its message (in _run); hypothesis draws another, so
    # every counted example checks the partition.
    assume(res is not None)
    vals = res.values
    assert res.keep.all()  # no gap, finite poses: every frame is assigned
    assert set(vals) <= set(SPLIT_ORDER)
    assert sum(res.report.counts.values()) == len(frames)
    # Deterministic.
    _, again = _run(case)
    assert again is not None
    assert list(again.values) == list(vals)
    # No group split across sets.
    groups = _group_of(frames, case["by"], case["block_s"])
    per_group = pd.Series(vals).groupby(groups.to_numpy()).nunique()
    assert (per_group == 1).all()
    # Fractions within one group of the target; two when a part had to be forced
    # non-empty (docs/splits.md; the exact bound is tested on cut_groups below).
    sizes = groups.value_counts()
    n = len(frames)
    fr = {"test": case["test"], "val": case["val"]}
    fr["train"] = 1 - fr["test"] - fr["val"]
    for part in SPLIT_ORDER:
        got = int((vals == part).sum())
        assert abs(got - fr[part] * n) <= 2 * sizes.max() + 1e-9
        if fr[part] > 0:
            assert got > 0


@given(
    st.lists(st.integers(1, 50), min_size=1, max_size=40),
    st.lists(st.sampled_from([0.0, 0.1, 0.2, 0.3]), min_size=2, max_size=4),
)
def test_cut_groups_within_one_group_unless_forced(sizes, fractions):
    assume(sum(fractions) > 0)
    s = np.asarray(sizes)
    part = cut_groups(s, fractions)
    assert (np.diff(part) >= 0).all()  # parts are consecutive stretches of the line
    n = s.sum()
    f = np.asarray(fractions) / sum(fractions)
    counts = np.bincount(part, weights=s, minlength=len(f))
    dev = np.abs(counts - f * n)
    need = int((f > 0).sum())
    if len(s) >= need:
        assert all(counts[p] > 0 for p in range(len(f)) if f[p] > 0)
    # Without any forcing (every positive part got a group by the midpoint rule), each
    # part is within one group of its target.
    mid = np.cumsum(s) - s / 2
    bounds = n * np.cumsum(f)[:-1]
    natural = np.searchsorted(bounds, mid, side="right")
    # A midpoint exactly on a boundary may go either way (both are the midpoint rule).
    tie = np.isclose(mid[:, None], bounds[None, :], rtol=0, atol=1e-9).any()
    if all((natural == p).any() for p in range(len(f)) if f[p] > 0):
        if not tie:
            assert (part == natural).all()
        assert (dev <= s.max() + 1e-9).all()
    else:
        assert (dev <= 2 * s.max() + 1e-9).all()


def test_hash_rule_is_blake2b_of_seed_and_key():
    d = hashlib.blake2b(b"7:run01#3", digest_size=8).digest()
    assert stable_uniform(["run01#3"], 7)[0] == int.from_bytes(d, "big") / 2**64
    u = stable_uniform([f"k{i}" for i in range(2000)], 0)
    assert u.min() >= 0 and u.max() < 1 and abs(u.mean() - 0.5) < 0.05


def test_block_split_fractions_groups_and_leakage():
    frames = make_frames(np.random.default_rng(1), n=12612, n_sequences=3)
    res = assign_splits(frames, test=0.2, val=0.16, block_s=30, seed=0)
    rep = res.report
    n = len(frames)
    assert rep.targets == {"test": 0.2, "val": 0.16, "train": pytest.approx(0.64)}
    for part, f in rep.targets.items():
        assert abs(rep.counts[part] - f * n) <= 300  # one 30 s block at 10 Hz
    assert rep.leakage_median_s is not None and rep.leakage_median_s > 1.0
    text = rep.summary()
    assert "30 s blocks" in text and "Warning" not in text
    assert rep.warnings == ()
    out = res.apply(frames)
    assert out["split"].tolist() == list(res.values)


def test_random_split_warns_and_reports_leakage():
    frames = make_frames(np.random.default_rng(2), n=3000, n_sequences=2)
    rep = assign_splits(frames, by="random", seed=1).report
    assert rep.leakage_median_s == pytest.approx(0.1)
    # The warning is in .warnings (the CLI prints it as a note), not in the summary.
    assert "leakage" in " ".join(rep.warnings) and "0.1 s" in rep.summary()
    assert abs(rep.counts["test"] - 600) <= 1


def test_sequence_split_keeps_sequences_whole_and_is_stable_when_adding_sequences():
    frames = _frames([50] * 20, seed=3)
    before = assign_splits(frames, by="sequence", test=0.2, val=0.2, seed=5)
    seq_split = pd.Series(before.values).groupby(frames["sequence"].to_numpy()).agg(set)
    assert all(len(s) == 1 for s in seq_split)
    more = pd.concat([frames, _frames([50] * 22, seed=3).iloc[1000:]], ignore_index=True)
    after = assign_splits(more, by="sequence", test=0.2, val=0.2, seed=5)
    changed = int((after.values[: len(frames)] != before.values).sum())
    added = len(more) - len(frames)
    # Only groups whose midpoint is within `added` frames of one of the 2 cuts can move.
    assert changed <= 2 * (added + 50)


def test_block_split_stable_when_adding_a_sequence():
    base = make_frames(np.random.default_rng(4), n=20000, n_sequences=5)
    extra = make_frames(np.random.default_rng(4), n=24000, n_sequences=6)
    extra = extra[extra["sequence"] == "run06"]
    a = assign_splits(base, seed=2)
    b = assign_splits(pd.concat([base, extra], ignore_index=True), seed=2)
    changed = int((b.values[: len(base)] != a.values).sum())
    assert changed <= 2 * (len(extra) + 300)


def test_gap_drops_frames_near_other_parts_and_reports_them():
    frames = make_frames(np.random.default_rng(5), n=6000, n_sequences=2)
    res = assign_splits(frames, block_s=20, gap_s=1.5, seed=0)
    rep = res.report
    dropped = int((~res.keep).sum())
    assert dropped == sum(rep.gap_dropped.values()) > 0
    assert "within 1.5 s of another part dropped" in rep.summary()
    kept = frames[res.keep].assign(split=res.values[res.keep])
    for _, seq in kept.groupby("sequence"):
        t = seq["timestamp_ns"].to_numpy()
        lab = seq["split"].to_numpy()
        for part in SPLIT_ORDER:
            mine, other = t[lab == part], np.sort(t[lab != part])
            if len(mine) and len(other):
                j = np.clip(np.searchsorted(other, mine), 1, len(other) - 1)
                near = np.minimum(np.abs(mine - other[j - 1]), np.abs(other[j] - mine))
                assert near.min() >= 1.5 * NS


def test_stratified_split_assigns_each_room_separately():
    frames = make_frames(np.random.default_rng(6), n=12000, n_sequences=4, rooms=("A", "B"))
    res = assign_splits(frames, stratify="room", block_s=30, seed=0)
    out = res.apply(frames)
    for _, room in out.groupby("room"):
        share = room["split"].value_counts(normalize=True)
        assert abs(share["test"] - 0.2) < 0.08
    groups = _group_of(frames, "block", 30.0, stratify="room")
    assert (pd.Series(res.values).groupby(groups.to_numpy()).nunique() == 1).all()
    assert "stratified by room" in res.report.summary()


def test_folds_partition_and_sizes():
    frames = make_frames(np.random.default_rng(7), n=9000, n_sequences=3)
    res = assign_folds(frames, folds=10, block_s=30, seed=0)
    folds = res.values.astype(int)
    counts = np.bincount(folds, minlength=10)
    assert counts.min() > 0 and (np.abs(counts - 900) <= 300).all()
    groups = _group_of(frames, "block", 30.0)
    assert (pd.Series(folds).groupby(groups.to_numpy()).nunique() == 1).all()
    again = assign_folds(frames, folds=10, block_s=30, seed=0)
    assert list(again.values) == list(res.values)
    out = res.apply(frames)
    assert str(out["fold"].dtype) == "Int16"
    assert "fold 9" in res.report.summary()


def test_nonfinite_poses_are_excluded_and_counted():
    frames = make_frames(np.random.default_rng(8), n=2000, nan_poses=9)
    res = assign_splits(frames, by="random", seed=0)
    assert res.report.nonfinite_dropped == 9
    assert int((~res.keep).sum()) == 9
    assert all(v is None for v in res.values[~res.keep])
    assert "9 frame(s) with a non-finite" in res.report.summary()


def test_different_seeds_give_different_splits():
    frames = _frames([30] * 30)
    a = assign_splits(frames, by="sequence", seed=0).values
    b = assign_splits(frames, by="sequence", seed=1).values
    assert list(a) != list(b)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"test": 0.6, "val": 0.4}, "leaves nothing for train"),
        ({"test": 0.7, "val": 0.5}, "leaves nothing for train"),
        ({"test": -0.1}, "test fraction must be in"),
        ({"test": 0.0, "val": 0.0}, "nothing to split off"),
        ({"by": "sequence"}, "2 sequence\\(s\\) cannot fill 3 split parts"),
        ({"stratify": "floor"}, "cannot stratify by 'floor': no such column"),
        ({"stratify": "room"}, "the column is empty"),
        ({"by": "sequence", "gap_s": 1.0}, "gap_s applies to block splits only"),
        ({"by": "shuffle"}, "by must be"),
        ({"block_s": 0.0}, "block_s must be a positive"),
    ],
)
def test_bad_split_input(kwargs, match):
    frames = _frames([40, 40])
    with pytest.raises(InputError, match=match):
        assign_splits(frames, **kwargs)


def test_block_split_needs_timestamps_and_folds_need_groups():
    frames = make_frames(np.random.default_rng(9), n=500, timestamps=False)
    with pytest.raises(InputError, match="needs timestamp_ns, but 500 frame"):
        assign_splits(frames)
    res = assign_splits(frames, by="random")  # no times: no leakage figure, still splits
    assert res.report.leakage_median_s is None
    with pytest.raises(InputError, match="folds must be an integer >= 2"):
        assign_folds(frames, folds=1)
    with pytest.raises(InputError, match="3 sequence\\(s\\) cannot fill 5 fold parts"):
        assign_folds(frames, folds=5, by="sequence")


def test_a_grouping_record_and_single_keywords_agree():
    frames = _frames([300, 300, 300])
    by_keyword = assign_splits(frames, block_s=5, gap_s=0.5, seed=3)
    by_record = assign_splits(frames, grouping=Grouping(block_s=5, gap_s=0.5, seed=3))
    mixed = assign_splits(frames, grouping=Grouping(block_s=5, gap_s=0.5, seed=0), seed=3)
    assert by_keyword.values.tolist() == by_record.values.tolist() == mixed.values.tolist()
    assert by_keyword.report == by_record.report == mixed.report
    # A different seed moves groups: the keyword really replaced the record's seed.
    assert assign_splits(frames, grouping=Grouping(block_s=5, gap_s=0.5)).values.tolist() != (
        mixed.values.tolist()
    )
    folds = assign_folds(frames, folds=3, grouping=Grouping(by="sequence"), seed=1)
    assert (
        folds.values.tolist()
        == assign_folds(frames, folds=3, by="sequence", seed=1).values.tolist()
    )
    with pytest.raises(
        TypeError,
        match="assign_folds\\(\\) got an unexpected keyword argument 'block'; "
        "it takes block_s, by, gap_s, seed, stratify",
    ):
        assign_folds(frames, folds=3, block=5)
    with pytest.raises(InputError, match="gap_s applies to block splits only"):
        Grouping(by="random", gap_s=1.0)


def test_default_block_length_follows_the_longest_sequence() -> None:
    from labeltools.splits import DEFAULT_BLOCK_S, default_block_s

    def frames_over(seconds: float) -> pd.DataFrame:
        t = np.linspace(0, seconds * 1e9, 201).astype(np.int64)
        return pd.DataFrame({"sequence": "s", "timestamp_ns": t})

    assert default_block_s(frames_over(20.0)) == 1.0  # 20 s / 16 = 1.25, rounded down
    assert default_block_s(frames_over(50.0)) == 2.0  # 3.1 s rounded down to 1-2-5
    assert default_block_s(frames_over(110.0)) == 5.0
    assert default_block_s(frames_over(3600.0)) == DEFAULT_BLOCK_S  # capped
    assert default_block_s(pd.DataFrame({"sequence": ["s"]})) == DEFAULT_BLOCK_S  # no times


def test_a_short_session_splits_with_the_default_blocks_and_says_so() -> None:
    n = 201  # 20 s at 10 Hz: one 30 s block could not make three parts
    frames = pd.DataFrame(
        {
            "frame_id": [f"f{i}" for i in range(n)],
            "sequence": "run1",
            "timestamp_ns": (np.arange(n) * 100_000_000).astype(np.int64),
            "x": np.arange(n, dtype=float),
            "y": 0.0,
            "yaw": 0.0,
        }
    )
    res = assign_splits(frames, test=0.2, val=0.16, seed=0)
    rep = res.report
    assert rep.block_s == 1.0 and rep.block_s_is_default
    assert all(rep.counts[p] > 0 for p in ("train", "val", "test"))
    assert "1 s blocks (default: the longest sequence / 16" in rep.summary()
    assert assign_splits(frames, block_s=1.0, seed=0).values.tolist() == res.values.tolist()
