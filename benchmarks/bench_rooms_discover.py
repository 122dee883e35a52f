"""Room discovery (``discover_rooms``) vs the one-room baseline and plain spectral clustering.

Scenes: the synthetic floor plans of ``tests/test_zones_discover.py`` (rooms as
rectangles, 0.9 m doors, a robot roaming every room twice through the doors, frames 3 cm
apart): a 2 m corridor with four 4 x 4 m rooms off it (5 true rooms), two rooms joined
by one door, an L-shaped room, a 12 x 9 m hall. Per scene and seed, in the same run:

- ``discover``: :func:`labeltools.zones.discover_rooms` with its defaults;
- ``one room``: what split-rooms does today without a room column (every frame in one
  room; ARI 0 against several rooms by definition);
- ``spectral``: the split-rooms kernel on the whole floor (:func:`spectral_zones`, k
  chosen by silhouette in 2..8), i.e. splitting the floor as if it were a room;
- ``sklearn k=5`` (corridor only): scikit-learn ``SpectralClustering`` with a kNN
  affinity told the true number of rooms, on a 4000-frame sample (labels spread to the
  other frames by nearest sample).

Printed: rooms found and adjusted Rand index (ARI) against the true rooms per seed, their
means, and the ratios of the means from the same run. Goal (issue): exactly the number
of rooms and ARI >= 0.9 on the plans with doors, one room on the hall.

    .venv/bin/python benchmarks/bench_rooms_discover.py [--seeds 8] [--no-sklearn]
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # for tests.test_zones_discover

from labeltools.zones import discover_rooms, spectral_zones
from tests.test_zones_discover import FloorPlan, corridor_plan, l_room, open_hall, two_rooms
from tests.test_zones_discover import roam as roam_plan

PLANS: dict[str, tuple[Callable[[], FloorPlan], int]] = {
    "corridor + 4 rooms": (corridor_plan, 5),
    "two rooms, one door": (two_rooms, 2),
    "L-shaped room": (l_room, 1),
    "open hall 12 x 9 m": (open_hall, 1),
}


def ari(truth: np.ndarray, labels: np.ndarray) -> float:
    from sklearn.metrics import adjusted_rand_score

    return float(adjusted_rand_score(truth, labels))


def sklearn_spectral(xy: np.ndarray, k: int, seed: int) -> np.ndarray:
    """SpectralClustering (kNN affinity, k given) on a sample; the rest by nearest sample."""
    from scipy.spatial import cKDTree
    from sklearn.cluster import SpectralClustering
    from threadpoolctl import threadpool_limits

    rng = np.random.default_rng(seed)
    idx = np.sort(rng.choice(len(xy), size=min(4000, len(xy)), replace=False))
    with threadpool_limits(limits=1):
        sc = SpectralClustering(
            n_clusters=k, affinity="nearest_neighbors", n_neighbors=10, random_state=seed
        )
        lab = np.asarray(sc.fit_predict(xy[idx]), dtype=np.int64)
    _, near = cKDTree(xy[idx]).query(xy)
    out: np.ndarray = lab[np.asarray(near, dtype=np.int64)]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seeds", type=int, default=8, help="seeds per plan (0..N-1)")
    ap.add_argument("--no-sklearn", action="store_true", help="skip the sklearn k=5 peer")
    args = ap.parse_args(argv)
    ok = True
    for name, (make, n_true) in PLANS.items():
        rows: dict[str, list[tuple[int, float]]] = {"discover": [], "one room": [], "spectral": []}
        if n_true == 5 and not args.no_sklearn:
            rows["sklearn k=5"] = []
        times: list[float] = []
        n_frames = 0
        for seed in range(args.seeds):
            plan = make()
            xy = roam_plan(plan, np.random.default_rng(seed))
            truth = plan.truth(xy)
            n_frames += len(xy)
            t0 = time.perf_counter()
            d = discover_rooms(xy)
            times.append(time.perf_counter() - t0)
            rows["discover"].append((d.n_rooms, ari(truth, d.labels)))
            rows["one room"].append((1, ari(truth, np.zeros(len(xy), dtype=np.int64))))
            z = spectral_zones(xy, seed=0)
            rows["spectral"].append((z.k, ari(truth, z.labels)))
            if "sklearn k=5" in rows:
                rows["sklearn k=5"].append((5, ari(truth, sklearn_spectral(xy, 5, seed))))
        print(
            f"{name}: {n_true} true room(s), {args.seeds} seeds, "
            f"{n_frames / args.seeds:,.0f} frames each; discover {np.mean(times):.2f} s mean"
        )
        for method, res in rows.items():
            counts = " ".join(f"{k}" for k, _ in res)
            aris = " ".join(f"{a:.3f}" for _, a in res)
            exact = sum(k == n_true for k, _ in res)
            print(
                f"  {method:12s} rooms {counts:24s} exact {exact}/{len(res)}  "
                f"ARI {aris}  mean {np.mean([a for _, a in res]):.3f}"
            )
        if n_true > 1:
            mean = {m: float(np.mean([a for _, a in r])) for m, r in rows.items()}
            for peer in ("one room", "spectral", "sklearn k=5"):
                if peer not in mean:
                    continue
                if mean[peer] > 0:
                    ratio = f"{mean['discover'] / mean[peer]:.1f}x"
                else:
                    ratio = "inf (the peer's ARI is 0)"
                print(f"  ratio        mean ARI discover / {peer}: {ratio}")
        hit = [k == n_true and (n_true == 1 or a >= 0.9) for k, a in rows["discover"]]
        ok &= _target(f"{name}: {n_true} room(s) and ARI >= 0.9 on every seed", all(hit))
    return 0 if ok else 1


def _target(what: str, met: bool) -> bool:
    print(f"  {'ok  ' if met else 'MISS'} {what}")
    return met


if __name__ == "__main__":
    sys.exit(main())
