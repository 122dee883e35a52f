"""Camera pose from the anchors, plane homographies, focal self-calibration.

World frame: the arena floor is z = 0, z up (the frame of every labeltools pose, see
docs/conventions.md). A pinhole camera with intrinsics ``K`` and pose ``(R, t)`` (world ->
camera: ``X_c = R X_w + t``) images the plane z = h through the homography::

    H_h = K [r1  r2  t + h r3]

where ``r1, r2, r3`` are the columns of ``R``. The robot's marker lies in the plane
z = height, so its corners must be mapped back through ``H_h``, not through the floor
homography ``H_0``: with an oblique camera and a 150 mm marker height the floor mapping
misplaces the robot by centimetres (the parallax grows with the tilt and with the
distance from the image centre). :func:`floor_homography` is kept as that naive baseline.

Without a camera file the focal length is estimated from the floor homography alone
(:func:`estimate_focal`), assuming square pixels, no skew and the principal point at the
image centre; lens distortion cannot be estimated that way and is taken as zero.

:func:`fit_plane_map` is what the tracker fits once per video: a :class:`PlaneMap` from
image pixels to the robot marker's plane, through the fitted camera or, when that is
exact and needs no focal length, a homography alone.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, TypedDict, Unpack

import numpy as np

from labeltools._records import resolved
from labeltools._typing import FloatArray
from labeltools.arena import ArenaSpec, CameraSpec
from labeltools.errors import TrackingError

__all__ = [
    "AnchorFit",
    "AnchorFitParams",
    "CameraModel",
    "FocalEstimate",
    "PlaneMap",
    "apply_homography",
    "estimate_focal",
    "fit_camera",
    "fit_camera_from_anchors",
    "fit_homography",
    "fit_plane_map",
    "floor_homography",
    "principal_point",
]


def _cv2() -> Any:
    import cv2

    return cv2


def principal_point(image_size: tuple[int, int]) -> tuple[float, float]:
    """The image centre ``((w - 1) / 2, (h - 1) / 2)`` in OpenCV pixel coordinates."""
    w, h = image_size
    return (w - 1) / 2.0, (h - 1) / 2.0


def apply_homography(h: FloatArray, pts: FloatArray) -> FloatArray:
    """Map (N, 2) points through a 3x3 homography."""
    p = np.asarray(pts, dtype=np.float64).reshape(-1, 2)
    q = np.column_stack([p, np.ones(len(p))]) @ np.asarray(h, dtype=np.float64).T
    return np.asarray(q[:, :2] / q[:, 2:3], dtype=np.float64)


def fit_homography(src: FloatArray, dst: FloatArray) -> FloatArray:
    """Least-squares homography (refined on reprojection error) mapping ``src`` to ``dst``.

    Raises:
        TrackingError: fewer than 4 points or a degenerate configuration.
    """
    cv2 = _cv2()
    s = np.asarray(src, dtype=np.float64).reshape(-1, 2)
    d = np.asarray(dst, dtype=np.float64).reshape(-1, 2)
    if len(s) < 4:
        raise TrackingError(f"a homography needs at least 4 points, got {len(s)}")
    h, _ = cv2.findHomography(s, d, 0)
    if h is None or not np.all(np.isfinite(h)):
        raise TrackingError("the anchor corners are degenerate (collinear?); check the arena file")
    return np.asarray(h / h[2, 2], dtype=np.float64)


def floor_homography(world_xy: FloatArray, image_px: FloatArray) -> FloatArray:
    """The naive image -> floor homography from anchor correspondences.

    This is the published method's map: exact for points on the floor, wrong for anything
    above it (kept for comparison, see :class:`~labeltools.tracking.TrackConfig`).
    """
    return fit_homography(image_px, world_xy)


@dataclass(frozen=True)
class FocalEstimate:
    """A focal length estimated from the floor homography."""

    focal_px: float
    tilt_deg: float
    """Angle between the optical axis and straight down."""
    algebraic_px: float
    """The closed-form estimate before the reprojection-error refinement."""


def _focal_closed_form(h: FloatArray, c: tuple[float, float], scale: float) -> float:
    """f from r1 . r2 = 0 and |r1| = |r2| with K = [[f, 0, cx], [0, f, cy], [0, 0, 1]].

    Returns the focal length in pixels, or NaN when the constraints have no real solution.
    """
    # Move the principal point to the origin and condition the pixel scale.
    t = np.array([[1.0 / scale, 0.0, -c[0] / scale], [0.0, 1.0 / scale, -c[1] / scale], [0, 0, 1]])
    g = t @ h
    g = g / np.linalg.norm(g[:, :2])
    (a1, a2), (b1, b2), (c1, c2) = g[0, :2], g[1, :2], g[2, :2]
    # With w = 1 / f'^2:  w (a1 a2 + b1 b2) + c1 c2 = 0  and
    #                     w (a1^2 + b1^2 - a2^2 - b2^2) + (c1^2 - c2^2) = 0.
    coef = np.array([a1 * a2 + b1 * b2, a1 * a1 + b1 * b1 - a2 * a2 - b2 * b2])
    rhs = -np.array([c1 * c2, c1 * c1 - c2 * c2])
    denom = float(coef @ coef)
    if denom <= 0:
        return math.nan
    w = float(coef @ rhs) / denom
    if not w > 0:
        return math.nan
    return scale / math.sqrt(w)


def estimate_focal(
    world_xy: FloatArray,
    image_px: FloatArray,
    image_size: tuple[int, int],
    *,
    min_tilt_deg: float = 10.0,
    source: str = "the video",
) -> FocalEstimate:
    """Estimate the focal length (px) from floor points seen by an undistorted camera.

    The principal point is fixed at the image centre, pixels are square and there is no
    skew. The closed-form solution of the two rotation constraints seeds a Levenberg-
    Marquardt refinement of focal length and pose on the reprojection error.

    Raises:
        TrackingError: the view is too close to straight down (tilt below
            ``min_tilt_deg``) for the focal length to be determined; pass a camera file
            or set the robot marker height to 0.
    """
    cv2 = _cv2()
    wxy = np.asarray(world_xy, dtype=np.float64).reshape(-1, 2)
    ipx = np.asarray(image_px, dtype=np.float64).reshape(-1, 2)
    c = principal_point(image_size)
    scale = float(max(image_size))
    h = fit_homography(wxy, ipx)
    f0 = _focal_closed_form(h, c, scale)
    hint = (
        "pass camera=CAM.yaml (a calibration of this camera) or set the robot marker "
        "height to 0 in the arena file"
    )
    if not math.isfinite(f0):
        raise TrackingError(
            f"cannot estimate the focal length from the anchors in {source}: the view is "
            f"(close to) straight down, so the floor homography does not determine it; {hint}"
        )
    k0 = np.array([[f0, 0.0, c[0]], [0.0, f0, c[1]], [0.0, 0.0, 1.0]])
    obj = np.column_stack([wxy, np.zeros(len(wxy))]).astype(np.float32)
    img = ipx.astype(np.float32)
    flags = (
        cv2.CALIB_USE_INTRINSIC_GUESS
        | cv2.CALIB_FIX_PRINCIPAL_POINT
        | cv2.CALIB_FIX_ASPECT_RATIO
        | cv2.CALIB_ZERO_TANGENT_DIST
        | cv2.CALIB_FIX_K1
        | cv2.CALIB_FIX_K2
        | cv2.CALIB_FIX_K3
    )
    f = f0
    try:
        _, k, _, rvecs, _ = cv2.calibrateCamera(
            [obj],
            [img],
            (int(image_size[0]), int(image_size[1])),
            k0.copy(),
            np.zeros(5),
            flags=flags,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
        )
        f_ref = float(k[0, 0])
        if math.isfinite(f_ref) and 0.5 * f0 < f_ref < 2.0 * f0:
            f = f_ref
            r = cv2.Rodrigues(rvecs[0])[0]
        else:
            r = None
    except cv2.error:
        r = None
    if r is None:
        k1 = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
        _, rvec, _ = cv2.solvePnP(obj, img, k1, np.zeros(5), flags=cv2.SOLVEPNP_IPPE)
        r = cv2.Rodrigues(rvec)[0]
    tilt = math.degrees(math.acos(min(1.0, abs(float(r[2, 2])))))
    if tilt < min_tilt_deg:
        raise TrackingError(
            f"cannot estimate the focal length from the anchors in {source}: the camera "
            f"looks {tilt:.1f} deg off straight down (at least {min_tilt_deg:g} deg is needed "
            f"to determine it); {hint}"
        )
    return FocalEstimate(focal_px=f, tilt_deg=tilt, algebraic_px=f0)


@dataclass(frozen=True)
class CameraModel:
    """A static camera: intrinsics, distortion and its pose over the arena."""

    camera_matrix: FloatArray
    dist_coeffs: FloatArray
    rvec: FloatArray
    tvec: FloatArray
    image_size: tuple[int, int]
    focal_estimated: bool = False
    reproj_err_px: float = math.nan
    """RMS reprojection error of the anchor corners used in the fit."""
    anchor_err_px: Mapping[int, float] = field(default_factory=dict)
    """RMS reprojection error per anchor id used in the fit."""
    dropped_anchors: tuple[int, ...] = ()

    @property
    def rotation(self) -> FloatArray:
        return np.asarray(_cv2().Rodrigues(self.rvec)[0], dtype=np.float64)

    @property
    def focal(self) -> float:
        return float(0.5 * (self.camera_matrix[0, 0] + self.camera_matrix[1, 1]))

    @property
    def tilt_deg(self) -> float:
        """Angle between the optical axis and straight down."""
        return math.degrees(math.acos(min(1.0, abs(float(self.rotation[2, 2])))))

    @property
    def position(self) -> FloatArray:
        """Camera centre in world coordinates."""
        return np.asarray(-self.rotation.T @ self.tvec.reshape(3), dtype=np.float64)

    def plane_matrix(self, height: float) -> FloatArray:
        """``[r1 r2 t + h r3]``: world (x, y, 1) on the plane z = h -> normalised camera."""
        r = self.rotation
        t = self.tvec.reshape(3)
        return np.column_stack([r[:, 0], r[:, 1], t + height * r[:, 2]])

    def homography(self, height: float) -> FloatArray:
        """``H_h = K [r1 r2 t + h r3]``, plane z = h -> undistorted pixels."""
        return np.asarray(self.camera_matrix @ self.plane_matrix(height), dtype=np.float64)

    def normalise(self, px: FloatArray) -> FloatArray:
        """Undistorted, normalised image coordinates (N, 2) of pixel points."""
        cv2 = _cv2()
        p = np.asarray(px, dtype=np.float64).reshape(-1, 1, 2)
        if not np.any(self.dist_coeffs):
            k = self.camera_matrix
            q = p.reshape(-1, 2)
            x = (q[:, 0] - k[0, 2] - k[0, 1] * (q[:, 1] - k[1, 2]) / k[1, 1]) / k[0, 0]
            y = (q[:, 1] - k[1, 2]) / k[1, 1]
            return np.column_stack([x, y])
        n = cv2.undistortPoints(
            p,
            self.camera_matrix,
            self.dist_coeffs,
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-10),
        )
        return np.asarray(n, dtype=np.float64).reshape(-1, 2)

    def image_to_plane(self, px: FloatArray, height: float) -> FloatArray:
        """World (x, y) on the plane z = ``height`` of (N, 2) pixel points."""
        m_inv = np.asarray(np.linalg.inv(self.plane_matrix(height)), dtype=np.float64)
        return apply_homography(m_inv, self.normalise(px))

    def plane_to_image(self, xy: FloatArray, height: float) -> FloatArray:
        """Pixel points (N, 2), distortion included, of world (x, y) on the plane z = h."""
        cv2 = _cv2()
        p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        obj = np.column_stack([p, np.full(len(p), float(height))])
        img, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.camera_matrix, self.dist_coeffs)
        return np.asarray(img, dtype=np.float64).reshape(-1, 2)

    def project(self, world: FloatArray) -> FloatArray:
        """Pixel points (N, 2) of world points (N, 3), distortion included."""
        cv2 = _cv2()
        obj = np.asarray(world, dtype=np.float64).reshape(-1, 3)
        img, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.camera_matrix, self.dist_coeffs)
        return np.asarray(img, dtype=np.float64).reshape(-1, 2)


def fit_camera(
    world: FloatArray,
    image_px: FloatArray,
    *,
    camera_matrix: FloatArray,
    dist_coeffs: FloatArray,
    image_size: tuple[int, int],
    focal_estimated: bool = False,
) -> CameraModel:
    """Camera pose from floor points (N, 3) and their pixels (N, 2): IPPE, then LM refinement."""
    cv2 = _cv2()
    obj = np.asarray(world, dtype=np.float64).reshape(-1, 3)
    img = np.asarray(image_px, dtype=np.float64).reshape(-1, 2)
    if len(obj) < 4:
        raise TrackingError(f"the camera pose needs at least 4 anchor corners, got {len(obj)}")
    k = np.asarray(camera_matrix, dtype=np.float64)
    d = np.asarray(dist_coeffs, dtype=np.float64).ravel()
    planar = bool(np.allclose(obj[:, 2], obj[0, 2]))
    method = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(obj, img, k, d, flags=method)
    if not ok:
        raise TrackingError("solvePnP failed on the anchor corners; check the arena file")
    rvec, tvec = cv2.solvePnPRefineLM(
        obj,
        img,
        k,
        d,
        rvec,
        tvec,
        (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12),
    )
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    err = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    model = CameraModel(
        camera_matrix=k,
        dist_coeffs=d,
        rvec=np.asarray(rvec, dtype=np.float64).reshape(3),
        tvec=np.asarray(tvec, dtype=np.float64).reshape(3),
        image_size=image_size,
        focal_estimated=focal_estimated,
        reproj_err_px=err,
    )
    # The world origin must be in front of the camera (IPPE can return the mirror pose).
    if float((model.rotation @ obj.mean(axis=0) + model.tvec)[2]) <= 0:
        raise TrackingError("the camera pose puts the anchors behind the camera; check the arena")
    return model


@dataclass(frozen=True)
class AnchorFit:
    """How the static camera is fitted to the anchors' corners (:func:`fit_camera_from_anchors`,
    :func:`fit_plane_map`)."""

    image_size: tuple[int, int]
    """(width, height) of the images in pixels."""
    camera: CameraSpec | None = None
    """The intrinsics and distortion; None: the focal length is estimated, no distortion."""
    min_tilt_deg: float = 10.0
    """Least camera tilt the focal length is estimated from (:func:`estimate_focal`)."""
    outlier_px: float = 3.0
    """An anchor reprojecting worse than this is tried left out."""
    rest_px: float | None = None
    """RMS the other anchors must fit within for one to be dropped; None: ``outlier_px / 2``."""
    source: str = "the video"
    """What the corners were seen in, for the messages."""


class AnchorFitParams(TypedDict, total=False):
    """The fields of :class:`AnchorFit`, as single keywords of the fits."""

    image_size: tuple[int, int]
    camera: CameraSpec | None
    min_tilt_deg: float
    outlier_px: float
    rest_px: float | None
    source: str


def fit_camera_from_anchors(
    observed: Mapping[int, FloatArray],
    arena: ArenaSpec,
    fit: AnchorFit | None = None,
    **overrides: Unpack[AnchorFitParams],
) -> CameraModel:
    """Fit the static camera to per-anchor (4, 2) pixel corners (e.g. medians over frames).

    ``fit`` (:class:`AnchorFit`) says how, or its fields as single keywords (``camera=None,
    image_size=(1280, 720)``), or both. Without ``camera`` the focal length is estimated
    first (:func:`estimate_focal`). When an anchor reprojects worse than ``outlier_px``, the
    fit is repeated without each anchor in turn; if leaving one out makes the rest fit (RMS
    within ``rest_px``, default ``outlier_px / 2``) while it stays off (by ``outlier_px``
    and ten times the rest's RMS), it is dropped (a misplaced anchor must not bend the
    camera pose). A camera that fits every anchor a little off (a wrong focal length,
    unmodelled distortion) fits three anchors better than four, but not ten times better
    than the one left out: no anchor is dropped then. This needs at least 4 anchors: with 3,
    any of them could be the wrong one.

    Raises:
        TrackingError: fewer than 2 anchors, or the focal length cannot be estimated.
    """
    how = resolved("fit_camera_from_anchors", AnchorFit, fit, overrides)
    outlier_px, rest_px = how.outlier_px, how.rest_px
    ids = _usable_ids(observed, arena, how.source)
    dropped: list[int] = []
    fit_to = functools.partial(_fit_ids, observed=observed, arena=arena, how=how)
    model, per = fit_to(ids)
    while len(ids) >= 4 and float(per.max()) > outlier_px:
        best: tuple[float, int, CameraModel, FloatArray] | None = None
        for k in range(len(ids)):
            rest = ids[:k] + ids[k + 1 :]
            try:
                m_k, per_k = fit_to(rest)
            except TrackingError:
                continue
            rms = float(np.sqrt(np.mean(per_k**2)))
            if best is None or rms < best[0]:
                best = (rms, k, m_k, per_k)
        if best is None or best[0] > (outlier_px / 2 if rest_px is None else rest_px):
            break
        rms, k, m_k, per_k = best
        left_out = m_k.project(_anchor_corners(arena, ids[k]))
        off = float(
            np.sqrt(
                np.mean(np.sum((left_out - np.asarray(observed[ids[k]]).reshape(4, 2)) ** 2, 1))
            )
        )
        if off <= max(outlier_px, 10.0 * rms):
            break
        dropped.append(ids.pop(k))
        model, per = m_k, per_k
    return dataclasses.replace(
        model,
        anchor_err_px={i: float(e) for i, e in zip(ids, per, strict=True)},
        dropped_anchors=tuple(dropped),
    )


def _usable_ids(observed: Mapping[int, FloatArray], arena: ArenaSpec, source: str) -> list[int]:
    """The ids of ``observed`` that are anchors of ``arena``, sorted; at least 2 of them."""
    ids = sorted(i for i in observed if arena.anchor(i) is not None)
    if len(ids) < 2:
        raise TrackingError(
            f"only {len(ids)} anchor(s) usable in {source} (need at least 2, 4 recommended); "
            "check that the anchors are in view and their ids match the arena file"
        )
    return ids


def _fit_ids(
    ids: list[int], *, observed: Mapping[int, FloatArray], arena: ArenaSpec, how: AnchorFit
) -> tuple[CameraModel, FloatArray]:
    """Fit to the anchors ``ids``; return the model and the RMS error (px) per anchor."""
    camera, image_size = how.camera, how.image_size
    world = np.concatenate([_anchor_corners(arena, i) for i in ids])
    px = np.concatenate([np.asarray(observed[i], dtype=np.float64).reshape(4, 2) for i in ids])
    if camera is not None:
        k = np.asarray(camera.camera_matrix, dtype=np.float64)
        d = np.asarray(camera.dist_coeffs, dtype=np.float64)
    else:
        est = estimate_focal(
            world[:, :2], px, image_size, min_tilt_deg=how.min_tilt_deg, source=how.source
        )
        c = principal_point(image_size)
        k = np.array([[est.focal_px, 0.0, c[0]], [0.0, est.focal_px, c[1]], [0.0, 0.0, 1.0]])
        d = np.zeros(5)
    model = fit_camera(
        world,
        px,
        camera_matrix=k,
        dist_coeffs=d,
        image_size=image_size,
        focal_estimated=camera is None,
    )
    proj = model.project(world).reshape(len(ids), 4, 2)
    per = np.sqrt(np.mean(np.sum((proj - px.reshape(len(ids), 4, 2)) ** 2, axis=2), axis=1))
    return model, np.asarray(per, dtype=np.float64)


def _anchor_corners(arena: ArenaSpec, marker_id: int) -> FloatArray:
    """World corners (4, 3) of the anchor ``marker_id`` (known to be in ``arena``)."""
    a = arena.anchor(marker_id)
    assert a is not None
    return a.corners()


@dataclass(frozen=True)
class PlaneMap:
    """How image points map to the robot marker's plane: a fitted camera, or a homography.

    The homography alone is used for the naive floor map, and when there is no camera file
    and the marker lies on the floor (then it is exact and needs no focal length).
    """

    camera: CameraModel | None
    img_to_plane: FloatArray | None
    """Undistorted pixels -> plane (x, y), when mapping by homography."""
    plane_h: float
    anchors_used: tuple[int, ...]
    dropped_anchors: tuple[int, ...]
    reproj_err_px: float
    anchor_img: Mapping[int, FloatArray]
    """Where each anchor's corners are in the image (for the ROI search)."""

    @property
    def focal(self) -> float:
        return self.camera.focal if self.camera is not None else math.nan

    @property
    def focal_estimated(self) -> bool:
        return self.camera.focal_estimated if self.camera is not None else False

    @property
    def tilt_deg(self) -> float:
        return self.camera.tilt_deg if self.camera is not None else math.nan

    def undistort(self, px: FloatArray) -> FloatArray:
        """Pixel points (N, 2) as an undistorted camera with the same K would see them."""
        p = np.asarray(px, dtype=np.float64).reshape(-1, 2)
        cam = self.camera
        if cam is None or not np.any(cam.dist_coeffs):
            return p
        n = cam.normalise(p)
        k = cam.camera_matrix
        return np.column_stack([k[0, 0] * n[:, 0] + k[0, 2], k[1, 1] * n[:, 1] + k[1, 2]])

    def distort(self, px: FloatArray) -> FloatArray:
        """The inverse of :meth:`undistort`."""
        cam = self.camera
        if cam is None or not np.any(cam.dist_coeffs):
            return px
        k = cam.camera_matrix
        n = np.column_stack(
            [(px[:, 0] - k[0, 2]) / k[0, 0], (px[:, 1] - k[1, 2]) / k[1, 1], np.ones(len(px))]
        )
        rot = CameraModel(k, cam.dist_coeffs, np.zeros(3), np.zeros(3), cam.image_size)
        return rot.project(n)

    def to_plane(self, px: FloatArray) -> FloatArray:
        """Plane (x, y) of pixel points (N, 2)."""
        if self.img_to_plane is not None:
            return apply_homography(self.img_to_plane, self.undistort(px))
        assert self.camera is not None
        return self.camera.image_to_plane(px, self.plane_h)

    def to_image(self, xy: FloatArray) -> FloatArray:
        """Pixel points (N, 2) of plane points."""
        if self.img_to_plane is not None:
            inv = np.asarray(np.linalg.inv(self.img_to_plane), dtype=np.float64)
            return self.distort(apply_homography(inv, xy))
        assert self.camera is not None
        return self.camera.plane_to_image(xy, self.plane_h)

    def describe(self, image_size: tuple[int, int]) -> dict[str, Any]:
        """The map as a dict of arrays (the tracking report's ``camera``)."""
        out: dict[str, Any] = {"image_size": list(image_size), "plane_height": self.plane_h}
        cam = self.camera
        if cam is not None:
            out.update(
                camera_matrix=cam.camera_matrix,
                dist_coeffs=cam.dist_coeffs,
                rvec=cam.rvec,
                tvec=cam.tvec,
                position=cam.position,
            )
        if self.img_to_plane is not None:
            out["image_to_plane_homography"] = self.img_to_plane
        return out


def fit_plane_map(
    medians: Mapping[int, FloatArray],
    arena: ArenaSpec,
    fit: AnchorFit | None = None,
    *,
    naive_floor: bool = False,
    need_camera: bool = False,
    **overrides: Unpack[AnchorFitParams],
) -> PlaneMap:
    """The map from pixels to the robot marker's plane, fitted to anchor corners (4, 2).

    ``fit`` and ``overrides`` say how the camera is fitted, as for
    :func:`fit_camera_from_anchors`. Without a ``camera`` in them, a marker on the floor (or
    ``naive_floor``) is mapped by the floor homography of the anchors (unless
    ``need_camera``: the marker height is to be measured); otherwise the camera is fitted
    and the marker mapped through the plane z = height (z = 0 with ``naive_floor``: the
    published method, for comparison).

    Raises:
        TrackingError: fewer than 2 anchors, degenerate corners, no focal length.
    """
    # Every robot marker on the floor: the floor homography maps them all.
    how = resolved("fit_plane_map", AnchorFit, fit, overrides)
    floor_only = all(r.height == 0.0 for r in arena.robots) and not need_camera
    if how.camera is None and (floor_only or naive_floor):
        ids = _usable_ids(medians, arena, how.source)
        world = np.concatenate([_anchor_corners(arena, i)[:, :2] for i in ids])
        px = np.concatenate([medians[i] for i in ids])
        w2i = fit_homography(world, px)
        proj = apply_homography(w2i, world)
        rms = float(np.sqrt(np.mean(np.sum((proj - px) ** 2, axis=1))))
        return PlaneMap(
            camera=None,
            img_to_plane=floor_homography(world, px),
            plane_h=0.0,
            anchors_used=tuple(ids),
            dropped_anchors=(),
            reproj_err_px=rms,
            anchor_img={i: proj[4 * k : 4 * k + 4] for k, i in enumerate(ids)},
        )
    model = fit_camera_from_anchors(medians, arena, how)
    used = tuple(sorted(model.anchor_err_px))
    h_floor = None
    if naive_floor:
        g0 = PlaneMap(model, None, 0.0, used, (), 0.0, {})
        world = np.concatenate([_anchor_corners(arena, i)[:, :2] for i in used])
        px = g0.undistort(np.concatenate([medians[i] for i in used]))
        h_floor = floor_homography(world, px)
    return PlaneMap(
        camera=model,
        img_to_plane=h_floor,
        plane_h=0.0 if naive_floor else arena.robot.height,
        anchors_used=used,
        dropped_anchors=model.dropped_anchors,
        reproj_err_px=model.reproj_err_px,
        anchor_img={i: model.project(_anchor_corners(arena, i)) for i in used},
    )
