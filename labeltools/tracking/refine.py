"""Joint refinement of the camera over the anchors and the robot marker's detections.

The anchors alone fix the camera pose, but on a plane they cannot tell a wrong focal
length or an unmodelled radial distortion from a slightly different pose: the fit is a
few tenths of a pixel off and the robot, a known-size square at a known height, lands
millimetres to centimetres off. :func:`refine_camera` adjusts focal length, k1 and the
pose together with one pose (x, y, yaw) per robot detection, on the reprojection error of
every anchor corner (time-averaged) and every robot-marker corner (scipy's
``least_squares``, with the Jacobian's sparsity: each detection depends on its own pose
and the camera only). The principal point stays at the camera file's (or the image
centre), the other distortion coefficients at the file's.

On correct inputs it costs a little (the robot corners are noisier than the anchors'
medians), so the tracker runs it as a check that warns, and uses it with
``refine_camera``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from labeltools._typing import FloatArray
from labeltools.arena import ArenaSpec
from labeltools.tracking.homography import CameraModel
from labeltools.tracking.kernels import marker_pose

__all__ = ["Refinement", "refine_camera"]

#: Robot detections the refinement uses at most (evenly spread over the segment).
MAX_DETECTIONS = 80


@dataclass(frozen=True)
class Refinement:
    """A refined camera and how much it changes."""

    camera: CameraModel
    focal_before: float
    k1_before: float
    anchor_rms_before: float
    anchor_rms_after: float
    robot_rms_before: float
    robot_rms_after: float
    shift_median: float
    """Median change of the robot marker's position, refined against fitted camera
    (arena units)."""
    n_detections: int

    @property
    def focal(self) -> float:
        return self.camera.focal

    @property
    def k1(self) -> float:
        return float(self.camera.dist_coeffs[0])

    def to_json(self) -> dict[str, Any]:
        return {
            "focal_px": self.focal,
            "k1": self.k1,
            "focal_before_px": self.focal_before,
            "k1_before": self.k1_before,
            "anchor_rms_px": [self.anchor_rms_before, self.anchor_rms_after],
            "robot_rms_px": [self.robot_rms_before, self.robot_rms_after],
            "shift_median": self.shift_median,
            "n_detections": self.n_detections,
        }


def _rodrigues(rvec: FloatArray) -> FloatArray:
    theta = float(np.linalg.norm(rvec))
    if theta < 1e-12:
        return np.eye(3)
    k = rvec / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.asarray(
        np.eye(3) + math.sin(theta) * kx + (1 - math.cos(theta)) * (kx @ kx), dtype=np.float64
    )


def _project(
    world: FloatArray, f: float, c: FloatArray, d: FloatArray, rvec: FloatArray, t: FloatArray
) -> FloatArray:
    """OpenCV's pinhole + (k1, k2, p1, p2, k3) projection of (N, 3) points, in numpy."""
    pc = world @ _rodrigues(rvec).T + t
    x, y = pc[:, 0] / pc[:, 2], pc[:, 1] / pc[:, 2]
    k1, k2, p1, p2, k3 = d
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.column_stack([f * xd + c[0], f * yd + c[1]])


def _square(poses: FloatArray, size: float, height: float) -> FloatArray:
    """World corners (n * 4, 3) of squares of side ``size`` at (x, y, yaw) on z = height."""
    h = size / 2.0
    local = np.array([[-h, h], [h, h], [h, -h], [-h, -h]])
    cy, sy = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    x = poses[:, None, 0] + local[None, :, 0] * cy[:, None] - local[None, :, 1] * sy[:, None]
    y = poses[:, None, 1] + local[None, :, 0] * sy[:, None] + local[None, :, 1] * cy[:, None]
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, float(height))])


def refine_camera(
    camera: CameraModel,
    anchors: Mapping[int, FloatArray],
    arena: ArenaSpec,
    robot_corners: FloatArray,
    *,
    height: float,
) -> Refinement | None:
    """Refine focal length, k1 and pose over anchor corners and robot detections.

    Args:
        camera: the camera fitted to the anchors (the starting point).
        anchors: per anchor id (used in the fit), its time-averaged (4, 2) corners.
        arena: the arena (anchor positions, the robot marker's side).
        robot_corners: detected robot-marker corners (n, 4, 2).
        height: the plane of the robot marker.

    Returns:
        The refinement, or None with fewer than 3 robot detections.
    """
    from scipy.optimize import least_squares
    from scipy.sparse import lil_matrix

    det = np.asarray(robot_corners, dtype=np.float64).reshape(-1, 4, 2)
    if len(det) < 3:
        return None
    if len(det) > MAX_DETECTIONS:
        det = det[np.linspace(0, len(det) - 1, MAX_DETECTIONS).round().astype(int)]
    ids = sorted(i for i in anchors if arena.anchor(i) is not None)
    a_world = np.concatenate([_anchor(arena, i) for i in ids])
    a_px = np.concatenate([np.asarray(anchors[i], dtype=np.float64).reshape(4, 2) for i in ids])
    size = arena.robot.size
    k = camera.camera_matrix
    c = np.array([k[0, 2], k[1, 2]])
    d0 = np.zeros(5)
    d0[: min(5, camera.dist_coeffs.size)] = camera.dist_coeffs.ravel()[:5]
    wc = camera.image_to_plane(det.reshape(-1, 2), height).reshape(-1, 4, 2)
    _, _, _, myaw, _ = marker_pose(wc, yaw_offset=0.0, offset_x=0.0, offset_y=0.0)
    poses0 = np.column_stack([wc.mean(axis=1), myaw])
    n = len(det)
    x0 = np.concatenate([[camera.focal, d0[0]], camera.rvec, camera.tvec, poses0.ravel()])
    scale = np.concatenate([[camera.focal * 0.01, 0.01], np.full(3, 1e-3)])
    scale = np.concatenate([scale, np.full(3, max(1.0, float(np.linalg.norm(camera.tvec))) * 1e-3)])
    scale = np.concatenate([scale, np.tile([size * 0.01, size * 0.01, 1e-2], n)])

    def unpack(p: FloatArray) -> tuple[float, FloatArray, FloatArray, FloatArray, FloatArray]:
        d = d0.copy()
        d[0] = p[1]
        return float(p[0]), d, p[2:5], p[5:8], p[8:].reshape(n, 3)

    def residuals(p: FloatArray) -> FloatArray:
        f, d, rv, t, poses = unpack(p)
        ra = _project(a_world, f, c, d, rv, t) - a_px
        rr = _project(_square(poses, size, height), f, c, d, rv, t) - det.reshape(-1, 2)
        return np.concatenate([ra.ravel(), rr.ravel()])

    n_a = a_px.size
    sparsity = lil_matrix((n_a + 8 * n, 8 + 3 * n), dtype=int)
    sparsity[:, :8] = 1
    for j in range(n):
        sparsity[n_a + 8 * j : n_a + 8 * j + 8, 8 + 3 * j : 8 + 3 * j + 3] = 1
    r0 = residuals(x0)
    sol = least_squares(
        residuals, x0, jac_sparsity=sparsity, x_scale=scale, method="trf", max_nfev=200
    )
    f, d, rv, t, _ = unpack(sol.x)
    kr = np.array([[f, 0.0, c[0]], [0.0, f, c[1]], [0.0, 0.0, 1.0]])
    refined = CameraModel(
        camera_matrix=kr,
        dist_coeffs=d,
        rvec=np.asarray(rv, dtype=np.float64),
        tvec=np.asarray(t, dtype=np.float64),
        image_size=camera.image_size,
        focal_estimated=camera.focal_estimated,
        reproj_err_px=_rms(sol.fun[:n_a]),
        anchor_err_px=camera.anchor_err_px,
        dropped_anchors=camera.dropped_anchors,
    )
    moved = refined.image_to_plane(det.reshape(-1, 2), height).reshape(-1, 4, 2).mean(axis=1)
    shift = np.hypot(*(moved - poses0[:, :2]).T)
    return Refinement(
        camera=refined,
        focal_before=camera.focal,
        k1_before=float(d0[0]),
        anchor_rms_before=_rms(r0[:n_a]),
        anchor_rms_after=_rms(sol.fun[:n_a]),
        robot_rms_before=_rms(r0[n_a:]),
        robot_rms_after=_rms(sol.fun[n_a:]),
        shift_median=float(np.median(shift)),
        n_detections=n,
    )


def _rms(r: FloatArray) -> float:
    """RMS point error of stacked (x, y) residuals."""
    return float(np.sqrt(np.mean(r.reshape(-1, 2) ** 2, axis=0).sum()))


def _anchor(arena: ArenaSpec, marker_id: int) -> FloatArray:
    a = arena.anchor(marker_id)
    assert a is not None
    return a.corners()
