"""The onboard camera of a dataset: its intrinsics and its mount on the robot.

A planar robot dataset (x, y, yaw) says where the robot was, not where its camera looked
from. :class:`OnboardCamera` adds what the exports to the visual-localisation ecosystem
need: :class:`Intrinsics` (the OpenCV pinhole model: size, focal lengths, principal point,
distortion) and :class:`Mount` (the camera's optical frame in the robot's body frame). The
card stores it as ``onboard_camera`` (docs/formats.md); :func:`camera_poses` turns a frames
table into camera-to-world rotations and camera centres.

Invariants (checked where the records are built):

* The camera frame is OpenCV's optical frame: x right, y down, z forward (the viewing
  direction). A ROS body-convention frame (REP 103: x forward, y left, z up) is turned into it
  with :data:`ROS_BODY_TO_OPTICAL` (:meth:`Mount.from_ros_body`).
* ``Mount.rotation`` is a w-first unit quaternion (qw >= 0) rotating camera coordinates into
  body coordinates; ``Mount.translation_m`` is the optical centre in the body frame, in metres
  whatever the dataset's units (scaled on use).
* Poses in a frames table are body-to-world. A dataset whose rows already are camera poses
  (Cambridge Landmarks, 7-Scenes) has the identity mount.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools._records import attrs
from labeltools._typing import FloatArray, PathLike, Units
from labeltools.errors import ConfigError, SchemaError

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CARD_KEY",
    "ROS_BODY_TO_OPTICAL",
    "Intrinsics",
    "Mount",
    "OnboardCamera",
    "camera_poses",
    "read_onboard_camera",
    "resolve_camera",
    "save_onboard_camera",
]

#: The card key of the onboard camera.
CARD_KEY = "onboard_camera"

#: Rotation (w-first) taking OpenCV optical coordinates (x right, y down, z forward) into a
#: REP 103 body-convention frame (x forward, y left, z up): optical z -> x, x -> -y, y -> -z.
ROS_BODY_TO_OPTICAL: tuple[float, float, float, float] = (0.5, -0.5, 0.5, -0.5)

_UNIT_SCALE: dict[str, float] = {"m": 1.0, "mm": 1000.0}


def _finite(values: Sequence[float], what: str) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ConfigError(f"onboard camera: {what} {list(out)} has a non-finite value")
    return out


@dataclass(frozen=True)
class Intrinsics:
    """OpenCV pinhole intrinsics of the onboard images (pixels; pixel centres at integers)."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple[float, ...] = ()
    """OpenCV order: k1, k2, p1, p2[, k3[, k4, k5, k6 ...]]; empty for none (all zeros are
    stored as empty)."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ConfigError(f"onboard camera: image size {self.width}x{self.height} is not > 0")
        _finite((self.fx, self.fy, self.cx, self.cy), "fx, fy, cx, cy")
        if self.fx <= 0 or self.fy <= 0:
            raise ConfigError(f"onboard camera: focal lengths fx={self.fx}, fy={self.fy} not > 0")
        dist = _finite(self.distortion, "distortion")
        # No distortion is one value: all-zero coefficients are stored as none.
        object.__setattr__(self, "distortion", dist if any(dist) else ())
        if len(self.distortion) not in (0, 4, 5, 8, 12, 14):
            raise ConfigError(
                f"onboard camera: {len(self.distortion)} distortion coefficients; OpenCV "
                "takes 4, 5, 8, 12 or 14"
            )

    @property
    def matrix(self) -> FloatArray:
        """The 3x3 camera matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def has_distortion(self) -> bool:
        return any(self.distortion)

    def to_json(self) -> dict[str, Any]:
        return {**attrs(self, "width height fx fy cx cy"), "distortion": list(self.distortion)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Intrinsics:
        return cls(
            width=int(d["width"]),
            height=int(d["height"]),
            fx=float(d["fx"]),
            fy=float(d["fy"]),
            cx=float(d["cx"]),
            cy=float(d["cy"]),
            distortion=tuple(float(v) for v in d.get("distortion", ())),
        )

    @classmethod
    def from_matrix(
        cls, k: Any, width: int, height: int, distortion: Sequence[float] = ()
    ) -> Intrinsics:
        """From a 3x3 camera matrix (skew is refused: no exporter target stores it)."""
        m = np.asarray(k, dtype=np.float64).reshape(3, 3)
        if abs(m[0, 1]) > 1e-9 * max(1.0, abs(m[0, 0])):
            raise ConfigError(f"onboard camera: camera matrix has skew {m[0, 1]}; expected 0")
        return cls(width, height, m[0, 0], m[1, 1], m[0, 2], m[1, 2], tuple(distortion))


def _unit_quaternion(q: Sequence[float], what: str) -> tuple[float, float, float, float]:
    arr = np.asarray(_finite(q, what), dtype=np.float64)
    if arr.shape != (4,):
        raise ConfigError(f"onboard camera: {what} needs 4 values (qw, qx, qy, qz)")
    n = float(np.linalg.norm(arr))
    if abs(n - 1.0) > 1e-6:
        raise ConfigError(f"onboard camera: {what} {arr.tolist()} is not a unit quaternion")
    arr = arr / n
    if arr[0] < 0:
        arr = -arr
    return (float(arr[0]), float(arr[1]), float(arr[2]), float(arr[3]))


@dataclass(frozen=True)
class Mount:
    """Where the camera sits on the robot: its optical frame in the robot's body frame."""

    translation_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Optical centre in the body frame, metres."""
    rotation: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)
    """w-first unit quaternion rotating optical-frame coordinates into body coordinates."""

    def __post_init__(self) -> None:
        t = _finite(self.translation_m, "mount translation")
        if len(t) != 3:
            raise ConfigError("onboard camera: mount translation needs 3 values (x, y, z)")
        object.__setattr__(self, "translation_m", t)
        object.__setattr__(self, "rotation", _unit_quaternion(self.rotation, "mount rotation"))

    @classmethod
    def identity(cls) -> Mount:
        """The rows are the camera's own poses (body frame = optical frame)."""
        return cls()

    @classmethod
    def from_ros_body(
        cls, translation_m: Sequence[float], rotation: Sequence[float] = (1.0, 0.0, 0.0, 0.0)
    ) -> Mount:
        """From a REP 103 camera frame (x forward) given by ``rotation`` in the body frame."""
        from labeltools.geometry import quat_multiply

        q = quat_multiply(np.asarray(rotation, np.float64), np.asarray(ROS_BODY_TO_OPTICAL))
        return cls(tuple(translation_m), tuple(float(v) for v in q))  # type: ignore[arg-type]

    @property
    def is_identity(self) -> bool:
        return self.translation_m == (0.0, 0.0, 0.0) and self.rotation == (1.0, 0.0, 0.0, 0.0)

    def to_json(self) -> dict[str, Any]:
        return {"translation_m": list(self.translation_m), "rotation": list(self.rotation)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Mount:
        return cls(tuple(d["translation_m"]), tuple(d["rotation"]))


@dataclass(frozen=True)
class OnboardCamera:
    """The onboard camera: intrinsics, mount, and where each came from."""

    intrinsics: Intrinsics | None = None
    mount: Mount | None = None
    source: Mapping[str, str] = field(default_factory=dict)
    """What gave each part, e.g. ``{"intrinsics": "/camera/camera_info", "mount": "tf ..."}``."""

    def to_json(self) -> dict[str, Any]:
        d: dict[str, Any] = {}
        if self.intrinsics is not None:
            d["intrinsics"] = self.intrinsics.to_json()
        if self.mount is not None:
            d["mount"] = self.mount.to_json()
        if self.source:
            d["source"] = dict(self.source)
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> OnboardCamera:
        try:
            return cls(
                intrinsics=Intrinsics.from_json(d["intrinsics"]) if d.get("intrinsics") else None,
                mount=Mount.from_json(d["mount"]) if d.get("mount") else None,
                source={str(k): str(v) for k, v in dict(d.get("source", {})).items()},
            )
        except (KeyError, TypeError, ValueError, ConfigError) as exc:
            raise SchemaError(f"card {CARD_KEY!r} is malformed: {exc}") from exc

    def merged(self, other: OnboardCamera) -> OnboardCamera:
        """This camera with every part ``other`` has replaced by ``other``'s."""
        return OnboardCamera(
            intrinsics=other.intrinsics or self.intrinsics,
            mount=other.mount or self.mount,
            source={**self.source, **other.source},
        )

    def describe(self, units: Units = "m") -> str:
        """One line: ``640x480 fx=525 fy=525 cx=319.5 cy=239.5, mount (0, 0, 0.11) m``."""
        parts = []
        k = self.intrinsics
        if k is not None:
            dist = ", distorted" if k.has_distortion else ""
            parts.append(
                f"{k.width}x{k.height} fx={k.fx:g} fy={k.fy:g} cx={k.cx:g} cy={k.cy:g}{dist}"
            )
        else:
            parts.append("no intrinsics")
        if self.mount is None:
            parts.append("no mount")
        elif self.mount.is_identity:
            parts.append("poses are the camera's own")
        else:
            t = ", ".join(f"{v:g}" for v in self.mount.translation_m)
            parts.append(f"mount ({t}) m")
        return ", ".join(parts)


def read_onboard_camera(path: PathLike) -> OnboardCamera:
    """Read ``--onboard-camera``: an OpenCV FileStorage camera file, plus an optional mount.

    The intrinsics are those of ``aruco-track --camera`` (``camera_matrix``,
    ``distortion_coefficients``, and ``image_width``/``image_height``, which are required
    here). The mount is optional: ``mount_translation_m`` (x, y, z of the optical centre in the
    robot body frame, metres) and either ``mount_rotation`` (w-first quaternion, optical frame
    into body) or ``mount_convention: ros`` with ``mount_rotation`` of a REP 103 camera frame.
    """
    import cv2

    from labeltools.arena import load_camera

    p = Path(path)
    spec = load_camera(p)
    if spec.image_width is None or spec.image_height is None:
        raise ConfigError(
            f"onboard camera file {p} has no image_width/image_height; add both (pixels)"
        )
    intr = Intrinsics.from_matrix(
        spec.camera_matrix, spec.image_width, spec.image_height, tuple(spec.dist_coeffs.tolist())
    )
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    try:
        t = _vector(fs.getNode("mount_translation_m"))
        q = _vector(fs.getNode("mount_rotation"))
        conv = fs.getNode("mount_convention")
        convention = conv.string() if not conv.empty() else "optical"
    finally:
        fs.release()
    mount = None
    if t is not None or q is not None:
        if t is None:
            raise ConfigError(
                f"onboard camera file {p}: mount_rotation without mount_translation_m"
            )
        rot = tuple(q) if q is not None else (1.0, 0.0, 0.0, 0.0)
        if convention not in ("optical", "ros"):
            raise ConfigError(
                f"onboard camera file {p}: mount_convention {convention!r} is not optical or ros"
            )
        try:
            mount = (
                Mount.from_ros_body(t, rot) if convention == "ros" else Mount(tuple(t), rot)  # type: ignore[arg-type]
            )
        except ConfigError as exc:
            raise ConfigError(f"onboard camera file {p}: {exc}") from exc
    return OnboardCamera(
        intr, mount, {"intrinsics": p.name, **({"mount": p.name} if mount else {})}
    )


def save_onboard_camera(camera: OnboardCamera, path: PathLike) -> None:
    """Write ``camera`` as the camera file :func:`read_onboard_camera` reads (mount optional)."""
    import cv2

    k = camera.intrinsics
    if k is None:
        raise ConfigError("an onboard camera file needs intrinsics; this camera has none")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        fs.write("image_width", k.width)
        fs.write("image_height", k.height)
        fs.write("camera_matrix", k.matrix)
        fs.write("distortion_coefficients", np.asarray(k.distortion or (0.0,) * 5).reshape(1, -1))
        if camera.mount is not None:
            fs.write("mount_translation_m", np.asarray(camera.mount.translation_m).reshape(1, 3))
            fs.write("mount_rotation", np.asarray(camera.mount.rotation).reshape(1, 4))
            fs.write("mount_convention", "optical")
    finally:
        fs.release()


def resolve_camera(
    camera: OnboardCamera | PathLike | None, inputs: dict[str, str], sources: list[PathLike]
) -> OnboardCamera | None:
    """``camera`` read when it is a camera file, whose fingerprint and path are recorded in
    ``inputs`` (as ``onboard_camera``) and ``sources`` (an output may not replace it)."""
    if camera is None or isinstance(camera, OnboardCamera):
        return camera
    from labeltools.card import fingerprint

    cam = read_onboard_camera(camera)
    inputs["onboard_camera"] = fingerprint(camera)
    sources.append(camera)
    return cam


def _vector(node: Any) -> list[float] | None:
    if node.empty():
        return None
    if node.isSeq():
        return [float(node.at(i).real()) for i in range(node.size())]
    mat = node.mat()
    return None if mat is None else [float(v) for v in np.asarray(mat).ravel()]


def camera_poses(
    frames: pd.DataFrame, camera: OnboardCamera | None, units: Units = "m"
) -> tuple[FloatArray, FloatArray]:
    """Camera-to-world rotations ``(n, 3, 3)`` and camera centres ``(n, 3)`` of every row.

    The body orientation is the row's quaternion (``qw..qz``) where all four are present,
    else a rotation by ``yaw`` about world z; the body position is ``x, y`` and ``z`` (0
    where absent). The mount then places the camera: ``R_wc = R_wb R_bc`` and
    ``c = p_b + R_wb t_bc`` (``t_bc`` scaled to the dataset's units).

    Raises:
        ConfigError: the camera has no mount (``camera`` is None or ``camera.mount`` is None).
    """
    from labeltools.geometry import quat_from_yaw, quat_to_matrix

    if camera is None or camera.mount is None:
        raise ConfigError(
            "the dataset's card has no onboard camera mount, so frames have no camera pose; "
            "give one with --onboard-camera (a camera file with mount_translation_m and "
            "mount_rotation) or extract with --camera-frame"
        )
    n = len(frames)
    yaw = frames["yaw"].to_numpy(np.float64)
    q = quat_from_yaw(yaw) if n else np.zeros((0, 4))
    if all(c in frames.columns for c in ("qw", "qx", "qy", "qz")):
        given = frames[["qw", "qx", "qy", "qz"]].to_numpy(np.float64)
        ok = np.isfinite(given).all(axis=1)
        q = np.where(ok[:, None], given, q)
    r_wb = quat_to_matrix(q) if n else np.zeros((0, 3, 3))
    z = frames["z"].to_numpy(np.float64) if "z" in frames.columns else np.zeros(n)
    pos = np.column_stack(
        [frames["x"].to_numpy(np.float64), frames["y"].to_numpy(np.float64), np.nan_to_num(z)]
    )
    mount = camera.mount
    if mount.is_identity:
        return r_wb, pos
    r_bc = quat_to_matrix(np.asarray(mount.rotation))
    t_bc = np.asarray(mount.translation_m) * _UNIT_SCALE[units]
    return r_wb @ r_bc, pos + r_wb @ t_bc
