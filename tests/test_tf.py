"""TF trees: construction checks, composed and interpolated lookups, errors, summaries.

The reference for composition and interpolation is independent of labeltools.tf: 4x4
matrices from :func:`labeltools.geometry.quat_to_matrix` and scipy's ``Slerp``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

from labeltools import geometry as g
from labeltools.errors import InputError, ParameterError
from labeltools.tf import TfLookupError, TfReason, TfTree, planar_columns

MS = 1_000_000
SPAN = 10**9  # dynamic edges generated below all cover [0, SPAN]
I64 = np.iinfo(np.int64)


# ----------------------------------------------------------------------------- builders


@dataclass
class Rows:
    """Flat transforms as a bag gives them."""

    parent: list[str]
    child: list[str]
    stamp: list[int]
    t: list[list[float]]
    q: list[list[float]]
    static: list[bool]

    def add(
        self, parent: str, child: str, stamp: int, t: object, q: object, static: bool = False
    ) -> None:
        self.parent.append(parent)
        self.child.append(child)
        self.stamp.append(stamp)
        self.t.append(list(np.asarray(t, dtype=float)))
        self.q.append(list(np.asarray(q, dtype=float)))
        self.static.append(static)

    def tree(self, **kw: object) -> TfTree:
        return TfTree.from_transforms(
            self.parent,
            self.child,
            np.asarray(self.stamp, dtype=np.int64),
            np.asarray(self.t, dtype=float).reshape(-1, 3),
            np.asarray(self.q, dtype=float).reshape(-1, 4),
            static=np.asarray(self.static, dtype=bool),
            **kw,  # type: ignore[arg-type]
        )


def rows() -> Rows:
    return Rows([], [], [], [], [], [])


def rand_quat(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    q = rng.normal(size=(4,) if n is None else (n, 4))
    return g.quat_normalize(q)


def random_tree(seed: int, n_frames: int) -> tuple[TfTree, list[str]]:
    """A random tree over f0..f{n-1} (root f0); edges static or dynamic, covering [0, SPAN]."""
    rng = np.random.default_rng(seed)
    r = rows()
    frames = [f"f{i}" for i in range(n_frames)]
    for i in range(1, n_frames):
        parent = frames[int(rng.integers(0, i))]
        if rng.random() < 0.35:
            r.add(parent, frames[i], 0, rng.normal(size=3), rand_quat(rng), static=True)
            continue
        k = int(rng.integers(0, 6))
        stamps = np.unique(np.r_[0, SPAN, rng.integers(1, SPAN, k)])
        for s in rng.permutation(stamps):  # out of order on purpose: the tree sorts
            r.add(parent, frames[i], int(s), rng.normal(size=3), rand_quat(rng))
    return r.tree(), frames


def edge_matrix(tree: TfTree, parent: str, child: str, t: np.ndarray) -> np.ndarray:
    """Reference ``T_parent<-child`` (m, 4, 4) at t: scipy Slerp and linear translation."""
    e = tree.edge(parent, child)
    m = np.zeros((t.size, 4, 4))
    m[:, 3, 3] = 1.0
    if e.static:
        m[:, :3, :3] = g.quat_to_matrix(e.quaternions[0])
        m[:, :3, 3] = e.translations[0]
        return m
    s = e.stamps_ns.astype(float)
    rot = Rotation.from_quat(e.quaternions[:, [1, 2, 3, 0]])
    m[:, :3, :3] = Slerp(s, rot)(t.astype(float)).as_matrix()
    m[:, :3, 3] = np.stack([np.interp(t, s, e.translations[:, k]) for k in range(3)], -1)
    return m


def root_matrix(tree: TfTree, frame: str, t: np.ndarray) -> np.ndarray:
    """Reference ``T_root<-frame`` (m, 4, 4)."""
    m = np.broadcast_to(np.eye(4), (t.size, 4, 4)).copy()
    f = frame
    while (p := tree.parent(f)) is not None:
        m = edge_matrix(tree, p, f, t) @ m
        f = p
    return m


def nav_tree() -> TfTree:
    """map -> odom (10 Hz), odom -> base_link (50 Hz), base_link -> camera_link (static)."""
    r = rows()
    for k in range(11):
        r.add("map", "odom", k * 100 * MS, [0.01 * k, 0, 0], g.quat_from_yaw(0.01 * k))
    for k in range(51):
        r.add("odom", "base_link", k * 20 * MS, [0.02 * k, 0.01 * k, 0], g.quat_from_yaw(0.02 * k))
    r.add("base_link", "camera_link", 5, [0.1, 0, 0.3], g.quat_from_yaw(np.pi / 2), static=True)
    return r.tree()


seeds = st.integers(0, 2**32 - 1)
sizes = st.integers(2, 7)


# ----------------------------------------------------------------------------- properties


@given(seeds, sizes, st.data())
def test_chain_at_edge_stamps_is_the_product_of_the_edge_transforms(
    seed: int, n: int, data: st.DataObject
) -> None:
    tree, frames = random_tree(seed, n)
    a, b = data.draw(st.sampled_from(frames)), data.draw(st.sampled_from(frames))
    t = np.array([0, SPAN], dtype=np.int64)  # every dynamic edge has a transform there
    r = tree.lookup(a, b, t, max_gap_ns=None)
    want = np.broadcast_to(np.eye(4), (2, 4, 4)).copy()
    for step in r.chain:
        e = step.edge
        k = np.searchsorted(e.stamps_ns, t) if not e.static else np.zeros(2, dtype=int)
        m = np.zeros((2, 4, 4))
        m[:, :3, :3] = g.quat_to_matrix(e.quaternions[k])
        m[:, :3, 3] = e.translations[k]
        m[:, 3, 3] = 1.0
        want = want @ (np.linalg.inv(m) if step.inverse else m)
    np.testing.assert_allclose(r.matrix(), want, atol=1e-9)
    assert r.valid.all()


@given(seeds, sizes, st.data())
def test_lookup_composes_through_the_common_ancestor(
    seed: int, n: int, data: st.DataObject
) -> None:
    tree, frames = random_tree(seed, n)
    a, b = data.draw(st.sampled_from(frames)), data.draw(st.sampled_from(frames))
    t = np.random.default_rng(seed).integers(0, SPAN + 1, 20).astype(np.int64)
    r = tree.lookup(a, b, t, max_gap_ns=None)
    want = np.linalg.inv(root_matrix(tree, a, t)) @ root_matrix(tree, b, t)
    np.testing.assert_allclose(r.matrix(), want, atol=1e-9)
    assert r.quaternion.shape == (20, 4) and (r.quaternion[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(r.quaternion, axis=1), 1.0, atol=1e-12)


@given(seeds, sizes, st.data())
def test_lookup_b_a_is_the_inverse_of_lookup_a_b(seed: int, n: int, data: st.DataObject) -> None:
    tree, frames = random_tree(seed, n)
    a, b = data.draw(st.sampled_from(frames)), data.draw(st.sampled_from(frames))
    t = np.random.default_rng(seed + 1).integers(0, SPAN + 1, 10).astype(np.int64)
    ab = tree.lookup(a, b, t, max_gap_ns=None).matrix()
    ba = tree.lookup(b, a, t, max_gap_ns=None).matrix()
    np.testing.assert_allclose(ab @ ba, np.broadcast_to(np.eye(4), ab.shape), atol=1e-9)


@given(
    st.integers(-(10**15), 10**15),
    st.lists(st.integers(1, 10**9), min_size=1, max_size=5),
    st.floats(-3.0, 3.0),
    seeds,
    st.booleans(),
)
def test_constant_velocity_edge_is_interpolated_exactly(
    t0: int, steps: list[int], angle: float, seed: int, fixed_in_parent: bool
) -> None:
    """Constant linear velocity and constant angular velocity about a fixed axis: the
    interpolated pose is the true pose at every stamp, here inside a static mount chain."""
    rng = np.random.default_rng(seed)
    stamps = t0 + np.cumsum([0, *steps]).astype(np.int64)
    dur = float(stamps[-1] - stamps[0])
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    p0, v, q0 = rng.normal(size=3), rng.normal(size=3), rand_quat(rng)

    def truth(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = (t - stamps[0]).astype(float) / dur  # fraction of the motion done
        h = 0.5 * angle * f
        turn = np.concatenate([np.cos(h)[:, None], np.sin(h)[:, None] * axis], axis=1)
        q = g.quat_multiply(turn, q0) if fixed_in_parent else g.quat_multiply(q0, turn)
        return p0 + f[:, None] * v, g.quat_normalize(q)

    r = rows()
    pt, qt = truth(stamps)
    for s, p, q in zip(stamps, pt, qt, strict=True):
        r.add("odom", "base_link", int(s), p, q)
    mount_q = rand_quat(rng)
    r.add("world", "odom", 0, [1.0, 2.0, 3.0], mount_q, static=True)
    tree = r.tree()
    t = np.r_[stamps, rng.integers(stamps[0], stamps[-1] + 1, 30)].astype(np.int64)
    got = tree.lookup("odom", "base_link", t, max_gap_ns=None)
    wp, wq = truth(t)
    np.testing.assert_allclose(got.translation, wp, atol=1e-9)
    np.testing.assert_allclose(got.quaternion, wq, atol=1e-12)
    world = tree.lookup("world", "base_link", t, max_gap_ns=None)
    np.testing.assert_allclose(
        world.quaternion, g.quat_normalize(g.quat_multiply(mount_q, wq)), atol=1e-12
    )
    rot = g.quat_to_matrix(mount_q)
    np.testing.assert_allclose(world.translation, [1, 2, 3] + wp @ rot.T, atol=1e-9)


@given(seeds, st.lists(st.integers(I64.min, I64.max), min_size=1, max_size=20))
def test_static_edges_hold_at_every_time(seed: int, stamps: list[int]) -> None:
    rng = np.random.default_rng(seed)
    r = rows()
    for parent, child in (("base", "a"), ("a", "b"), ("base", "c")):
        r.add(parent, child, int(rng.integers(0, 100)), rng.normal(size=3), rand_quat(rng), True)
    tree = r.tree()
    t = np.asarray(stamps, dtype=np.int64)
    got = tree.lookup("c", "b", t, max_gap_ns=10)
    assert got.valid.all() and (got.dt_ns == 0).all()
    want = np.linalg.inv(root_matrix(tree, "c", t[:1])) @ root_matrix(tree, "b", t[:1])
    np.testing.assert_allclose(got.matrix(), np.broadcast_to(want, got.matrix().shape), atol=1e-9)


@given(seeds, sizes, st.data())
def test_vectorised_lookup_equals_per_stamp_lookup(seed: int, n: int, data: st.DataObject) -> None:
    tree, frames = random_tree(seed, n)
    a, b = data.draw(st.sampled_from(frames)), data.draw(st.sampled_from(frames))
    t = np.random.default_rng(seed).integers(-SPAN // 4, SPAN + SPAN // 4, 12).astype(np.int64)
    gap = data.draw(st.sampled_from([None, SPAN // 3]))
    whole = tree.lookup(a, b, t, max_gap_ns=gap, missing="nan")
    for i, ti in enumerate(t):
        one = tree.lookup(a, b, ti, max_gap_ns=gap, missing="nan")
        assert one.translation.shape == (3,) and one.valid.shape == ()
        assert bool(one.valid) == bool(whole.valid[i])
        assert int(one.reason) == int(whole.reason[i])
        assert int(one.failed_step) == int(whole.failed_step[i])
        np.testing.assert_array_equal(one.translation, whole.translation[i])
        np.testing.assert_array_equal(one.quaternion, whole.quaternion[i])
        if one.valid:
            again = tree.lookup(a, b, ti, max_gap_ns=gap)  # "raise" agrees where valid
            np.testing.assert_array_equal(again.translation, one.translation)


@given(seeds, sizes, st.data())
def test_stamps_outside_an_edge_are_refused_or_masked(
    seed: int, n: int, data: st.DataObject
) -> None:
    tree, frames = random_tree(seed, n)
    a, b = data.draw(st.sampled_from(frames)), data.draw(st.sampled_from(frames))
    dynamic = [s.edge for s in tree.chain(a, b) if not s.edge.static]
    t = np.array([-1, 0, SPAN // 2, SPAN, SPAN + 1], dtype=np.int64)
    r = tree.lookup(a, b, t, max_gap_ns=None, missing="nan")
    inside = [False, True, True, True, False] if dynamic else [True] * 5
    assert r.valid.tolist() == inside
    assert np.isnan(r.translation[~r.valid]).all() and np.isnan(r.quaternion[~r.valid]).all()
    assert not np.isnan(r.translation[r.valid]).any()
    if dynamic:
        assert r.reason.tolist()[0] == TfReason.BEFORE_START
        assert r.reason.tolist()[-1] == TfReason.AFTER_END
        first = r.chain[int(r.failed_step[0])].edge
        assert first is dynamic[0]
        with pytest.raises(TfLookupError) as exc:
            tree.lookup(a, b, t, max_gap_ns=None)
        msg = str(exc.value)
        assert f"TF edge {first.parent} -> {first.child}" in msg and "t=-1 ns" in msg
        assert "before the first" in msg and "missing='nan'" in msg
        assert exc.value.edge == first.key and exc.value.stamp_ns == -1
        assert exc.value.kind == "before-start"


# ----------------------------------------------------------------------------- lookup rules


def test_exact_ends_are_covered_and_nothing_beyond() -> None:
    tree = nav_tree()
    r = tree.lookup("map", "base_link", [0, 1000 * MS], max_gap_ns=None)
    assert r.valid.all()
    with pytest.raises(TfLookupError, match=r"t=1000000001 ns.*1 ns|1000000001.*after the last"):
        tree.lookup("map", "base_link", 1000 * MS + 1)
    with pytest.raises(TfLookupError, match="map -> odom"):
        tree.lookup("odom", "map", 1000 * MS + 1)


def test_gap_rule_is_bag_extracts_exclusive_per_edge() -> None:
    r = rows()
    for s in (0, 100 * MS, 400 * MS):
        r.add("odom", "base", s, [s / 1e9, 0, 0], [1, 0, 0, 0])
    tree = r.tree()
    with pytest.raises(TfLookupError) as exc:
        tree.lookup("odom", "base", [50 * MS, 250 * MS], max_gap_ns=300 * MS)
    msg = str(exc.value)
    assert "odom -> base has a gap at t=250000000 ns" in msg
    assert "100000000 and 400000000 ns" in msg and "300.0 ms apart" in msg
    assert "1 of 2 stamps" in msg and "edge_max_gap_ns={('odom', 'base'): ...}" in msg
    assert exc.value.kind == "gap" and exc.value.gap_ns == 300 * MS
    ok = tree.lookup("odom", "base", [250 * MS, 400 * MS], max_gap_ns=300 * MS + 1)
    np.testing.assert_allclose(ok.translation[:, 0], [0.25, 0.4])
    # an exact stamp is covered whatever the gaps around it
    assert tree.lookup("odom", "base", 100 * MS, max_gap_ns=1).valid
    per_edge = tree.lookup(
        "odom", "base", 250 * MS, max_gap_ns=1, edge_max_gap_ns={("/odom", "base"): None}
    )
    assert per_edge.valid
    masked = tree.lookup("odom", "base", [250 * MS, 50 * MS], missing="nan")  # default 200 ms
    assert masked.valid.tolist() == [False, True]
    assert masked.reason.tolist() == [TfReason.GAP, TfReason.OK]
    assert masked.missing == 1
    assert masked.missing_summary() == "1 of 2 stamps have no transform: 1 gap on odom -> base"
    assert masked.dt_ns.tolist() == [-1, 50 * MS]
    with pytest.raises(ParameterError, match="not a TF edge"):
        tree.lookup("odom", "base", 0, edge_max_gap_ns={("base", "odom"): 5})


def test_identity_and_scalar_and_shapes() -> None:
    tree = nav_tree()
    same = tree.lookup("odom", "odom", 123)
    assert same.chain == () and same.valid
    np.testing.assert_array_equal(same.quaternion, [1, 0, 0, 0])
    grid = tree.lookup("map", "camera_link", np.full((2, 3), 500 * MS, dtype=np.int64))
    assert grid.translation.shape == (2, 3, 3) and grid.valid.shape == (2, 3)
    assert grid.matrix().shape == (2, 3, 4, 4)


def test_nav_chain_values_and_steps() -> None:
    tree = nav_tree()
    steps = tree.chain("camera_link", "map")
    assert [str(s) for s in steps] == [
        "camera_link -> base_link (inverse)",
        "base_link -> odom (inverse)",
        "odom -> map (inverse)",
    ]
    assert [str(s) for s in tree.chain("odom", "camera_link")] == [
        "odom -> base_link",
        "base_link -> camera_link",
    ]
    r = tree.lookup("map", "base_link", 500 * MS)  # map->odom: yaw .05, x .05; odom->base: yaw .5
    yaw0, yaw1 = 0.05, 0.5
    want = np.array([0.05, 0, 0]) + g.quat_to_matrix(g.quat_from_yaw(yaw0)) @ [0.5, 0.25, 0]
    np.testing.assert_allclose(r.translation, want, atol=1e-12)
    assert np.isclose(r.columns()["yaw"], yaw0 + yaw1)
    assert r.dt_ns == 0


def test_missing_connection_names_both_sides_and_the_roots() -> None:
    r = rows()
    r.add("map", "odom", 0, [0, 0, 0], [1, 0, 0, 0])
    r.add("odom", "base_link", 0, [0, 0, 0], [1, 0, 0, 0])
    r.add("camera_mount", "camera", 0, [0, 0, 0], [1, 0, 0, 0], static=True)
    tree = r.tree()
    with pytest.raises(TfLookupError) as exc:
        tree.lookup("base_link", "camera", 0)
    msg = str(exc.value)
    assert exc.value.kind == "not-connected"
    assert "no TF chain between base_link and camera" in msg
    assert "base_link reaches the tree rooted at map: map, odom, base_link" in msg
    assert "camera reaches the tree rooted at camera_mount: camera_mount, camera" in msg
    assert "roots are: camera_mount, map" in msg
    assert not tree.connected("map", "camera") and tree.connected("/map", "base_link")
    assert tree.connected_pairs() == (
        ("base_link", "map"),
        ("base_link", "odom"),
        ("camera", "camera_mount"),
        ("map", "odom"),
    )


def test_unknown_frame_suggests_a_close_name() -> None:
    with pytest.raises(
        TfLookupError, match="'base_lnk' is not in the TF tree; did you mean base_link"
    ):
        nav_tree().lookup("map", "base_lnk", 0)


def test_bad_arguments() -> None:
    tree = nav_tree()
    with pytest.raises(TypeError, match="integer nanoseconds"):
        tree.lookup("map", "odom", 0.5)
    with pytest.raises(ParameterError, match="max_gap_ns"):
        tree.lookup("map", "odom", 0, max_gap_ns=0)
    with pytest.raises(ParameterError, match="missing"):
        tree.lookup("map", "odom", 0, missing="drop")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="must be"):
        TfTree.from_transforms(["a"], ["b"], [0], np.zeros((1, 2)), [[1, 0, 0, 0]])
    with pytest.raises(TypeError, match="integer nanoseconds"):
        TfTree.from_transforms(["a"], ["b"], [0.0], np.zeros((1, 3)), [[1, 0, 0, 0]])


# ----------------------------------------------------------------------------- construction


def test_child_with_two_parents_is_refused_naming_both() -> None:
    r = rows()
    r.add("odom", "base_link", 0, [0, 0, 0], [1, 0, 0, 0])
    r.add("map", "base_link", 0, [0, 0, 0], [1, 0, 0, 0], static=True)
    with pytest.raises(InputError, match="frame base_link has two parents") as exc:
        r.tree()
    assert "map (static)" in str(exc.value) and "odom (dynamic, 1 transforms)" in str(exc.value)


def test_cycles_and_self_links_are_refused() -> None:
    r = rows()
    for p, c in (("a", "b"), ("b", "c"), ("c", "a"), ("root", "x")):
        r.add(p, c, 0, [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(
        InputError, match="cycle: (a -> b -> c -> a|b -> c -> a -> b|c -> a -> b -> c)"
    ):
        r.tree()
    r = rows()
    r.add("/a", "a", 7, [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(InputError, match=r"transform 0 \(stamp 7 ns\) links frame a to itself"):
        r.tree()


def test_non_finite_transforms_are_refused_or_dropped() -> None:
    r = rows()
    r.add("odom", "base", 0, [0, 0, 0], [1, 0, 0, 0])
    r.add("odom", "base", 5, [np.nan, 0, 0], [1, 0, 0, 0])
    r.add("odom", "base", 9, [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(InputError, match="odom -> base: non-finite transform at stamp 5 ns"):
        r.tree()
    tree = r.tree(nonfinite="drop")
    e = tree.edge("odom", "base")
    assert e.dropped == 1 and e.stamps_ns.tolist() == [0, 9]
    assert "1 non-finite dropped" in tree.describe()


def test_quaternions_are_normalised_within_tolerance_and_refused_beyond() -> None:
    r = rows()
    r.add("odom", "base", 0, [0, 0, 0], [-1.004, 0, 0, 0])
    e = r.tree().edge("odom", "base")
    np.testing.assert_array_equal(e.quaternions, [[1.0, 0, 0, 0]])
    r = rows()
    r.add("odom", "base", 0, [0, 0, 0], [1, 0, 0, 0])
    r.add("odom", "base", 3, [0, 0, 0], [0.5, 0.5, 0, 0])
    with pytest.raises(
        InputError, match=r"odom -> base: the quaternion .* at stamp 3 ns has norm 0.707"
    ):
        r.tree()
    assert r.tree(quat_tolerance=0.6).edge("odom", "base").count == 2


def test_unsorted_and_duplicate_stamps_are_sorted_keeping_the_last() -> None:
    r = rows()
    for s, x in ((30, 3.0), (10, 1.0), (20, 2.0), (10, 1.5), (30, 3.5)):
        r.add("odom", "base", s, [x, 0, 0], [1, 0, 0, 0])
    e = r.tree().edge("odom", "base")
    assert e.stamps_ns.tolist() == [10, 20, 30]
    assert e.translations[:, 0].tolist() == [1.5, 2.0, 3.5]
    assert e.duplicates == 2 and e.reordered == 2
    assert not e.stamps_ns.flags.writeable


def test_static_latest_wins_and_mixed_static_dynamic_is_refused() -> None:
    r = rows()
    r.add("base", "cam", 50, [1, 0, 0], [1, 0, 0, 0], static=True)
    r.add("base", "cam", 10, [2, 0, 0], [1, 0, 0, 0], static=True)
    e = r.tree().edge("base", "cam")
    assert e.static and e.count == 1 and e.translations[0, 0] == 2.0 and e.duplicates == 1
    r.add("base", "cam", 60, [3, 0, 0], [1, 0, 0, 0], static=False)
    with pytest.raises(
        InputError, match=r"base -> cam is both static \(2 transforms\) and dynamic"
    ):
        r.tree()


def test_frame_names_lose_a_leading_slash_and_empty_names_are_refused() -> None:
    r = rows()
    r.add("/map", " odom", 0, [0, 0, 0], [1, 0, 0, 0])
    tree = r.tree()
    assert tree.frames == ("map", "odom")
    assert tree.lookup("/map", "/odom", 0).valid
    r.add("odom", "/", 0, [0, 0, 0], [1, 0, 0, 0])
    with pytest.raises(InputError, match="transform 1 .* empty frame name"):
        r.tree()


def test_empty_tree() -> None:
    tree = TfTree.from_transforms([], [], np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 4)))
    assert tree.frames == () and tree.edges == ()
    assert tree.describe().startswith("TF tree: 0 frames, 0 edges")
    with pytest.raises(TfLookupError, match="frames are: \\(none\\)"):
        tree.lookup("map", "odom", 0)


# ----------------------------------------------------------------------------- summaries


def test_describe_and_json() -> None:
    tree = nav_tree()
    text = tree.describe()
    assert text.splitlines()[0] == "TF tree: 4 frames, 3 edges (2 dynamic, 1 static), 1 tree"
    assert "└── odom  11 transforms over 1000.0 ms, 10.0 Hz, largest interval 100.0 ms" in text
    assert "base_link  51 transforms over 1000.0 ms, 50.0 Hz" in text
    assert "camera_link  static" in text
    assert "connected: all 4 frames" in text
    js = tree.to_json()
    assert js["roots"] == ["map"] and js["trees"] == {
        "map": ["map", "odom", "base_link", "camera_link"]
    }
    assert {e["child"]: e["rate_hz"] for e in js["edges"]} == {
        "base_link": pytest.approx(50.0),
        "camera_link": None,
        "odom": pytest.approx(10.0),
    }
    assert repr(tree) == "TfTree(4 frames, 3 edges)"


def test_planar_columns_match_the_frames_table() -> None:
    yaw = np.array([0.3, -2.0, np.nan])
    q = g.quat_from_yaw(np.nan_to_num(yaw))
    q[2] = np.nan
    cols = planar_columns(np.array([[1, 2, 3], [4, 5, 6], [np.nan] * 3]), q)
    assert list(cols) == ["x", "y", "z", "qw", "qx", "qy", "qz", "yaw"]
    np.testing.assert_allclose(cols["yaw"][:2], yaw[:2])
    assert cols["x"].tolist()[:2] == [1.0, 4.0] and np.isnan(cols["yaw"][2])
    np.testing.assert_array_equal(cols["qw"][:2], q[:2, 0])
