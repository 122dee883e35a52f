"""``approximate_time`` against the compiled ROS 2 C++ ApproximateTime policy.

Input: 1 h of 30 Hz camera stamps (+-3 ms jitter) and 100 Hz odometry stamps (+-0.5 ms
jitter) at Unix-epoch scale (468,000 messages); the three-topic case adds a second 30 Hz
camera 5-9 ms behind the first (576,000 messages). Cases:

* batch: two topics, unbounded queues (C++: a queue of 1000, which never fills here).
* bounded queue 10: ``queue_size=10`` on both sides (certified two-topic path).
* bounded queue 3: ``queue_size=3``, where the bound binds almost everywhere (the
  two-topic window walk).
* three topics: unbounded (the N-topic sweep; C++: queue 1000).
* three topics, bounded queue 10 (the sweep, proved not to bind) and 3 (the N-topic
  window walk).

The baseline is ``/work/shared/tools/approx_cpp`` (the unmodified ros2/message_filters
headers with stub time types): its ``build.sh`` builds the two-topic driver into a
temporary folder; the three-topic driver is the small C++ file :data:`DRIVER3` below,
compiled there against the same headers. Each driver times its own matching loop
(``steady_clock`` around the ``add()`` calls; reading files and making messages excluded)
and reports the best of its repeats; this script runs the driver and ``approximate_time``
alternately, ``--repeat`` rounds, keeping the best of each, and checks that the sets are
identical. The C++ drivers report wall-clock time only, so the ratio is C++ wall / Python
wall; Python's CPU time is printed beside it because the machine may be busy.
Ratio >= 1 means ``approximate_time`` is at least as fast as C++.

Run: ``.venv/bin/python benchmarks/bench_approximate_cpp.py [--repeat R] [--cpp-dir DIR]``
(``--cpp-dir`` keeps the built drivers there and reuses them on the next run).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from labeltools._typing import IntArray
from labeltools.sync import approximate_time

TOOL = Path("/work/shared/tools/approx_cpp")
EPOCH_NS = 1_700_000_000 * 1_000_000_000
HOUR_S = 3600
CPP_UNBOUNDED = 1000  # a C++ queue size that never fills on these streams

DRIVER3 = r"""
// Feeds three int64-ns stamp files in stamp order (ties: lower topic first) into
// Synchronizer<ApproximateTime<Msg, Msg, Msg>>; writes the published index triples.
// usage: driver3 s0.bin s1.bin s2.bin out.bin QUEUE_SIZE AGE_PENALTY REPEATS
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <vector>
#include "message_filters/synchronizer.hpp"
#include "message_filters/sync_policies/approximate_time.hpp"

struct Msg { std_msgs::msg::Header header; int64_t idx = 0; };
using Policy = message_filters::sync_policies::ApproximateTime<Msg, Msg, Msg>;
using Ptr = std::shared_ptr<const Msg>;

static std::vector<int64_t> load(const char * p) {
  std::ifstream f(p, std::ios::binary | std::ios::ate);
  size_t n = f.tellg() / 8; f.seekg(0);
  std::vector<int64_t> v(n); f.read(reinterpret_cast<char *>(v.data()), n * 8); return v;
}
static std::vector<int64_t> OUT;
static void cb(const Ptr & a, const Ptr & b, const Ptr & c) {
  OUT.push_back(a->idx); OUT.push_back(b->idx); OUT.push_back(c->idx);
}
int main(int argc, char ** argv) {
  if (argc != 8) return 2;
  std::vector<int64_t> st[3] = {load(argv[1]), load(argv[2]), load(argv[3])};
  uint32_t qs = std::strtoul(argv[5], nullptr, 10);
  double ap = std::atof(argv[6]);
  int reps = std::atoi(argv[7]);
  std::vector<Ptr> m[3];  // messages made once, outside the timed loop
  for (int t = 0; t < 3; ++t) for (size_t i = 0; i < st[t].size(); ++i) {
    auto x = std::make_shared<Msg>(); int64_t ns = st[t][i];
    x->header.stamp.sec = ns / 1000000000LL; x->header.stamp.nanosec = ns % 1000000000LL;
    x->idx = i; m[t].push_back(x);
  }
  double best = 1e30;
  for (int r = 0; r < reps; ++r) {
    OUT.clear();
    Policy pol(qs); pol.setAgePenalty(ap);
    message_filters::Synchronizer<Policy> sync(pol); sync.registerCallback(&cb);
    size_t p[3] = {0, 0, 0};
    auto t0 = std::chrono::steady_clock::now();
    for (;;) {
      int k = -1;
      for (int t = 0; t < 3; ++t)
        if (p[t] < st[t].size() && (k < 0 || st[t][p[t]] < st[k][p[k]])) k = t;
      if (k < 0) break;
      if (k == 0) sync.add<0>(m[0][p[0]++]);
      else if (k == 1) sync.add<1>(m[1][p[1]++]);
      else sync.add<2>(m[2][p[2]++]);
    }
    double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (dt < best) best = dt;
  }
  std::ofstream f(argv[4], std::ios::binary);
  f.write(reinterpret_cast<const char *>(OUT.data()), OUT.size() * 8);
  std::printf("{\"sets\": %zu, \"best_s\": %.6f}\n", OUT.size() / 3, best);
}
"""


def stream(rng: np.random.Generator, hz: int, jitter_ns: int) -> IntArray:
    n = HOUR_S * hz
    t = EPOCH_NS + np.arange(n, dtype=np.int64) * (1_000_000_000 // hz)
    return np.sort(t + rng.integers(-jitter_ns, jitter_ns + 1, n))


def build(out_dir: Path) -> tuple[Path, Path] | str:
    """The two- and three-topic drivers in ``out_dir`` (reused if there), or why not."""
    if not (TOOL / "build.sh").is_file():
        return f"{TOOL}/build.sh not found"
    if shutil.which("g++") is None:
        return "no g++ on PATH"
    drv2, drv3 = out_dir / "approx_driver", out_dir / "approx_driver3"
    if not drv2.exists():
        print(f"building {drv2} ...", flush=True)
        subprocess.run(["bash", str(TOOL / "build.sh"), str(drv2)], check=True)
    if not drv3.exists():
        print(f"building {drv3} ...", flush=True)
        src = out_dir / "approx_driver3.cpp"
        src.write_text(DRIVER3)
        cmd = ["g++", "-O2", "-std=c++17", "-I", str(TOOL / "include"), "-I", str(TOOL / "stub")]
        cmd += [str(src), str(TOOL / "connection.cpp"), "-o", str(drv3)]
        subprocess.run(cmd, check=True)
    return drv2, drv3


@dataclass(frozen=True)
class Case:
    label: str
    topics: int
    queue_size: int | None
    repeat: int  # Python repeats per round


def run_cpp(
    drivers: tuple[Path, Path], files: list[Path], out: Path, case: Case
) -> tuple[float, IntArray]:
    q = str(case.queue_size or CPP_UNBOUNDED)
    if case.topics == 2:
        cmd = [str(drivers[0]), str(files[0]), str(files[1]), str(out), q, "0.1", "-1", "3"]
    else:
        cmd = [str(drivers[1]), *map(str, files), str(out), q, "0.1", "3"]
    res = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    return float(res["best_s"]), np.fromfile(out, dtype="<i8").reshape(-1, case.topics)


def run_python(stamps: list[IntArray], case: Case) -> tuple[float, float, IntArray]:
    wall = cpu = float("inf")
    sets = np.zeros((0, case.topics), dtype=np.int64)
    for _ in range(case.repeat):
        w0, c0 = time.perf_counter(), time.process_time()
        sets = approximate_time(stamps[: case.topics], queue_size=case.queue_size)
        wall = min(wall, time.perf_counter() - w0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, sets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="interleaved rounds")
    parser.add_argument("--cpp-dir", type=Path, help="build (or reuse) the drivers here")
    parser.add_argument("--only", default="", help="run the cases whose label has this text")
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    cam, odo = stream(rng, 30, 3_000_000), stream(rng, 100, 500_000)
    cam2 = np.sort(cam + rng.integers(5_000_000, 9_000_001, cam.size))
    stamps = [cam, odo, cam2]
    cases = [
        Case("batch (2 topics, unbounded)", 2, None, 5),
        Case("bounded queue 10", 2, 10, 5),
        Case("bounded queue 3", 2, 3, 3),
        Case("3 topics, unbounded", 3, None, 3),
        Case("3 topics, bounded queue 10", 3, 10, 3),
        Case("3 topics, bounded queue 3", 3, 3, 1),
    ]
    cases = [c for c in cases if args.only in c.label]
    with tempfile.TemporaryDirectory(prefix="bench_approx_cpp.") as tmp:
        build_dir = args.cpp_dir or Path(tmp)
        build_dir.mkdir(parents=True, exist_ok=True)
        drivers = build(build_dir)
        if isinstance(drivers, str):
            print(f"skipped: the C++ baseline is unavailable ({drivers})")
            return
        files = [Path(tmp) / f"topic{t}.bin" for t in range(3)]
        for f, s in zip(files, stamps, strict=True):
            s.astype("<i8").tofile(f)
        print(f"1 h: {cam.size:,} + {odo.size:,} (+ {cam2.size:,}) stamps")
        header = f"{'case':36} {'C++ s':>8} {'Python s':>9} {'CPU s':>7} {'ratio':>7}"
        print(header)
        for case in cases:
            best: dict[str, Any] = {"cpp": float("inf"), "wall": float("inf"), "cpu": 1e9}
            for _ in range(args.repeat):
                cpp_s, cpp_sets = run_cpp(drivers, files[: case.topics], Path(tmp) / "o", case)
                wall, cpu, sets = run_python(stamps, case)
                if not np.array_equal(sets, cpp_sets):
                    raise SystemExit(f"{case.label}: approximate_time and C++ disagree")
                best = {
                    "cpp": min(best["cpp"], cpp_s),
                    "wall": min(best["wall"], wall),
                    "cpu": min(best["cpu"], cpu),
                }
            ratio = best["cpp"] / best["wall"]
            print(
                f"{case.label:36} {best['cpp']:8.3f} {best['wall']:9.3f} {best['cpu']:7.3f} "
                f"{ratio:6.2f}x  ({sets.shape[0]:,} identical sets)",
                flush=True,
            )


if __name__ == "__main__":
    main()
