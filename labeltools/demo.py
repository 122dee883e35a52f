"""The built-in example: render a synthetic session and run the whole pipeline on it.

``labeltools demo DIR`` (and ``make demo``) call :func:`run_demo`. Every step is the same
library function its own command calls; the demo only chains them and compares the
results with the synthetic ground truth, so it doubles as an end-to-end check.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._io import claim_output, write_marker
from labeltools._typing import PathLike, StepReport
from labeltools.errors import DependencyError

if TYPE_CHECKING:
    from labeltools.synth import SessionInfo

__all__ = ["DEMO_ENTRIES", "DemoResult", "run_demo"]

#: What a demo folder holds (so ``overwrite`` knows it wrote everything in it).
DEMO_ENTRIES = ("session", "poses.parquet", "raw", "thinned", "zoned", "final", "report")


@dataclass(frozen=True)
class DemoResult:
    """Where the demo wrote its outputs and what it measured."""

    root: Path
    final: Path
    report: Path | None
    accuracy: dict[str, dict[str, float]]
    """Tracking accuracy against the truth: 'camera file', 'self-calibrated', 'naive floor'."""
    sync_error: dict[str, float]
    seconds: dict[str, float] = field(default_factory=dict)


def _onboard_error(dataset: Path, onboard_truth: Path) -> dict[str, float]:
    import pandas as pd

    from labeltools.dataset import read_dataset
    from labeltools.geometry import angle_diff

    frames = read_dataset(dataset).frames
    truth = pd.read_parquet(onboard_truth)
    m = frames.merge(
        truth[["onboard_timestamp_ns", "x", "y", "yaw"]].rename(
            columns={"x": "tx", "y": "ty", "yaw": "tyaw", "onboard_timestamp_ns": "timestamp_ns"}
        ),
        on="timestamp_ns",
    )
    pos = np.hypot(
        m["x"].to_numpy(dtype=np.float64) - m["tx"].to_numpy(dtype=np.float64),
        m["y"].to_numpy(dtype=np.float64) - m["ty"].to_numpy(dtype=np.float64),
    )
    yaw = np.degrees(np.abs(angle_diff(m["yaw"].to_numpy(), m["tyaw"].to_numpy())))
    return {
        "n": float(len(m)),
        "pos_err_median": float(np.median(pos)) if len(pos) else float("nan"),
        "pos_err_p95": float(np.percentile(pos, 95)) if len(pos) else float("nan"),
        "yaw_err_median_deg": float(np.median(yaw)) if len(yaw) else float("nan"),
    }


def _text(report: StepReport) -> str:
    """A step's warnings (as the CLI shows them), then its summary."""
    return "".join(f"warning: {w}\n" for w in report.warnings) + report.summary()


def run_demo(
    out: PathLike,
    *,
    seed: int = 0,
    n_frames: int = 300,
    overwrite: bool = False,
    echo: Callable[[str], None] = print,
    progress: Callable[[str, int | None], Any] | None = None,
) -> DemoResult:
    """Render a session into ``out/session`` and run every pipeline step on it.

    Writes ``session/``, ``poses.parquet``, ``raw/`` (sync), ``thinned/``, ``zoned/``
    (split-rooms), ``final/`` (split) and ``report/`` (when matplotlib is installed) under
    ``out``, atomically as a whole. ``echo`` receives the report, section by section.
    With ``overwrite``, only an earlier demo folder is replaced.
    """
    final_root = Path(out)
    # Not one atomic directory: every step records its input paths in the card, and those
    # must be the final ones. Each step writes atomically; a failure removes the whole demo.
    # The claim holds the folder's lock for the whole run and refuses to replace anything
    # but an earlier demo folder.
    with claim_output(final_root, overwrite=overwrite, kind="demo") as root:
        if root.exists():
            shutil.rmtree(root)
        root.mkdir()
        write_marker(root, "demo", entries=DEMO_ENTRIES)
        return _run_demo(root, final_root, seed=seed, n_frames=n_frames, echo=echo)


def _run_demo(
    root: Path, final_root: Path, *, seed: int, n_frames: int, echo: Callable[[str], None]
) -> DemoResult:
    seconds: dict[str, float] = {}
    try:
        info = _simulate(root, seed=seed, n_frames=n_frames, echo=echo, seconds=seconds)
        accuracy = _track(root, info, echo=echo, seconds=seconds)
        raw, sync_error = _sync(root, info, echo=echo, seconds=seconds)
        _thin_zone_split(root, raw, seed=seed, echo=echo, seconds=seconds)
        wrote_report = _report(root, raw, echo=echo, seconds=seconds)
    except BaseException:
        shutil.rmtree(root, ignore_errors=True)
        raise

    final_path = final_root / "final"
    report_path = final_root / "report" if wrote_report else None
    echo(
        "== done in "
        + ", ".join(f"{k} {v:.1f} s" for k, v in seconds.items())
        + f"\n   final dataset: {final_path}"
        + (f"\n   report: {report_path / 'index.html'}" if report_path else "")
    )
    return DemoResult(
        root=final_root,
        final=final_path,
        report=report_path,
        accuracy=accuracy,
        sync_error=sync_error,
        seconds=seconds,
    )


@contextmanager
def _timed(seconds: dict[str, float], name: str) -> Iterator[None]:
    """Record how long the block took as ``seconds[name]`` (when it succeeds)."""
    t0 = time.perf_counter()
    yield
    seconds[name] = time.perf_counter() - t0


def _simulate(
    root: Path,
    *,
    seed: int,
    n_frames: int,
    echo: Callable[[str], None],
    seconds: dict[str, float],
) -> SessionInfo:
    from labeltools.synth import render_session

    with _timed(seconds, "simulate"):
        info = render_session(root / "session", seed=seed, n_frames=n_frames)
    echo(
        f"== simulate: {info.n_frames} overhead frames {info.width}x{info.height} "
        f"({info.n_frames / info.fps:.1f} s), robot marker {info.robot_height:g} mm above "
        f"the floor, camera tilt {info.camera.tilt_deg:.0f} deg, "
        f"{info.n_onboard} onboard frames; "
        + (
            f"anchor {info.occlusion.anchor_id} occluded for part of the run"
            if info.occlusion
            else "no occlusion"
        )
    )
    return info


def _track(
    root: Path, info: SessionInfo, *, echo: Callable[[str], None], seconds: dict[str, float]
) -> dict[str, dict[str, float]]:
    """Track with the camera file (written to poses.parquet), self-calibrated and naively."""
    import pandas as pd

    from labeltools.tracking import TrackConfig, evaluate, track_video, write_poses

    accuracy: dict[str, dict[str, float]] = {}
    truth = pd.read_parquet(info.truth)
    with _timed(seconds, "aruco-track"):
        poses, report = track_video(
            info.video, info.arena_file, camera=info.camera_file, times=info.times
        )
    write_poses(poses, root / "poses.parquet", report=report)
    accuracy["camera file"] = evaluate(poses, truth)
    with _timed(seconds, "aruco-track (self-calibrated)"):
        poses_sc, report_sc = track_video(info.video, info.arena_file, times=info.times)
    accuracy["self-calibrated"] = evaluate(poses_sc, truth)
    naive, _ = track_video(
        info.video,
        info.arena_file,
        camera=info.camera_file,
        times=info.times,
        config=TrackConfig(naive_floor=True),
    )
    accuracy["naive floor"] = evaluate(naive, truth)
    echo("== aruco-track\n" + _text(report))
    echo(
        f"   self-calibration estimated focal {report_sc.focal_px:.1f} px "
        f"(true {info.camera.spec.focal:.1f} px)"
    )
    echo("   accuracy against the synthetic truth (tracked frames):")
    for name, a in accuracy.items():
        echo(
            f"   {name:>16}: position median {a['pos_err_median']:.3f} mm, "
            f"p95 {a['pos_err_p95']:.3f} mm, max {a['pos_err_max']:.3f} mm; "
            f"yaw median {a['yaw_err_median_deg']:.3f} deg; "
            f"tracked {a['tracked_pct']:.1f} %"
        )
    return accuracy


def _sync(
    root: Path, info: SessionInfo, *, echo: Callable[[str], None], seconds: dict[str, float]
) -> tuple[Path, dict[str, float]]:
    from labeltools.onboard import sync_frames

    with _timed(seconds, "sync"):
        raw, sync_report = sync_frames(
            info.onboard_dir,
            root / "poses.parquet",
            root / "raw",
            offset_ms=info.onboard_offset_ns / 1e6,
            onboard_camera=info.onboard_camera_file,
        )
    sync_error = _onboard_error(raw, info.onboard_truth)
    echo("== sync\n" + _text(sync_report))
    echo(
        f"   onboard-frame pose error vs truth: median {sync_error['pos_err_median']:.3f} mm, "
        f"p95 {sync_error['pos_err_p95']:.3f} mm, yaw median "
        f"{sync_error['yaw_err_median_deg']:.3f} deg"
    )
    return raw, sync_error


def _thin_zone_split(
    root: Path, raw: Path, *, seed: int, echo: Callable[[str], None], seconds: dict[str, float]
) -> None:
    """thin -> split-rooms -> split, each echoed as the command it stands for."""
    from labeltools.splits import split_dataset
    from labeltools.thinning import thin_dataset
    from labeltools.zones import split_rooms

    with _timed(seconds, "thin"):
        thinned, thin_report = thin_dataset(
            raw, root / "thinned", threshold=3, cell=100.0, seed=seed
        )
    echo("== thin --threshold 3 --cell 100\n" + _text(thin_report))

    with _timed(seconds, "split-rooms"):
        zones_report = split_rooms(thinned, root / "zoned", k_range=(2, 6), seed=seed)
    echo("== split-rooms\n" + _text(zones_report))

    with _timed(seconds, "split"):
        _, split_report = split_dataset(
            root / "zoned",
            root / "final",
            test=0.2,
            val=0.16,
            by="block",
            seed=seed,
        )
    echo("== split --by block\n" + _text(split_report))


def _report(
    root: Path, raw: Path, *, echo: Callable[[str], None], seconds: dict[str, float]
) -> bool:
    """The HTML report, when matplotlib is installed; whether it was written."""
    try:
        with _timed(seconds, "report"):
            from labeltools.report import write_report

            write_report(root / "final", root / "report", compare=raw)
    except DependencyError as exc:
        echo(f"== report skipped: {exc}")
        return False
    return True
