"""split-rooms' one-thread limit on a first call: first vs second ``spectral_zones`` call.

Every run is a fresh process (what ``labeltools split-rooms`` is): it calls
``spectral_zones`` twice on the same 20k-frame corridor (``bench_zones.make_corridor``,
default options) and times both calls. The first call also imports scipy and scikit-learn
(lazily); the process runs under ``-X importtime``, and the time of the imports made during
the first call is subtracted, so ``first`` below is the first call's computation. All but one
core are kept busy by ``while 1: pass`` processes (``--load``), as on a shared machine, where
a thread pool that is not limited oversubscribes. The children run without
``OMP_NUM_THREADS`` / ``OPENBLAS_NUM_THREADS`` / ``MKL_NUM_THREADS``. ``switches`` are the
process's voluntary context switches during a call: threads waiting for each other (a pool
handing out work and waiting for it), plus the first call's file reads; a call that runs on
one thread makes next to none, however busy the machine (unlike the times, which vary a lot
on a shared machine).

Prints every run and the median of the per-run ratios; the target (issue) is a first call
within 1.5x of a second call.

    .venv/bin/python benchmarks/bench_zones_threads.py [--frames 20000] [--repeats 5] [--load N]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from bench_zones import make_corridor

TWO_CALLS = """
import json, resource, sys, time
import numpy as np
import labeltools.zones
xy = np.load(sys.argv[1])
out = {}
for call in ("first", "second"):
    print("CALL " + call, file=sys.stderr, flush=True)
    t0, s0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_nvcsw
    r = labeltools.zones.spectral_zones(xy)
    out[call] = time.perf_counter() - t0
    out[call + "_switches"] = resource.getrusage(resource.RUSAGE_SELF).ru_nvcsw - s0
    print("END " + call, file=sys.stderr, flush=True)
out["k"] = r.k
print(json.dumps(out))
"""

THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def _imports_during(stderr: str, call: str) -> float:
    """Seconds of the top-level imports ``-X importtime`` logged during ``call``."""
    lines = stderr.splitlines()
    body = lines[lines.index(f"CALL {call}") + 1 : lines.index(f"END {call}")]
    total_us = 0
    for line in body:
        parts = line.split("|")
        # "import time: self | cumulative | name", the name indented by depth.
        if line.startswith("import time:") and parts[2][:2] != "  " and parts[1].strip().isdigit():
            total_us += int(parts[1])
    return total_us / 1e6


def _run(path: str) -> dict[str, float]:
    env = {k: v for k, v in os.environ.items() if k not in THREAD_VARS}
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", TWO_CALLS, path],
        capture_output=True,
        text=True,
        check=True,
        env=env,
    )
    r: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    r["imports"] = _imports_during(out.stderr, "first")
    return r


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument(
        "--load", type=int, default=None, help="busy processes (default: cores - 1, at least 1)"
    )
    args = ap.parse_args(argv)
    n_load = args.load if args.load is not None else max(1, (os.cpu_count() or 2) - 1)
    busy = [subprocess.Popen([sys.executable, "-c", "while 1: pass"]) for _ in range(n_load)]
    try:
        with tempfile.TemporaryDirectory() as d:
            path = str(Path(d) / "xy.npy")
            np.save(path, make_corridor(args.frames))
            print(
                f"{args.frames:,} frames, default options, {os.cpu_count()} cores, "
                f"{n_load} busy process(es); fresh process per run"
            )
            runs = []
            for i in range(args.repeats):
                r = _run(path)
                runs.append(r)
                first = r["first"] - r["imports"]
                print(
                    f"  run {i + 1}: first {first:6.2f} s (+ imports {r['imports']:5.2f} s, "
                    f"switches {r['first_switches']:5.0f})  second {r['second']:6.2f} s "
                    f"(switches {r['second_switches']:5.0f})  "
                    f"ratio {first / r['second']:5.2f}x  k={r['k']:.0f}",
                    flush=True,
                )
    finally:
        for p in busy:
            p.kill()
            p.wait()
    ratio = statistics.median((r["first"] - r["imports"]) / r["second"] for r in runs)
    with_imports = statistics.median(r["first"] / r["second"] for r in runs)
    print(f"median ratio first / second: {ratio:.2f}x (target < 1.5x)")
    print(f"  (with the first call's imports: {with_imports:.2f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
