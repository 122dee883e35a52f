"""The onboard camera of a recording: its mount from the TF tree, its intrinsics from
``CameraInfo``, for the card of ``bag-extract`` (see :mod:`labeltools.camera`).

* **Mount**: ``T_body<-camera`` looked up through the TF tree (any chain, static or
  dynamic). A dynamic chain must hold still: it is looked up at stamps across the time all
  its edges cover and refused when it moves by more than :data:`MOUNT_TOLERANCE_M` or
  :data:`MOUNT_TOLERANCE_DEG`. A frame whose name says ``optical`` is taken as an optical
  frame (z forward); any other as a REP 103 camera frame (x forward) and turned into the
  optical frame (``convention`` overrides the name).
* **Intrinsics**: the first ``sensor_msgs/CameraInfo`` message of ``info_topic`` (by
  default the ``camera_info`` topic beside the image topic, when the recording has one);
  the ``plumb_bob`` and ``rational_polynomial`` models are OpenCV's.
"""

from __future__ import annotations

import posixpath
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, Literal, TypeAlias

import numpy as np

from labeltools.bags.tftree import TransformRows, is_static_topic
from labeltools.bags.typedefs import TF, norm_frame
from labeltools.errors import BagError

if TYPE_CHECKING:
    from labeltools.bags.opening import Bag
    from labeltools.camera import Intrinsics, Mount, OnboardCamera

__all__ = [
    "CAMERA_INFO",
    "MOUNT_TOLERANCE_DEG",
    "MOUNT_TOLERANCE_M",
    "Convention",
    "bag_camera",
    "camera_info_topic",
    "read_intrinsics",
    "read_mount",
]

CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
#: A dynamic mount may move this little over the recording and still count as one mount.
MOUNT_TOLERANCE_M = 1e-3
MOUNT_TOLERANCE_DEG = 0.1
#: Stamps a dynamic mount is checked at.
_MOUNT_SAMPLES = 64
#: Distortion models whose coefficients are OpenCV's (k1, k2, p1, p2, k3[, k4, k5, k6]).
_OPENCV_MODELS = ("plumb_bob", "rational_polynomial", "")

Convention: TypeAlias = Literal["auto", "optical", "ros"]


def camera_info_topic(bag: Bag, image_topic: str) -> str | None:
    """The ``camera_info`` topic beside ``image_topic`` (``/cam/image_raw/compressed`` ->
    ``/cam/camera_info``), if the recording has one with the CameraInfo type."""
    base = image_topic.rstrip("/")
    if base.endswith("/compressed"):
        base = base[: -len("/compressed")]
    name = posixpath.join(posixpath.dirname(base) or "/", "camera_info")
    t = bag.topics.get(name)
    return name if t is not None and t.msgtype == CAMERA_INFO else None


def read_intrinsics(bag: Bag, topic: str) -> Intrinsics:
    """The intrinsics in the first CameraInfo message of ``topic``.

    Raises:
        BagError: no such topic, not CameraInfo, no message, a model OpenCV does not share
            (e.g. ``equidistant``), or a K that is not a pinhole camera matrix.
    """
    from labeltools.camera import Intrinsics
    from labeltools.errors import ConfigError

    t = bag.topic(topic, role="camera info topic")
    if t.msgtype != CAMERA_INFO:
        raise BagError(f"{bag.label}: {t.name} is {t.msgtype}, not {CAMERA_INFO}")
    msg = next((bag.deserialize(raw, t) for _, _, raw in bag.messages([t.name])), None)
    if msg is None:
        raise BagError(f"{bag.label}: {t.name} has no message; record the camera_info topic")
    k = _field(msg, "k", "K")
    d = [float(v) for v in _field(msg, "d", "D")]
    model = str(msg.distortion_model)
    if model not in _OPENCV_MODELS or (model == "" and any(d)):
        raise BagError(
            f"{bag.label}: {t.name} uses the {model!r} distortion model, which is not OpenCV's "
            "pinhole model; give the camera with --onboard-camera instead"
        )
    try:
        return Intrinsics.from_matrix(np.asarray(k, np.float64), int(msg.width), int(msg.height), d)
    except ConfigError as exc:
        raise BagError(f"{bag.label}: {t.name}: {exc}") from exc


def _field(msg: Any, ros2: str, ros1: str) -> Sequence[float]:
    values: Sequence[float] = getattr(msg, ros2) if hasattr(msg, ros2) else getattr(msg, ros1)
    return values


def read_mount(
    bag: Bag, body_frame: str, camera_frame: str, *, convention: Convention = "auto"
) -> tuple[Mount, str]:
    """The camera's mount on the body from the recording's TF tree, and how it was read.

    Raises:
        BagError: no TF, a frame not in the tree, a chain whose edges never overlap in
            time, or a mount that moves (beyond the tolerances).
    """
    from labeltools.camera import Mount
    from labeltools.tf import TfLookupError

    rows = TransformRows()
    tf_topics = [t.name for t in bag.topics.values() if t.msgtype == TF]
    if not tf_topics:
        raise BagError(f"{bag.label}: no /tf or /tf_static topic, so no camera mount")
    for name, _, raw in bag.scan(tf_topics):
        rows.add(bag.deserialize(raw, bag.topics[name]), static=is_static_topic(name))
    tree = rows.tree(bag.label)
    body, cam = norm_frame(body_frame), norm_frame(camera_frame)
    try:
        chain = tree.chain(body, cam)
    except TfLookupError as exc:
        raise BagError(f"{bag.label}: camera mount: {exc}") from exc
    dynamic = [s.edge for s in chain if not s.edge.static]
    if not dynamic:
        look = tree.lookup(body, cam, 0)
        how = "static"
    else:
        lo = max(e.start_ns for e in dynamic)
        hi = min(e.end_ns for e in dynamic)
        if lo > hi:
            raise BagError(
                f"{bag.label}: camera mount {body} -> {cam}: its dynamic edges never cover one "
                "time together"
            )
        stamps = np.linspace(lo, hi, _MOUNT_SAMPLES).round().astype(np.int64)
        look = tree.lookup(body, cam, stamps, max_gap_ns=None, missing="nan")
        _check_still(
            look.translation, look.quaternion, f"{bag.label}: camera mount {body} -> {cam}"
        )
        how = f"dynamic, still within {MOUNT_TOLERANCE_M * 1e3:g} mm / {MOUNT_TOLERANCE_DEG:g} deg"
    t = np.asarray(look.translation, np.float64).reshape(-1, 3)
    q = np.asarray(look.quaternion, np.float64).reshape(-1, 4)
    ok = np.isfinite(t).all(axis=1)
    trans = tuple(float(v) for v in np.median(t[ok], axis=0))
    quat = tuple(float(v) for v in q[ok][0])
    optical = "optical" in cam.lower() if convention == "auto" else convention == "optical"
    mount = Mount(trans, quat) if optical else Mount.from_ros_body(trans, quat)  # type: ignore[arg-type]
    frame = "optical frame" if optical else "REP 103 frame (x forward), turned to optical"
    return mount, f"tf {body} -> {cam} ({how}; {frame})"


def _check_still(t: Any, q: Any, what: str) -> None:
    t = np.asarray(t, np.float64)
    q = np.asarray(q, np.float64)
    ok = np.isfinite(t).all(axis=1)
    if not ok.any():
        raise BagError(f"{what}: no stamp where all its edges have transforms")
    t, q = t[ok], q[ok]
    moved = float(np.linalg.norm(t - t[0], axis=1).max())
    dots = np.clip(np.abs(q @ q[0]), 0.0, 1.0)
    turned = float(np.degrees(2 * np.arccos(dots)).max())
    if moved > MOUNT_TOLERANCE_M or turned > MOUNT_TOLERANCE_DEG:
        raise BagError(
            f"{what} moves during the recording ({moved * 1e3:.1f} mm, {turned:.2f} deg); a "
            "dataset holds one mount: give the camera with --onboard-camera"
        )


def bag_camera(
    bag: Bag,
    image_topic: str,
    *,
    camera_frame: str | None = None,
    body_frame: str = "base_link",
    info_topic: str | None = None,
    convention: Convention = "auto",
) -> OnboardCamera | None:
    """The onboard camera of ``bag``: the mount when ``camera_frame`` is given, the
    intrinsics from ``info_topic`` (default: :func:`camera_info_topic`); None when neither.
    """
    from labeltools.camera import OnboardCamera

    source: dict[str, str] = {}
    topic = info_topic or camera_info_topic(bag, image_topic)
    intrinsics = None
    if topic is not None:
        intrinsics = read_intrinsics(bag, topic)
        source["intrinsics"] = f"{topic} (CameraInfo)"
    mount = None
    if camera_frame is not None:
        mount, how = read_mount(bag, body_frame, camera_frame, convention=convention)
        source["mount"] = how
    if intrinsics is None and mount is None:
        return None
    return OnboardCamera(intrinsics, mount, source)
