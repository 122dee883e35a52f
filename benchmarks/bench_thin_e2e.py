"""``labeltools thin`` and ``split`` end to end (read, kernel, write, card) vs a pandas script.

Input: a synthetic robot session of ``--frames`` frames (default 3M; 20 runs at 10 Hz over
two 2 x 1.5 m rooms in mm, with lingering spots; ``tests.factories.frames``), written once
as a labeltools dataset under ``--cache`` and reused. Two image layouts (``--images``):

- ``none``: image paths ``onboard/<run>/<i>.png`` outside ``images/``, as an imported tree
  has them: derived datasets keep such paths as they are, nothing is re-linked.
- ``shared``: image paths ``images/<run>/<i mod 500>.png``, 10,000 real (tiny) files shared
  by the frames with the same relative path pattern as a real dataset: derived datasets
  hard-link every referenced file once. (A 3M-file folder is too slow to make here; the
  per-path work on 3M paths is the same.)

Variants, each in a fresh process (peak RSS is ``VmHWM`` from ``/proc/self/status``, which
sees Arrow's memory; the time is the operation's, after the imports):

- ``thin``: :func:`labeltools.thinning.thin_dataset` (threshold 20, 50 mm cells, 8 bins).
- ``thin-pandas``: ``pd.read_parquet`` -> labeltools' own :func:`thin_frames` kernel ->
  ``to_parquet``: what a quick script does (no validation, card or images).
- ``split``: :func:`labeltools.splits.split_dataset` (defaults: 30 s-or-shorter blocks).
- ``split-pandas``: ``pd.read_parquet`` -> :func:`assign_splits` -> ``apply`` ->
  ``to_parquet``.

Runs are interleaved ``--repeats`` times; the best time and the largest peak of each are
kept, and the ratio labeltools / pandas is printed (target: <= 1.0x in time, and a peak
<= 1.5 GiB at 3M frames). CPU time (user + sys) is printed beside the wall time: on a
shared machine it is the steadier of the two, and so is the median of the run-by-run
ratios (each labeltools run over the pandas run just after it), printed below.

    .venv/bin/python benchmarks/bench_thin_e2e.py [--frames 3000000] [--images none shared]
        [--repeats 3] [--cache /tmp/labeltools-bench-e2e]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # for tests.factories

SHARED_PER_RUN = 500
GIB = 1 << 30

CHILD = r"""
import json, os, sys, time
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import labeltools.dataset, labeltools.thinning, labeltools.splits

variant, src, out = sys.argv[1], sys.argv[2], sys.argv[3]
t0, c0 = time.perf_counter(), os.times()
if variant == "thin":
    labeltools.thinning.thin_dataset(src, out, threshold=20, cell=50.0)
elif variant == "split":
    labeltools.splits.split_dataset(src, out)
elif variant == "thin-pandas":
    df = pd.read_parquet(os.path.join(src, "frames.parquet"))
    res = labeltools.thinning.thin_frames(df, threshold=20, cell=50.0)
    os.makedirs(out)
    df[res.keep].reset_index(drop=True).to_parquet(os.path.join(out, "frames.parquet"))
elif variant == "split-pandas":
    df = pd.read_parquet(os.path.join(src, "frames.parquet"))
    res = labeltools.splits.assign_splits(df)
    os.makedirs(out)
    res.apply(df).to_parquet(os.path.join(out, "frames.parquet"))
else:
    raise SystemExit(f"unknown variant {variant}")
wall, c1 = time.perf_counter() - t0, os.times()
hwm = 0
with open("/proc/self/status") as fh:
    for line in fh:
        if line.startswith("VmHWM:"):
            hwm = int(line.split()[1]) * 1024
n = pq.read_metadata(os.path.join(out, "frames.parquet")).num_rows
print(json.dumps({"wall": wall, "user": c1.user - c0.user, "sys": c1.system - c0.system,
                  "hwm": hwm, "rows_out": n}))
"""


def make_input(cache: Path, n: int, images: str) -> Path:
    """The cached input dataset of ``n`` frames with the ``images`` layout."""
    from labeltools.dataset import Card, open_writer
    from tests.factories.frames import make_frames, to_arrow

    root = cache / f"raw-{n}-{images}"
    if (root / "dataset.json").is_file():
        return root
    t0 = time.perf_counter()
    frames = make_frames(
        np.random.default_rng(0),
        n=n,
        n_sequences=20,
        rooms=("A", "B"),
        room_size=(2_000.0, 1_500.0),
        n_spots=6,
    )
    with open_writer(root, overwrite=True) as w:
        if images == "shared":
            seq = frames["sequence"].astype(str).to_numpy()
            idx = frames.groupby("sequence").cumcount().to_numpy() % SHARED_PER_RUN
            frames["image_path"] = [
                f"images/{s}/{i:06d}.png" for s, i in zip(seq, idx, strict=True)
            ]
            for rel in sorted(set(frames["image_path"])):
                w.write_image_bytes(rel[len("images/") :], b"\x89PNG tiny")
        w.finish(to_arrow(frames), Card(name=f"bench-{n}", units="mm"))
    print(f"made {root} in {time.perf_counter() - t0:.1f} s", flush=True)
    return root


def run_child(variant: str, src: Path, work: Path) -> dict[str, Any]:
    out = work / f"out-{variant}"
    shutil.rmtree(out, ignore_errors=True)
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, variant, str(src), str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"{variant} failed:\n{proc.stderr}")
    shutil.rmtree(out, ignore_errors=True)
    r: dict[str, Any] = json.loads(proc.stdout.strip().splitlines()[-1])
    return r


def _median(values: list[float]) -> float:
    return float(np.median(values))


def main() -> None:
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    parser.add_argument("--frames", type=int, default=3_000_000)
    parser.add_argument("--images", nargs="+", choices=("none", "shared"), default=["none"])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--variants", nargs="+", default=["thin", "split"], choices=("thin", "split")
    )
    parser.add_argument(
        "--cache", type=Path, default=Path(tempfile.gettempdir()) / "labeltools-bench-e2e"
    )
    args = parser.parse_args()
    args.cache.mkdir(parents=True, exist_ok=True)
    work = Path(tempfile.mkdtemp(prefix="work-", dir=args.cache))
    ok = True
    try:
        for images in args.images:
            src = make_input(args.cache, args.frames, images)
            names = [v for base in args.variants for v in (base, f"{base}-pandas")]
            best: dict[str, dict[str, Any]] = {}
            runs: dict[str, list[dict[str, Any]]] = {v: [] for v in names}
            for rep in range(args.repeats):
                for v in names:
                    r = run_child(v, src, work)
                    print(
                        f"  [{images}] {v:13s} run {rep + 1}: {r['wall']:6.2f} s "
                        f"(user {r['user']:.2f}, sys {r['sys']:.2f}), peak "
                        f"{r['hwm'] / GIB:.2f} GiB, {r['rows_out']:,} rows",
                        flush=True,
                    )
                    r["cpu"] = r["user"] + r["sys"]
                    runs[v].append(r)
                    b = best.setdefault(v, dict(r))
                    for k in ("wall", "cpu"):
                        b[k] = min(b[k], r[k])
                    if r["cpu"] <= b["cpu"]:
                        b["sys"] = r["sys"]
                    b["hwm"] = max(b["hwm"], r["hwm"])
            print(f"{args.frames:,} frames, images {images} (best of {args.repeats}):")
            for base in args.variants:
                lt, pd_ = best[base], best[f"{base}-pandas"]
                ratio = lt["wall"] / pd_["wall"]
                cpu_ratio = lt["cpu"] / pd_["cpu"]
                fits = lt["hwm"] <= 1.5 * GIB
                ok &= ratio <= 1.0 and fits
                print(
                    f"  {base:5s}: labeltools {lt['wall']:.2f} s (cpu {lt['cpu']:.2f}, sys "
                    f"{lt['sys']:.2f}), peak {lt['hwm'] / GIB:.2f} GiB | pandas script "
                    f"{pd_['wall']:.2f} s (cpu {pd_['cpu']:.2f}), peak {pd_['hwm'] / GIB:.2f} GiB"
                    f" | ratio {ratio:.2f}x wall, {cpu_ratio:.2f}x cpu, "
                    f"{lt['hwm'] / pd_['hwm']:.2f}x memory"
                )
                # Each run over the pandas run just after it: a load that comes and goes
                # on a shared machine moves both alike (printed only; the target is above).
                pairs = list(zip(runs[base], runs[f"{base}-pandas"], strict=True))
                by_wall = _median([a["wall"] / b["wall"] for a, b in pairs])
                by_cpu = _median([a["cpu"] / b["cpu"] for a, b in pairs])
                print(f"         run by run: median {by_wall:.2f}x wall, {by_cpu:.2f}x cpu")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print("OK" if ok else "MISSED", "(targets: <= 1.0x the pandas script, <= 1.5 GiB peak)")


if __name__ == "__main__":
    main()
