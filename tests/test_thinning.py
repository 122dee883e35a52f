"""Density thinning: the cap's invariants (property tests), the grid, the frames step."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeltools.errors import InputError
from labeltools.thinning import (
    DensityGrid,
    ThinOptions,
    default_cell,
    density_grid,
    density_thin,
    heading_bin,
    thin_frames,
)
from tests.factories.frames import make_frames


def _cell_ids(x, y, yaw, cell, bins):
    """(ix, iy, heading) per point, computed independently of the module under test."""
    b = heading_bin(yaw, bins) if bins > 1 else np.zeros(len(x), dtype=np.int64)
    return list(zip(np.floor(x / cell).astype(int), np.floor(y / cell).astype(int), b, strict=True))


def _naive(x, y, yaw, t, *, threshold, cell, bins):
    """A per-cell Python loop: the obvious implementation of the documented rule."""
    cells = defaultdict(list)
    for i, c in enumerate(_cell_ids(x, y, yaw, cell, bins)):
        cells[c].append(i)
    keep = np.zeros(len(x), dtype=bool)
    for members in cells.values():
        idx = sorted(members, key=lambda i: (t[i], i))
        c = len(idx)
        if c <= threshold:
            chosen = range(c)
        elif threshold == 1:
            chosen = [(c - 1) // 2]
        else:
            chosen = {int(np.floor(k * (c - 1) / (threshold - 1) + 0.5)) for k in range(threshold)}
        for r in chosen:
            keep[idx[r]] = True
    return keep


@st.composite
def poses(draw, max_n=250):
    n = draw(st.integers(0, max_n))
    # Integer-ish coordinates on a small area force many points into shared cells.
    x = np.array(draw(st.lists(st.integers(-6, 6), min_size=n, max_size=n)), float) * 0.37
    y = np.array(draw(st.lists(st.integers(-4, 4), min_size=n, max_size=n)), float) * 0.41
    yaw = np.array(
        draw(st.lists(st.floats(-np.pi, np.pi), min_size=n, max_size=n)), dtype=float
    ).reshape(n)
    t = np.array(draw(st.lists(st.integers(0, 40), min_size=n, max_size=n)), dtype=np.int64)
    return x, y, yaw, t


params = st.fixed_dictionaries(
    {
        "threshold": st.integers(1, 6),
        "cell": st.sampled_from([0.3, 0.5, 1.0, 2.5]),
        "yaw_bins": st.sampled_from([1, 4, 8]),
        "seed": st.one_of(st.none(), st.integers(0, 3)),
    }
)


def _thin(x, y, yaw, t, p):
    return density_thin(
        x,
        y,
        threshold=p["threshold"],
        cell=p["cell"],
        yaw=yaw,
        yaw_bins=p["yaw_bins"],
        t=t,
        seed=p["seed"],
    )


@given(poses(), params)
def test_cap_invariants(data, p):
    x, y, yaw, t = data
    keep = _thin(x, y, yaw, t, p)
    assert keep.dtype == bool and keep.shape == x.shape
    before = _cell_ids(x, y, yaw, p["cell"], p["yaw_bins"])
    after = [c for c, k in zip(before, keep, strict=True) if k]
    # Occupied-cell set unchanged (coverage preserved).
    assert set(after) == set(before)
    count_before = defaultdict(int)
    count_after = defaultdict(int)
    for c in before:
        count_before[c] += 1
    for c in after:
        count_after[c] += 1
    for c, n in count_before.items():
        # Cells at or below the threshold are untouched; bigger ones keep exactly N.
        assert count_after[c] == min(n, p["threshold"])
    # Idempotent: thinning the result removes nothing.
    again = _thin(x[keep], y[keep], yaw[keep], t[keep], p)
    assert again.all()


@given(poses(), params)
def test_matches_naive_per_cell_loop(data, p):
    x, y, yaw, t = data
    p = {**p, "seed": None}
    got = _thin(x, y, yaw, t, p)
    want = _naive(x, y, yaw, t, threshold=p["threshold"], cell=p["cell"], bins=p["yaw_bins"])
    np.testing.assert_array_equal(got, want)


def test_cells_too_far_apart_to_pack_match_naive_per_cell_loop():
    # Cell indices spanning ~2^53: the cell sort cannot pack them with the positions into
    # one int64 and takes the stable sort instead; the result is the same.
    rng = np.random.default_rng(7)
    n = 400
    x = rng.choice([-4e15, 0.0, 4e15], n) + rng.integers(0, 3, n)
    y = rng.integers(0, 2, n).astype(float)
    yaw = rng.uniform(-np.pi, np.pi, n)
    t = rng.integers(0, 30, n)
    for threshold in (1, 2, 5):
        got = density_thin(x, y, threshold=threshold, cell=1.0, yaw=yaw, t=t)
        want = _naive(x, y, yaw, t, threshold=threshold, cell=1.0, bins=8)
        np.testing.assert_array_equal(got, want)


@given(poses(), params)
def test_deterministic_and_seed_only_breaks_ties(data, p):
    x, y, yaw, t = data
    a = _thin(x, y, yaw, t, p)
    np.testing.assert_array_equal(a, _thin(x, y, yaw, t, p))
    distinct_t = np.arange(len(x), dtype=np.int64)[::-1].copy()
    one = _thin(x, y, yaw, distinct_t, {**p, "seed": 1})
    two = _thin(x, y, yaw, distinct_t, {**p, "seed": 2})
    np.testing.assert_array_equal(one, two)


def _tied_cell(n=40):
    """n points in one cell, all at the same time: only the seed can order them."""
    return np.full(n, 0.5), np.full(n, 0.5), np.zeros(n, dtype=np.int64)


def test_seed_breaks_ties_between_equal_times():
    x, y, t = _tied_cell()
    kept = {
        seed: tuple(np.flatnonzero(density_thin(x, y, threshold=3, cell=1.0, t=t, seed=seed)))
        for seed in range(8)
    }
    # Every seed keeps exactly the cap; the same seed the same frames ...
    assert all(len(k) == 3 for k in kept.values())
    for seed, k in kept.items():
        again = density_thin(x, y, threshold=3, cell=1.0, t=t, seed=seed)
        assert tuple(np.flatnonzero(again)) == k
    # ... and other seeds other frames (a version that ignored the seed keeps one set).
    assert len(set(kept.values())) > 1
    # Without a seed, ties keep row order: first, middle, last row.
    plain = density_thin(x, y, threshold=3, cell=1.0, t=t)
    assert np.flatnonzero(plain).tolist() == [0, 20, 39]


def test_seed_orders_only_the_tied_frames():
    # Two time groups in one cell: 10 frames at t=0, then 10 at t=1. With a cap of 2 the
    # first and last frame in time are kept: one of each group, whatever the seed.
    x, y, _ = _tied_cell(20)
    t = np.repeat([0, 1], 10)
    for seed in range(5):
        keep = density_thin(x, y, threshold=2, cell=1.0, t=t, seed=seed)
        assert keep[:10].sum() == 1 and keep[10:].sum() == 1


def test_thin_frames_seed_breaks_timestamp_ties():
    frames = make_frames(np.random.default_rng(4), n=600)
    frames["timestamp_ns"] = 0  # every frame at one time: only the seed orders a cell
    a = thin_frames(frames, threshold=2, cell=1e9, yaw_bins=1, seed=1)
    b = thin_frames(frames, threshold=2, cell=1e9, yaw_bins=1, seed=2)
    assert a.report.frames_after == b.report.frames_after == 2
    assert a.report.seed == 1
    assert not np.array_equal(a.keep, b.keep)
    np.testing.assert_array_equal(
        a.keep, thin_frames(frames, threshold=2, cell=1e9, yaw_bins=1, seed=1).keep
    )


def test_keeps_first_last_and_spreads_in_time():
    n = 101
    x = np.full(n, 0.5)
    y = np.full(n, 0.5)
    t = np.arange(n)[::-1].copy()  # reverse time order: selection follows t, not rows
    keep = density_thin(x, y, threshold=5, cell=1.0, t=t)
    assert np.flatnonzero(keep[::-1]).tolist() == [0, 25, 50, 75, 100]
    mid = density_thin(x, y, threshold=1, cell=1.0, t=t)
    assert np.flatnonzero(mid).tolist() == [50]


def test_cap_keeps_coverage_where_literal_deletion_loses_it():
    frames = make_frames(np.random.default_rng(3), n=4000)
    x, y = frames["x"].to_numpy(), frames["y"].to_numpy()
    grid = density_grid(x, y, cell=50.0)
    keep = density_thin(x, y, threshold=3, cell=50.0)
    occupied = int((grid.counts > 0).sum())
    assert int((density_grid(x[keep], y[keep], cell=50.0).counts > 0).sum()) == occupied
    # Deleting every frame of a cell above the threshold (one literal reading of the
    # Botball-table CNN localisation work's "removed points whose density exceeds a threshold")
    # empties the dense places entirely and keeps fewer frames.
    literal_kept = int(grid.counts[grid.counts <= 3].sum())
    assert literal_kept < keep.sum()
    assert int(((grid.counts > 0) & (grid.counts <= 3)).sum()) < occupied


def test_heading_bins_wrap_and_centre_on_plus_x():
    assert heading_bin([np.pi, -np.pi], 8).tolist() == [4, 4]
    eps = 1e-9
    assert heading_bin([np.pi / 8 - eps, -np.pi / 8 + eps, 0.0], 8).tolist() == [0, 0, 0]
    assert heading_bin([0, np.pi / 2, np.pi, -np.pi / 2], 4).tolist() == [0, 1, 2, 3]
    assert heading_bin([np.nan, 3 * np.pi], 4).tolist() == [-1, 2]
    # Yaw wraps inside the thinning too: pi and -pi share a cell.
    keep = density_thin([0.1, 0.1], [0.1, 0.1], threshold=1, cell=1.0, yaw=[np.pi, -np.pi])
    assert keep.sum() == 1


def test_nonfinite_points_are_never_kept():
    x = np.array([0.1, np.nan, 0.2, 0.3, np.inf])
    y = np.array([0.1, 0.1, np.nan, 0.3, 0.1])
    yaw = np.array([0.0, 0.0, 0.0, np.nan, 0.0])
    keep = density_thin(x, y, threshold=10, cell=1.0, yaw=yaw)
    assert keep.tolist() == [True, False, False, False, False]
    # Without heading bins the yaw is not needed.
    keep = density_thin(x, y, threshold=10, cell=1.0, yaw=yaw, yaw_bins=1)
    assert keep.tolist() == [True, False, False, True, False]


def test_groups_count_density_separately():
    x = np.zeros(10) + 0.5
    keep = density_thin(x, x, threshold=2, cell=1.0, groups=np.repeat(["a", "b"], 5))
    assert keep.sum() == 4


def test_bad_parameters():
    with pytest.raises(InputError, match="threshold must be an integer >= 1"):
        density_thin([0.0], [0.0], threshold=0, cell=1.0)
    with pytest.raises(InputError, match="threshold"):
        density_thin([0.0], [0.0], threshold=2.5, cell=1.0)  # type: ignore[arg-type]
    with pytest.raises(InputError, match="cell must be a positive"):
        density_thin([0.0], [0.0], threshold=1, cell=0.0)
    with pytest.raises(InputError, match="yaw_bins was given without yaw"):
        density_thin([0.0], [0.0], threshold=1, cell=1.0, yaw_bins=4)
    with pytest.raises(InputError, match="y has 2 values but x has 1"):
        density_thin([0.0], [0.0, 1.0], threshold=1, cell=1.0)
    with pytest.raises(InputError, match="too small"):
        density_thin([1e300], [0.0], threshold=1, cell=1e-300)
    with pytest.raises(InputError, match="non-finite"):
        density_thin([0.0], [0.0], threshold=1, cell=1.0, t=[np.nan])


def test_density_grid_counts_match_points():
    rng = np.random.default_rng(0)
    x = rng.uniform(-3, 7, 500)
    y = rng.uniform(2, 4, 500)
    yaw = rng.uniform(-np.pi, np.pi, 500)
    g = density_grid(x, y, cell=0.5, yaw=yaw)
    assert isinstance(g, DensityGrid)
    assert g.counts.sum() == 500 and g.counts.shape[2] == 8
    assert g.x_edges[0] <= x.min() and g.x_edges[-1] > x.max()
    assert g.y_edges[0] <= y.min() and g.y_edges[-1] > y.max()
    assert g.xy_counts().shape == g.counts.shape[:2]
    empty = density_grid([], [], cell=1.0)
    assert empty.counts.size == 0


def test_default_cell_is_nice_and_stable():
    assert default_cell([0, 2000], [0, 100]) == 50.0
    assert default_cell([0, 1999.2], [0, 100]) == 50.0
    assert default_cell([0, 2000.7], [0, 100]) == 50.0
    assert default_cell([0, 20.0], [0, 3]) == 0.5
    assert default_cell([0, 8.0], [0, 3]) == 0.2
    assert default_cell([1.0], [1.0]) == 1.0
    assert default_cell([np.nan], [1.0]) == 1.0


def test_thin_frames_report_and_nan_policy():
    frames = make_frames(np.random.default_rng(5), n=3000, nan_poses=7)
    res = thin_frames(frames, threshold=5, units="mm")
    rep = res.report
    assert rep.nonfinite_dropped == 7
    assert rep.frames_before == 3000
    assert rep.frames_after == int(res.keep.sum())
    assert rep.capped_removed == 3000 - 7 - rep.frames_after
    assert rep.max_density_after <= 5 < rep.max_density_before
    assert rep.cell == 50.0 and rep.cell_is_default
    assert rep.time_source == "timestamp_ns"
    text = rep.summary()
    assert "3,000 ->" in text and "7 frame(s) with a non-finite" in text
    out = res.apply(frames)
    assert set(out["frame_id"]) <= set(frames["frame_id"])
    assert np.isfinite(out[["x", "y", "yaw"]].to_numpy()).all()
    again = thin_frames(out, threshold=5, cell=rep.cell)
    assert again.report.frames_after == len(out)
    assert again.report.to_json()["removed_by_cap"] == 0


def test_an_options_record_and_single_keywords_agree():
    frames = make_frames(np.random.default_rng(11), n=3000, n_sequences=2)
    by_keyword = thin_frames(frames, threshold=4, cell=80.0, seed=2)
    by_record = thin_frames(frames, ThinOptions(threshold=4, cell=80.0, seed=2))
    mixed = thin_frames(frames, ThinOptions(threshold=9, cell=80.0, seed=2), threshold=4)
    assert by_keyword.report == by_record.report == mixed.report
    assert (by_keyword.keep == by_record.keep).all() and (by_keyword.keep == mixed.keep).all()
    assert mixed.report.threshold == 4  # the keyword replaced the record's threshold
    with pytest.raises(InputError, match="threshold must be an integer >= 1"):
        ThinOptions(threshold=0)
    with pytest.raises(InputError, match="cell must be a positive"):
        thin_frames(frames, ThinOptions(threshold=4), cell=-1.0)
    with pytest.raises(TypeError, match="thin_frames\\(\\) needs a threshold"):
        thin_frames(frames)
    with pytest.raises(TypeError, match="unexpected keyword argument 'treshold'; it takes "):
        thin_frames(frames, treshold=4)


def test_thin_frames_by_sequence_and_row_order():
    frames = make_frames(np.random.default_rng(6), n=2000, n_sequences=2, timestamps=False)
    per_seq = thin_frames(frames, threshold=3, cell=100.0, by_sequence=True)
    pooled = thin_frames(frames, threshold=3, cell=100.0)
    assert per_seq.report.frames_after >= pooled.report.frames_after
    assert per_seq.report.time_source.startswith("row order")
    assert "counted per sequence" in per_seq.report.summary()
    with pytest.raises(InputError, match="threshold"):
        thin_frames(frames, threshold=0)
