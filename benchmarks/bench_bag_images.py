"""bag-extract's image side: the encode pool against one thread, JPEG pass-through against
a plain read-and-write loop. Every ratio is against a baseline run in the same process.

1. raw ``rgb8`` 640x480 -> PNG: :func:`labeltools.bags.extract` with ``encode_workers=2``
   against ``encode_workers=1`` (today's single-threaded loop), as throughput (frames/s)
   ratios; target >= 1.7x on 2 cores. The outputs are compared byte for byte.
2. JPEG ``CompressedImage`` kept as it is: ``extract`` against the floor, a plain rosbags
   loop that reads the image topic once and writes each image's bytes to its file (no
   poses, no matching, no provenance; the ``mcap`` cases are ROS2 bags in MCAP storage,
   which rosbags reads too); target <= 1.3x. Peak memory of both by
   tracemalloc (every Python and NumPy allocation, every thread); target <= 1.2x. The
   provenance fingerprint of the input, which extract computes beside the extraction, is
   also measured on its own, so its share of the peak shows.

The machine may be busy, so the runs are interleaved (baseline, ours; then the other way
round) and each case reports the ratio of the best times and the median of the per-round
ratios, for wall-clock and for CPU time. On a shared Linux machine (autogroup scheduling)
a process gets one session's share of the CPUs however many threads it runs, so there the
pool's wall-clock ratio says little; the critical-path column, from CPU times, is what two
idle cores allow: the serial run's own thread against max(the pool's calling thread, all
its threads / 2).

Run: ``.venv/bin/python benchmarks/bench_bag_images.py [--raw N] [--jpeg N] [--repeat R]``
(``--only pool`` or ``--only jpeg`` for one part).
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import os
import shutil
import statistics
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bags import write_bag

SIZE = (640, 480)
Runner = Callable[[Path, Path], int]


def extract_with(workers: int) -> Runner:
    def run(bag: Path, out: Path) -> int:
        from labeltools.bags import extract

        rep = extract([bag], out, image_topic="/camera", pose_topic="/odom", encode_workers=workers)
        return rep.frames

    run.__name__ = f"extract_{workers}"
    return run


def floor(bag: Path, out: Path) -> int:
    """A plain rosbags loop: read every image message once, write its bytes to a file."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    out.mkdir(parents=True)
    n = 0
    with AnyReader([bag], default_typestore=get_typestore(Stores.LATEST)) as r:
        conns = [c for c in r.connections if c.topic == "/camera"]
        for conn, _, raw in r.messages(conns):
            msg: Any = r.deserialize(raw, conn.msgtype)
            with open(out / f"{n:06d}.jpg", "wb") as fh:
                fh.write(msg.data)
            n += 1
    return n


def provenance_hash(bag: Path, out: Path) -> int:
    """What extract computes beside the extraction: the input's fingerprint."""
    from labeltools.bags import FINGERPRINT_FULL_LIMIT
    from labeltools.dataset import fingerprint

    out.mkdir(parents=True)
    for p in bag.rglob("*") if bag.is_dir() else [bag]:
        if p.is_file():
            fingerprint(p, full_limit=FINGERPRINT_FULL_LIMIT)
    return 0


Times = tuple[float, float, float]


def interleaved(
    rounds: int, fns: list[Runner], bag: Path, work: Path, *, keep: bool = False
) -> tuple[list[list[Times]], dict[str, str]]:
    """(wall, process CPU, calling thread's CPU) seconds of every run of each function, and
    a digest of each function's first output (with ``keep``). Rounds alternate the order of
    the functions."""
    times: list[list[Times]] = [[] for _ in fns]
    digests: dict[str, str] = {}
    for k in range(rounds):
        order = list(enumerate(fns)) if k % 2 == 0 else list(enumerate(fns))[::-1]
        for i, fn in order:
            out = work / f"out-{k}" / "ds"  # same name: the dataset card records it
            gc.collect()
            t, c, m = time.perf_counter(), time.process_time(), time.thread_time()
            fn(bag, out)
            times[i].append(
                (time.perf_counter() - t, time.process_time() - c, time.thread_time() - m)
            )
            if keep and fn.__name__ not in digests:
                digests[fn.__name__] = digest(out)
            shutil.rmtree(out.parent)
    return times, digests


def digest(root: Path) -> str:
    """sha256 of every image file (name and bytes) and of frames.parquet."""
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        if p.is_file() and (p.suffix in (".png", ".jpg") or p.name == "frames.parquet"):
            h.update(p.relative_to(root).as_posix().encode() + b"\0" + p.read_bytes())
    return h.hexdigest()


def peak_memory(fn: Runner, bag: Path, work: Path) -> float:
    """Peak traced bytes (MB) while ``fn`` runs."""
    out = work / "mem" / "ds"
    gc.collect()
    tracemalloc.start()
    try:
        fn(bag, out)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
        shutil.rmtree(out.parent)
    return peak / 1e6


def ratios(ours: list[float], base: list[float]) -> tuple[float, float]:
    """(best / best, median of per-round ratios) of two lists of times."""
    per_round = [o / b for o, b in zip(ours, base, strict=True)]
    return min(ours) / min(base), statistics.median(per_round)


def png_encode_ms() -> float:
    """Best time of one cv2.imencode('.png') of a bench frame (the default settings)."""
    w, h = SIZE
    yy, xx = np.mgrid[0:h, 0:w]
    img = np.stack([xx * 255 // w, yy * 255 // h, (xx + yy) * 127 // (w + h)], -1)
    img = (img + np.random.default_rng(0).integers(0, 24, (h, w, 3))).astype(np.uint8)
    best = float("inf")
    for _ in range(15):
        t = time.perf_counter()
        cv2.imencode(".png", img)
        best = min(best, time.perf_counter() - t)
    return best * 1e3


def bench_pool(work: Path, *, n: int, repeat: int) -> list[tuple[float, float]]:
    print(f"1. raw rgb8 {SIZE[0]}x{SIZE[1]} -> PNG, {n} frames: encode pool (2) vs one thread")
    print(f"   one PNG encode (cv2 defaults): {png_encode_ms():.1f} ms")
    print(
        f"   {'case':6s} {'1 thread':>9s} {'pool':>9s}   {'throughput ratio, wall':>24s}"
        f"   {'CPU':>5s}   {'critical path':>13s}   output"
    )
    got = []
    serial, pool = extract_with(1), extract_with(2)
    for fmt in ("ros1", "mcap"):
        bag = work / (f"{fmt}-raw" + (".bag" if fmt == "ros1" else ""))
        write_bag(bag, fmt=fmt, n_images=n, size=SIZE, jpeg=False)
        serial(bag, work / "warm" / "ds")  # imports, type stores, page cache
        shutil.rmtree(work / "warm")
        (one, two), digests = interleaved(repeat, [serial, pool], bag, work, keep=True)
        best, median = ratios([t[0] for t in one], [t[0] for t in two])  # time 1 / time 2
        cpu = statistics.median(b[1] / a[1] for a, b in zip(one, two, strict=True))
        # What 2 idle cores would give, from CPU times (which other processes barely move):
        # the serial run's own thread does everything but the input hash; with the pool the
        # run takes at least max(calling thread, all threads / 2).
        path = statistics.median(a[2] / max(b[2], b[1] / 2) for a, b in zip(one, two, strict=True))
        same = "byte-identical" if len(set(digests.values())) == 1 else "DIFFERENT"
        print(
            f"   {fmt:6s} {n / min(t[0] for t in one):5.1f} f/s {n / min(t[0] for t in two):5.1f}"
            f" f/s   best {best:4.2f}x median {median:4.2f}x   {cpu:4.2f}x   {path:12.2f}x   {same}"
        )
        got.append((median, path))
        shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
    print(
        "   (throughput ratio: 1-thread time / pool time; CPU: pool CPU / 1-thread CPU; critical"
        " path: the ratio 2 idle cores allow, from CPU times)"
    )
    return got


def bench_passthrough(work: Path, *, n: int, repeat: int) -> list[tuple[float, float, float]]:
    print(f"2. JPEG CompressedImage kept, {n} frames: extract vs a plain rosbags read+write loop")
    print(
        f"   {'case':6s} {'floor':>7s} {'extract':>8s}   {'wall ratio':>16s}   {'CPU':>5s}"
        f"   {'calling thread':>14s}   {'peak MB floor / extract (hash alone)':>36s}"
    )
    got = []
    ours = extract_with(2)
    for fmt in ("ros1", "mcap"):
        bag = work / (f"{fmt}-jpeg" + (".bag" if fmt == "ros1" else ""))
        write_bag(bag, fmt=fmt, n_images=n, size=SIZE, jpeg=True)
        for fn in (floor, ours):
            fn(bag, work / "warm" / "ds")
            shutil.rmtree(work / "warm")
        (base, mine), _ = interleaved(repeat, [floor, ours], bag, work)
        wall_best, wall_med = ratios([t[0] for t in mine], [t[0] for t in base])
        cpu_med = ratios([t[1] for t in mine], [t[1] for t in base])[1]
        own_med = ratios([t[2] for t in mine], [t[2] for t in base])[1]
        mem_floor = peak_memory(floor, bag, work)
        mem_ours = peak_memory(ours, bag, work)
        mem_hash = peak_memory(provenance_hash, bag, work)
        print(
            f"   {fmt:6s} {min(t[0] for t in base):5.3f} s {min(t[0] for t in mine):6.3f} s   "
            f"{wall_best:4.2f}x med {wall_med:4.2f}x   {cpu_med:4.2f}x   {own_med:13.2f}x   "
            f"{mem_floor:6.1f} / {mem_ours:5.1f} ({mem_hash:4.1f}) = {mem_ours / mem_floor:4.2f}x"
        )
        got.append((wall_med, own_med, mem_ours / mem_floor))
        shutil.rmtree(bag) if bag.is_dir() else bag.unlink()
    print(
        "   (medians of per-round ratios; CPU: every thread, the input hash included; calling"
        " thread: without it, what 2 idle cores give as the hash runs beside)"
    )
    return got


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--raw", type=int, default=100, help="raw frames in part 1")
    ap.add_argument("--jpeg", type=int, default=2000, help="JPEG frames in part 2")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--only", choices=("pool", "jpeg"), default=None)
    args = ap.parse_args()
    print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench_bag_images.") as tmp:
        work = Path(tmp)
        verdicts: list[tuple[str, float, bool]] = []
        if args.only in (None, "pool"):
            pool = bench_pool(work, n=args.raw, repeat=args.repeat)
            wall, path = min(p[0] for p in pool), min(p[1] for p in pool)
            verdicts.append(("pool throughput >= 1.7x, wall median", wall, wall >= 1.7))
            verdicts.append(("pool throughput >= 1.7x, critical path", path, path >= 1.7))
        if args.only in (None, "jpeg"):
            jpeg = bench_passthrough(work, n=args.jpeg, repeat=args.repeat)
            wall, own, memory = (max(j[k] for j in jpeg) for k in range(3))
            verdicts.append(("JPEG <= 1.3x the floor, wall median", wall, wall <= 1.3))
            verdicts.append(("JPEG <= 1.3x the floor, calling thread", own, own <= 1.3))
            verdicts.append(("JPEG peak memory <= 1.2x the floor", memory, memory <= 1.2))
    print(f"load now {os.getloadavg()[0]:.2f}; worst case of each target:")
    for what, value, ok in verdicts:
        print(f"  {what}: {value:.2f}x, {'met' if ok else 'NOT met'}")


if __name__ == "__main__":
    main()
