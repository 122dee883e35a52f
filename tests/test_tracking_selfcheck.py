"""The tracker checking itself: each wrong input warns, a correct one does not, and the
``estimate_height`` / ``refine_camera`` options (and the re-fit after a camera move) get
the poses back.

Sessions are rendered with the tracking tests' own renderer (tests/test_tracking_render.py)
at 640x480: a correct rig, the same frames with k1 = -0.2, and one whose camera tips 0.5
deg about its own x axis halfway through. The wrong inputs are wrong files for the same
frames: the marker height 30 mm off, the focal length 5 % off, an anchor placed 20 mm off,
and no camera file for the distorted frames.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pandas as pd
import pytest

from labeltools.arena import AnchorSpec, ArenaSpec, CameraSpec, marker_corners, save_arena
from labeltools.cli._flags import option_flags, to_flags
from labeltools.cli.track import aruco_track
from labeltools.dataset import read_table
from labeltools.errors import ParameterError, TrackingError
from labeltools.provenance import tracking_line
from labeltools.tracking import TrackConfig, TrackReport, evaluate, track_video
from labeltools.tracking.homography import CameraModel
from labeltools.tracking.selfcheck import FitNoise, MotionMonitor, estimate_height
from tests.factories.cli import run_cli
from tests.test_tracking_render import default_arena, look_at, render_frame

CFG = TrackConfig(calib_frames=10)
SIZE = (640, 480)
FOCAL = 560.0
N = 30


@dataclasses.dataclass(frozen=True)
class Rig:
    frames: Path
    arena: ArenaSpec
    camera: CameraSpec
    truth: pd.DataFrame


def _tipped(r: np.ndarray, t: np.ndarray, deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The camera turned ``deg`` about its own x axis, in the same place."""
    pos = -r.T @ t
    a = math.radians(deg)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    r2 = rx @ r
    return r2, -r2 @ pos


def _render(
    root: Path, *, seed: int, dist: tuple[float, ...] = (0.0,) * 5, tip_at: int | None = None
) -> Rig:
    """N frames (PNG named by ns) of the robot driving under a 640x480 camera."""
    rng = np.random.default_rng(seed)
    w, h = SIZE
    k = np.array([[FOCAL, 0, (w - 1) / 2], [0, FOCAL, (h - 1) / 2], [0, 0, 1.0]])
    d = np.asarray(dist, float)
    r, t = look_at(np.array([600.0, -650.0, 1500.0]), np.array([600.0, 450.0, 0.0]))
    arena = default_arena(150.0)
    frames = root / "frames"
    frames.mkdir(parents=True)
    times = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.int64) * 33_333_333
    phase = rng.uniform(0, 2 * math.pi)
    rows = []
    for i in range(N):
        s = i / 30.0
        x = 600 + 350 * math.sin(0.9 * s + phase)
        y = 450 + 250 * math.sin(1.3 * s + 2 * phase)
        myaw = 0.7 * s + phase
        markers = [(a.id, a.corners()) for a in arena.anchors]
        markers.append((arena.robot.id, marker_corners(x, y, arena.robot.size, myaw, 150.0)))
        rr, tt = (r, t) if tip_at is None or i < tip_at else _tipped(r, t, 0.5)
        cv2.imwrite(
            str(frames / f"{times[i]}.png"), render_frame(k, d, rr, tt, markers, SIZE, rng=rng)
        )
        yaw = myaw + arena.robot.yaw_offset
        rows.append(
            {"frame_index": i, "timestamp_ns": int(times[i]), "x": x, "y": y,
             "yaw": math.atan2(math.sin(yaw), math.cos(yaw))}
        )  # fmt: skip
    return Rig(frames, arena, CameraSpec(k, d, w, h), pd.DataFrame(rows))


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Rig:
    return _render(tmp_path_factory.mktemp("ok"), seed=11)


@pytest.fixture(scope="module")
def distorted(tmp_path_factory: pytest.TempPathFactory) -> Rig:
    return _render(tmp_path_factory.mktemp("dist"), seed=12, dist=(-0.2, 0.0, 0.0, 0.0, 0.0))


@pytest.fixture(scope="module")
def tipped(tmp_path_factory: pytest.TempPathFactory) -> Rig:
    return _render(tmp_path_factory.mktemp("tip"), seed=13, tip_at=N // 2)


def _track(
    rig: Rig, *, arena: ArenaSpec | None = None, camera: Any = "file", **cfg: Any
) -> tuple[float, TrackReport]:
    cam = rig.camera if camera == "file" else camera
    df, rep = track_video(
        rig.frames, arena or rig.arena, camera=cam, config=dataclasses.replace(CFG, **cfg)
    )
    return evaluate(df, rig.truth)["pos_err_median"], rep


def _height(arena: ArenaSpec, h: float) -> ArenaSpec:
    return dataclasses.replace(arena, robot=dataclasses.replace(arena.robot, height=h))


def _with(warnings: tuple[str, ...], text: str) -> list[str]:
    return [w for w in warnings if text in w]


# ----------------------------------------------------------------------------- correct inputs


@pytest.mark.parametrize("camera", ["file", None])
def test_a_correct_rig_does_not_warn(rig: Rig, camera: Any) -> None:
    err, rep = _track(rig, camera=camera)
    assert rep.warnings == ()
    assert err < 0.5
    # The thresholds come from the video's own noise, well above the correct fit.
    assert 0 < rep.corner_noise_px < 0.1
    assert rep.camera_reproj_err_px < rep.fit_warn_px / 2
    assert abs(rep.marker_height_measured - 150.0) < rep.marker_height_resolution
    assert rep.marker_height_resolution < 15.0
    assert rep.refinement["shift_median"] < 1.0 and not rep.refinement["used"]
    assert "Robot marker height from its apparent size" in rep.summary()


# ----------------------------------------------------------------------------- wrong inputs


def test_a_wrong_marker_height_warns_and_is_estimated(rig: Rig) -> None:
    wrong = _height(rig.arena, 120.0)
    err, rep = _track(rig, arena=wrong)
    assert err > 20.0
    assert len(_with(rep.warnings, "apparent size puts it")) == 1
    flags = option_flags([aruco_track])
    assert "pass --estimate-height" in to_flags(_with(rep.warnings, "apparent size")[0], flags)
    # The refinement check does not blame the camera for it.
    assert not _with(rep.warnings, "refining the camera")
    err, rep = _track(rig, arena=wrong, estimate_height=True)
    assert err < 1.0
    assert rep.height_estimated and abs(rep.marker_height - 150.0) < 3.0
    assert rep.warnings == ()
    assert "used (estimate_height=True)" in rep.summary()
    assert "marker height 150." in (tracking_line(rep.to_json()) or "")


def test_a_wrong_focal_length_warns_and_is_refined(rig: Rig) -> None:
    k = rig.camera.camera_matrix.copy()
    k[:2, :2] *= 0.95
    wrong = dataclasses.replace(rig.camera, camera_matrix=k)
    err_before, rep = _track(rig, camera=wrong)
    assert len(_with(rep.warnings, "fit the camera poorly")) == 1
    assert "camera file" in _with(rep.warnings, "fit the camera poorly")[0]
    assert len(_with(rep.warnings, "refining the camera")) == 1
    # A focal length off fits three anchors better than four: still, none is dropped.
    assert rep.anchors_dropped == ()
    err, rep = _track(rig, camera=wrong, refine_camera=True)
    assert err < 1.0 and err < err_before
    assert rep.focal_px == pytest.approx(FOCAL, rel=0.01)
    assert rep.refinement["used"]


def test_distortion_without_a_camera_file_warns_and_is_refined(distorted: Rig) -> None:
    ok, rep = _track(distorted)
    assert rep.warnings == () and ok < 0.5
    err_before, rep = _track(distorted, camera=None)
    assert err_before > 3.0
    poor = _with(rep.warnings, "fit the camera poorly")
    assert len(poor) == 1 and "no camera file" in poor[0]
    assert _with(rep.warnings, "refining the camera")
    err, rep = _track(distorted, camera=None, refine_camera=True)
    assert err < 1.0
    assert rep.refinement["k1"] == pytest.approx(-0.2, abs=0.03)


def test_a_misplaced_anchor_is_left_out_and_said(rig: Rig) -> None:
    anchors = list(rig.arena.anchors)
    anchors[2] = dataclasses.replace(anchors[2], x=anchors[2].x + 20.0)
    wrong = dataclasses.replace(rig.arena, anchors=tuple(anchors))
    err, rep = _track(rig, arena=wrong)
    assert rep.anchors_dropped == (2,)
    assert len(_with(rep.warnings, "anchor(s) [2] left out")) == 1
    assert err < 1.0
    # A fixed threshold overrides the noise-tied one: at the old 3 px it is kept (and
    # bends the camera), but the fit, judged by the noise, still warns.
    err_fixed, rep = _track(rig, arena=wrong, anchor_outlier_px=3.0)
    assert rep.anchors_dropped == () and err_fixed > err
    assert _with(rep.warnings, "fit the camera poorly")


@pytest.mark.parametrize("field", ["anchor_outlier_px", "camera_motion_px"])
def test_fixed_thresholds_must_be_positive(field: str) -> None:
    with pytest.raises(ParameterError, match=f"{field}=0.0"):
        TrackConfig(**{field: 0.0})


def test_a_camera_tipped_mid_video_is_fitted_again(tipped: Rig) -> None:
    err, rep = _track(tipped)
    assert rep.camera_moves and abs(rep.camera_moves[0] - N // 2) <= 1
    assert len(_with(rep.warnings, "the camera moved at frame")) == 1
    assert "fitted again" in _with(rep.warnings, "the camera moved")[0]
    assert err < 1.0
    assert rep.n_tracked == N


# ----------------------------------------------------------------------------- anchors, robot


def test_anchors_out_of_view_are_not_waited_for_and_said(rig: Rig) -> None:
    # Where the image's left border meets the floor, half way down.
    bx, by = _camera().image_to_plane(np.array([[0.0, 239.5]]), 0.0)[0]
    extra = (
        AnchorSpec(4, 600.0, 3000.0, 80.0),  # far behind the camera's view
        AnchorSpec(5, 600.0, 450.0, 80.0),  # in view, but not printed
        AnchorSpec(6, float(bx), float(by), 80.0),  # across the border
    )
    arena = dataclasses.replace(rig.arena, anchors=(*rig.arena.anchors, *extra))
    _, rep = _track(rig, arena=arena)
    assert rep.anchors_unseen == (4, 5, 6)
    assert _with(rep.warnings, "anchor(s) [6] never seen: the fitted camera puts them across")
    assert rep.calib_frames == CFG.calib_frames  # not every frame of the video
    assert _with(rep.warnings, "anchor(s) [4] never seen: the fitted camera puts them outside")
    inside = _with(rep.warnings, "anchor(s) [5] never seen")
    assert len(inside) == 1 and "check their ids" in inside[0]
    assert not any("check their ids" in w for w in rep.warnings if "[4]" in w or "[6]" in w)


def test_robot_marker_never_detected_says_what_was_seen(rig: Rig) -> None:
    arena = dataclasses.replace(rig.arena, robot=dataclasses.replace(rig.arena.robot, id=9))
    with pytest.raises(TrackingError, match=r"id 9.*seen instead: markers of other ids: 7"):
        _track(rig, arena=arena)


# ----------------------------------------------------------------------------- units


def _camera(height: float = 1500.0) -> CameraModel:
    r, t = look_at(np.array([600.0, -650.0, height]), np.array([600.0, 450.0, 0.0]))
    k = np.array([[FOCAL, 0, 319.5], [0, FOCAL, 239.5], [0, 0, 1.0]])
    return CameraModel(k, np.zeros(5), cv2.Rodrigues(r)[0].ravel(), t, SIZE)


@pytest.mark.parametrize("h", [0.0, 75.0, 150.0, 400.0])
def test_estimate_height_is_exact_on_exact_corners(h: float) -> None:
    cam = _camera()
    rng = np.random.default_rng(0)
    corners = np.stack(
        [
            cam.project(marker_corners(x, y, 90.0, a, h))
            for x, y, a in zip(rng.uniform(200, 1000, 9), rng.uniform(200, 700, 9),
                               rng.uniform(-3, 3, 9), strict=True)
        ]
    )  # fmt: skip
    est = estimate_height(corners, cam, size=90.0, noise=FitNoise(frame_px=0.02, n_samples=20))
    assert est is not None and est.n == 9
    assert est.height == pytest.approx(h, abs=1e-6)
    assert not est.disagrees(h) and est.disagrees(h + 2 * est.resolution)


def test_motion_monitor_tells_a_moved_anchor_from_a_moved_camera() -> None:
    expected = {i: np.array([100.0 * i, 50.0]) for i in range(4)}
    mon = MotionMonitor(expected=expected, limit_px=dict.fromkeys(range(4), 1.0))
    moved_anchor = {i: c + (np.array([4.0, 0.0]) if i == 2 else 0.0) for i, c in expected.items()}
    assert all(mon.add(i, moved_anchor) is None for i in range(10))
    assert mon.moved_anchors() == {2: (0, pytest.approx(4.0))}
    shifted = {i: c + np.array([0.0, 5.0]) for i, c in expected.items()}
    # One frame off is a glitch, three in a row a move (from the first of them).
    assert mon.add(10, shifted) is None
    assert mon.add(11, expected) is None
    assert [mon.add(i, shifted) for i in range(12, 15)] == [None, None, 12]


# ----------------------------------------------------------------------------- command line


def test_cli_estimate_height_and_refine_camera(rig: Rig, tmp_path: Path) -> None:
    arena = tmp_path / "arena.toml"
    save_arena(_height(rig.arena, 180.0), arena)
    out = tmp_path / "p.parquet"
    code, stdout, err = run_cli(
        "aruco-track", str(rig.frames), "--arena", str(arena), "--calib-frames", "10",
        "--estimate-height", "--refine-camera", "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    assert "warning" not in err
    assert "used (--estimate-height)" in stdout and "used (--refine-camera)" in stdout
    poses = read_table(out, kind="poses")
    assert evaluate(poses, rig.truth)["pos_err_median"] < 1.0
