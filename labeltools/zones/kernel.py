"""The zone kernel: split one room's positions into zones by spectral clustering of places.

:func:`spectral_zones` clusters the room's positions for every ``k`` in a range, scores
each clustering with the silhouette coefficient and keeps the best ``k`` (the rule of the
COLD room-classification work).

It clusters *places*, not frames. Frames are millimetres apart along a pass and decimetres
across passes, so a graph over raw frames clusters passes; a dense RBF affinity over raw
frames (the textbook call) needs O(n²) memory. Instead the room is reduced to landmark
representatives, one per occupied grid cell (0.15 m by default) weighted by its frame
count (:func:`representatives`); a k-nearest-neighbour graph over the representatives
(:func:`affinity`), with edge weights ``count_i * count_j`` (what an affinity over the
cells' frames adds up to), gives one spectral embedding with ``k_max`` eigenvectors
(:func:`spectral_embedding`: ARPACK, start vector from the seed); its first ``k`` columns
are clustered with weighted k-means (:func:`weighted_kmeans`) for every ``k``; the
silhouette is scored on a fixed seeded sample of frames (each frame takes its cell's
label), so scores are comparable across ``k`` and close to the textbook's. With an axis the
clusters become slabs (:func:`slab_cuts`). Every frame's zone is its cell's zone, so the
cost is O(n log n) in the frames and bounded in the cells (``max_representatives``).

The building blocks named above are public (and tested) so that the method can be checked
step by step; :func:`spectral_zones` is what the rooms and the step use.
"""

from __future__ import annotations

import contextlib
import functools
import importlib
import logging
import math
import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray, IntArray, Units
from labeltools.errors import InputError, ParameterError
from labeltools.grid import combine_keys
from labeltools.zones.options import Axis, ZoneOptions, ZoneParams, ZoneResult

if TYPE_CHECKING:
    from typing import Unpack

    from scipy import sparse

__all__ = [
    "Representatives",
    "affinity",
    "representatives",
    "slab_cuts",
    "spectral_embedding",
    "spectral_zones",
    "weighted_kmeans",
]

log = logging.getLogger(__name__)

_KMEANS_N_INIT = 10
_DENSE_EIGEN_BELOW = 300
# Shift for shift-invert Lanczos: just below 0, the smallest eigenvalue of a Laplacian,
# so the wanted eigenvalues are the best separated ones of (L - sigma I)^-1.
_SIGMA = -1e-5
_MAX_COARSEN = 30
#: What the one-thread block of :func:`spectral_zones` imports (its lazy imports): loaded
#: before the limit, which only reaches the thread pools (BLAS, OpenMP) already loaded. A
#: new import in the block goes here (tests/test_zones_threads.py finds pools loaded late).
_BLOCK_MODULES = (
    "scipy.linalg",
    "scipy.sparse",
    "scipy.sparse.csgraph",
    "scipy.sparse.linalg",
    "scipy.spatial",
    "scipy.spatial.distance",
    "sklearn.cluster",
    "sklearn.metrics",
)


def spectral_zones(
    xy: npt.ArrayLike,
    *,
    yaw: npt.ArrayLike | None = None,
    units: Units = "m",
    options: ZoneOptions | None = None,
    **overrides: Unpack[ZoneParams],
) -> ZoneResult:
    """Split one room's positions into zones; choose the number of zones by silhouette.

    Args:
        xy: (n, 2) positions, in ``units``.
        yaw: optional (n,) headings in radians: cluster on position *and* heading (a
            corridor's two directions of travel see different things).
        units: unit of ``xy`` ('m' or 'mm'), for the defaults of ``cell``/``yaw_scale``.
        options: the tuning (:class:`~labeltools.zones.ZoneOptions`; default: its
            defaults, seed 0).
        **overrides: fields of ``options`` to replace, e.g. ``seed=3, axis="auto"``
            (:class:`~labeltools.zones.ZoneParams`).

    Returns:
        A :class:`~labeltools.zones.ZoneResult`; a room with too few occupied cells for
        ``k_min`` zones (or with no k meeting ``min_zone_frames``) is one zone, with the
        reason in ``note``.

    Raises:
        ParameterError: invalid parameters (k_min < 2, k_max < k_min, ...); a ValueError.
        InputError: NaN or infinite positions or headings.
    """
    opts = ZoneOptions.resolve(options, **overrides)
    cell = opts.cell_in(units)
    pos, heading, yaw_scale = _inputs(xy, yaw, opts, units)
    n = len(pos)
    ks = list(range(opts.k_min, opts.k_max + 1))
    rng = np.random.default_rng(opts.seed)
    kmeans_seed, sample_seed, v0_seed = (int(s) for s in rng.integers(0, 2**31 - 1, size=3))
    if n == 0:
        return ZoneResult(
            labels=np.zeros(0, dtype=np.int64),
            k=1,
            scores={k: math.nan for k in ks},
            selected_by="too-small",
            zone_frames=(),
            cell=cell,
            note="no frames",
        )
    features = _features(pos, heading, yaw_scale)
    reps = representatives(
        pos, heading, features, cell=cell, yaw_scale=yaw_scale, cap=opts.max_representatives
    )
    m = len(reps.counts)
    direction = _direction(opts.axis, reps.xy, reps.counts)
    one_zone = functools.partial(_one_zone, n, ks=ks, reps=reps, direction=direction)
    if m < 2 * opts.k_min:
        return one_zone(
            selected_by="too-small",
            note=f"too small for {opts.k_min} zones: {m} occupied {_fmt_len(reps.cell, units)} "
            f"cell(s), need {2 * opts.k_min}",
        )
    # A room needs 2 cells per zone; larger k are not tried.
    ks_possible = [k for k in ks if 2 * k <= m]

    with _one_thread():
        sample_idx = _sample(n, opts.sample, sample_seed)
        scorer = _Scorer(_distances(features[sample_idx]), reps.inverse[sample_idx])
        embedding = _embed(
            reps, n_neighbors=opts.n_neighbors, n_components=ks_possible[-1], seed=v0_seed
        )
        u = np.asarray(direction)
        t_frames = pos @ u if opts.axis is not None else None
        candidates = [
            c
            for k in ks_possible
            if (c := _candidate(k, embedding, reps, u, t_frames, scorer, kmeans_seed)) is not None
        ]

    scores: dict[int, float] = {k: math.nan for k in ks}
    scores.update((c.k, c.score) for c in candidates)
    chosen = _choose_k(candidates, opts)
    if chosen is None:
        finite = any(math.isfinite(c.score) for c in candidates)
        span = f"{opts.k_min}..{opts.k_max}"
        return one_zone(
            selected_by="min-zone-frames" if finite else "too-small",
            note=f"no k in {span} gives zones of at least {opts.min_zone_frames} frames"
            if finite
            else f"no k in {span} gives distinct clusters",
            scores=scores,
        )
    best, selected_by = chosen
    if t_frames is None:
        labels = best.zone_of_rep[reps.inverse]
    else:
        labels = np.searchsorted(np.asarray(best.cuts), t_frames, side="right").astype(np.int64)
    return ZoneResult(
        labels=labels,
        k=best.k,
        scores=scores,
        selected_by=selected_by,
        zone_frames=tuple(int(c) for c in best.sizes),
        n_representatives=m,
        cell=reps.cell,
        axis=direction,
        cuts=best.cuts,
        agreement=best.agreement,
    )


def _inputs(
    xy: npt.ArrayLike, yaw: npt.ArrayLike | None, opts: ZoneOptions, units: Units
) -> tuple[FloatArray, FloatArray | None, float | None]:
    """Positions, headings (or None) and the heading scale (None without headings)."""
    pos = _as_positions(xy)
    if yaw is None:
        return pos, None, None
    heading = np.asarray(yaw, dtype=np.float64).reshape(-1)
    if len(heading) != len(pos):
        raise ParameterError(f"yaw has {len(heading)} values for {len(pos)} positions")
    _check_finite(heading, "heading")
    return pos, heading, opts.yaw_scale_in(units)


@contextlib.contextmanager
def _one_thread() -> Iterator[None]:
    """Run the block with every BLAS and OpenMP thread pool limited to one thread.

    One thread: these problems are small (<= max_representatives cells, `sample` frames),
    threads oversubscribe busy machines badly, and k-means' threaded reductions would make
    the zones depend on the machine's core count. ``threadpool_limits`` only limits the
    pools loaded when it is entered, and scipy's BLAS and scikit-learn's OpenMP load with
    their modules: import those first, or a process's first call (the CLI's only one) runs
    them with every core.
    """
    for name in _BLOCK_MODULES:
        importlib.import_module(name)
    from threadpoolctl import threadpool_info, threadpool_limits

    with threadpool_limits(limits=1):
        if log.isEnabledFor(logging.DEBUG):
            pools = ", ".join(
                f"{os.path.basename(p['filepath'])}: {p['num_threads']}" for p in threadpool_info()
            )
            log.debug("threads per pool in the one-thread block: %s", pools)
        yield


# ----------------------------------------------------------------------------- choosing k


@dataclass(frozen=True)
class _Scorer:
    """The silhouette of a labelling of the cells, on the fixed sample of frames."""

    distances: npt.NDArray[np.float32]
    cell_of_sample: IntArray  # cell of every sampled frame

    def __call__(self, rep_labels: IntArray) -> float:
        return _silhouette(self.distances, rep_labels[self.cell_of_sample])


@dataclass(frozen=True)
class _Candidate:
    """One k that gave k distinct clusters (and, with an axis, k slabs)."""

    k: int
    score: float
    """Silhouette of the clusters (NaN when it is undefined on the sample)."""
    sizes: IntArray
    """Frames per zone: per cluster, or per slab with an axis."""
    zone_of_rep: IntArray
    """Zone of every representative: clusters numbered along the axis."""
    cuts: tuple[float, ...] = ()
    """With an axis: the k-1 slab boundaries."""
    agreement: float | None = None
    """With an axis: fraction of frames whose slab is their cluster's."""


def _candidate(
    k: int,
    embedding: FloatArray,
    reps: Representatives,
    u: FloatArray,
    t_frames: FloatArray | None,
    scorer: _Scorer,
    seed: int,
) -> _Candidate | None:
    """Cluster the first k columns of the embedding; None when k clusters (or slabs) fail."""
    rep_labels = weighted_kmeans(embedding[:, :k], reps.counts, k, seed)
    if rep_labels is None:
        return None
    ordered = _order_along(rep_labels, reps.xy, reps.counts, u, k)
    if t_frames is None:
        sizes = np.bincount(ordered, weights=reps.counts, minlength=k).astype(np.int64)
        return _Candidate(k, scorer(rep_labels), sizes, ordered)
    cuts = slab_cuts(reps.xy @ u, ordered, reps.counts, k)
    if cuts is None:
        return None
    slab = np.searchsorted(cuts, t_frames, side="right").astype(np.int64)
    return _Candidate(
        k,
        scorer(rep_labels),
        np.bincount(slab, minlength=k).astype(np.int64),
        ordered,
        cuts=tuple(float(c) for c in cuts),
        agreement=float(np.mean(slab == ordered[reps.inverse])),
    )


def _choose_k(candidates: Sequence[_Candidate], opts: ZoneOptions) -> tuple[_Candidate, str] | None:
    """The chosen candidate and how (``"silhouette"`` or ``"prefer-fewer"``), or None.

    Eligible: a finite score and every zone at least ``min_zone_frames``. The highest
    score wins (ties: the smaller k); with ``prefer_fewer``, the smallest k within it.
    """
    eligible = {
        c.k: c
        for c in candidates
        if math.isfinite(c.score) and int(c.sizes.min()) >= opts.min_zone_frames
    }
    if not eligible:
        return None
    best = max(c.score for c in eligible.values())
    k_best = min(k for k, c in eligible.items() if c.score == best)
    selected_by = "silhouette"
    if opts.prefer_fewer > 0:
        k_few = min(k for k, c in eligible.items() if c.score >= best - opts.prefer_fewer)
        if k_few != k_best:
            k_best, selected_by = k_few, "prefer-fewer"
    return eligible[k_best], selected_by


# ----------------------------------------------------------------------------- building blocks


def _as_positions(xy: npt.ArrayLike) -> FloatArray:
    pos = np.asarray(xy, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ParameterError(f"xy must have shape (n, 2), got {pos.shape}")
    _check_finite(pos, "position")
    return np.ascontiguousarray(pos)


def _check_finite(a: FloatArray, what: str) -> None:
    finite = np.isfinite(a)
    bad = ~finite.all(axis=1) if finite.ndim > 1 else ~finite
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{int(bad.sum())} {what}(s) are NaN or infinite (first at row {first}); "
            "drop or repair those frames before splitting rooms"
        )


def _fmt_len(v: float, units: str) -> str:
    return f"{v:.3g} {units}"


def _features(pos: FloatArray, heading: FloatArray | None, yaw_scale: float | None) -> FloatArray:
    """What distances are measured on: x, y (and the heading as a circle of radius s)."""
    if heading is None:
        return pos
    assert yaw_scale is not None
    return np.column_stack([pos, yaw_scale * np.cos(heading), yaw_scale * np.sin(heading)])


@dataclass(frozen=True)
class Representatives:
    """Landmark representatives of a room: one per occupied grid cell (see
    :func:`representatives`)."""

    features: FloatArray
    """(m, d) mean feature vector of the cell's frames."""
    xy: FloatArray
    """(m, 2) mean position."""
    counts: FloatArray
    """(m,) frames in the cell."""
    inverse: IntArray
    """(n,) cell of every frame."""
    cell: float
    """Side of the cells actually used (larger than asked when the cap applied)."""


def _grid_keys(
    pos: FloatArray, heading: FloatArray | None, cell: float, yaw_scale: float | None
) -> IntArray:
    """One key per frame, equal for frames of the same cell; keys sort cells by (x, y, heading)."""
    # Anchored at the world origin (as `thin`'s grid), so cells do not move with the extent.
    cols = [np.floor(pos[:, j] / cell).astype(np.int64) for j in range(2)]
    if heading is not None:
        assert yaw_scale is not None
        bins = max(4, round(2 * math.pi * yaw_scale / cell))
        frac = (heading + math.pi) / (2 * math.pi)
        cols.append(np.floor(frac * bins).astype(np.int64) % bins)
    return combine_keys(*cols)


def representatives(
    pos: FloatArray,
    heading: FloatArray | None,
    features: FloatArray,
    *,
    cell: float,
    yaw_scale: float | None,
    cap: int,
) -> Representatives:
    """Reduce a room's frames to one representative per occupied grid cell.

    Args:
        pos: (n, 2) positions.
        heading: optional (n,) headings in radians; cells are then also binned by heading
            (bins of about one cell width on the circle of radius ``yaw_scale``).
        features: (n, d) feature vectors whose per-cell means the representatives carry.
        cell: cell side, in the unit of ``pos``.
        yaw_scale: with ``heading``: length one radian counts as.
        cap: most cells; above it the grid is coarsened until it fits.
    """
    for _ in range(_MAX_COARSEN):
        keys = _grid_keys(pos, heading, cell, yaw_scale)
        _, inverse, counts_i = np.unique(keys, return_inverse=True, return_counts=True)
        m = len(counts_i)
        if m <= cap:
            break
        # Fewer, larger cells: the number of cells shrinks roughly with the cell area.
        cell *= max(1.05, math.sqrt(m / cap) * 1.02)
    else:  # pragma: no cover - the cell grows geometrically, so this needs absurd input
        raise InputError(f"cannot reduce {len(pos)} positions to {cap} cells")
    inverse = inverse.reshape(-1).astype(np.int64)
    counts = counts_i.astype(np.float64)
    mean = (
        np.column_stack(
            [
                np.bincount(inverse, weights=features[:, j], minlength=m)
                for j in range(features.shape[1])
            ]
        )
        / counts[:, None]
    )
    return Representatives(
        features=mean,
        xy=np.ascontiguousarray(mean[:, :2]),
        counts=counts,
        inverse=inverse,
        cell=cell,
    )


def _direction(axis: Axis | None, xy: FloatArray, w: FloatArray) -> tuple[float, float]:
    """Unit vector zones are ordered along: the weighted principal axis, or x / y."""
    if axis == "x":
        return (1.0, 0.0)
    if axis == "y":
        return (0.0, 1.0)
    return principal_axis(xy, w)


def principal_axis(xy: FloatArray, w: FloatArray) -> tuple[float, float]:
    """Unit vector of the weighted principal axis of points ``xy`` (n, 2) with weights
    ``w``, with a fixed sign: along +x for a mostly-x axis, else along +y; (1, 0) for
    fewer than two points."""
    if len(xy) < 2:
        return (1.0, 0.0)
    mean = np.average(xy, axis=0, weights=w)
    d = xy - mean
    cov = (d * w[:, None]).T @ d / w.sum()
    vals, vecs = np.linalg.eigh(cov)
    u = vecs[:, int(np.argmax(vals))]
    j = 0 if abs(u[0]) >= abs(u[1]) else 1
    if u[j] < 0:
        u = -u
    return (float(u[0]), float(u[1]))


def affinity(reps: Representatives, n_neighbors: int) -> sparse.csr_matrix:
    """Symmetric kNN graph over the representatives.

    Edge weight ``sqrt(count_i count_j) * exp(-d^2 / 2 s^2)``, ``s`` the median neighbour
    distance. The geometric mean of the counts makes sparsely visited cells (transit
    between places) weak links, as in an affinity over the frames themselves, without the
    product's extreme spread of degrees (whose higher eigenvectors localise on single
    sparse cells). The Gaussian, cut at 4 s, keeps a small group of cells far from the
    rest (fewer cells than neighbours) from being glued to it by full-strength edges;
    disconnected parts are then bridged by :func:`_bridge_components`.
    """
    from scipy import sparse
    from scipy.spatial import cKDTree

    m = len(reps.counts)
    nn = min(n_neighbors, m - 1)
    tree = cKDTree(reps.features)
    dist, idx = tree.query(reps.features, k=nn + 1)
    scale = max(float(np.median(dist[:, 1:])), 1e-12)
    rows = np.repeat(np.arange(m), nn + 1)
    cols = idx.reshape(-1)
    d = dist.reshape(-1)
    keep = (rows != cols) & (d <= 4.0 * scale)
    kernel = np.exp(-0.5 * (d[keep] / scale) ** 2)
    a = sparse.csr_matrix((kernel, (rows[keep], cols[keep])), shape=(m, m))
    a = (a + a.T) * 0.5
    w = sparse.diags(np.sqrt(reps.counts / reps.counts.mean()))
    graph = sparse.csr_matrix(w @ a @ w)
    return _bridge_components(graph, tree, reps.features, scale)


def _bridge_components(
    graph: sparse.csr_matrix, tree: Any, features: FloatArray, reach: float
) -> sparse.csr_matrix:
    """Join a disconnected graph by weak links along the components' minimum spanning tree.

    Without them, k below the number of components clusters an arbitrary basis of the
    degenerate null space (labels that change with the solver's start vector). Each link
    joins the closest pair of cells of two components (Boruvka rounds) with a weight
    1e-3 * median edge * (reach / length)^2: far below any real edge, and weaker the
    farther apart, so the farthest groups are split first, as a global RBF would.
    """
    from scipy import sparse
    from scipy.sparse import csgraph

    n_comp, comp = csgraph.connected_components(graph, directed=False)
    if n_comp == 1:
        return graph
    m = graph.shape[0]
    base = 1e-3 * float(np.median(graph.data))
    reach = max(reach, 1e-12)
    bridges: dict[tuple[int, int], float] = {}
    while n_comp > 1:
        sizes = np.bincount(comp, minlength=n_comp)
        largest = int(np.argmax(sizes))
        for c in range(n_comp):
            if c == largest:
                continue
            members = np.flatnonzero(comp == c)
            # Among the |c| + 1 nearest cells of any member at least one is outside c.
            k = min(len(members) + 1, m)
            d, nb = tree.query(features[members], k=k)
            d = np.where(comp[nb] != c, d, np.inf)
            row, col = np.unravel_index(int(np.argmin(d)), d.shape)
            a, b = int(members[row]), int(nb[row, col])
            bridges[min(a, b), max(a, b)] = float(d[row, col])
        i, j = (np.array(v, dtype=np.int64) for v in zip(*bridges, strict=True))
        length = np.array(list(bridges.values()))
        weight = base * (reach / np.maximum(length, reach)) ** 2
        links = sparse.csr_matrix(
            (np.concatenate([weight, weight]), (np.concatenate([i, j]), np.concatenate([j, i]))),
            shape=(m, m),
        )
        joined = sparse.csr_matrix(graph + links)
        n_comp, comp = csgraph.connected_components(joined, directed=False)
    return joined


def _embed(reps: Representatives, *, n_neighbors: int, n_components: int, seed: int) -> FloatArray:
    return spectral_embedding(
        affinity(reps, n_neighbors),
        n_components,
        v0=np.random.default_rng(seed).uniform(-1.0, 1.0, len(reps.counts)),
    )


def spectral_embedding(
    adjacency: sparse.csr_matrix, n_components: int, *, v0: FloatArray, dense: bool = False
) -> FloatArray:
    """First ``n_components`` eigenvectors of the normalised Laplacian, divided by sqrt(deg).

    These are the random-walk Laplacian's eigenvectors, as in scikit-learn's
    SpectralClustering. ARPACK in shift-invert mode with a given start vector is
    deterministic; tiny graphs use a dense solver.
    """
    from scipy.sparse import csgraph

    laplacian, dd = csgraph.laplacian(adjacency, normed=True, return_diag=True)
    m = adjacency.shape[0]
    if dense or m < _DENSE_EIGEN_BELOW or n_components >= m - 1:
        from scipy.linalg import eigh

        _, vecs = eigh(laplacian.toarray(), subset_by_index=[0, n_components - 1])
    else:
        from scipy.sparse.linalg import ArpackNoConvergence, eigsh

        try:
            vals, vecs = eigsh(laplacian.tocsc(), k=n_components, sigma=_SIGMA, which="LM", v0=v0)
        except ArpackNoConvergence:
            # Rare; the cell cap keeps a dense solve affordable (5000 cells: ~200 MB).
            log.warning("ARPACK did not converge on %d cells; using a dense solver", m)
            return spectral_embedding(adjacency, n_components, v0=v0, dense=True)
        vecs = vecs[:, np.argsort(vals)]
    emb = vecs / dd[:, None]
    # Deterministic signs: the largest entry of every column is positive.
    rows = np.argmax(np.abs(emb), axis=0)
    emb *= np.sign(emb[rows, np.arange(emb.shape[1])])
    return np.ascontiguousarray(emb)


def weighted_kmeans(x: FloatArray, w: FloatArray, k: int, seed: int) -> IntArray | None:
    """Weighted k-means labels, or None when fewer than ``k`` distinct clusters come out."""
    from sklearn.cluster import KMeans

    km = KMeans(n_clusters=k, n_init=_KMEANS_N_INIT, random_state=seed)
    labels = np.asarray(km.fit_predict(x, sample_weight=w), dtype=np.int64)
    if len(np.unique(labels)) < k:
        return None
    return labels


def _sample(n: int, size: int, seed: int) -> IntArray:
    if n <= size:
        return np.arange(n, dtype=np.int64)
    idx = np.random.default_rng(seed).choice(n, size=size, replace=False)
    return np.sort(idx).astype(np.int64)


def _distances(x: FloatArray) -> npt.NDArray[np.float32]:
    """Pairwise distances of the silhouette sample, computed once and reused for every k.

    float32 (100 MB at the default 5000 frames), filled in blocks so no float64 copy of
    the whole matrix ever exists; centred first so millimetre coordinates lose nothing.
    """
    from scipy.spatial.distance import cdist

    xc = x - x.mean(axis=0)
    n = len(xc)
    out = np.empty((n, n), dtype=np.float32)
    step = 512
    for i in range(0, n, step):
        out[i : i + step] = cdist(xc[i : i + step], xc)
    np.fill_diagonal(out, 0.0)
    return out


def _silhouette(distances: npt.NDArray[np.float32], labels: IntArray) -> float:
    from sklearn.metrics import silhouette_score

    n_labels = len(np.unique(labels))
    if n_labels < 2 or n_labels >= len(labels):
        return math.nan
    return float(silhouette_score(distances, labels, metric="precomputed"))


def _order_along(
    labels: IntArray, xy: FloatArray, w: FloatArray, direction: FloatArray, k: int
) -> IntArray:
    """Relabel clusters 0..k-1 by their weighted mean position along ``direction``."""
    t = xy @ direction
    mean_t = np.bincount(labels, weights=w * t, minlength=k) / np.bincount(
        labels, weights=w, minlength=k
    )
    order = np.lexsort((np.arange(k), mean_t))
    rank = np.empty(k, dtype=np.int64)
    rank[order] = np.arange(k)
    return rank[labels]


def slab_cuts(t: FloatArray, rank: IntArray, w: FloatArray, k: int) -> FloatArray | None:
    """k-1 cut points along ``t`` whose k slabs best agree with the cluster ranks.

    Exact dynamic programme over the representatives sorted by ``t``: slab j holds
    cluster j; the cuts maximise the frames (weights) that land in their cluster's slab,
    every slab holding at least one representative. Cuts fall midway between
    neighbouring representatives. None when there are fewer than k distinct values.
    """
    order = np.argsort(t, kind="stable")
    ts, rs, ws = t[order], rank[order], w[order]
    m = len(ts)
    # cum[j][i]: weight of rank-j representatives among the first i sorted ones.
    cum = np.zeros((k, m + 1))
    for j in range(k):
        cum[j, 1:] = np.cumsum(np.where(rs == j, ws, 0.0))
    # A cut at i (between sorted i-1 and i) is allowed only where t strictly increases.
    allowed = np.zeros(m + 1, dtype=bool)
    allowed[1:m] = ts[1:] > ts[:-1]
    f = np.full(m + 1, -np.inf)
    f[1:] = cum[0, 1:]
    back = np.zeros((k, m + 1), dtype=np.int64)
    idx = np.arange(m + 1)
    for j in range(1, k):
        h = np.where(allowed, f - cum[j], -np.inf)
        run = np.maximum.accumulate(h)
        prev = np.concatenate([[-np.inf], run[:-1]])
        record = h > prev
        arg = np.maximum.accumulate(np.where(record, idx, 0))
        # Best cut strictly before i: shift by one.
        best_val = np.concatenate([[-np.inf], run[:-1]])
        best_arg = np.concatenate([[0], arg[:-1]])
        f = cum[j] + best_val
        back[j] = best_arg
    if not math.isfinite(f[m]):
        return None
    cuts = np.empty(k - 1, dtype=np.int64)
    i = m
    for j in range(k - 1, 0, -1):
        i = int(back[j, i])
        cuts[j - 1] = i
    return (ts[cuts - 1] + ts[cuts]) / 2.0


def _one_zone(
    n: int,
    *,
    ks: Sequence[int],
    reps: Representatives,
    direction: tuple[float, float],
    selected_by: str,
    note: str,
    scores: Mapping[int, float] | None = None,
) -> ZoneResult:
    return ZoneResult(
        labels=np.zeros(n, dtype=np.int64),
        k=1,
        scores=dict(scores) if scores is not None else {k: math.nan for k in ks},
        selected_by=selected_by,
        zone_frames=(n,),
        n_representatives=len(reps.counts),
        cell=reps.cell,
        axis=direction,
        note=note,
    )
