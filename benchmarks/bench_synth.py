"""Overhead renderer against its reference path, and whole sessions against today's path.

The session is the one ``render_session`` (and ``labeltools simulate``) renders for
``--seconds`` at 30 fps (default 120 s, 3600 frames, 1280x720, seed 0, occlusion on):
same poses, timestamps, occlusion window and frame random numbers. Two renderers are
built from the same seed; frame by frame, one draws with ``_render_reference`` (the
straightforward path, the baseline) and the other with ``render``, alternating which goes
first so load from other processes hits both alike. Every pair of frames must be equal
byte for byte. Printed: wall-clock and CPU seconds (all threads) of each path over the
session, and their ratio.

``--session`` also times the whole session (frames, mp4v encoding, truth, onboard
images), ``--repeat`` times per path in the order today, now, now, today, ...: "today" is
the path ``render_session`` took before its steps overlapped (every step in turn on one
thread, the trajectory drawn through ``_Region._clear_reference`` and
``_advance_reference``), "now" is ``render_session`` itself. Both write the same bytes
(checked on the first pair). Printed: best wall-clock seconds of each, their ratio, and
CPU seconds (all threads); then what the mp4v encoder alone takes for as many frames (it
runs on one thread, so no path that writes the same video can be faster).

Run: ``.venv/bin/python benchmarks/bench_synth.py [--seconds S] [--distort] [--session]
[--repeat N] [--session-only]``
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from labeltools.synth import SessionSpec, render_session, trajectory
from labeltools.synth import session as synth_session
from labeltools.synth.renderer import OverheadRenderer
from labeltools.synth.session import _timeline


def renderers(spec: SessionSpec) -> tuple[OverheadRenderer, OverheadRenderer]:
    """Two identical renderers of ``spec``'s session (as ``render_session`` builds it)."""
    arena = spec.arena()
    camera = spec.camera(arena)
    out = []
    for _ in range(2):
        r_scene = np.random.default_rng(spec.seed).spawn(5)[0]
        out.append(
            OverheadRenderer(
                arena,
                camera,
                rng=r_scene,
                supersample=spec.supersample,
                occluded_anchor=spec.occluded_anchor if spec.occlude else None,
            )
        )
    return out[0], out[1]


def compare(spec: SessionSpec) -> tuple[list[float], list[float], int]:
    """Seconds (wall, CPU) of the reference and the fast path, and mismatching frames."""
    ref, fast = renderers(spec)
    arena, camera = ref.arena, ref.camera
    _, r_traj, r_time, r_frames, _ = np.random.default_rng(spec.seed).spawn(5)
    tl = _timeline(spec, arena, camera, r_time=r_time, r_traj=r_traj)
    state = r_frames.bit_generator.state
    rngs = [np.random.default_rng(), np.random.default_rng()]
    for g in rngs:
        g.bit_generator.state = state
    paths = [ref._render_reference, fast.render]
    wall, cpu = [0.0, 0.0], [0.0, 0.0]
    bad = 0
    for i in range(spec.n_frames):
        x, y, yaw = (float(v) for v in tl.poses[i])
        time_s, occluded = (int(tl.times[i]) - tl.t0) * 1e-9, bool(tl.occluded[i])
        frames = [np.empty(0, np.uint8), np.empty(0, np.uint8)]
        for j in (0, 1) if i % 2 == 0 else (1, 0):
            t0, c0 = time.perf_counter(), time.process_time()
            frames[j] = paths[j](x, y, yaw, rng=rngs[j], time_s=time_s, occluded=occluded)
            wall[j] += time.perf_counter() - t0
            cpu[j] += time.process_time() - c0
        bad += not np.array_equal(frames[0], frames[1])
    return wall, cpu, bad


@contextlib.contextmanager
def todays_trajectory() -> Iterator[None]:
    """Draw trajectories the way ``render_session`` did before (the reference steps)."""
    region, saved = trajectory._Region, (trajectory._Region.clear, trajectory._advance)
    region.clear = region._clear_reference  # type: ignore[method-assign]
    trajectory._advance = trajectory._advance_reference
    try:
        yield
    finally:
        region.clear, trajectory._advance = saved  # type: ignore[method-assign]


def run_session(spec: SessionSpec, out: Path, *, today: bool) -> tuple[float, float]:
    """Wall-clock and CPU seconds of writing ``spec``'s session to ``out`` today's way
    (serial, reference trajectory) or with ``render_session``."""
    t0, c0 = time.perf_counter(), time.process_time()
    if today:
        with todays_trajectory():
            synth_session._render(out, spec, overwrite=False, progress=None, overlap=False)
    else:
        render_session(out, spec)
    return time.perf_counter() - t0, time.process_time() - c0


def digest(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root``."""
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def compare_sessions(spec: SessionSpec, repeat: int) -> bool:
    """Time today's session path against ``render_session``, interleaved; print the best
    of each and their ratio. Returns whether both wrote the same bytes."""
    runs: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
    same = True
    for i in range(repeat):
        with tempfile.TemporaryDirectory(prefix="bench_synth.") as tmp:
            for today in (True, False) if i % 2 == 0 else (False, True):
                out = Path(tmp) / ("today" if today else "now")
                runs[today].append(run_session(spec, out, today=today))
            if i == 0:
                same = digest(Path(tmp) / "today") == digest(Path(tmp) / "now")
    (base, base_cpu), (new, new_cpu) = min(runs[True]), min(runs[False])
    print(
        f"session    today {base:7.1f} s wall {base_cpu:7.1f} s CPU   "
        f"now {new:7.1f} s wall {new_cpu:7.1f} s CPU   (best of {repeat})"
    )
    print(f"session    {base / new:5.2f}x wall {base_cpu / new_cpu:5.2f}x CPU, same bytes {same}")
    return same


def encoder_floor(spec: SessionSpec, sample: int = 300) -> float:
    """Seconds the mp4v encoder alone needs for ``spec``'s frame count: the session's first
    ``sample`` frames rendered once, then encoded (best of 3, on one thread like the
    session's encoder), scaled to the session. Nothing overlapped can write the same video
    faster."""
    import cv2

    renderer, _ = renderers(spec)
    _, r_traj, r_time, rng, _ = np.random.default_rng(spec.seed).spawn(5)
    tl = _timeline(spec, renderer.arena, renderer.camera, r_time=r_time, r_traj=r_traj)
    sample = min(sample, spec.n_frames)
    frames = [
        renderer.render(
            *(float(v) for v in tl.poses[i]),
            rng=rng,
            time_s=(int(tl.times[i]) - tl.t0) * 1e-9,
            occluded=bool(tl.occluded[i]),
        )
        for i in range(sample)
    ]
    best = float("inf")
    with tempfile.TemporaryDirectory(prefix="bench_synth.") as tmp:
        for _ in range(3):
            w = cv2.VideoWriter(str(Path(tmp) / "v.mp4"), cv2.VideoWriter.fourcc(*"mp4v"),
                                spec.fps, (spec.width, spec.height))  # fmt: skip
            t0 = time.perf_counter()
            for f in frames:
                w.write(f)
            w.release()
            best = min(best, time.perf_counter() - t0)
    return best * spec.n_frames / sample


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=120.0, help="session length (default 120)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--distort", action="store_true", help="render with radial distortion")
    ap.add_argument("--session", action="store_true", help="also time the whole session")
    ap.add_argument("--session-only", action="store_true", help="time only the whole session")
    ap.add_argument("--repeat", type=int, default=1, help="session runs per path")
    args = ap.parse_args(argv)
    spec = SessionSpec(seed=args.seed, n_frames=round(args.seconds * 30), distort=args.distort)
    print(
        f"session: {args.seconds:g} s, {spec.n_frames} frames {spec.width}x{spec.height}, "
        f"seed {spec.seed}, distort {spec.distort}"
    )
    bad = 0
    if not args.session_only:
        wall, cpu, bad = compare(spec)
        for name, w, c in zip(("reference", "render"), wall, cpu, strict=True):
            print(
                f"{name:10s} {w:7.1f} s wall {c:7.1f} s CPU   "
                f"{1e3 * w / spec.n_frames:6.2f} ms/frame"
            )
        print(f"ratio      {wall[0] / wall[1]:5.2f}x wall {cpu[0] / cpu[1]:5.2f}x CPU")
        print(f"identical  {spec.n_frames - bad} of {spec.n_frames} frames")
    if args.session or args.session_only:
        bad += not compare_sessions(spec, args.repeat)
        floor = encoder_floor(spec)
        print(f"encoder    {floor:7.1f} s for {spec.n_frames} frames alone: the floor of any "
              "path writing these bytes")  # fmt: skip
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
