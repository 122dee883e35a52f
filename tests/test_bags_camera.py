"""The onboard camera from a recording: the TF mount and CameraInfo, into bag-extract's card."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from labeltools.bags import open_bag
from labeltools.bags.camera import bag_camera, camera_info_topic, read_intrinsics, read_mount
from labeltools.camera import ROS_BODY_TO_OPTICAL
from labeltools.dataset import read_dataset
from labeltools.errors import BagError
from tests.conftest import SHARED_FIXTURES
from tests.factories.bags import SyntheticBag, make_bag, make_header, make_typestore
from tests.factories.cli import run_cli

NAV2 = SHARED_FIXTURES / "bags" / "evo" / "nav2_turtlebot.mcap"
K = [500.0, 0.0, 319.5, 0.0, 505.0, 239.5, 0.0, 0.0, 1.0]
D = [0.1, -0.2, 0.001, 0.002, 0.03]


def _with_camera(sb: SyntheticBag, out: Path, *, model: str = "plumb_bob") -> Path:
    """A copy of a ROS1 bag with /tf_static base_link -> camera_link ((0.2, 0, 0.3), no
    rotation) and one /camera/camera_info message."""
    from rosbags.rosbag1 import Reader, Writer

    ts = make_typestore(True)
    t = ts.types
    tr = t["geometry_msgs/msg/TransformStamped"](
        header=make_header(ts, 0, "base_link", ros1=True),
        child_frame_id="camera_link",
        transform=t["geometry_msgs/msg/Transform"](
            translation=t["geometry_msgs/msg/Vector3"](x=0.2, y=0.0, z=0.3),
            rotation=t["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        ),
    )
    tf_raw = bytes(
        ts.serialize_ros1(t["tf2_msgs/msg/TFMessage"](transforms=[tr]), "tf2_msgs/msg/TFMessage")
    )
    roi = t["sensor_msgs/msg/RegionOfInterest"](
        x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
    )
    info = t["sensor_msgs/msg/CameraInfo"](
        header=make_header(ts, 0, "camera", ros1=True),
        height=480, width=640, distortion_model=model, D=np.array(D), K=np.array(K),
        R=np.eye(3).ravel(), P=np.zeros(12), binning_x=0, binning_y=0, roi=roi,
    )  # fmt: skip
    info_raw = bytes(ts.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
    out.parent.mkdir(parents=True, exist_ok=True)
    with Reader(sb.path) as r, Writer(out) as w:
        conns = {c.id: w.add_connection(c.topic, c.msgtype, typestore=ts) for c in r.connections}
        st = w.add_connection("/tf_static", "tf2_msgs/msg/TFMessage", typestore=ts)
        ci = w.add_connection("/camera/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        w.write(st, int(r.start_time), tf_raw)
        w.write(ci, int(r.start_time), info_raw)
        for c, lg, data in r.messages():
            w.write(conns[c.id], lg, data)
    return out


@pytest.fixture
def camera_bag(tmp_path: Path) -> tuple[SyntheticBag, Path]:
    sb = make_bag(tmp_path / "in", pose_type="tf")
    return sb, _with_camera(sb, tmp_path / "cam" / "run1.bag")


def test_mount_and_intrinsics_from_the_recording(camera_bag: tuple[SyntheticBag, Path]) -> None:
    sb, path = camera_bag
    with open_bag(path) as bag:
        assert camera_info_topic(bag, sb.image_topic) == "/camera/camera_info"
        k = read_intrinsics(bag, "/camera/camera_info")
        mount, how = read_mount(bag, "base_link", "camera_link")
    assert (k.width, k.height, k.fx, k.fy, k.cx, k.cy) == (640, 480, 500.0, 505.0, 319.5, 239.5)
    assert k.distortion == tuple(D)
    assert mount.translation_m == (0.2, 0.0, 0.3)
    # camera_link is a REP 103 frame: turned into the optical frame.
    assert np.allclose(mount.rotation, ROS_BODY_TO_OPTICAL)
    assert "REP 103" in how and "static" in how


def test_unsupported_distortion_model_is_refused(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", pose_type="tf")
    path = _with_camera(sb, tmp_path / "cam" / "run1.bag", model="equidistant")
    with open_bag(path) as bag, pytest.raises(BagError, match="equidistant.*--onboard-camera"):
        read_intrinsics(bag, "/camera/camera_info")


def test_unknown_camera_frame_is_named(camera_bag: tuple[SyntheticBag, Path]) -> None:
    _, path = camera_bag
    with open_bag(path) as bag, pytest.raises(BagError, match="camera_lnk"):
        bag_camera(bag, "/camera/image_raw", camera_frame="camera_lnk")


def test_bag_extract_puts_the_camera_in_the_card(
    camera_bag: tuple[SyntheticBag, Path], tmp_path: Path
) -> None:
    sb, path = camera_bag
    out = tmp_path / "ds"
    code, _, err = run_cli(
        "bag-extract", str(path), "--image-topic", sb.image_topic, "--pose-topic", "/tf",
        "--tf-frames", "odom,base_link", "--mode", "interpolate", "--camera-frame",
        "camera_link", "-o", str(out),
    )  # fmt: skip
    assert code == 0, err
    cam = read_dataset(out).card.camera
    assert cam is not None and cam.intrinsics is not None and cam.mount is not None
    assert cam.intrinsics.fx == 500.0 and cam.mount.translation_m == (0.2, 0.0, 0.3)
    assert set(cam.source) == {"intrinsics", "mount"}
    # Without --camera-frame the CameraInfo beside the image topic still gives intrinsics.
    code, _, err = run_cli(
        "bag-extract", str(path), "--image-topic", sb.image_topic, "--pose-topic", "/tf",
        "--tf-frames", "odom,base_link", "--mode", "interpolate", "-o", str(tmp_path / "d2"),
    )  # fmt: skip
    assert code == 0, err
    cam2 = read_dataset(tmp_path / "d2").card.camera
    assert cam2 is not None and cam2.mount is None and cam2.intrinsics == cam.intrinsics


def test_bag_extract_refuses_a_missing_camera_frame_before_writing(
    camera_bag: tuple[SyntheticBag, Path], tmp_path: Path
) -> None:
    sb, path = camera_bag
    code, _, err = run_cli(
        "bag-extract", str(path), "--image-topic", sb.image_topic, "--pose-topic", "/tf",
        "--tf-frames", "odom,base_link", "--mode", "interpolate", "--camera-frame", "nope",
        "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 1 and err.count("error:") == 1 and "nope" in err
    assert not (tmp_path / "ds").exists()


@pytest.mark.skipif(not NAV2.exists(), reason=f"public fixture {NAV2} is absent")
def test_nav2_optical_frame_equals_the_converted_camera_frame() -> None:
    """The TurtleBot 4 URDF's optical frame is its REP 103 frame turned the standard way."""
    with open_bag(NAV2) as bag:
        optical, how_o = read_mount(bag, "base_link", "oakd_rgb_camera_optical_frame")
        body, how_b = read_mount(bag, "base_link", "oakd_rgb_camera_frame")
    assert "optical frame" in how_o and "REP 103" in how_b
    assert np.allclose(optical.rotation, body.rotation, atol=1e-12)
    assert np.allclose(optical.translation_m, body.translation_m, atol=1e-12)
    assert optical.translation_m[2] == pytest.approx(0.24353)
