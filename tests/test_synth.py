"""Tests of labeltools.synth and ``labeltools simulate``."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import click
import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

import labeltools.synth as synth
from labeltools.arena import load_arena, load_camera, marker_corners
from labeltools.cli import cli
from labeltools.errors import OutputExistsError, ParameterError
from tests.factories.sessions import make_poses, make_session, make_trajectory

# ----------------------------------------------------------------------------- helpers


def _detector() -> Any:
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    params.cornerRefinementWinSize = 4
    params.cornerRefinementMaxIterations = 100
    params.cornerRefinementMinAccuracy = 0.001
    return cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50), params)


def _detect(det: Any, img: np.ndarray) -> dict[int, np.ndarray]:
    corners, ids, _ = det.detectMarkers(img)
    if ids is None:
        return {}
    return {int(i): c.reshape(4, 2) for i, c in zip(ids.ravel(), corners, strict=True)}


def _decode(video: Path) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, img = cap.read()
        if not ok:
            break
        frames.append(img)
    cap.release()
    return frames


def _polygon_moments(p: np.ndarray) -> tuple[float, np.ndarray]:
    x, y = p[:, 0], p[:, 1]
    x1, y1 = np.roll(x, -1), np.roll(y, -1)
    cross = x * y1 - x1 * y
    area = cross.sum() / 2
    centroid = np.array([((x + x1) * cross).sum(), ((y + y1) * cross).sum()]) / (6 * area)
    return abs(area), centroid


def _edge_loop(world: np.ndarray, per_edge: int = 8) -> np.ndarray:
    """Densify a closed world polygon (so distorted edges project as curves)."""
    t = np.arange(per_edge) / per_edge
    return np.concatenate(
        [a + t[:, None] * (b - a) for a, b in zip(world, np.roll(world, -1, 0), strict=True)]
    )


def _ink_moments(
    cam: synth.SynthCamera, marker_id: int, x: float, y: float, yaw: float, size: float, z: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Analytic ink area (px^2) and centroid (px), a quiet-zone window, the black square.

    Built from the documented conventions only (corner 0 at marker (-h, +h), rows of the
    printed marker run toward marker -y), not from the renderer's internals.
    """
    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    bits = cv2.aruco.generateImageMarker(d, marker_id, 6, borderBits=1)
    c, h = size / 6, size / 2
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])

    def world(local: np.ndarray) -> np.ndarray:
        return np.column_stack([local @ rot.T + (x, y), np.full(len(local), z)])

    area, moment = 0.0, np.zeros(2)
    for i in range(6):
        for j in range(6):
            if bits[i, j] < 128:
                x0, y1 = -h + j * c, h - i * c
                cell = np.array([[x0, y1], [x0 + c, y1], [x0 + c, y1 - c], [x0, y1 - c]])
                a, m = _polygon_moments(cam.project(_edge_loop(world(cell))))
                area += a
                moment += a * m
    hw = h + 0.75 * c  # three quarters into the quiet zone
    window = cam.project(_edge_loop(world(np.array([[-hw, hw], [hw, hw], [hw, -hw], [-hw, -hw]]))))
    square = cam.project(_edge_loop(world(np.array([[-h, h], [h, h], [h, -h], [-h, -h]]))))
    return area, moment / area, window, square


def _image_ink(img: np.ndarray, window: np.ndarray, square: np.ndarray) -> tuple[float, np.ndarray]:
    """Ink (px^2) and ink centroid in ``window``, with the frame's gain taken from the paper."""
    mask = np.zeros(img.shape[:2], np.uint8)
    cv2.fillPoly(mask, [np.round(window * 16).astype(np.int32)], 1, shift=4)
    filled = np.zeros_like(mask)
    cv2.fillPoly(filled, [np.round(square * 16).astype(np.int32)], 1, shift=4)
    black = cv2.dilate(filled, np.ones((5, 5), np.uint8))
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(np.float64)
    gain = np.median(grey[(mask == 1) & (black == 0)]) / synth.PAPER_LEVEL
    ys, xs = np.nonzero(mask)
    ink = (gain * synth.PAPER_LEVEL - grey[ys, xs]) / (gain * (synth.PAPER_LEVEL - synth.INK_LEVEL))
    return float(ink.sum()), np.array([(ink * xs).sum(), (ink * ys).sum()]) / ink.sum()


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> synth.SessionInfo:
    return make_session(tmp_path_factory.mktemp("synth"), onboard_offset_ms=37.5)


@pytest.fixture(scope="module")
def session_frames(session: synth.SessionInfo) -> list[np.ndarray]:
    return _decode(session.video)


@pytest.fixture(scope="module")
def truth(session: synth.SessionInfo) -> pd.DataFrame:
    return pd.read_parquet(session.truth)


# ----------------------------------------------------------------------------- trajectory


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectory_stays_in_region_with_realistic_motion(seed: int) -> None:
    bounds = (140.0, 140.0, 1060.0, 760.0)
    keep_out = [(80.0, 80.0, 300.0), (1120.0, 820.0, 380.0)]
    traj = make_trajectory(
        np.random.default_rng(seed),
        1200,
        rate_hz=30.0,
        bounds=bounds,
        keep_out=keep_out,
        max_yaw_rate=2.0,
        max_yaw_accel=6.0,
    )
    x, y = traj.x, traj.y
    assert np.all((x >= bounds[0]) & (x <= bounds[2]) & (y >= bounds[1]) & (y <= bounds[3]))
    for cx, cy, r in keep_out:
        assert np.min(np.hypot(x - cx, y - cy)) >= r
    assert np.all(traj.v >= 0) and traj.v.max() <= 300.0 + 1e-9
    assert np.abs(traj.omega).max() <= 2.0 + 1e-9
    dt = traj.step_ns * 1e-9
    assert np.abs(np.diff(traj.v)).max() <= 400.0 * dt + 1e-9  # smooth speed
    assert np.abs(np.diff(traj.omega)).max() <= 6.0 * dt + 1e-9  # and yaw rate
    moving = traj.v > 50
    assert 0.5 < moving.mean() < 0.95  # mostly driving, sometimes stopped
    assert (moving & (np.abs(traj.omega) > 0.5)).mean() > 0.02  # turns while driving
    spinning = (traj.v == 0) & (np.abs(traj.omega) > 0.5)
    assert spinning.mean() > 0.01  # turns / rotations in place


def test_trajectory_pose_at_is_closed_form_and_continuous() -> None:
    traj = make_trajectory(np.random.default_rng(4), 300)
    k = np.arange(0, len(traj.v) + 1, 37)
    p = traj.pose_at(k * traj.step_ns)
    np.testing.assert_allclose(p[:, 0], traj.x[k], atol=1e-9)
    np.testing.assert_allclose(p[:, 1], traj.y[k], atol=1e-9)
    np.testing.assert_allclose(np.cos(p[:, 2] - traj.theta[k]), 1.0, atol=1e-12)
    t = np.arange(0, traj.duration_ns, 333_333)
    step = np.hypot(*np.diff(traj.pose_at(t)[:, :2], axis=0).T)
    assert step.max() <= 300.0 * 333_333e-9 + 1e-9  # no jumps between knots
    with pytest.raises(ValueError, match="outside the trajectory"):
        traj.pose_at([traj.duration_ns + 1])


def test_trajectory_is_deterministic_and_make_poses_is_a_poses_table() -> None:
    a = make_trajectory(np.random.default_rng(9), 200)
    b = make_trajectory(np.random.default_rng(9), 200)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.omega, b.omega)
    df = make_poses(3, 50)
    assert list(df.columns) == ["timestamp_ns", "x", "y", "yaw"]
    assert df["timestamp_ns"].dtype == np.int64
    assert np.all(np.diff(df["timestamp_ns"]) > 0)
    assert np.all(np.abs(df["yaw"]) <= math.pi)


# ----------------------------------------------------------------------------- camera


def test_place_camera_is_oblique_and_frames_the_arena() -> None:
    arena = synth.default_arena()
    cam = synth.place_camera(arena, tilt_deg=30.0, camera_height=1600.0)
    assert cam.position[2] == pytest.approx(1600.0)
    axis = cam.rotation[2]  # optical axis in world coordinates
    assert math.degrees(math.acos(-axis[2])) == pytest.approx(30.0)
    centre = cam.project([[600.0, 450.0, 0.0]])[0]
    np.testing.assert_allclose(centre, [639.5, 359.5], atol=1e-6)
    pts = [[x, y, z] for x in (0, 1200) for y in (0, 900) for z in (0, 150)]
    uv = cam.project(pts)
    assert np.all((uv > 10) & (uv < [1270, 710]))
    # A camera file written from it reads back identically.
    assert np.allclose(cam.plane_homography(0.0)[:, 2], cam.spec.camera_matrix @ cam.translation)


def test_place_camera_refuses_placements_that_lose_the_arena() -> None:
    arena = synth.default_arena()
    for tilt in (60.0, 75.0, -5.0, math.nan):
        with pytest.raises(ValueError, match=r"tilt must be in \[0, 60\) degrees"):
            synth.place_camera(arena, tilt_deg=tilt)
    with pytest.raises(ValueError, match="at least 300 mm above the robot marker"):
        synth.place_camera(arena, camera_height=400.0)
    # Low and steep: only a fisheye could keep the whole table in the picture.
    with pytest.raises(ValueError, match=r"would need a 1\d\d deg wide lens .* lower the tilt"):
        synth.place_camera(arena, camera_height=460.0, tilt_deg=0.0)
    with pytest.raises(ValueError, match="azimuth"):
        synth.place_camera(arena, azimuth_deg=math.inf)


def test_camera_options_change_the_camera_and_are_recorded(tmp_path: Path) -> None:
    kw: dict[str, Any] = {"n_frames": 4, "width": 320, "height": 240, "occlude": False}
    base = make_session(tmp_path, "base", **kw)
    assert (base.camera.tilt_deg, base.camera.height, base.camera.azimuth_deg) == (
        synth.CAMERA_TILT_DEG,
        synth.CAMERA_HEIGHT,
        synth.CAMERA_AZIMUTH_DEG,
    )
    s = make_session(
        tmp_path,
        "moved",
        camera_tilt_deg=38.0,
        camera_height=1800.0,
        camera_azimuth_deg=60.0,
        **kw,
    )
    cam = s.camera
    assert cam.position[2] == pytest.approx(1800.0)
    assert math.degrees(math.acos(-cam.rotation[2][2])) == pytest.approx(38.0)
    look = cam.rotation[2][:2] / np.hypot(*cam.rotation[2][:2])
    assert math.degrees(math.atan2(look[1], look[0])) == pytest.approx(60.0)
    assert not np.allclose(cam.position, base.camera.position)
    doc = json.loads(s.session_json.read_text())["camera"]
    assert (doc["tilt_deg"], doc["height_mm"], doc["azimuth_deg"]) == (38.0, 1800.0, 60.0)
    np.testing.assert_allclose(doc["position_mm"], cam.position)
    # The camera file and the truth follow the new placement: the arena is still in view.
    np.testing.assert_allclose(load_camera(s.camera_file).camera_matrix, cam.spec.camera_matrix)
    truth = pd.read_parquet(s.truth)
    uv = truth[[f"marker_{a}{c}" for c in range(4) for a in "uv"]].to_numpy().reshape(-1, 2)
    assert np.all((uv > 0) & (uv < [320, 240]))


# ----------------------------------------------------------------------------- rendering


@pytest.fixture(scope="module")
def renderers() -> dict[bool, tuple[synth.SynthCamera, synth.OverheadRenderer]]:
    arena = synth.default_arena()
    out = {}
    for distort in (False, True):
        cam = synth.place_camera(arena, distortion=synth.DEFAULT_DISTORTION if distort else None)
        out[distort] = (cam, synth.OverheadRenderer(arena, cam, rng=np.random.default_rng(1)))
    return out


POSES = [(330.0, 300.0, -2.9), (520.0, 610.0, 0.02), (880.0, 420.0, 1.57), (700.0, 250.0, 2.2)]


@pytest.mark.parametrize("distort", [False, True])
def test_render_geometry_is_exact(renderers: dict[bool, Any], distort: bool) -> None:
    """Ink area and ink centroid of every marker match the analytic projection.

    The box-filtered render must give each pixel its ink coverage, so the total ink in
    the quiet-zone window is the projected ink area and its centroid is the projected
    centroid: this checks the geometry to ~0.01 px (noise and blur included).
    """
    cam, ren = renderers[distort]
    rng = np.random.default_rng(0)
    for x, y, yaw in POSES:
        img = ren.render(x, y, yaw, rng=rng)
        markers = [(7, x, y, yaw, 90.0, 150.0)] + [
            (a.id, a.x, a.y, a.yaw, a.size, 0.0) for a in ren.arena.anchors
        ]
        for mid, mx, my, myaw, size, z in markers:
            area, centroid, window, square = _ink_moments(cam, mid, mx, my, myaw, size, z)
            ink, ink_centroid = _image_ink(img, window, square)
            assert ink / area == pytest.approx(1.0, abs=0.01), (mid, x, y)
            assert np.linalg.norm(ink_centroid - centroid) < 0.03, (mid, x, y)


def test_detected_corners_match_projected_truth(renderers: dict[bool, Any]) -> None:
    """cv2.aruco corners agree with the analytic projection of the truth.

    cornerSubPix pulls convex corners inward by ~0.15 px (more on small markers); the
    marker centre, which trackers use, has no such bias.
    """
    cam, ren = renderers[False]
    det = _detector()
    rng = np.random.default_rng(2)
    robot_err: list[np.ndarray] = []
    anchor_err: list[np.ndarray] = []
    centre_err: list[float] = []
    for x, y, yaw in POSES:
        found = _detect(det, ren.render(x, y, yaw, rng=rng))
        truth = {7: cam.project(marker_corners(x, y, 90.0, yaw, z=150.0))}
        truth |= {a.id: cam.project(a.corners()) for a in ren.arena.anchors}
        for mid, want in truth.items():
            err = np.linalg.norm(found[mid] - want, axis=1)
            (robot_err if mid == 7 else anchor_err).append(err)
            centre_err.append(float(np.linalg.norm(found[mid].mean(0) - want.mean(0))))
    robot, anchors = np.concatenate(robot_err), np.concatenate(anchor_err)
    assert np.median(robot) < 0.3 and robot.max() < 0.45
    assert np.median(anchors) < 0.4 and anchors.max() < 0.6
    assert max(centre_err) < 0.1


def test_render_is_deterministic_per_rng(renderers: dict[bool, Any]) -> None:
    cam, ren = renderers[True]
    a = ren.render(500.0, 400.0, 1.0, rng=np.random.default_rng(5), time_s=1.5)
    b = ren.render(500.0, 400.0, 1.0, rng=np.random.default_rng(5), time_s=1.5)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (720, 1280, 3) and a.dtype == np.uint8


def test_onboard_view_differs_by_pose() -> None:
    a = synth.onboard_view(300.0, 300.0, 0.0)
    b = synth.onboard_view(300.0, 300.0, 1.5)
    c = synth.onboard_view(700.0, 300.0, 0.0)
    assert a.shape == (120, 160, 3) and a.dtype == np.uint8
    assert np.abs(a.astype(int) - b).mean() > 10
    assert np.abs(a.astype(int) - c).mean() > 3


# ----------------------------------------------------------------------------- sessions


def test_session_files_are_complete_and_consistent(
    session: synth.SessionInfo, session_frames: list[np.ndarray], truth: pd.DataFrame
) -> None:
    for p in (
        session.video,
        session.times,
        session.arena_file,
        session.camera_file,
        session.truth,
        session.onboard_truth,
        session.session_json,
    ):
        assert p.is_file(), p
    times = pd.read_csv(session.times)
    assert list(times.columns) == ["frame", "timestamp_ns"]
    assert times["timestamp_ns"].dtype == np.int64
    assert len(session_frames) == len(times) == len(truth) == session.n_frames == 60
    assert session_frames[0].shape == (480, 640, 3)
    cap = cv2.VideoCapture(str(session.video))
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 60
    cap.release()
    ts = times["timestamp_ns"].to_numpy()
    assert ts[0] > 1_700_000_000 * 10**9  # a realistic Unix time
    period = np.diff(ts) / 1e6
    assert np.all((period > 30.0) & (period < 36.7)) and np.std(period) > 0.1  # jitter
    np.testing.assert_array_equal(truth["timestamp_ns"].to_numpy(), ts)
    np.testing.assert_array_equal(truth["frame_index"].to_numpy(), np.arange(60))
    assert np.all(np.abs(truth["yaw"]) <= math.pi)

    arena = load_arena(session.arena_file)
    assert arena == session.arena
    assert [a.id for a in arena.anchors] == [0, 1, 2, 3] and arena.robot.id == 7
    assert arena.robot.height == 150.0
    cam = load_camera(session.camera_file)
    np.testing.assert_allclose(cam.camera_matrix, session.camera.spec.camera_matrix)
    assert (cam.image_width, cam.image_height) == (640, 480)

    doc = json.loads(session.session_json.read_text())
    assert doc["seed"] == 0 and doc["counts"]["overhead_frames"] == 60
    assert doc["occlusion"] == {
        "anchor_id": 1,
        "start_frame": 24,
        "stop_frame": 36,
        "start_ns": int(ts[24]),
        "stop_ns": int(ts[36]),
    }
    assert doc["onboard"]["offset_ns"] == 37_500_000
    np.testing.assert_allclose(doc["camera"]["camera_matrix"], cam.camera_matrix)


def test_truth_columns_match_the_video(
    session: synth.SessionInfo, session_frames: list[np.ndarray], truth: pd.DataFrame
) -> None:
    """Detected robot corners on decoded MP4 frames agree with the truth table."""
    det = _detector()
    errs = []
    for i in range(0, 60, 6):
        found = _detect(det, session_frames[i])
        row = truth.iloc[i]
        want = np.array([[row[f"marker_u{c}"], row[f"marker_v{c}"]] for c in range(4)])
        expect = session.camera.project(
            marker_corners(row["x"], row["y"], 90.0, row["yaw"], z=150.0)
        )
        np.testing.assert_allclose(want, expect, atol=1e-9)
        errs.append(np.linalg.norm(found[7] - want, axis=1))
    err = np.concatenate(errs)
    assert np.median(err) < 0.35 and err.max() < 0.7


def test_occluded_anchor_is_hidden_only_in_its_window(
    session: synth.SessionInfo, session_frames: list[np.ndarray], truth: pd.DataFrame
) -> None:
    occ = session.occlusion
    assert occ is not None and (occ.anchor_id, occ.start_frame, occ.stop_frame) == (1, 24, 36)
    det = _detector()
    hidden = truth["occluded_anchor"].to_numpy() == 1
    assert hidden.sum() == 12 and np.all(hidden[24:36])
    for i in (0, 10, 24, 30, 35, 36, 59):
        ids = set(_detect(det, session_frames[i]))
        assert 7 in ids, i
        if hidden[i]:
            assert ids & {0, 1, 2, 3} == {0, 2, 3}, i
        else:
            assert {0, 1, 2, 3} <= ids, i


def test_onboard_frames_and_their_truth(session: synth.SessionInfo, truth: pd.DataFrame) -> None:
    onb = pd.read_parquet(session.onboard_truth)
    files = sorted(session.onboard_dir.glob("*.png"))
    assert len(files) == len(onb) == session.n_onboard == 20
    stamps = onb["onboard_timestamp_ns"].to_numpy()
    assert sorted(f.stem for f in files) == sorted(str(s) for s in stamps)
    assert list(onb["image_path"]) == [f"onboard/{s}.png" for s in stamps]
    np.testing.assert_array_equal(stamps - onb["timestamp_ns"].to_numpy(), 37_500_000)
    t = onb["timestamp_ns"].to_numpy()
    assert t[0] >= session.first_ns and t[-1] <= session.last_ns
    period = np.diff(t) / 1e6
    assert np.all((period > 95) & (period < 105))
    img = cv2.imread(str(files[0]))
    assert img is not None and img.shape == (120, 160, 3)
    # Onboard poses lie on the same trajectory as the overhead truth.
    tt = truth["timestamp_ns"].to_numpy()
    x = np.interp(t, tt, truth["x"].to_numpy())
    assert np.abs(x - onb["x"].to_numpy()).max() < 1.0


def test_same_seed_same_session_other_seed_differs(tmp_path: Path) -> None:
    kw: dict[str, Any] = {"n_frames": 12, "width": 320, "height": 240}
    a = make_session(tmp_path, "a", seed=5, **kw)
    b = make_session(tmp_path, "b", seed=5, **kw)
    c = make_session(tmp_path, "c", seed=6, **kw)
    pd.testing.assert_frame_equal(pd.read_parquet(a.truth), pd.read_parquet(b.truth))
    assert a.truth.read_bytes() == b.truth.read_bytes()
    assert a.session_json.read_text() == b.session_json.read_text()
    for fa, fb in zip(_decode(a.video), _decode(b.video), strict=True):
        np.testing.assert_array_equal(fa, fb)
    pa_ = sorted(a.onboard_dir.iterdir())
    assert [p.name for p in pa_] == [p.name for p in sorted(b.onboard_dir.iterdir())]
    assert all(p.read_bytes() == (b.onboard_dir / p.name).read_bytes() for p in pa_)
    assert not pd.read_parquet(a.truth)["x"].equals(pd.read_parquet(c.truth)["x"])
    with pytest.raises(OutputExistsError, match="already exists"):
        make_session(tmp_path, "a", seed=5, **kw)


def test_distorted_session_projects_truth_with_distortion(tmp_path: Path) -> None:
    s = make_session(tmp_path, distort=True, n_frames=6, occlude=False)
    cam = load_camera(s.camera_file)
    np.testing.assert_allclose(cam.dist_coeffs[:2], synth.DEFAULT_DISTORTION)
    t = pd.read_parquet(s.truth).iloc[3]
    uv = np.array([[t[f"marker_u{c}"], t[f"marker_v{c}"]] for c in range(4)])
    world = marker_corners(t["x"], t["y"], 90.0, t["yaw"], z=150.0)
    rvec, _ = cv2.Rodrigues(s.camera.rotation)
    expect, _ = cv2.projectPoints(
        world, rvec, s.camera.translation, cam.camera_matrix, cam.dist_coeffs
    )
    np.testing.assert_allclose(uv, expect.reshape(4, 2), atol=1e-9)
    assert s.occlusion is None
    assert (pd.read_parquet(s.truth)["occluded_anchor"] == -1).all()


def test_session_spec_validates_once_with_parameter_names() -> None:
    spec = synth.SessionSpec()
    assert (spec.n_frames, spec.camera_tilt_deg, spec.occlusion_window) == (600, 28.0, (0.4, 0.6))
    cases: list[tuple[dict[str, Any], str]] = [
        ({"n_frames": 1}, "n_frames must be at least 2, got 1"),
        ({"width": 32}, "image size 32x720 is too small"),
        ({"fps": 0.0}, r"fps \(0.0\) and onboard_hz \(10.0\) must be in \(0, 240\]"),
        ({"onboard_hz": math.nan}, "onboard_hz"),
        ({"robot_height": 900.0}, r"robot_height must be in \[0, 800\] mm"),
        ({"occlusion_window": (0.6, 0.4)}, "occlusion_window must be fractions"),
        ({"supersample": 0}, "supersample must be >= 1"),
    ]
    for kw, match in cases:
        with pytest.raises(ParameterError, match=match):
            synth.SessionSpec(**kw)
    # Without occlusion the window is not looked at; the camera is checked with the arena.
    synth.SessionSpec(occlude=False, occlusion_window=(0.6, 0.4))
    with pytest.raises(ParameterError, match="deg wide lens"):
        synth.SessionSpec(camera_height=460.0, camera_tilt_deg=0.0).camera()
    with pytest.raises(ValueError, match="tilt must be in"):  # ParameterError is a ValueError
        synth.SessionSpec(camera_tilt_deg=70.0).camera()
    with pytest.raises(AttributeError):
        spec.seed = 3  # type: ignore[misc]


def test_render_session_spec_and_keywords_are_the_same(tmp_path: Path) -> None:
    kw: dict[str, Any] = {"n_frames": 4, "width": 320, "height": 240, "seed": 8}
    by_kw = make_session(tmp_path, "kw", distort=True, onboard_offset_ms=-5.0, **kw)
    spec = synth.SessionSpec(distort=True, onboard_offset_ms=-5.0, **kw)
    by_spec = synth.render_session(tmp_path / "spec", spec)
    overridden = synth.render_session(
        tmp_path / "over", synth.SessionSpec(**kw), distort=True, onboard_offset_ms=-5.0
    )
    assert by_kw.spec == by_spec.spec == overridden.spec == spec
    for info in (by_spec, overridden):
        for name in ("overhead.mp4", "truth.parquet", "onboard_truth.parquet", "session.json"):
            assert (info.root / name).read_bytes() == (by_kw.root / name).read_bytes(), name
    with pytest.raises(TypeError, match="n_framez"):
        synth.render_session(tmp_path / "typo", n_framez=4)
    assert not (tmp_path / "typo").exists()


def test_session_info_is_a_step_report(session: synth.SessionInfo) -> None:
    assert session.warnings == ()
    text = session.summary()
    assert text.startswith("Rendered 60 overhead frames (640x480, 30 fps, ")
    assert "onboard clock +37.5 ms" in text and "anchor 1 is covered in frames 24-35" in text
    assert "warning" not in text
    doc = session.to_json()
    json.dumps(doc)  # plain JSON
    assert doc["spec"] == dataclasses.asdict(session.spec)
    assert doc["spec"]["n_frames"] == 60 and doc["spec"]["onboard_offset_ms"] == 37.5
    assert session.occlusion is not None
    assert doc["occlusion"] == dataclasses.asdict(session.occlusion)
    assert doc["camera"]["focal_px"] == pytest.approx(session.camera.spec.focal)


# ----------------------------------------------------------------------------- CLI


def test_cli_simulate_defaults_are_the_session_spec_defaults() -> None:
    from labeltools.cli.simulate import simulate

    spec = synth.SessionSpec()
    params = {p.name: p for p in simulate.params if isinstance(p, click.Option)}
    fields = [f.name for f in dataclasses.fields(synth.SessionSpec)]
    for name, p in params.items():
        if name in fields:
            assert p.default == getattr(spec, name), name
    # Every spec field a user can set from the command line is there (the rest are fixed).
    assert set(fields) - set(params) == {
        "occlude",
        "occluded_anchor",
        "occlusion_window",
        "supersample",
    }


def test_cli_simulate_writes_refuses_and_overwrites(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    args = [
        "simulate",
        "--out",
        str(out),
        "--frames",
        "8",
        "--width",
        "320",
        "--height",
        "240",
        "--seed",
        "2",
        "--onboard-offset-ms",
        "-12",
        "--no-occlusion",
    ]
    runner = CliRunner()
    res = runner.invoke(cli, args)
    assert res.exit_code == 0, res.output
    assert "Rendered 8 overhead frames" in res.output and "-12 ms" in res.output
    assert (out / "overhead.mp4").is_file() and (out / "session.json").is_file()
    assert json.loads((out / "session.json").read_text())["occlusion"] is None

    res = runner.invoke(cli, args)
    assert res.exit_code == 1
    assert res.output.startswith("error: ") and "already exists" in res.output
    assert "Traceback" not in res.output

    res = runner.invoke(cli, [*args, "--overwrite"])
    assert res.exit_code == 0, res.output

    moved = tmp_path / "moved"
    res = runner.invoke(
        cli,
        [
            *args[:2],
            str(moved),
            *args[3:],
            "--tilt",
            "20",
            "--camera-height",
            "1900",
            "--azimuth",
            "60",
        ],
    )
    assert res.exit_code == 0, res.output
    assert "camera 1900 mm high, tilt 20 deg, azimuth 60 deg" in res.output
    cam = json.loads((moved / "session.json").read_text())["camera"]
    assert (cam["tilt_deg"], cam["height_mm"], cam["azimuth_deg"]) == (20.0, 1900.0, 60.0)


def test_cli_simulate_help_and_usage_errors() -> None:
    runner = CliRunner()
    res = runner.invoke(cli, ["simulate", "--help"])
    assert res.exit_code == 0
    assert "Example:" in res.output and "labeltools simulate -o" in res.output
    res = runner.invoke(cli, ["simulate", "--out", "x", "--frames", "1"])
    assert res.exit_code == 2


def test_cli_simulate_bad_camera_placement(tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "bad"
    res = runner.invoke(cli, ["simulate", "--out", str(out), "--tilt", "70"])
    assert res.exit_code == 2 and "--tilt" in res.output and "0<=x<60" in res.output
    res = runner.invoke(
        cli, ["simulate", "--out", str(out), "--camera-height", "460", "--tilt", "0"]
    )
    assert res.exit_code == 2
    assert "deg wide lens to keep the arena in view" in res.output
    assert "--camera-height, --tilt, --azimuth" in res.output and "Traceback" not in res.output
    res = runner.invoke(cli, ["simulate", "--out", str(out), "--camera-height", "300"])
    assert res.exit_code == 2 and "at least 300 mm above the robot marker" in res.output
    assert not out.exists()


def test_simulate_help_does_not_import_cv2() -> None:
    code = (
        "import sys\n"
        "from click.testing import CliRunner\n"
        "from labeltools.cli import cli\n"
        "r = CliRunner().invoke(cli, ['simulate', '--help'])\n"
        "assert r.exit_code == 0, r.output\n"
        "assert 'cv2' not in sys.modules, 'cv2 imported'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
