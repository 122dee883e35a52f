"""Plane homographies, camera fit from anchors, focal self-calibration."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeltools.arena import AnchorSpec, ArenaSpec, CameraSpec, RobotSpec
from labeltools.errors import TrackingError
from labeltools.tracking.homography import (
    AnchorFit,
    CameraModel,
    apply_homography,
    estimate_focal,
    fit_camera_from_anchors,
    fit_plane_map,
    floor_homography,
)
from tests.test_tracking_render import look_at

SIZE = (1280, 720)


def _camera(
    eye: tuple[float, float, float] = (600.0, -500.0, 1600.0),
    focal: float = 1000.0,
    dist: tuple[float, ...] = (0.0,) * 5,
) -> tuple[CameraModel, np.ndarray, np.ndarray]:
    k = np.array([[focal, 0, (SIZE[0] - 1) / 2], [0, focal, (SIZE[1] - 1) / 2], [0, 0, 1.0]])
    r, t = look_at(np.array(eye), np.array([600.0, 450.0, 0.0]))
    model = CameraModel(k, np.asarray(dist, float), cv2.Rodrigues(r)[0].ravel(), t, SIZE)
    return model, r, t


def _arena() -> ArenaSpec:
    pos = [(80.0, 80.0), (1120.0, 80.0), (1120.0, 820.0), (80.0, 820.0)]
    anchors = tuple(AnchorSpec(i, x, y, 70.0) for i, (x, y) in enumerate(pos))
    return ArenaSpec("DICT_4X4_50", "mm", anchors, RobotSpec(7, 90.0, 150.0), 1200, 900)


@pytest.mark.parametrize("dist", [(0.0,) * 5, (-0.12, 0.03, 0.0, 0.0, 0.0)])
@given(
    x=st.floats(100, 1100),
    y=st.floats(100, 800),
    h=st.floats(0, 400),
)
def test_image_to_plane_inverts_projection(
    dist: tuple[float, ...], x: float, y: float, h: float
) -> None:
    model, _, _ = _camera(dist=dist)
    px = model.project(np.array([[x, y, h]]))
    np.testing.assert_allclose(model.image_to_plane(px, h), [[x, y]], atol=1e-6)
    np.testing.assert_allclose(model.plane_to_image(np.array([[x, y]]), h), px, atol=1e-6)


def test_plane_homography_is_k_r1_r2_t_plus_h_r3() -> None:
    model, r, t = _camera()
    h = 150.0
    expected = model.camera_matrix @ np.column_stack([r[:, 0], r[:, 1], t + h * r[:, 2]])
    np.testing.assert_allclose(model.homography(h), expected, atol=1e-9)
    world = np.array([[300.0, 200.0, h], [900.0, 700.0, h]])
    np.testing.assert_allclose(
        apply_homography(model.homography(h), world[:, :2]), model.project(world), atol=1e-8
    )
    assert model.tilt_deg == pytest.approx(math.degrees(math.atan2(950.0, 1600.0)), abs=1e-6)
    np.testing.assert_allclose(model.position, [600.0, -500.0, 1600.0], atol=1e-8)


def test_floor_homography_is_exact_on_the_floor_and_wrong_above_it() -> None:
    model, _, _ = _camera()
    world = np.concatenate([a.corners() for a in _arena().anchors])
    hf = floor_homography(world[:, :2], model.project(world))
    p = np.array([[400.0, 600.0, 0.0], [400.0, 600.0, 150.0]])
    mapped = apply_homography(hf, model.project(p))
    np.testing.assert_allclose(mapped[0], p[0, :2], atol=1e-6)
    # Parallax: a point 150 mm up appears pushed away from the camera's nadir.
    cam = model.position
    shift = np.hypot(*(p[1, :2] - cam[:2])) * 150.0 / (cam[2] - 150.0)
    assert np.hypot(*(mapped[1] - p[1, :2])) == pytest.approx(shift, rel=1e-6)


def _anchor_obs(model: CameraModel, arena: ArenaSpec, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    return {
        a.id: model.project(a.corners()) + rng.normal(0, noise, (4, 2))
        if noise
        else model.project(a.corners())
        for a in arena.anchors
    }


@pytest.mark.parametrize("eye", [(600.0, -500.0, 1600.0), (1500.0, 100.0, 1400.0)])
def test_focal_self_calibration(eye: tuple[float, float, float]) -> None:
    model, _, _ = _camera(eye=eye, focal=1100.0)
    arena = _arena()
    obs = _anchor_obs(model, arena)
    world = np.concatenate([a.corners()[:, :2] for a in arena.anchors])
    px = np.concatenate([obs[a.id] for a in arena.anchors])
    est = estimate_focal(world, px, SIZE)
    assert est.focal_px == pytest.approx(1100.0, rel=1e-6)
    assert est.algebraic_px == pytest.approx(1100.0, rel=1e-6)
    assert est.tilt_deg == pytest.approx(model.tilt_deg, abs=1e-3)
    noisy = _anchor_obs(model, arena, noise=0.1, seed=3)
    fitted = fit_camera_from_anchors(noisy, arena, camera=None, image_size=SIZE)
    assert fitted.focal_estimated
    assert fitted.focal == pytest.approx(1100.0, rel=0.03)
    p = np.array([[500.0, 500.0, 150.0]])
    err = np.hypot(*(fitted.image_to_plane(model.project(p), 150.0)[0] - p[0, :2]))
    assert err < 3.0


@pytest.mark.parametrize("eye", [(600.0, 450.0, 1800.0), (650.0, 380.0, 1800.0)])
def test_straight_down_view_refuses_self_calibration(eye: tuple[float, float, float]) -> None:
    model, _, _ = _camera(eye=eye)
    assert model.tilt_deg < 5
    obs = _anchor_obs(model, _arena(), noise=0.05)
    with pytest.raises(TrackingError, match="straight down.*camera=CAM.yaml"):
        fit_camera_from_anchors(obs, _arena(), camera=None, image_size=SIZE)
    # With a camera file the same view is fine.
    spec = CameraSpec(model.camera_matrix, model.dist_coeffs)
    fitted = fit_camera_from_anchors(obs, _arena(), camera=spec, image_size=SIZE)
    assert fitted.reproj_err_px < 0.2


def test_a_misplaced_anchor_is_left_out_of_the_camera_fit() -> None:
    model, _, _ = _camera()
    arena = _arena()
    obs = _anchor_obs(model, arena, noise=0.05)
    moved = AnchorSpec(2, 1120.0 - 40.0, 820.0, 70.0)  # the file says x = 1080: wrong
    bad = ArenaSpec(
        arena.dictionary, arena.units, (*arena.anchors[:2], moved, arena.anchors[3]), arena.robot
    )
    spec = CameraSpec(model.camera_matrix, model.dist_coeffs)
    fitted = fit_camera_from_anchors(obs, bad, camera=spec, image_size=SIZE)
    assert fitted.dropped_anchors == (2,)
    assert sorted(fitted.anchor_err_px) == [0, 1, 3]
    assert fitted.reproj_err_px < 0.2


def test_the_fit_record_and_single_keywords_agree() -> None:
    model, _, _ = _camera()
    arena = _arena()
    obs = _anchor_obs(model, arena, noise=0.05)
    moved = AnchorSpec(2, 1120.0 - 40.0, 820.0, 70.0)
    bad = ArenaSpec(
        arena.dictionary, arena.units, (*arena.anchors[:2], moved, arena.anchors[3]), arena.robot
    )
    spec = CameraSpec(model.camera_matrix, model.dist_coeffs)
    how = AnchorFit(image_size=SIZE, camera=spec)
    by_keyword = fit_camera_from_anchors(obs, bad, camera=spec, image_size=SIZE)
    by_record = fit_camera_from_anchors(obs, bad, how)
    assert by_record.dropped_anchors == by_keyword.dropped_anchors == (2,)
    np.testing.assert_array_equal(by_record.tvec, by_keyword.tvec)
    # A keyword replaces the record's field: with no tolerance for the rest, none is dropped.
    assert fit_camera_from_anchors(obs, bad, how, rest_px=0.0).dropped_anchors == ()
    # The plane map fits the same camera from the same record.
    plane = fit_plane_map(obs, bad, how)
    assert plane.camera is not None and plane.dropped_anchors == (2,)
    np.testing.assert_array_equal(plane.camera.tvec, by_record.tvec)
    with pytest.raises(TypeError, match="image_size"):
        fit_camera_from_anchors(obs, bad, camera=spec)  # no image size: nothing to fit in


def test_too_few_anchors() -> None:
    model, _, _ = _camera()
    arena = _arena()
    obs = {0: model.project(arena.anchors[0].corners())}
    spec = CameraSpec(model.camera_matrix, model.dist_coeffs)
    with pytest.raises(TrackingError, match="only 1 anchor"):
        fit_camera_from_anchors(obs, arena, camera=spec, image_size=SIZE)
