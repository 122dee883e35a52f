"""aruco-track throughput against decode-only and a bare detection loop, in the same process.

Four loops over the same video, timed alternately (so load from other processes hits
them alike):

* **decode only**: the frames as ``track_video`` reads them (``iter_frames(grey=True)``,
  in the calling thread) and nothing else: the ceiling of any tracker on this video.
* **bare loop**: decode, convert to grey, ``cv2.aruco.ArucoDetector.detectMarkers`` on
  the full frame (same dictionary, sub-pixel refinement, nothing else).
* **aruco-track serial** (``TrackConfig(prefetch=0)``): decoding and detection take turns
  in one thread.
* **aruco-track prefetch** (the default ``TrackConfig().prefetch``): a thread decodes
  the next frames while this one detects markers (OpenCV releases the GIL in both).

Printed per loop: the best frames/s, the ratio to decode only (best against best, and
the median of the paired runs), and the cores it kept busy (process CPU time / wall
time, FFmpeg's and OpenCV's own threads included). The serial and prefetch ratios come
from the same run, so they compare directly; their poses are checked to be equal.

Usage::

    python benchmarks/bench_aruco.py                       # renders a 720p session first
    python benchmarks/bench_aruco.py --size 1280x720 --size 1920x1080 --repeat 5
    python benchmarks/bench_aruco.py VIDEO --arena ARENA.toml [--camera CAM.yaml]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

#: fps and cores of one timed run.
Run = tuple[float, float]


def _timed(fn: Callable[[], int]) -> Run:
    t0, c0 = time.perf_counter(), time.process_time()
    n = fn()
    wall = time.perf_counter() - t0
    return n / wall, (time.process_time() - c0) / wall


def decode_only(video: Path, times: Path | None) -> int:
    """Frames read as track_video reads them (luma plane where possible), serially."""
    from labeltools.tracking.frames import iter_frames, read_times_csv

    t = read_times_csv(times) if times is not None else None
    n = 0
    for _ in iter_frames(video, times=t, grey=True, prefetch=0):
        n += 1
    return n


def bare_loop(video: Path, dictionary: str) -> int:
    """Decode + grey + full-frame detectMarkers."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    det = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), params
    )
    cap = cv2.VideoCapture(str(video))
    n = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        grey = cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY)
        det.detectMarkers(grey)
        n += 1
    cap.release()
    return n


def tracker(
    video: Path,
    arena: Path,
    camera: Path | None,
    times: Path | None,
    *,
    roi: bool,
    prefetch: int,
    keep: dict[int, Any],
) -> int:
    """labeltools.tracking.track_video (everything included); its poses go into ``keep``."""
    from labeltools.tracking import TrackConfig, track_video

    cfg = TrackConfig(roi=roi, prefetch=prefetch)
    poses, _ = track_video(video, arena, camera=camera, times=times, config=cfg)
    keep.setdefault(prefetch, poses)
    return len(poses)


def bench(
    video: Path, arena: Path, camera: Path | None, times: Path | None, args: argparse.Namespace
) -> None:
    from labeltools.arena import load_arena
    from labeltools.tracking import TrackConfig

    dictionary = load_arena(arena).dictionary
    default = TrackConfig().prefetch
    poses: dict[int, Any] = {}
    runs: dict[str, Callable[[], int]] = {
        "decode only (iter_frames grey, serial)": lambda: decode_only(video, times),
        "bare loop (decode+grey+detectMarkers)": lambda: bare_loop(video, dictionary),
        "aruco-track serial (prefetch=0)": lambda: tracker(
            video, arena, camera, times, roi=True, prefetch=0, keep=poses
        ),
        f"aruco-track prefetch={default}": lambda: tracker(
            video, arena, camera, times, roi=True, prefetch=default, keep=poses
        ),
    }
    if args.no_roi:
        runs["aruco-track full frame"] = lambda: tracker(
            video, arena, camera, times, roi=False, prefetch=default, keep={}
        )
    res: dict[str, list[Run]] = {k: [] for k in runs}
    for _ in range(args.repeat):
        for name, fn in runs.items():
            res[name].append(_timed(fn))
    base = [fps for fps, _ in res["decode only (iter_frames grey, serial)"]]
    for name, values in res.items():
        fps = [v for v, _ in values]
        cores = statistics.median(c for _, c in values)
        paired = statistics.median(v / b for v, b in zip(fps, base, strict=True))
        print(
            f"  {name:40s} best {max(fps):7.1f} frames/s   / decode only: best "
            f"{max(fps) / max(base):5.2f}, median paired {paired:5.2f}   cores {cores:4.2f}"
        )
    same = poses[0].equals(poses[default]) and poses[0].attrs == poses[default].attrs
    print(f"  serial and prefetch poses identical: {same}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("video", nargs="?", type=Path, help="overhead video (default: render one)")
    ap.add_argument("--arena", type=Path)
    ap.add_argument("--camera", type=Path)
    ap.add_argument("--times", type=Path)
    ap.add_argument("--frames", type=int, default=600, help="frames to render (default 600)")
    ap.add_argument(
        "--size",
        action="append",
        metavar="WxH",
        help="render this frame size (repeatable; default 1280x720)",
    )
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-roi", action="store_true", help="also time the full-frame tracker")
    args = ap.parse_args(argv)

    if args.video is not None:
        if args.arena is None:
            ap.error("--arena is required with VIDEO")
        print(f"{args.video}")
        bench(args.video, args.arena, args.camera, args.times, args)
        return 0
    from labeltools.synth import render_session

    for size in args.size or ["1280x720"]:
        w, h = (int(v) for v in size.lower().split("x"))
        with tempfile.TemporaryDirectory(prefix="bench_aruco.") as tmp:
            t0 = time.perf_counter()
            info = render_session(
                Path(tmp) / "s", seed=args.seed, n_frames=args.frames, width=w, height=h
            )
            print(
                f"rendered {info.n_frames} frames {info.width}x{info.height} "
                f"(seed {args.seed}) in {time.perf_counter() - t0:.1f} s"
            )
            bench(info.video, info.arena_file, info.camera_file, info.times, args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
