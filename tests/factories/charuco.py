"""Rendered calibration views: a ChArUco board or a chessboard seen by a known camera.

The board is drawn flat (``CharucoBoard.generateImage``, or squares for a chessboard) at
``PX_PER_MM`` and warped into each view by ray casting: every output pixel (supersampled
``SUPERSAMPLE`` times per side) is undistorted through the camera's model (OpenCV's
fixed-point inverse, run to convergence), its ray meets the board plane, and the flat
image is sampled there; the supersampled view is then averaged down (``INTER_AREA``). The
undistorted rays depend only on the camera, so they are computed once per camera.

Example::

    cam = known_camera()
    views = render_views(cam, board_charuco(), poses=spread_poses(cam, n=20, seed=0))
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray, UInt8Array
from labeltools.arena import CameraSpec

F32Array = npt.NDArray[np.float32]

__all__ = [
    "BOARD_CHARUCO",
    "BOARD_CHESS",
    "Pose",
    "corner_poses",
    "known_camera",
    "render_views",
    "spread_poses",
    "write_views",
]

#: The ChArUco board of the tests: 7 x 5 squares of 40 mm, 30 mm markers.
BOARD_CHARUCO = "charuco:7x5:40:30:DICT_5X5_100"
#: A chessboard with 9 x 6 inner corners of 30 mm squares.
BOARD_CHESS = "chessboard:9x6:30"
PX_PER_MM = 6.0
SUPERSAMPLE = 2
MARGIN_PX = 60  # white around the flat board (a quiet zone for the detectors)
BACKGROUND = 110


def known_camera() -> CameraSpec:
    """800 x 600, a slightly anisotropic focal length, barrel distortion, small tangential."""
    k = np.array([[620.0, 0.0, 405.0], [0.0, 616.0, 296.0], [0.0, 0.0, 1.0]])
    dist = np.array([-0.21, 0.07, 0.0006, -0.0004, 0.0])
    return CameraSpec(k, dist, 800, 600)


@dataclass(frozen=True)
class Pose:
    """Board to camera: ``p_cam = R(rvec) @ p_board + tvec`` (board points in mm)."""

    rvec: FloatArray
    tvec: FloatArray


def _board_extent(board: str) -> tuple[float, float]:
    parts = board.split(":")
    cols, rows = (int(v) for v in parts[1].split("x"))
    square = float(parts[2])
    if parts[0] == "chessboard":
        cols, rows = cols + 1, rows + 1
    return cols * square, rows * square


def _rotation(rng: np.random.Generator, max_tilt_deg: float) -> FloatArray:
    ax, ay = np.radians(rng.uniform(-max_tilt_deg, max_tilt_deg, size=2))
    az = np.radians(rng.uniform(-25, 25))
    rx = cv2.Rodrigues(np.array([ax, 0.0, 0.0]))[0]
    ry = cv2.Rodrigues(np.array([0.0, ay, 0.0]))[0]
    rz = cv2.Rodrigues(np.array([0.0, 0.0, az]))[0]
    return np.asarray(rx @ ry @ rz, dtype=np.float64)


def _pose_at(
    cam: CameraSpec, board: str, rot: FloatArray, u: float, v: float, depth: float
) -> Pose:
    """The pose that puts the board's centre on pixel (u, v) (undistorted) at ``depth`` mm."""
    w, h = _board_extent(board)
    ray = np.linalg.solve(cam.camera_matrix, np.array([u, v, 1.0]))
    t = depth * ray - rot @ np.array([w / 2, h / 2, 0.0])
    return Pose(np.asarray(cv2.Rodrigues(rot)[0], dtype=np.float64).ravel(), t)


def _board_pixels(cam: CameraSpec, board: str, pose: Pose) -> FloatArray:
    w, h = _board_extent(board)
    xs, ys = np.meshgrid(np.linspace(0, w, 8), np.linspace(0, h, 6))
    pts = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)])
    uv, _ = cv2.projectPoints(pts, pose.rvec, pose.tvec, cam.camera_matrix, cam.dist_coeffs)
    return np.asarray(uv, dtype=np.float64).reshape(-1, 2)


def spread_poses(
    cam: CameraSpec,
    *,
    n: int,
    seed: int,
    board: str = BOARD_CHARUCO,
    max_tilt_deg: float = 40.0,
    depth: tuple[float, float] = (420.0, 650.0),
) -> list[Pose]:
    """``n`` poses whose board lies wholly in the image, spread over all of it."""
    assert cam.image_width is not None and cam.image_height is not None
    w, h = cam.image_width, cam.image_height
    rng = np.random.default_rng(seed)
    poses: list[Pose] = []
    # Cycle the board's centre through a 3 x 3 grid of the image, jittered.
    targets = [(fx, fy) for fy in (0.28, 0.5, 0.72) for fx in (0.25, 0.5, 0.75)]
    while len(poses) < n:
        fx, fy = targets[len(poses) % len(targets)]
        u = w * (fx + rng.uniform(-0.06, 0.06))
        v = h * (fy + rng.uniform(-0.06, 0.06))
        pose = _pose_at(cam, board, _rotation(rng, max_tilt_deg), u, v, rng.uniform(*depth))
        uv = _board_pixels(cam, board, pose)
        inside = (uv[:, 0] > 4) & (uv[:, 0] < w - 5) & (uv[:, 1] > 4) & (uv[:, 1] < h - 5)
        if inside.all() and pose.tvec[2] > 0:
            poses.append(pose)
    return poses


def corner_poses(cam: CameraSpec, *, n: int, seed: int, board: str = BOARD_CHARUCO) -> list[Pose]:
    """``n`` poses that keep the board in the top-left quarter of the image only."""
    assert cam.image_width is not None and cam.image_height is not None
    w, h = cam.image_width, cam.image_height
    rng = np.random.default_rng(seed)
    poses: list[Pose] = []
    while len(poses) < n:
        u, v = w * rng.uniform(0.17, 0.24), h * rng.uniform(0.18, 0.26)
        pose = _pose_at(cam, board, _rotation(rng, 30.0), u, v, rng.uniform(1000.0, 1150.0))
        uv = _board_pixels(cam, board, pose)
        if (uv[:, 0] > 4).all() and (uv[:, 1] > 4).all() and (uv < [w / 2, h / 2]).all():
            poses.append(pose)
    return poses


def _flat_board(board: str) -> UInt8Array:
    """The board drawn flat at PX_PER_MM with a MARGIN_PX white border (grey, uint8)."""
    w_mm, h_mm = _board_extent(board)
    size = (round(w_mm * PX_PER_MM) + 2 * MARGIN_PX, round(h_mm * PX_PER_MM) + 2 * MARGIN_PX)
    parts = board.split(":")
    if parts[0] == "charuco":
        cols, rows = (int(v) for v in parts[1].split("x"))
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, parts[4]))
        b = cv2.aruco.CharucoBoard((cols, rows), float(parts[2]), float(parts[3]), d)
        return np.asarray(b.generateImage(size, marginSize=MARGIN_PX), dtype=np.uint8)
    img = np.full((size[1], size[0]), 255, dtype=np.uint8)
    square = round(float(parts[2]) * PX_PER_MM)
    cols, rows = (int(v) + 1 for v in parts[1].split("x"))
    for r in range(rows):
        for c in range(cols):
            if (r + c) % 2 == 0:
                y0, x0 = MARGIN_PX + r * square, MARGIN_PX + c * square
                img[y0 : y0 + square, x0 : x0 + square] = 0
    return img


def _undistort(k: FloatArray, dist: FloatArray, uv: FloatArray) -> FloatArray:
    """Normalised undistorted (x, y) of distorted pixels ``uv`` (N, 2): OpenCV's fixed-point
    iteration for k1, k2, p1, p2, k3, run to convergence."""
    k1, k2, p1, p2, k3 = (float(v) for v in dist[:5])
    xd = (uv[:, 0] - k[0, 2]) / k[0, 0]
    yd = (uv[:, 1] - k[1, 2]) / k[1, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(40):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
        dy = p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
        x, y = (xd - dx) / radial, (yd - dy) / radial
    return np.column_stack([x, y])


#: Output pixels between the exactly undistorted samples of :func:`_rays`.
RAY_STEP = 2


@functools.cache
def _rays(key: tuple[float, ...], w: int, h: int) -> tuple[F32Array, F32Array]:
    """Undistorted normalised (x, y) of every supersampled output pixel, as two planes.

    Exact every RAY_STEP output pixels (one sample beyond each edge too), bilinear in
    between, at the supersampled pixel centres ``(i + 0.5) / s - 0.5``. The model is
    smooth, so interpolation moves a ray by about 0.001 px.
    """
    k = np.array(key[:9]).reshape(3, 3)
    dist = np.array(key[9:])
    n, s = RAY_STEP, SUPERSAMPLE
    off = (n - 1) / 2 - n  # output coordinate of coarse sample 0
    us = off + n * np.arange(w // n + 3)
    vs = off + n * np.arange(h // n + 3)
    uu, vv = np.meshgrid(us, vs)
    xy = _undistort(k, dist, np.column_stack([uu.ravel(), vv.ravel()]))

    def where(size: int) -> tuple[npt.NDArray[np.intp], FloatArray]:
        c = ((np.arange(size * s) + 0.5) / s - 0.5 - off) / n
        i0 = np.floor(c).astype(np.intp)
        return i0, c - i0

    j0, f = where(w)
    i0, g = where(h)
    out = []
    for plane in (xy[:, 0].reshape(len(vs), len(us)), xy[:, 1].reshape(len(vs), len(us))):
        top = plane[i0][:, j0] * (1 - f) + plane[i0][:, j0 + 1] * f
        bottom = plane[i0 + 1][:, j0] * (1 - f) + plane[i0 + 1][:, j0 + 1] * f
        v = (top * (1 - g)[:, None] + bottom * g[:, None]).astype(np.float32)
        v.setflags(write=False)
        out.append(v)
    return out[0], out[1]


def render_view(
    cam: CameraSpec,
    board: str,
    pose: Pose,
    *,
    noise: float = 1.5,
    rng: np.random.Generator | None = None,
) -> UInt8Array:
    """One grey view of ``board`` at ``pose`` through ``cam`` (distortion included)."""
    assert cam.image_width is not None and cam.image_height is not None
    w, h = cam.image_width, cam.image_height
    key = (*cam.camera_matrix.ravel().tolist(), *cam.dist_coeffs.ravel().tolist())
    x, y = _rays(tuple(key), w, h)
    rot = cv2.Rodrigues(pose.rvec)[0]
    # Normalised image plane -> board pixels of the flat image: one homography.
    to_px = np.array(
        [[PX_PER_MM, 0.0, MARGIN_PX - 0.5], [0.0, PX_PER_MM, MARGIN_PX - 0.5], [0.0, 0.0, 1.0]]
    )
    g = to_px @ np.linalg.inv(np.column_stack([rot[:, 0], rot[:, 1], pose.tvec]))
    g = g.astype(np.float32)
    den = g[2, 0] * x + g[2, 1] * y + g[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        mx = (g[0, 0] * x + g[0, 1] * y + g[0, 2]) / den
        my = (g[1, 0] * x + g[1, 1] * y + g[1, 2]) / den
    behind = ~(den > 0)
    mx[behind] = -1e6
    my[behind] = -1e6
    hi = cv2.remap(
        _flat_board(board),
        mx,
        my,
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=BACKGROUND,
    )
    img = cv2.resize(hi, (w, h), interpolation=cv2.INTER_AREA).astype(np.float64)
    img = 30.0 + img * (200.0 / 255.0)  # not pure black and white, as a print is not
    if noise > 0:
        gen = rng if rng is not None else np.random.default_rng(0)
        img += gen.normal(0.0, noise, img.shape)
    return np.asarray(np.clip(np.rint(img), 0, 255), dtype=np.uint8)


def render_views(
    cam: CameraSpec, board: str, poses: list[Pose], *, seed: int = 0
) -> list[UInt8Array]:
    rng = np.random.default_rng(seed)
    return [render_view(cam, board, p, rng=rng) for p in poses]


def write_views(folder: Path, images: list[UInt8Array], *, prefix: str = "view") -> Path:
    """Write ``images`` as PNG files ``prefix-00.png``, ... into ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, img in enumerate(images):
        cv2.imwrite(str(folder / f"{prefix}-{i:02d}.png"), img)
    return folder
