"""labeltools.zones.discover: rooms of an unlabelled floor, cut at its doors."""

from __future__ import annotations

import json
import math
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st
from sklearn.metrics import adjusted_rand_score

from labeltools.errors import InputError, ParameterError
from labeltools.zones import DiscoverOptions, RoomDiscovery, discover_frames, discover_rooms
from labeltools.zones.discover import OUTSIDE, RoomRaster

# ----------------------------------------------------------------------------- floor plans

#: The robot's radius: its centre stays this far from every wall.
CLEAR = 0.2
WALL = 0.1
Rect = tuple[float, float, float, float]


@dataclass
class FloorPlan:
    """Rooms as rectangles of where the robot's centre can be, joined at portals."""

    rects: list[Rect] = field(default_factory=list)
    room: list[str | None] = field(default_factory=list)
    """The true room of every rectangle; None for a doorway."""
    links: dict[tuple[int, int], tuple[float, float]] = field(default_factory=dict)
    doors: list[tuple[float, float]] = field(default_factory=list)

    def add_room(self, name: str, x0: float, y0: float, x1: float, y1: float) -> int:
        """A room between walls at x0, y0, x1, y1."""
        self.rects.append((x0 + CLEAR, y0 + CLEAR, x1 - CLEAR, y1 - CLEAR))
        self.room.append(name)
        return len(self.rects) - 1

    def add_part(self, of: int, x0: float, y0: float, x1: float, y1: float) -> int:
        """Another rectangle of room ``of`` (the other arm of an L), overlapping it."""
        name = self.room[of]
        assert name is not None
        i = self.add_room(name, x0, y0, x1, y1)
        a, b = self.rects[of], self.rects[i]
        self.links[(of, i)] = (
            (max(a[0], b[0]) + min(a[2], b[2])) / 2,
            (max(a[1], b[1]) + min(a[3], b[3])) / 2,
        )
        return i

    def add_door(
        self, a: int, b: int, centre: tuple[float, float], width: float, *, along_y: bool
    ) -> None:
        """A doorway of ``width`` in the wall between rooms ``a`` and ``b`` (a below/left)."""
        cx, cy = centre
        half, depth = width / 2 - CLEAR, WALL / 2 + CLEAR
        if along_y:  # the wall runs along y: a on the left, b on the right
            self.rects.append((cx - depth, cy - half, cx + depth, cy + half))
            pa, pb = (cx - depth, cy), (cx + depth, cy)
        else:
            self.rects.append((cx - half, cy - depth, cx + half, cy + depth))
            pa, pb = (cx, cy - depth), (cx, cy + depth)
        self.room.append(None)
        d = len(self.rects) - 1
        self.links[(a, d)] = pa
        self.links[(d, b)] = pb
        self.doors.append(centre)

    def truth(self, xy: np.ndarray) -> np.ndarray:
        """True room of every position: the nearest room rectangle (doorways split)."""
        names = sorted({r for r in self.room if r is not None})
        label = np.full(len(xy), -1)
        best = np.full(len(xy), np.inf)
        for (x0, y0, x1, y1), room in zip(self.rects, self.room, strict=True):
            if room is None:
                continue
            dx = np.maximum(np.maximum(x0 - xy[:, 0], xy[:, 0] - x1), 0)
            dy = np.maximum(np.maximum(y0 - xy[:, 1], xy[:, 1] - y1), 0)
            d = np.hypot(dx, dy)
            closer = d < best
            label[closer], best[closer] = names.index(room), d[closer]
        return label


def corridor_plan(
    n_rooms: int = 4, *, size: float = 4.0, corridor: float = 2.0, door: float = 0.9
) -> FloorPlan:
    """A corridor along x with ``n_rooms`` square rooms along its +y side, a door each."""
    p = FloorPlan()
    c = p.add_room("corridor", 0, 0, n_rooms * (size + WALL) - WALL, corridor)
    for i in range(n_rooms):
        x0, y0 = i * (size + WALL), corridor + WALL
        r = p.add_room(f"room{i}", x0, y0, x0 + size, y0 + size)
        p.add_door(c, r, (x0 + size / 2, corridor + WALL / 2), door, along_y=False)
    return p


def two_rooms(door: float = 0.9) -> FloorPlan:
    """Two 5 m x 4 m rooms side by side, one door in the wall between them."""
    p = FloorPlan()
    a = p.add_room("a", 0, 0, 5, 4)
    b = p.add_room("b", 5 + WALL, 0, 10 + WALL, 4)
    p.add_door(a, b, (5 + WALL / 2, 2.0), door, along_y=True)
    return p


def l_room(arm: float = 3.0) -> FloorPlan:
    """An L: 9 m along x and 9 m along y, arms ``arm`` wide."""
    p = FloorPlan()
    a = p.add_room("L", 0, 0, 9, arm)
    p.add_part(a, 9 - arm, 0, 9, 9)
    return p


def open_hall(w: float = 12.0, h: float = 9.0) -> FloorPlan:
    p = FloorPlan()
    p.add_room("hall", 0, 0, w, h)
    return p


def roam(
    plan: FloorPlan,
    rng: np.random.Generator,
    *,
    visits: int = 2,
    density: tuple[float, float] = (2.0, 3.0),
    step: float = 0.03,
) -> np.ndarray:
    """A robot roaming the plan: rooms in random order (each ``visits`` times), through the
    doors between them; in each room a wandering walk (heading noise, pulled towards random
    goals, turning back at walls) of ``density`` metres per square metre. Frames 3 cm
    apart, 1 cm of pose noise."""
    nbr: dict[int, list[tuple[int, tuple[float, float]]]] = {}
    for (i, j), pt in plan.links.items():
        nbr.setdefault(i, []).append((j, pt))
        nbr.setdefault(j, []).append((i, pt))
    names = sorted({r for r in plan.room if r is not None})
    parts = {n: [r for r, m in zip(plan.rects, plan.room, strict=True) if m == n] for n in names}
    first = {n: plan.room.index(n) for n in names}

    def route(a: int, b: int) -> list[tuple[int, tuple[float, float]]]:
        prev: dict[int, tuple[int, tuple[float, float]] | None] = {a: None}
        queue = deque([a])
        while queue:
            u = queue.popleft()
            for v, pt in nbr.get(u, []):
                if v not in prev:
                    prev[v] = (u, pt)
                    queue.append(v)
        hops = []
        while b != a:
            hop = prev[b]
            assert hop is not None
            hops.append(hop)
            b = hop[0]
        return hops[::-1]

    def goal(name: str) -> tuple[float, float]:
        rs = parts[name]
        w = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in rs])
        x0, y0, x1, y1 = rs[int(rng.choice(len(rs), p=w / w.sum()))]
        return (float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1)))

    def line(a: tuple[float, float], b: tuple[float, float]) -> np.ndarray:
        pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
        n = max(1, int(np.hypot(*(pb - pa)) / step))
        seg: np.ndarray = pa + (pb - pa) * (np.arange(n) / n)[:, None]
        return seg

    order = np.concatenate([rng.permutation([first[n] for n in names]) for _ in range(visits)])
    cur = int(order[0])
    here = goal(plan.room[cur])  # type: ignore[arg-type]
    heading = float(rng.uniform(0, 2 * math.pi))
    out = []
    for nxt in (int(o) for o in order):
        for k, (left, pt) in enumerate(route(cur, nxt)):
            if k > 0 and plan.room[left] is not None:  # across a room between two doors
                via = goal(plan.room[left])  # type: ignore[arg-type]
                out.append(line(here, via))
                here = via
            out.append(line(here, pt))
            here = pt
        cur = nxt
        name = plan.room[cur]
        assert name is not None
        rs = parts[name]
        g = goal(name)  # into the room first, then wander
        out.append(line(here, g))
        here = g
        n = int(rng.uniform(*density) * sum((r[2] - r[0]) * (r[3] - r[1]) for r in rs) / step)
        noise = rng.normal(0, 0.15, n).tolist()
        walk = np.empty((n, 2))
        (x, y), g = here, goal(name)
        for k in range(n):
            if (g[0] - x) ** 2 + (g[1] - y) ** 2 < 0.09:
                g = goal(name)
            to_goal = math.atan2(g[1] - y, g[0] - x)
            turn = math.atan2(math.sin(to_goal - heading), math.cos(to_goal - heading))
            h = heading + 0.1 * turn + noise[k]
            nx, ny = x + step * math.cos(h), y + step * math.sin(h)
            if not any(r[0] <= nx <= r[2] and r[1] <= ny <= r[3] for r in rs):
                h = to_goal  # a wall: head for the goal instead
                nx, ny = x + step * math.cos(h), y + step * math.sin(h)
            heading, x, y = h, nx, ny
            walk[k] = (x, y)
        out.append(walk)
        here = (x, y)
    xy = np.concatenate(out)
    return xy + rng.normal(0, 0.01, xy.shape)


def scene(plan: FloorPlan, seed: int) -> tuple[np.ndarray, np.ndarray]:
    xy = roam(plan, np.random.default_rng(seed))
    return xy, plan.truth(xy)


_CACHE: dict[tuple[str, int], tuple[np.ndarray, np.ndarray]] = {}


def corridor_scene(seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The corridor with four rooms (cached: several tests use it)."""
    key = ("corridor", seed)
    if key not in _CACHE:
        _CACHE[key] = scene(corridor_plan(), seed)
    return _CACHE[key]


def ari(truth: np.ndarray, labels: np.ndarray) -> float:
    return float(adjusted_rand_score(truth, labels))


def assert_consistent(d: RoomDiscovery, n: int) -> None:
    """Labels partition the frames; the per-room fields agree with them."""
    assert d.labels.shape == (n,) and d.labels.dtype == np.int64
    assert set(np.unique(d.labels)) == set(range(d.n_rooms))
    assert list(d.frames) == np.bincount(d.labels, minlength=d.n_rooms).tolist()
    width = len(str(d.n_rooms))
    assert d.names == tuple(f"room-{i + 1:0{width}d}" for i in range(d.n_rooms))
    assert list(d.names) == sorted(d.names)
    assert len(d.areas) == len(d.centres) == d.n_rooms and min(d.areas) > 0
    for door in d.doors:
        a, b = door.rooms
        assert 0 <= a < b < d.n_rooms and door.width > 0


# ----------------------------------------------------------------------------- floor plans


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_corridor_with_four_rooms_gives_five_rooms(seed: int) -> None:
    xy, truth = corridor_scene(seed)
    d = discover_rooms(xy)
    assert_consistent(d, len(xy))
    assert d.n_rooms == 5  # the four rooms and the corridor, which is a room of its own
    assert ari(truth, d.labels) >= 0.9
    # Every true room is (mostly) one discovered room, and vice versa.
    pairs = pd.crosstab(truth, d.labels).to_numpy()
    assert (pairs.max(axis=1) / pairs.sum(axis=1)).min() > 0.9
    assert sorted(pairs.argmax(axis=1)) == list(range(5))
    # A cut at every door, between the corridor and the room behind it.
    corridor = int(pairs[0].argmax())
    plan = corridor_plan()
    for i, (x, y) in enumerate(plan.doors):
        near = [c for c in d.doors if math.hypot(c.x - x, c.y - y) < 0.5]
        assert near, f"no cut near door {i} at ({x}, {y}): {d.doors}"
        assert {corridor, int(pairs[i + 1].argmax())} == set(near[0].rooms)
        assert near[0].width < 1.0  # the passage, not a wall


def test_two_rooms_joined_by_one_door() -> None:
    plan = two_rooms()
    xy, truth = scene(plan, 0)
    d = discover_rooms(xy)
    assert_consistent(d, len(xy))
    assert d.n_rooms == 2
    assert ari(truth, d.labels) >= 0.9
    # Numbered along x: the left room is room-1.
    assert d.axis[0] > 0.9 and d.centres[0][0] < d.centres[1][0]
    assert all(math.hypot(c.x - 5.05, c.y - 2.0) < 0.5 for c in d.doors)
    assert 10 < d.areas[0] < 20 and 10 < d.areas[1] < 20  # what was visited of 5 x 4 m


@pytest.mark.parametrize("seed", [1, 2])
def test_l_shaped_room_stays_one_room(seed: int) -> None:
    # The erosion is tied to the door's width, not the room's: the arms (3 m) and the
    # corner between them are all wider than a door, so the L is one seed.
    xy, _ = scene(l_room(), seed)
    d = discover_rooms(xy)
    assert d.n_rooms == 1 and d.doors == ()
    assert_consistent(d, len(xy))


def test_open_hall_is_one_room() -> None:
    xy, _ = scene(open_hall(), 2)
    d = discover_rooms(xy)
    assert d.n_rooms == 1 and d.doors == () and d.speck_frames == 0
    assert 60 < d.areas[0] < 108  # what was visited of a 12 x 9 m hall


def test_millimetres_give_the_same_rooms() -> None:
    xy, _ = corridor_scene(0)
    m = discover_rooms(xy)
    mm = discover_rooms(xy * 1000.0, units="mm")
    assert np.array_equal(m.labels, mm.labels)
    assert mm.names == m.names
    assert np.allclose(mm.areas, np.array(m.areas) * 1e6)
    assert np.allclose([c.x for c in mm.doors], [c.x * 1000 for c in m.doors])
    assert mm.cell == pytest.approx(100.0)
    assert np.array_equal(mm.rasters[0].labels, m.rasters[0].labels)
    # The options resolve in the unit (defaults in metres, scaled).
    res = DiscoverOptions().resolved("mm")
    assert res["door_width"] == 1000.0 and res["min_room_area"] == pytest.approx(1e6)
    assert res["min_room_width"] == pytest.approx(1200.0) and res["cell"] == 100.0


# ----------------------------------------------------------------------------- robustness


def test_walls_between_rooms_are_not_filled_in() -> None:
    # Rooms 0 and 1 also share a door: the wall piece between the three doors is enclosed
    # by visited space, but it is a wall (longer than max_hole), not a gap in coverage.
    plan = corridor_plan()
    plan.add_door(1, 3, (4.0 + WALL / 2, 4.1), 0.9, along_y=True)
    xy, truth = scene(plan, 3)
    d = discover_rooms(xy)
    assert d.n_rooms == 5
    assert ari(truth, d.labels) >= 0.9
    pairs = {c.rooms for c in d.doors}
    assert len(pairs) == 5  # four doors onto the corridor and the one between the rooms


def test_stray_poses_are_specks_that_join_a_room() -> None:
    xy, truth = corridor_scene(0)
    rng = np.random.default_rng(5)
    stray = np.concatenate(
        [rng.uniform(xy.min(axis=0), xy.max(axis=0), (25, 2)), [[500.0, 500.0], [-80.0, 3.0]]]
    )
    d = discover_rooms(np.concatenate([xy, stray]))
    assert_consistent(d, len(xy) + len(stray))
    assert d.n_rooms == 5
    assert 2 <= d.speck_frames <= len(stray)
    assert ari(truth, d.labels[: len(xy)]) >= 0.9
    assert len(d.rasters) == 1  # the far-away poses get no raster (and cost nothing)


def test_trajectory_that_does_not_fill_the_rooms() -> None:
    # Every sixth frame only: 18 cm apart along the path, so visited cells are not even
    # adjacent; the footprint dilation joins them into free space again.
    xy, truth = corridor_scene(1)
    d = discover_rooms(xy[::6])
    assert d.n_rooms == 5 and d.speck_frames == 0
    assert ari(truth[::6], d.labels) >= 0.9
    # Without the dilation the free space is dots and broken lines, hardly a room in it.
    bare = discover_rooms(xy[::6], footprint=0.01)
    assert bare.speck_frames > 100 and ari(truth[::6], bare.labels) < 0.9


def test_narrow_connection_between_rooms_is_a_cut_but_a_wide_one_is_not() -> None:
    xy, truth = scene(two_rooms(door=0.9), 4)
    assert discover_rooms(xy).n_rooms == 2
    # Told that doors are 0.2 m at most, the 0.9 m doorway (0.4 m of it visited) joins them.
    assert discover_rooms(xy, door_width=0.2, min_room_width=1.2).n_rooms == 1


def test_separate_parts_of_the_floor() -> None:
    a, _ = scene(open_hall(6.0, 5.0), 6)
    b, _ = scene(open_hall(6.0, 5.0), 7)
    xy = np.concatenate([a, b + np.array([50.0, 0.0])])
    d = discover_rooms(xy)
    assert d.n_rooms == 2 and len(d.rasters) == 2 and d.doors == ()
    assert (d.labels[: len(a)] == 0).all() and (d.labels[len(a) :] == 1).all()


def test_nothing_large_enough_for_a_room_is_one_room() -> None:
    xy = np.random.default_rng(8).normal(0, 0.05, (20, 2))
    d = discover_rooms(xy)
    assert d.n_rooms == 1 and (d.labels == 0).all() and d.notes
    assert "min_room_area" in d.notes[0]


def test_deterministic() -> None:
    xy, _ = corridor_scene(2)
    a, b = discover_rooms(xy), discover_rooms(xy.copy())
    assert np.array_equal(a.labels, b.labels)
    assert json.dumps(a.to_json()) == json.dumps(b.to_json())


# ----------------------------------------------------------------------------- the picture


def test_raster_matches_the_labels_and_round_trips_through_json() -> None:
    xy, _ = corridor_scene(0)
    d = discover_rooms(xy)
    (r,) = d.rasters
    x0, x1, y0, y1 = r.extent
    assert x0 <= xy[:, 0].min() and xy[:, 0].max() <= x1
    assert y0 <= xy[:, 1].min() and xy[:, 1].max() <= y1
    # The frame's cell holds the frame's room, and is visited.
    col = np.floor((xy[:, 0] - r.origin[0]) / r.cell + 1e-9).astype(int)
    row = np.floor((xy[:, 1] - r.origin[1]) / r.cell + 1e-9).astype(int)
    assert r.visited[row, col].all()
    assert (r.labels[row, col] == d.labels).mean() > 0.999
    assert set(np.unique(r.labels)) <= {OUTSIDE, -2, *range(d.n_rooms)}
    doc = json.loads(json.dumps(d.to_json(), allow_nan=False))
    assert set(doc["rooms"]) == set(d.names) and len(doc["doors"]) == len(d.doors)
    back = RoomRaster.from_json(doc["rasters"][0])
    assert np.array_equal(back.labels, r.labels) and np.array_equal(back.visited, r.visited)
    assert back.origin == r.origin and back.cell == r.cell
    assert "rasters" not in d.to_json(rasters=False)


@given(
    seed=st.integers(0, 10_000),
    n_blobs=st.integers(1, 4),
    scale=st.sampled_from([1.0, 1000.0]),
)
def test_always_a_partition(seed: int, n_blobs: int, scale: float) -> None:
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 12, (n_blobs, 2))
    xy = np.concatenate([c + rng.normal(0, rng.uniform(0.1, 1.5), (300, 2)) for c in centres])
    d = discover_rooms(xy * scale, units="m" if scale == 1.0 else "mm")
    assert_consistent(d, len(xy))
    assert sum(d.frames) == len(xy)


# ----------------------------------------------------------------------------- options


def test_options_are_validated() -> None:
    with pytest.raises(ParameterError, match="door_width must be a positive"):
        DiscoverOptions(door_width=-1.0)
    with pytest.raises(ParameterError, match="cell must be a positive"):
        DiscoverOptions(cell=math.nan)
    with pytest.raises(ParameterError, match="min_room_width"):
        DiscoverOptions(door_width=1.0, min_room_width=0.8)
    with pytest.raises(ParameterError, match="min_room_width"):
        DiscoverOptions(min_room_width=0.9).resolved("m")  # under the default door
    with pytest.raises(ParameterError, match="max_cells"):
        DiscoverOptions(max_cells=10)
    with pytest.raises(ParameterError, match="units"):
        discover_rooms(np.zeros((3, 2)), units="cm")  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="shape"):
        discover_rooms(np.zeros((3, 3)))
    with pytest.raises(InputError, match="no positions"):
        discover_rooms(np.zeros((0, 2)))
    bad = np.zeros((5, 2))
    bad[3, 1] = np.nan
    with pytest.raises(InputError, match="first at row 3"):
        discover_rooms(bad)
    # The options object and keywords are the same thing.
    xy, _ = scene(two_rooms(), 0)
    by_kw = discover_rooms(xy, door_width=1.1)
    by_opts = discover_rooms(xy, options=DiscoverOptions(door_width=1.1))
    assert np.array_equal(by_kw.labels, by_opts.labels)


def test_coarser_cells_when_the_raster_would_be_too_large() -> None:
    xy, truth = scene(two_rooms(), 0)
    d = discover_rooms(xy, max_cells=3000)
    assert d.cell > 0.1 and any("max_cells" in n for n in d.notes)
    assert_consistent(d, len(xy))


# ----------------------------------------------------------------------------- the step


def _frames(xy: np.ndarray) -> pd.DataFrame:
    n = len(xy)
    return pd.DataFrame(
        {
            "frame_id": [f"run1/{i:06d}" for i in range(n)],
            "sequence": "run1",
            "timestamp_ns": np.arange(n, dtype=np.int64) * 100_000_000,
            "image_path": [f"images/run1/{i:06d}.png" for i in range(n)],
            "x": xy[:, 0],
            "y": xy[:, 1],
            "yaw": np.zeros(n),
            "pose_source": "synthetic",
        }
    )


def test_discover_frames_gives_a_room_column() -> None:
    xy, truth = scene(two_rooms(), 0)
    frames = _frames(xy)
    room, d = discover_frames(frames)
    assert isinstance(room.dtype, pd.CategoricalDtype)
    assert list(room.cat.categories) == ["room-1", "room-2"]
    assert (room.to_numpy(dtype=object) == d.room_names()).all()
    frames["room"] = room
    with pytest.raises(InputError, match=r"already have rooms \(room-1 \(\d+ frames\)"):
        discover_frames(frames)
    frames["room"] = None  # an all-empty column is no rooms
    assert discover_frames(frames)[1].n_rooms == 2
    frames.loc[7, "x"] = np.nan
    with pytest.raises(InputError, match="frame run1/000007"):
        discover_frames(frames)


def test_split_rooms_discovers_then_zones_each_room(tmp_path: Path) -> None:
    from labeltools.dataset import Card, Dataset, read_dataset
    from labeltools.zones import ZONES_NAME, split_rooms

    xy, truth = scene(two_rooms(), 0)
    xy, truth = xy[::3], truth[::3]  # 9 cm apart: still one free space
    src = Dataset(frames=_frames(xy * 1000.0), card=Card(name="floor", units="mm"))
    out = tmp_path / "zoned"
    fast = {"k_range": (2, 3), "sample": 300}
    report = split_rooms(src, out, discover=True, **fast)  # type: ignore[arg-type]
    assert report.discovery is not None and report.discovery.n_rooms == 2
    assert [r.room for r in report.rooms] == ["room-1", "room-2"]
    text = report.summary()
    assert "room and zone columns" in text
    assert "rooms discovered in the visited free space" in text and "2 room(s), 1 cut(s)" in text
    assert "cuts: room-1|room-2 at (50" in text  # at x = 5.05 m, in mm
    ds = read_dataset(out)
    assert ari(truth, pd.factorize(ds.frames["room"])[0]) >= 0.9
    assert ds.frames["zone"].notna().all()
    doc = json.loads((out / ZONES_NAME).read_text())
    assert doc["parameters"]["rooms_from"] == "discover"
    assert doc["parameters"]["discover"]["door_width"] == 1000.0
    assert set(doc["rooms"]) == {"room-1", "room-2"}  # zoned as rooms, silhouette curves
    assert set(doc["discovery"]["rooms"]) == {"room-1", "room-2"}
    raster = RoomRaster.from_json(doc["discovery"]["rasters"][0])
    assert raster.cell == 100.0 and set(np.unique(raster.labels)) >= {0, 1}
    step = ds.card.provenance[-1]
    assert step.summary["discovered_rooms"] == 2
    # Discovered rooms can be selected like any others.
    only = split_rooms(
        src,
        tmp_path / "one",
        discover=DiscoverOptions(),
        rooms=["room-2"],
        **fast,  # type: ignore[arg-type]
    )
    assert [r.room for r in only.rooms] == ["room-2"] and only.unselected == ("room-1",)
    # A dataset with rooms keeps them: discovery refuses.
    with pytest.raises(InputError, match="already have rooms"):
        split_rooms(read_dataset(out), tmp_path / "again", discover=True)
    # Without discover nothing changes: no discovery in the report or zones.json.
    plain = split_rooms(src, tmp_path / "plain", **fast)  # type: ignore[arg-type]
    assert plain.discovery is None and "discovery" not in plain.to_json()


def test_cli_rooms_discover(tmp_path: Path) -> None:
    from labeltools.dataset import Card, read_dataset, write_dataset
    from tests.factories.cli import run_cli

    xy, _ = scene(two_rooms(), 0)
    frames = _frames(xy[::3] * 1000.0)
    frames["image_path"] = "/nonexistent/" + frames["frame_id"] + ".png"  # not linked
    src = write_dataset(frames, tmp_path / "floor", card=Card(name="f", units="mm"))
    out = tmp_path / "zoned"
    code, stdout, err = run_cli(
        "split-rooms", str(src), "--rooms", "discover", "--k-max", "3", "--sample", "300",
        "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    frames = read_dataset(out).frames
    assert sorted(frames["room"].astype(str).unique()) == ["room-1", "room-2"]
    assert frames["zone"].notna().all()


def test_unscored_k_are_named_in_words(tmp_path: Path) -> None:
    from labeltools.dataset import read_dataset
    from labeltools.zones import split_rooms
    from tests.factories.datasets import make_dataset

    src = read_dataset(make_dataset(tmp_path / "ds", n=20))
    text = split_rooms(src, tmp_path / "z", k_range=(2, 15)).summary()
    assert "not scored: the room has too few occupied cells" in text, text
    assert "(-:" not in text


def test_report_draws_the_free_space_of_discovered_rooms(tmp_path: Path) -> None:
    from labeltools.dataset import Card, Dataset
    from labeltools.report import write_report
    from labeltools.report.zones import free_space
    from labeltools.zones import ZONES_NAME, split_rooms

    xy, _ = scene(two_rooms(), 0)
    src = Dataset(frames=_frames(xy[::3] * 1000.0), card=Card(name="floor", units="mm"))
    out = tmp_path / "zoned"
    split_rooms(src, out, discover=True, k_range=(2, 3), sample=300)
    doc = json.loads((out / ZONES_NAME).read_text())
    found = free_space(doc)
    assert found is not None
    rasters, rooms, doors = found
    assert [r[0] for r in rooms] == ["room-1", "room-2"] and len(doors) == 1
    assert rasters[0].labels.shape == tuple(doc["discovery"]["rasters"][0]["shape"])
    # Without a discovery, or with a damaged raster, there is no picture (and no error).
    assert free_space({"rooms": {}}) is None
    broken = json.loads(json.dumps(doc))
    broken["discovery"]["rasters"][0]["labels"] = "not base64 zlib"
    assert free_space(broken) is None
    pytest.importorskip("matplotlib")
    result = write_report(out, tmp_path / "report")
    assert "free_space.png" in result.figures
    html = (tmp_path / "report" / "index.html").read_text()
    assert "Free space and discovered rooms" in html
