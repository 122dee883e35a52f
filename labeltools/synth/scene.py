"""The synthetic table and its camera: arena layout, robot body, camera placement.

A Botball-like 1200 x 900 mm table with four 70 mm anchors (ids 0-3) and robot marker 7,
seen by an oblique pinhole camera (optionally with radial distortion) aimed at its centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray
from labeltools.arena import AnchorSpec, ArenaSpec, CameraSpec, RobotSpec
from labeltools.errors import ParameterError

#: Radial distortion (k1, k2) used by ``render_session(distort=True)``: mild barrel.
DEFAULT_DISTORTION = (-0.12, 0.03)

#: Widest horizontal field of view :func:`place_camera` accepts (a wide-angle lens).
MAX_FOV_DEG = 120.0
#: Default camera placement of :func:`render_session`.
CAMERA_HEIGHT = 1600.0
CAMERA_TILT_DEG = 28.0
CAMERA_AZIMUTH_DEG = 84.0

ARENA_WIDTH = 1200.0
ARENA_HEIGHT = 900.0
ANCHOR_SIZE = 70.0
ANCHOR_INSET = 80.0
ROBOT_ID = 7
ROBOT_MARKER_SIZE = 90.0
QUIET_CELLS = 1
"""White quiet zone around every marker, in marker cells."""

#: Robot body in the robot frame (x forward, y left), mm: a chamfered plate on a base.
ROBOT_PLATE = np.array(
    [[100, -60], [100, 60], [75, 85], [-75, 85], [-100, 60], [-100, -60], [-75, -85], [75, -85]],
    dtype=np.float64,
)
#: The nose triangle painted on the plate (shows the heading).
ROBOT_NOSE = np.array([[96, 0], [70, 22], [70, -22]], dtype=np.float64)
#: Radius of the robot body around its reference point, mm.
ROBOT_RADIUS = float(np.max(np.hypot(ROBOT_PLATE[:, 0], ROBOT_PLATE[:, 1])))


def default_arena(
    *, robot_height: float = 150.0, width: float = ARENA_WIDTH, height: float = ARENA_HEIGHT
) -> ArenaSpec:
    """The synthetic Botball-like table: four 70 mm anchors (ids 0-3) and robot marker 7."""
    i = ANCHOR_INSET
    anchors = (
        AnchorSpec(id=0, x=i, y=i, size=ANCHOR_SIZE),
        AnchorSpec(id=1, x=width - i, y=i, size=ANCHOR_SIZE),
        AnchorSpec(id=2, x=width - i, y=height - i, size=ANCHOR_SIZE),
        AnchorSpec(id=3, x=i, y=height - i, size=ANCHOR_SIZE),
    )
    robot = RobotSpec(id=ROBOT_ID, size=ROBOT_MARKER_SIZE, height=robot_height)
    return ArenaSpec(
        dictionary="DICT_4X4_50",
        units="mm",
        anchors=anchors,
        robot=robot,
        width=width,
        height=height,
    )


def arena_size(arena: ArenaSpec) -> tuple[float, float]:
    """Width and height of ``arena`` (mm), the synthetic table's where the file has none."""
    w = arena.width if arena.width is not None else ARENA_WIDTH
    h = arena.height if arena.height is not None else ARENA_HEIGHT
    return w, h


def printed_side(size: float) -> float:
    """Side of a printed marker of ``size`` with its quiet zone (6 cells across a 4x4 marker)."""
    return size * (1 + 2 * QUIET_CELLS / 6)


def marker_pose(robot: RobotSpec, x: float, y: float, yaw: float) -> tuple[float, float, float]:
    """Centre and heading ``(x, y, yaw)`` of the robot marker when the robot is at a pose.

    The inverse of the tracker's mapping: robot yaw = marker yaw + ``yaw_offset``, and the
    robot reference point is ``(offset_x, offset_y)`` in the marker frame.
    """
    m_yaw = yaw - robot.yaw_offset
    mc, ms = math.cos(m_yaw), math.sin(m_yaw)
    mx = x - (mc * robot.offset_x - ms * robot.offset_y)
    my = y - (ms * robot.offset_x + mc * robot.offset_y)
    return mx, my, m_yaw


@dataclass(frozen=True, eq=False)
class SynthCamera:
    """A calibrated camera placed in the world.

    ``rotation`` and ``translation`` map world to camera coordinates
    (``p_cam = R @ p_world + t``); the camera looks along +z, image x right, y down.
    """

    spec: CameraSpec
    rotation: FloatArray
    translation: FloatArray
    height: float
    tilt_deg: float
    azimuth_deg: float

    @property
    def position(self) -> FloatArray:
        """Camera centre in world coordinates."""
        return np.asarray(-self.rotation.T @ self.translation, dtype=np.float64)

    @property
    def rvec(self) -> FloatArray:
        """Rodrigues vector of ``rotation`` (as cv2.solvePnP returns it)."""
        import cv2

        r, _ = cv2.Rodrigues(self.rotation)
        return np.asarray(r, dtype=np.float64).ravel()

    @property
    def distortion(self) -> tuple[float, float]:
        """Radial coefficients (k1, k2)."""
        d = self.spec.dist_coeffs
        return float(d[0]), float(d[1])

    def project(self, points: npt.ArrayLike) -> FloatArray:
        """Image coordinates (N, 2) of world points (N, 3), with distortion (cv2.projectPoints)."""
        import cv2

        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        uv, _ = cv2.projectPoints(
            pts, self.rvec, self.translation, self.spec.camera_matrix, self.spec.dist_coeffs
        )
        return np.asarray(uv, dtype=np.float64).reshape(-1, 2)

    def plane_homography(self, z: float, camera_matrix: FloatArray | None = None) -> FloatArray:
        """Homography from world plane ``z`` (x, y, 1) to undistorted pixels."""
        k = self.spec.camera_matrix if camera_matrix is None else camera_matrix
        r = self.rotation
        m = np.column_stack([r[:, 0], r[:, 1], r[:, 2] * z + self.translation])
        return np.asarray(k @ m, dtype=np.float64)


def look_at_centre(
    w: float, h: float, camera_height: float, tilt_deg: float, azimuth_deg: float
) -> tuple[FloatArray, FloatArray]:
    """World-to-camera ``(rot, t)`` of a camera ``camera_height`` above the floor, looking
    along ``azimuth_deg`` and ``tilt_deg`` from vertical at the centre of a ``w`` x ``h``
    arena (its image x axis level with the floor)."""
    target = np.array([w / 2, h / 2, 0.0])
    az = math.radians(azimuth_deg)
    horiz = np.array([math.cos(az), math.sin(az), 0.0])
    pos = target - camera_height * math.tan(math.radians(tilt_deg)) * horiz
    pos[2] = camera_height
    z_c = (target - pos) / np.linalg.norm(target - pos)
    x_c = np.cross(horiz, [0.0, 0.0, 1.0])
    x_c /= np.linalg.norm(x_c)
    rot = np.stack([x_c, np.cross(z_c, x_c), z_c])
    return rot, -rot @ pos


def place_camera(
    arena: ArenaSpec,
    *,
    image_width: int = 1280,
    image_height: int = 720,
    camera_height: float = CAMERA_HEIGHT,
    tilt_deg: float = CAMERA_TILT_DEG,
    azimuth_deg: float = CAMERA_AZIMUTH_DEG,
    distortion: tuple[float, float] | None = None,
    robot_height: float | None = None,
    margin_px: float = 16.0,
) -> SynthCamera:
    """Place a camera ``camera_height`` above the floor, tilted toward the arena centre.

    The camera looks horizontally along ``azimuth_deg`` (from world +x; 90 looks along +y
    from the y = 0 side) and ``tilt_deg`` from vertical, so the arena centre is the image
    centre. The focal length is the largest that keeps the arena (at the floor and at the
    robot marker height) ``margin_px`` inside the image. ``distortion`` is (k1, k2).

    Raises:
        ParameterError: ``tilt_deg`` outside [0, 60), ``camera_height`` less than 300 mm
            above the robot marker, or a placement from which the arena would need a lens
            wider than :data:`MAX_FOV_DEG` (horizontally) to stay in view.
    """
    w, h = arena_size(arena)
    zr = arena.robot.height if robot_height is None else robot_height
    if not 0 <= tilt_deg < 60:
        raise ParameterError(
            f"camera tilt must be in [0, 60) degrees from vertical, got {tilt_deg}; "
            "at 60 degrees and more the far side of the arena is seen too obliquely"
        )
    if not math.isfinite(camera_height) or camera_height <= zr + 300:
        raise ParameterError(
            f"camera height {camera_height} mm must be at least 300 mm above the robot "
            f"marker ({zr:g} mm), i.e. more than {zr + 300:g} mm"
        )
    if not math.isfinite(azimuth_deg):
        raise ParameterError(
            f"camera azimuth must be a finite number of degrees, got {azimuth_deg}"
        )
    rot, t = look_at_centre(w, h, camera_height, tilt_deg, azimuth_deg)
    rim = 30.0
    xs, ys = np.array([-rim, w + rim]), np.array([-rim, h + rim])
    pts = np.array([[x, y, z] for x in xs for y in ys for z in (0.0, zr)])
    cam = pts @ rot.T + t
    where = (
        f"a camera {camera_height:g} mm above the floor, tilted {tilt_deg:g} deg at azimuth "
        f"{azimuth_deg:g} deg"
    )
    # The nearest arena corner must be well in front of the camera, not beside or behind it.
    if np.any(cam[:, 2] <= 0.05 * camera_height):
        raise ParameterError(
            f"{where} cannot see the whole arena; raise the camera or lower the tilt"
        )
    xn, yn = cam[:, 0] / cam[:, 2], cam[:, 1] / cam[:, 2]
    cx, cy = (image_width - 1) / 2.0, (image_height - 1) / 2.0
    f = min((cx - margin_px) / np.max(np.abs(xn)), (cy - margin_px) / np.max(np.abs(yn)))
    fov = 2.0 * math.degrees(math.atan(cx / f))
    if fov > MAX_FOV_DEG:
        raise ParameterError(
            f"{where} would need a {fov:.0f} deg wide lens to keep the arena in view (at "
            f"most {MAX_FOV_DEG:g} deg); raise the camera or lower the tilt"
        )
    k = np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])
    k1, k2 = distortion if distortion is not None else (0.0, 0.0)
    spec = CameraSpec(
        camera_matrix=k,
        dist_coeffs=np.array([k1, k2, 0.0, 0.0, 0.0]),
        image_width=image_width,
        image_height=image_height,
    )
    return SynthCamera(
        spec=spec,
        rotation=rot,
        translation=t,
        height=camera_height,
        tilt_deg=tilt_deg,
        azimuth_deg=azimuth_deg,
    )


def keep_out(arena: ArenaSpec, camera: SynthCamera) -> list[tuple[float, float, float]]:
    """Discs ``(x, y, radius)`` around anchors that keep the robot, as the camera sees it, off them.

    The raised robot top appears pushed away from the camera's nadir by
    ``d * h / (H - h)``; the disc grows by that parallax.
    """
    nadir = camera.position[:2]
    ratio = arena.robot.height / (camera.height - arena.robot.height)
    out = []
    for a in arena.anchors:
        half_diag = printed_side(a.size) / math.sqrt(2)
        shift = float(np.hypot(a.x - nadir[0], a.y - nadir[1])) * ratio
        radius = (ROBOT_RADIUS + half_diag + 30.0 + shift) / (1 - ratio)
        out.append((a.x, a.y, radius))
    return out
