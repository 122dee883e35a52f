"""Onboard images: a cheap forward view from the robot, written one PNG per onboard stamp."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labeltools._typing import FloatArray, IntArray, UInt8Array
from labeltools.arena import ArenaSpec
from labeltools.synth.scene import ARENA_HEIGHT, ARENA_WIDTH, arena_size

if TYPE_CHECKING:
    from labeltools.camera import OnboardCamera

__all__ = [
    "ONBOARD_CAMERA_Z",
    "ONBOARD_HEIGHT",
    "ONBOARD_HFOV_DEG",
    "ONBOARD_WIDTH",
    "onboard_view",
    "simulated_camera",
    "write_onboard",
]

#: Size of the onboard images, px.
ONBOARD_WIDTH = 160
ONBOARD_HEIGHT = 120
#: Horizontal field of view of the onboard camera, degrees.
ONBOARD_HFOV_DEG = 70.0
#: Height of the onboard camera's optical centre above the robot's origin, mm.
ONBOARD_CAMERA_Z = 110.0


def simulated_camera(
    width: int = ONBOARD_WIDTH, height: int = ONBOARD_HEIGHT, hfov_deg: float = ONBOARD_HFOV_DEG
) -> OnboardCamera:
    """The camera :func:`onboard_view` renders with: a pinhole (no distortion) looking along
    the robot's +x, ``ONBOARD_CAMERA_Z`` above its origin."""
    from labeltools.camera import Intrinsics, Mount, OnboardCamera

    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    intrinsics = Intrinsics(width, height, f, f, (width - 1) / 2.0, (height - 1) / 2.0)
    mount = Mount.from_ros_body((0.0, 0.0, ONBOARD_CAMERA_Z / 1000.0))
    return OnboardCamera(intrinsics, mount, {"intrinsics": "simulator", "mount": "simulator"})


def onboard_view(
    x: float,
    y: float,
    yaw: float,
    *,
    arena_width: float = ARENA_WIDTH,
    arena_height: float = ARENA_HEIGHT,
    width: int = ONBOARD_WIDTH,
    height: int = ONBOARD_HEIGHT,
    hfov_deg: float = ONBOARD_HFOV_DEG,
    rng: np.random.Generator | None = None,
) -> UInt8Array:
    """A cheap "forward view" (BGR) from the robot: ray-cast walls, each striped its own way.

    Each wall has its own colour and stripes along it, so images differ with position and
    heading. ``rng`` adds a little sensor noise.
    """
    f = (width / 2) / math.tan(math.radians(hfov_deg) / 2)
    cx, cy = (width - 1) / 2.0, (height - 1) / 2.0
    rel = -np.arctan((np.arange(width) - cx) / f)
    phi = yaw + rel
    dx, dy = np.cos(phi), np.sin(phi)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 1e-12, (arena_width - x) / dx, np.where(dx < -1e-12, -x / dx, np.inf))
        ty = np.where(dy > 1e-12, (arena_height - y) / dy, np.where(dy < -1e-12, -y / dy, np.inf))
    hit_x = tx < ty
    t = np.maximum(np.minimum(tx, ty), 1.0)
    along = np.where(hit_x, y + t * dy, x + t * dx)
    wall = np.where(hit_x, np.where(dx > 0, 1, 3), np.where(dy > 0, 2, 0))
    colours = np.array([[60, 60, 200], [60, 180, 60], [200, 90, 40], [40, 190, 210]], np.float32)
    stripe = 0.72 + 0.28 * ((np.floor(along / 90.0) + wall) % 2)
    ramp = 0.8 + 0.2 * (along / max(arena_width, arena_height))
    perp = t * np.cos(rel)
    shade = stripe * ramp * np.clip(1.2 - perp / 2500.0, 0.5, 1.0)
    wall_rgb = colours[wall] * shade[:, None].astype(np.float32)  # (width, 3)
    cam_z, wall_z = ONBOARD_CAMERA_Z, 300.0
    top = cy - f * (wall_z - cam_z) / perp
    bottom = cy + f * cam_z / perp
    rows = np.arange(height, dtype=np.float64)[:, None]
    depth = np.clip((rows - cy) / (height - cy), 0, 1)
    floor_rgb = (np.array([150, 160, 165], np.float32) * (0.6 + 0.4 * depth)).astype(np.float32)
    sky = np.array([225, 215, 205], np.float32)
    img = np.where(
        ((rows >= top) & (rows <= bottom))[..., None],
        wall_rgb[None],
        np.where((rows > bottom)[..., None], floor_rgb[:, None, :], sky),
    ).astype(np.float32)
    if rng is not None:
        img += rng.standard_normal(img.shape, dtype=np.float32) * 2.0
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def write_onboard(
    directory: Path,
    stamps: IntArray,
    poses: FloatArray,
    *,
    arena: ArenaSpec,
    rng: np.random.Generator,
) -> list[str]:
    """Write one onboard PNG per pose, named by its stamp; return session-relative paths."""
    import cv2

    directory.mkdir()
    w, h = arena_size(arena)
    names = []
    for stamp, (x, y, yaw) in zip(stamps, poses, strict=True):
        img = onboard_view(float(x), float(y), float(yaw), arena_width=w, arena_height=h, rng=rng)
        name = f"{int(stamp)}.png"
        if not cv2.imwrite(str(directory / name), img):
            raise OSError(f"cannot write {directory / name}")
        names.append(f"{directory.name}/{name}")
    return names
