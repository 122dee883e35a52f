"""Room discovery: split an unlabelled floor into rooms at its narrow passages.

:func:`discover_rooms` rasterises the free space the robot visited, keeps the parts of it
that are wider than a door (a distance transform thresholded at the door's half width:
a morphological erosion), takes each such wide part as the seed of a room, and grows the
seeds back over the free space, so the floor is cut where it is no wider than a door. It
is the distance-transform flavour of occupancy-map room segmentation (Bormann et al.,
"Room Segmentation: Survey, Implementation, and Analysis", ICRA 2016: the ROS
``ipa_room_segmentation`` work), on a map made from the trajectory itself.

Deterministic (nothing is random); lengths default to values in metres, scaled to the
data's unit. Everything heavy (SciPy) is imported inside the functions.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt

from labeltools._typing import BoolArray, FloatArray, IntArray, Units
from labeltools.errors import InputError, ParameterError
from labeltools.zones.discover_records import (
    DEFAULT_DOOR_WIDTH_M,
    DEFAULT_FOOTPRINT_M,
    DEFAULT_MAX_CELLS,
    DEFAULT_MAX_HOLE_M,
    DEFAULT_MIN_ROOM_AREA_M2,
    DEFAULT_RASTER_CELL_M,
    MIN_ROOM_WIDTH_PER_DOOR,
    OUTSIDE,
    SPECK,
    DiscoverOptions,
    DiscoverParams,
    Door,
    RoomDiscovery,
    RoomRaster,
)
from labeltools.zones.kernel import principal_axis

if TYPE_CHECKING:
    from typing import Unpack

__all__ = [
    "DEFAULT_DOOR_WIDTH_M",
    "DEFAULT_FOOTPRINT_M",
    "DEFAULT_MAX_CELLS",
    "DEFAULT_MAX_HOLE_M",
    "DEFAULT_MIN_ROOM_AREA_M2",
    "DEFAULT_RASTER_CELL_M",
    "MIN_ROOM_WIDTH_PER_DOOR",
    "DiscoverOptions",
    "DiscoverParams",
    "Door",
    "RoomDiscovery",
    "RoomRaster",
    "discover_rooms",
]


# Distances in cells are compared with lengths divided by the cell side; the tolerance
# makes 0.15 / 0.1 and 150 / 100 the same threshold.
_EPS = 1e-6
# Two regions whose boundary is longer than this many door widths are one room.
_WIDE_CUT_PER_DOOR = 2.0


# ----------------------------------------------------------------------------- algorithm


def discover_rooms(
    xy: npt.ArrayLike,
    *,
    units: Units = "m",
    options: DiscoverOptions | None = None,
    **overrides: Unpack[DiscoverParams],
) -> RoomDiscovery:
    """Split a floor's positions into rooms at the passages no wider than a door.

    1. The positions are gridded into cells of ``cell`` (anchored at the world origin);
       cells holding a frame are *visited*. Parts of the floor whose free spaces cannot
       touch are rasterised on their own (a stray pose far away costs nothing).
    2. *Free space*: the visited cells dilated by ``footprint``, with the enclosed
       unvisited gaps no larger than ``max_hole`` filled in (a trajectory does not fill
       its rooms; walls are longer than that).
    3. A distance transform gives each free cell its distance to the outside. The cells
       farther than half ``door_width`` (the free space eroded by the door's half width)
       fall apart at every passage no wider than a door; each connected part that is
       somewhere wider than ``min_room_width`` seeds a room. A connected part of the free
       space with no seed is a room of its own if it covers ``min_room_area``.
    4. The seeds grow back over the free space from its widest places down (a watershed
       of the distance transform), so rooms meet where a passage is narrowest. Regions
       whose boundary is longer than twice ``door_width`` are one room (a room split by a
       gap in coverage); regions under ``min_room_area`` join the neighbour they share the
       longest boundary with.
    5. Every frame takes its cell's room; frames in specks of free space too small for a
       room (stray poses) take the room of the nearest other frame.

    Args:
        xy: (n, 2) positions, in ``units``.
        units: the unit of ``xy`` ('m' or 'mm'), for the default lengths.
        options: the tuning (:class:`DiscoverOptions`; default: its defaults).
        **overrides: fields of ``options`` to replace, e.g. ``door_width=1.2``.

    Returns:
        A :class:`RoomDiscovery`; at least one room (everything in one, with a note, when
        no part of the floor is a room).

    Raises:
        ParameterError: invalid options, or ``xy`` not of shape (n, 2).
        InputError: no positions, or NaN or infinite ones.
    """
    opts = DiscoverOptions.resolve(options, **overrides)
    p = _Params.of(opts, units)
    pos = _positions(xy)
    labels = np.full(len(pos), SPECK, dtype=np.int64)
    regions: list[_Region] = []
    parts: list[tuple[_Raster, npt.NDArray[np.int32]]] = []
    notes: list[str] = []
    for rows in _parts(pos, p):
        raster = _rasterise(pos[rows], p, notes)
        cell_room, found = _segment(raster, p)
        if not found:
            continue
        first = len(regions)
        regions.extend(found)
        frame_room = cell_room[raster.ij[:, 0], raster.ij[:, 1]].astype(np.int64)
        ok = frame_room >= 0
        labels[rows[ok]] = frame_room[ok] + first
        parts.append((raster, np.where(cell_room >= 0, cell_room + first, cell_room)))
    if not regions:
        notes.append(
            f"no part of the floor covers min_room_area ({p.min_area:g} {units}²): "
            "every frame is in one room"
        )
        return _one_room(pos, p, notes, opts.resolved(units))
    speck = labels == SPECK
    if speck.any():
        from scipy.spatial import cKDTree

        _, nearest = cKDTree(pos[~speck]).query(pos[speck])
        labels[speck] = labels[~speck][np.asarray(nearest, dtype=np.int64)]
    rooms = _result(labels, regions, parts, int(speck.sum()), notes)
    return dataclasses.replace(rooms, parameters=opts.resolved(units))


def _positions(xy: npt.ArrayLike) -> FloatArray:
    pos = np.asarray(xy, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ParameterError(f"xy must have shape (n, 2), got {pos.shape}")
    if len(pos) == 0:
        raise InputError("no positions to discover rooms in")
    bad = ~np.isfinite(pos).all(axis=1)
    if bad.any():
        raise InputError(
            f"{int(bad.sum())} position(s) are NaN or infinite (first at row "
            f"{int(np.flatnonzero(bad)[0])}); drop or repair those frames before "
            "discovering rooms"
        )
    return np.ascontiguousarray(pos)


@dataclass(frozen=True)
class _Params:
    """The options resolved in the data's unit."""

    cell: float
    door: float
    min_width: float
    footprint: float
    min_area: float
    max_hole: float
    max_cells: int

    @classmethod
    def of(cls, o: DiscoverOptions, units: Units) -> _Params:
        r = o.resolved(units)
        return cls(
            cell=float(r["cell"]),
            door=float(r["door_width"]),
            min_width=float(r["min_room_width"]),
            footprint=float(r["footprint"]),
            min_area=float(r["min_room_area"]),
            max_hole=float(r["max_hole"]),
            max_cells=o.max_cells,
        )


def _parts(pos: FloatArray, p: _Params) -> list[IntArray]:
    """Row indices of the parts of the floor whose free spaces could touch, largest first.

    Coarse cells at least as large as the reach of two dilated visited cells: free spaces
    that touch lie in the same or in neighbouring coarse cells.
    """
    from scipy import sparse
    from scipy.sparse import csgraph

    size = 2.0 * p.footprint + 3.0 * p.cell
    c = np.floor((pos - pos.min(axis=0)) / size).astype(np.int64)
    stride = int(c[:, 1].max()) + 3
    keys = c[:, 0] * stride + c[:, 1]
    uniq, inverse = np.unique(keys, return_inverse=True)
    m = len(uniq)
    rows, cols = [np.arange(m)], [np.arange(m)]
    for dx, dy in ((1, -1), (1, 0), (1, 1), (0, 1)):
        nb = uniq + dx * stride + dy
        at = np.minimum(np.searchsorted(uniq, nb), m - 1)
        hit = uniq[at] == nb
        rows.append(np.flatnonzero(hit))
        cols.append(at[hit])
    r, cc = np.concatenate(rows), np.concatenate(cols)
    graph = sparse.csr_matrix((np.ones(len(r)), (r, cc)), shape=(m, m))
    n_comp, comp = csgraph.connected_components(graph, directed=False)
    of_frame = comp[inverse.reshape(-1)]
    order = np.argsort(of_frame, kind="stable")
    bounds = np.searchsorted(of_frame[order], np.arange(n_comp + 1))
    groups = [order[bounds[i] : bounds[i + 1]].astype(np.int64) for i in range(n_comp)]
    groups.sort(key=lambda g: (-len(g), int(g[0])))
    return groups


@dataclass(frozen=True)
class _Raster:
    """The visited cells of one part of the floor."""

    origin: tuple[float, float]
    cell: float
    visited: BoolArray
    ij: IntArray
    """(n, 2) (row, col) of every frame of the part."""


def _rasterise(pos: FloatArray, p: _Params, notes: list[str]) -> _Raster:
    cell = p.cell
    pad = math.ceil(p.footprint / cell - _EPS) + 2
    while True:
        g = np.floor(pos / cell).astype(np.int64)
        lo = g.min(axis=0) - pad
        span = g.max(axis=0) - lo + pad + 1
        if int(span[0]) * int(span[1]) <= p.max_cells:
            break
        cell *= 1.25
    if cell != p.cell:
        notes.append(
            f"a part of the floor used cells of {cell:.3g} instead of {p.cell:.3g} to stay "
            f"within max_cells ({p.max_cells}); doors narrower than a few cells may be missed"
        )
    ij = np.column_stack([g[:, 1] - lo[1], g[:, 0] - lo[0]]).astype(np.int64)
    visited = np.zeros((int(span[1]), int(span[0])), dtype=bool)
    visited[ij[:, 0], ij[:, 1]] = True
    origin = (float(lo[0]) * cell, float(lo[1]) * cell)
    return _Raster(origin, cell, visited, ij)


@dataclass(frozen=True)
class _Region:
    """A room of one part of the floor, before the rooms are numbered."""

    cells: int
    centre: tuple[float, float]
    cell: float


def _segment(r: _Raster, p: _Params) -> tuple[npt.NDArray[np.int32], list[_Region]]:
    """Room of every cell of one part (0..k-1, or OUTSIDE / SPECK) and the k rooms."""
    from scipy import ndimage as ndi

    c = r.cell
    free = _free_space(r.visited, footprint=p.footprint / c, max_hole=p.max_hole / c)
    dist = ndi.distance_transform_edt(free)
    eight = np.ones((3, 3), dtype=bool)
    # A passage w cells wide has centre cells about (w + 1) / 2 cells from the outside.
    wide = dist > p.door / (2 * c) + 0.5 + _EPS
    seeds, n_seeds = ndi.label(wide, structure=eight)
    if n_seeds:
        peak = np.asarray(ndi.maximum(dist, seeds, index=np.arange(1, n_seeds + 1)))
        keep = np.concatenate([[False], peak > p.min_width / (2 * c) + 0.5 + _EPS])
        seeds, n_seeds = ndi.label(keep[seeds], structure=eight)
    # A part of the free space without a seed is a room if it is large enough.
    comp, n_comp = ndi.label(free, structure=eight)
    seeded = np.zeros(n_comp + 1, dtype=bool)
    seeded[np.unique(comp[seeds > 0])] = True
    sizes = np.bincount(comp.ravel(), minlength=n_comp + 1)
    min_cells = p.min_area / (c * c)
    markers = seeds.astype(np.int64)
    extra = np.flatnonzero(~seeded & (sizes >= min_cells - _EPS))
    extra = extra[extra > 0]
    if len(extra):
        lut = np.zeros(n_comp + 1, dtype=np.int64)
        lut[extra] = n_seeds + 1 + np.arange(len(extra))
        markers = np.where(markers > 0, markers, lut[comp])
    n_markers = n_seeds + len(extra)
    region = _flood(free, dist, markers)
    region = _merge(region, n_markers, door=p.door / c, min_cells=min_cells)
    return _finish(region, free, r)


def _free_space(visited: BoolArray, *, footprint: float, max_hole: float) -> BoolArray:
    """Visited cells dilated by ``footprint`` cells, with the enclosed gaps that fit in
    ``max_hole`` x ``max_hole`` cells filled (gaps in coverage; walls are longer)."""
    from scipy import ndimage as ndi

    free = np.asarray(ndi.distance_transform_edt(~visited) <= footprint + _EPS, dtype=bool)
    # 4-connected gaps (the dual of 8-connected free space); the raster's padding makes
    # the outside one gap that touches the border.
    gaps, n_gaps = ndi.label(~free)
    if n_gaps == 0:
        return free
    fill = np.zeros(n_gaps + 1, dtype=bool)
    limit = max_hole + _EPS
    for k, box in enumerate(ndi.find_objects(gaps), start=1):
        if box is None:
            continue
        rows, cols = box
        inside = rows.start > 0 and cols.start > 0
        inside = inside and rows.stop < free.shape[0] and cols.stop < free.shape[1]
        fill[k] = inside and rows.stop - rows.start <= limit and cols.stop - cols.start <= limit
    filled: BoolArray = free | fill[gaps]
    return filled


def _flood(free: BoolArray, dist: FloatArray, markers: IntArray) -> IntArray:
    """Grow the markers over the free space from the widest places down (a watershed of
    the distance transform): every free cell takes a region (0 where none reaches).

    Level by level (half a cell apart), the free cells at least that far from the outside
    join the region they are nearest to along such cells, so regions meet where a
    passage is narrowest, and a narrow stretch joins the region it is widest towards
    (the far end of a corridor stays with the corridor, not with a room off it).
    """
    from scipy import ndimage as ndi

    region = np.where(free, markers, 0).astype(np.int64)
    if not (region > 0).any():
        return region
    eight = np.ones((3, 3), dtype=bool)
    # Unlabelled free cells by level, widest first; cells no region reaches at their
    # level wait for the next one (a bump of free space joins when its saddle is reached).
    rows, cols = np.nonzero(free & (region == 0))
    if len(rows) == 0:
        return region
    level = np.floor(2.0 * dist[rows, cols]) / 2.0
    order = np.argsort(-level, kind="stable")
    rows, cols, level = rows[order], cols[order], level[order]
    bounds = np.flatnonzero(np.concatenate([[True], level[1:] != level[:-1], [True]]))
    wait_r = np.zeros(0, dtype=np.int64)
    wait_c = np.zeros(0, dtype=np.int64)
    for lo, hi in itertools.pairwise(bounds):
        tr = np.concatenate([wait_r, rows[lo:hi]])
        tc = np.concatenate([wait_c, cols[lo:hi]])
        r0, c0 = max(int(tr.min()) - 1, 0), max(int(tc.min()) - 1, 0)
        box = (slice(r0, int(tr.max()) + 2), slice(c0, int(tc.max()) + 2))
        sub = region[box]
        todo = np.zeros(sub.shape, dtype=bool)
        todo[tr - r0, tc - c0] = True
        sources = ndi.binary_dilation(todo, structure=eight) & (sub > 0)
        if sources.any():
            got = _nearest(todo | sources, np.where(sources, sub, 0))
            sub[todo] = got[todo]
        left = sub[tr - r0, tc - c0] == 0
        wait_r, wait_c = tr[left], tc[left]
    return region


def _nearest(mask: BoolArray, markers: IntArray) -> IntArray:
    """Every cell of ``mask`` takes the marker (> 0) nearest along ``mask`` (0: none)."""
    from scipy import sparse
    from scipy.sparse import csgraph

    h, w = mask.shape
    index = np.full(mask.shape, -1, dtype=np.int64)
    cells = np.flatnonzero(mask.ravel())
    index.ravel()[cells] = np.arange(len(cells))
    rows, cols, weights = [], [], []
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a = index[: h - dy, max(0, -dx) : w - max(0, dx)]
        b = index[dy:, max(0, dx) : w + min(0, dx)]
        both = (a >= 0) & (b >= 0)
        rows.append(a[both])
        cols.append(b[both])
        weights.append(np.full(int(both.sum()), math.hypot(dx, dy)))
    n = len(cells)
    graph = sparse.csr_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)
    )
    flat = markers.ravel()[cells]
    out = np.zeros(mask.shape, dtype=np.int64)
    sources = np.flatnonzero(flat > 0)
    if len(sources) == 0:
        return out
    _, _, nearest = csgraph.dijkstra(
        graph, directed=False, indices=sources, min_only=True, return_predecessors=True
    )
    nearest = np.asarray(nearest, dtype=np.int64)
    got = np.zeros(n, dtype=np.int64)
    reached = nearest >= 0
    got[reached] = flat[nearest[reached]]
    out.ravel()[cells] = got
    return out


def _touching(region: IntArray) -> tuple[IntArray, IntArray, FloatArray]:
    """Every pair of 4-neighbouring cells of two regions (> 0): the smaller region, the
    larger one, and the (row, col) of the point between the two cells."""
    h, w = region.shape
    yx, lo, hi = [], [], []
    for dy, dx in ((0, 1), (1, 0)):
        a, b = region[: h - dy, : w - dx], region[dy:, dx:]
        touch = (a > 0) & (b > 0) & (a != b)
        y, x = np.nonzero(touch)
        yx.append(np.column_stack([y + dy / 2, x + dx / 2]))
        lo.append(np.minimum(a[touch], b[touch]))
        hi.append(np.maximum(a[touch], b[touch]))
    return np.concatenate(lo), np.concatenate(hi), np.concatenate(yx)


def _cut_lengths(region: IntArray) -> dict[tuple[int, int], int]:
    """Length of the boundary between every two touching regions, in cell sides."""
    lo, hi, _ = _touching(region)
    pairs, counts = np.unique(np.column_stack([lo, hi]), axis=0, return_counts=True)
    return {(int(u), int(v)): int(c) for (u, v), c in zip(pairs, counts, strict=True)}


def _merge(region: IntArray, n: int, *, door: float, min_cells: float) -> IntArray:
    """Join regions whose boundary is longer than two doors, then regions too small for a
    room.

    The longest such boundary first (a room split by a gap in coverage touches itself
    along several passes; two doors between the same rooms are still separate rooms);
    then the smallest region under ``min_cells`` joins the neighbour it shares the longest
    boundary with. A region too small for a room with no neighbour is a speck (0).
    """
    cuts = _cut_lengths(region)
    area = np.bincount(region.ravel(), minlength=n + 1).astype(np.int64)
    area[0] = 0
    owner = np.arange(n + 1)
    while True:
        wide = [(c, k) for k, c in cuts.items() if c > _WIDE_CUT_PER_DOOR * door]
        if wide:
            a, b = max(wide)[1]
        else:
            touching = {i for k in cuts for i in k}
            small = [(int(area[i]), i) for i in touching if area[i] < min_cells]
            if not small:
                break
            a = min(small)[1]
            b = max((c, k[1] if k[0] == a else k[0]) for k, c in cuts.items() if a in k)[1]
        if area[a] > area[b]:
            a, b = b, a
        owner[owner == a] = b
        area[b] += area[a]
        area[a] = 0
        rekeyed: dict[tuple[int, int], int] = {}
        for (u0, v0), c in cuts.items():
            u, v = (b if u0 == a else u0), (b if v0 == a else v0)
            if u != v:
                k = (min(u, v), max(u, v))
                rekeyed[k] = rekeyed.get(k, 0) + c
        cuts = rekeyed
    alone = np.flatnonzero((owner == np.arange(n + 1)) & (area < min_cells))
    owner[np.isin(owner, alone)] = 0
    return owner[region]


def _finish(
    region: IntArray, free: BoolArray, r: _Raster
) -> tuple[npt.NDArray[np.int32], list[_Region]]:
    """Rooms numbered 0..k-1 (by their first cell), OUTSIDE and SPECK for the other cells."""
    ids = np.unique(region[region > 0])
    lut = np.zeros(int(region.max()) + 1, dtype=np.int32)
    lut[ids] = np.arange(len(ids), dtype=np.int32)
    out = np.where(free, np.int32(SPECK), np.int32(OUTSIDE)).astype(np.int32)
    inside = region > 0
    out[inside] = lut[region[inside]]
    rows, cols = np.nonzero(inside)
    room = out[rows, cols]
    k = len(ids)
    cells = np.bincount(room, minlength=k)
    cx = np.bincount(room, weights=cols + 0.5, minlength=k) / np.maximum(cells, 1)
    cy = np.bincount(room, weights=rows + 0.5, minlength=k) / np.maximum(cells, 1)
    x0, y0 = r.origin
    found = [
        _Region(
            cells=int(cells[i]),
            centre=(x0 + float(cx[i]) * r.cell, y0 + float(cy[i]) * r.cell),
            cell=r.cell,
        )
        for i in range(k)
    ]
    return out, found


def _result(
    labels: IntArray,
    regions: list[_Region],
    parts: list[tuple[_Raster, npt.NDArray[np.int32]]],
    speck_frames: int,
    notes: list[str],
) -> RoomDiscovery:
    """Number the rooms along the floor's principal axis; the cuts between them."""
    m = len(regions)
    centres = np.array([reg.centre for reg in regions], dtype=np.float64)
    weights = np.array([reg.cells * reg.cell**2 for reg in regions], dtype=np.float64)
    axis = principal_axis(centres, weights)
    along = centres @ np.asarray(axis)
    across = centres @ np.array([-axis[1], axis[0]])
    order = np.lexsort((np.arange(m), across, along))
    rank = np.empty(m, dtype=np.int64)
    rank[order] = np.arange(m)
    labels = rank[labels]
    rasters: list[RoomRaster] = []
    doors: list[Door] = []
    for raster, cell_room in parts:
        room = np.where(cell_room >= 0, rank[np.maximum(cell_room, 0)], cell_room)
        room = room.astype(np.int32)
        rasters.append(RoomRaster(raster.origin, raster.cell, room, raster.visited))
        doors.extend(_doors(room, raster))
    doors.sort(key=lambda d: (d.rooms, d.x, d.y))
    return RoomDiscovery(
        labels=labels,
        names=_names(m),
        areas=tuple(float(weights[i]) for i in order),
        frames=tuple(int(c) for c in np.bincount(labels, minlength=m)),
        centres=tuple((float(centres[i, 0]), float(centres[i, 1])) for i in order),
        doors=tuple(doors),
        rasters=tuple(rasters),
        axis=axis,
        cell=max(reg.cell for reg in regions),
        speck_frames=speck_frames,
        notes=tuple(notes),
    )


def _names(m: int) -> tuple[str, ...]:
    """``room-1`` .. ``room-m``, zero-padded from 10 rooms on so names sort in order."""
    width = len(str(m))
    return tuple(f"room-{i + 1:0{width}d}" for i in range(m))


def _doors(room: npt.NDArray[np.int32], raster: _Raster) -> list[Door]:
    """One :class:`Door` per connected piece of boundary between two rooms."""
    from scipy import ndimage as ndi

    lo, hi, yx = _touching(room.astype(np.int64) + 1)
    if len(lo) == 0:
        return []
    # Points between neighbouring cells lie on a half-cell grid; along a boundary they are
    # at most one cell apart, so pieces are the 8-connected parts of that grid, dilated.
    half = np.rint(2 * yx).astype(np.int64)
    doors = []
    for a, b in sorted({(int(u), int(v)) for u, v in zip(lo, hi, strict=True)}):
        pts = half[(lo == a) & (hi == b)]
        base = pts.min(axis=0) - 1
        grid = np.zeros(tuple(pts.max(axis=0) - base + 2), dtype=bool)
        grid[pts[:, 0] - base[0], pts[:, 1] - base[1]] = True
        pieces, n = ndi.label(ndi.binary_dilation(grid), structure=np.ones((3, 3), dtype=bool))
        piece = pieces[pts[:, 0] - base[0], pts[:, 1] - base[1]]
        for k in range(1, n + 1):
            q = yx[(lo == a) & (hi == b)][piece == k]
            if len(q) == 0:
                continue
            mid = q.mean(axis=0)
            span = float(np.hypot(*(q.max(axis=0) - q.min(axis=0)))) + 1.0
            doors.append(
                Door(
                    rooms=(a - 1, b - 1),
                    x=raster.origin[0] + (float(mid[1]) + 0.5) * raster.cell,
                    y=raster.origin[1] + (float(mid[0]) + 0.5) * raster.cell,
                    width=span * raster.cell,
                )
            )
    return doors


def _one_room(
    pos: FloatArray, p: _Params, notes: list[str], parameters: Mapping[str, float | int]
) -> RoomDiscovery:
    """Everything in one room: nothing on the floor is large enough to be one."""
    cells = np.unique(np.floor(pos / p.cell).astype(np.int64), axis=0)
    centre = pos.mean(axis=0)
    return RoomDiscovery(
        labels=np.zeros(len(pos), dtype=np.int64),
        names=("room-1",),
        areas=(float(len(cells)) * p.cell**2,),
        frames=(len(pos),),
        centres=((float(centre[0]), float(centre[1])),),
        doors=(),
        rasters=(),
        axis=(1.0, 0.0),
        cell=p.cell,
        notes=tuple(notes),
        parameters=dict(parameters),
    )
