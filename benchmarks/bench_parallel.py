"""Many recordings: in-process against ``--workers 2`` against a Dask ``LocalCluster`` of
2 workers, for ``bag-extract`` and for ``aruco-track``, in the same process.

8 synthetic recordings each (raw 640x480 bags written to PNG; rendered overhead sessions),
run through the library calls the CLI makes (``labeltools.bags.extract`` with
``BatchOptions``, ``labeltools.tracking.many.track_many``). Every configuration is timed
``--repeat`` times, interleaved, best wall time kept; CPU time is the whole process tree's
(this process, the children it reaped, and every live descendant such as Dask's workers),
so a configuration cannot look fast by doing its work where it is not counted. The
outputs of the three are compared file by file (they must be identical).

bag-extract runs with ``encode_workers=1`` in every configuration: the PNG encode pool
(threads in one process, measured by ``bench_bag_images.py``) would otherwise already use
the second core in the in-process baseline, and this measures the recordings' parallelism.
aruco-track runs twice: as the CLI runs it (a decode thread beside the tracking one,
``prefetch=3``), and, in the same way as bag-extract, with ``TrackConfig(prefetch=0)`` in
every configuration, so that one recording uses one core as on a cluster node's slot.

Targets (2 cores): ``--workers 2`` >= 1.6x the in-process run; Dask within 15 % of the pool.
Printed beside them: the cores the in-process run already keeps busy, and the speed-up the
machine allows at that CPU time (cores / cores busy): where one recording already uses most
of the machine (aruco-track decodes on a thread of its own), no executor can reach 1.6x.
The Dask cluster is started before each of its timed runs and closed after it (a cluster
is long-lived, so its start and a warm-up importing what the pool's workers preload are
not timed, only printed); it is not up while the other configurations run, whose CPU it
would otherwise share.

Run: ``.venv/bin/python benchmarks/bench_parallel.py [--bags 8] [--videos 8] [--repeat 3]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_bags import write_bag

_TICK = os.sysconf("SC_CLK_TCK")


def _descendants(pid: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", "rb") as fh:
                fields = fh.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        kids.setdefault(int(fields[1]), []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return out


def _live_cpu(pids: list[int]) -> dict[int, float]:
    cpu = {}
    for p in pids:
        try:
            with open(f"/proc/{p}/stat", "rb") as fh:
                fields = fh.read().rsplit(b")", 1)[1].split()
        except OSError:
            continue
        # utime + stime, and cutime + cstime: the children it reaped (a forkserver's workers)
        cpu[p] = sum(int(f) for f in fields[11:15]) / _TICK
    return cpu


def tree_cpu() -> tuple[float, dict[int, float]]:
    """(this process + reaped children, live descendants by pid), in CPU seconds."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system, _live_cpu(
        _descendants(os.getpid())
    )


def timed(fn: Callable[[], Any]) -> tuple[float, float]:
    """(wall s, process-tree CPU s) of ``fn()``."""
    own0, live0 = tree_cpu()
    t0 = time.perf_counter()
    fn()
    wall = time.perf_counter() - t0
    own1, live1 = tree_cpu()
    # Live descendants: what they used during the run (a process that ended and was reaped
    # moves into children_*; one that started during the run counts from zero).
    live = sum(v - live0.get(p, 0.0) for p, v in live1.items())
    return wall, own1 - own0 + max(live, 0.0)


def files(root: Path) -> dict[str, bytes]:
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "dataset.json"
    }


def make_bags(root: Path, n: int, frames: int) -> list[Path]:
    """ROS1 bags and ROS2 MCAP bag folders, alternately (rosbags writers)."""
    root.mkdir(parents=True, exist_ok=True)
    bags = []
    for i in range(n):
        ros1 = i % 2 == 0
        path = root / (f"rec{i}.bag" if ros1 else f"rec{i}")
        write_bag(path, fmt="ros1" if ros1 else "mcap", n_images=frames, size=(640, 480),
                  jpeg=False)  # fmt: skip
        bags.append(path)
    return bags


def make_sessions(root: Path, n: int, frames: int) -> list[Any]:
    from labeltools.synth import render_session
    from labeltools.tracking.many import Session

    out = []
    for i in range(n):
        info = render_session(root / f"s{i}", seed=i, n_frames=frames, width=1280, height=720)
        out.append(Session(video=info.video, arena=info.arena_file, camera=info.camera_file,
                           times=info.times, name=f"s{i}"))  # fmt: skip
    return out


def _warm() -> None:
    """Import what labeltools' worker processes preload (run on each Dask worker)."""
    import importlib

    from labeltools import _parallel

    for name in _parallel._PRELOAD:
        importlib.import_module(name)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--bags", type=int, default=8)
    ap.add_argument("--bag-frames", type=int, default=60)
    ap.add_argument("--videos", type=int, default=8)
    ap.add_argument("--video-frames", type=int, default=90)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args(argv)

    from labeltools._parallel import ParallelOptions
    from labeltools.bags import extract
    from labeltools.batch import BatchOptions
    from labeltools.tracking import TrackConfig
    from labeltools.tracking.many import track_many

    tmp = Path(tempfile.mkdtemp(prefix="bench_parallel_"))
    try:
        t0 = time.perf_counter()
        bags = make_bags(tmp / "bags", args.bags, args.bag_frames)
        sessions = make_sessions(tmp / "sessions", args.videos, args.video_frames)
        print(f"{os.cpu_count()} cores; inputs made in {time.perf_counter() - t0:.1f} s: "
              f"{len(bags)} bags x {args.bag_frames} raw 640x480 frames, {len(sessions)} "
              f"sessions x {args.video_frames} frames at 1280x720")  # fmt: skip
        configs: dict[str, ParallelOptions | None] = {
            "in-process": ParallelOptions(),
            "--workers 2": ParallelOptions(workers=2),
        }
        distributed: Any = None
        if not args.no_dask:
            try:
                import distributed
            except ImportError:
                print("Dask: the cluster extra is not installed; skipped")
            else:
                configs["Dask 2 workers"] = None  # the address of the cluster of the moment
        starts: list[float] = []

        @contextlib.contextmanager
        def options_of(name: str) -> Iterator[ParallelOptions]:
            # The cluster runs only around its own timed runs: with it up (idle), the
            # pool's bag-extract took 9 s more process-tree CPU and ran 1.24x instead of
            # 1.72x on 2 cores. Its start is not timed (a cluster is long-lived), only
            # printed.
            options = configs[name]
            if options is not None:
                yield options
                return
            t0 = time.perf_counter()
            with (
                distributed.LocalCluster(
                    n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
                ) as cluster,
                distributed.Client(cluster.scheduler_address) as client,
            ):
                client.run(_warm)  # as a cluster that has run labeltools tasks before
                starts.append(time.perf_counter() - t0)
                yield ParallelOptions(cluster=cluster.scheduler_address)

        def run_extract(name: str, parallel: ParallelOptions, k: int) -> Path:
            out = tmp / "out" / f"extract-{k}" / name.replace(" ", "_")
            extract(bags, out, image_topic="/camera", pose_topic="/odom", encode_workers=1,
                    batch=BatchOptions(parallel=parallel, layout="parts"))  # fmt: skip
            return out

        def run_track(name: str, parallel: ParallelOptions, k: int) -> Path:
            out = tmp / "out" / f"track-{k}" / name.replace(" ", "_")
            track_many(sessions, out, batch=BatchOptions(parallel=parallel))
            return out

        def run_track_serial(name: str, parallel: ParallelOptions, k: int) -> Path:
            out = tmp / "out" / f"track0-{k}" / name.replace(" ", "_")
            track_many(sessions, out, config=TrackConfig(prefetch=0),
                       batch=BatchOptions(parallel=parallel))  # fmt: skip
            return out

        ok = True
        steps: tuple[tuple[str, Callable[[str, ParallelOptions, int], Path]], ...] = (
            ("bag-extract", run_extract),
            ("aruco-track", run_track),
            ("aruco-track, decoding in the tracking thread (prefetch 0)", run_track_serial),
        )
        for step, runner in steps:
            best: dict[str, tuple[float, float]] = {}
            outputs: dict[str, Path] = {}
            for k in range(args.repeat):
                order = list(configs) if k % 2 == 0 else list(reversed(configs))
                for name in order:
                    holder: list[Path] = []
                    with options_of(name) as options:

                        def once(
                            n: str = name,
                            h: list[Path] = holder,
                            r: Any = runner,
                            i: int = k,
                            o: ParallelOptions = options,
                        ) -> None:
                            h.append(r(n, o, i))

                        wall, cpu = timed(once)
                    outputs[name] = holder[0]
                    if name not in best or wall < best[name][0]:
                        best[name] = (wall, cpu)
            base_wall = best["in-process"][0]
            ref = files(outputs["in-process"])
            if starts:
                print(f"\nDask LocalCluster (2 workers) started in {min(starts):.1f}-"
                      f"{max(starts):.1f} s (not timed)")  # fmt: skip
                starts.clear()
            print(f"\n{step}: best of {args.repeat}")
            print(f"   {'configuration':16s} {'wall s':>8s} {'tree CPU s':>11s} "
                  f"{'speed-up':>9s}   output")  # fmt: skip
            for name, (wall, cpu) in best.items():
                same = files(outputs[name]) == ref
                ok &= same
                print(f"   {name:16s} {wall:8.2f} {cpu:11.2f} {base_wall / wall:8.2f}x   "
                      f"{'identical' if same else 'DIFFERENT'}")  # fmt: skip
            pool = base_wall / best["--workers 2"][0]
            print(f"   --workers 2 >= 1.6x: {pool:.2f}x, {'met' if pool >= 1.6 else 'NOT met'}")
            # Recordings in parallel can only use the cores a serial run leaves idle.
            busy = best["in-process"][1] / base_wall
            cores = os.cpu_count() or 1
            print(f"   the in-process run keeps {busy:.2f} cores busy: with the same CPU "
                  f"time, {cores} cores allow at most {max(1.0, cores / busy):.2f}x")  # fmt: skip
            if "Dask 2 workers" in best:
                ratio = best["Dask 2 workers"][0] / best["--workers 2"][0]
                print(f"   Dask within 15 % of the pool: {ratio:.2f}x the pool's time, "
                      f"{'met' if ratio <= 1.15 else 'NOT met'}")  # fmt: skip
            shutil.rmtree(tmp / "out", ignore_errors=True)
        return 0 if ok else 1
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
