"""labeltools.bags: real fixtures, synthetic round trips, image decoding, bad input."""

from __future__ import annotations

import hashlib
import os
import shutil
import struct
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest

from labeltools import bags
from labeltools.bags import (
    bag_info,
    decode_image,
    extract,
    hints,
    match_pairs,
    matching,
    open_bag,
    poses,
    read_poses,
)
from labeltools.dataset import read_dataset
from labeltools.errors import BagError, ParameterError
from labeltools.geometry import quat_to_yaw, slerp
from labeltools.sync import MatchOptions
from tests.conftest import shared_fixture
from tests.factories.bags import (
    CUSTOM_MSG,
    CUSTOM_TYPE,
    SyntheticBag,
    make_bag,
    strip_definitions,
    truncate_copy,
    write_empty_bag,
)

ALL_FORMATS = ["ros1", "sqlite3", "mcap", "db3", "mcap-file", "mcap-ros1"]


def _extract(sb: SyntheticBag, out: Path, **kw: Any) -> bags.ExtractReport:
    kw.setdefault("image_topic", sb.image_topic)
    kw.setdefault("pose_topic", sb.pose_topic)
    return extract([sb.path], out, **kw)


def _nearest_pose(sb: SyntheticBag, t: int) -> int:
    return int(np.argmin(np.abs(sb.pose_stamps - t)))


def _check_images(ds: Any, sb: SyntheticBag) -> None:
    for _, row in ds.frames.iterrows():
        i = int(row["image_index"])
        data = (ds.root / row["image_path"]).read_bytes()
        exp = sb.expected[i]
        if isinstance(exp, bytes):
            assert data == exp, f"image {i} was re-encoded"
        else:
            img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
            assert img is not None
            assert img.dtype == exp.dtype and img.shape == exp.shape, (i, sb.encodings[i])
            np.testing.assert_array_equal(img, exp, err_msg=f"image {i} ({sb.encodings[i]})")


def _check_approx_pairs(ds: Any, sb: SyntheticBag) -> None:
    f = ds.frames
    assert len(f) == len(sb.image_stamps)
    for _, row in f.iterrows():
        i = int(row["image_index"])
        assert row["frame_id"] == f"{sb.name}/{i:06d}"
        assert row["timestamp_ns"] == sb.image_stamps[i]
        j = _nearest_pose(sb, int(sb.image_stamps[i]))
        assert row["pose_stamp_ns"] == sb.pose_stamps[j]
        assert row["pose_dt_ns"] == abs(int(sb.image_stamps[i]) - int(sb.pose_stamps[j]))
        np.testing.assert_array_equal([row.x, row.y, row.z], sb.pose_xyz[j])
        np.testing.assert_allclose([row.qw, row.qx, row.qy, row.qz], sb.pose_q[j], atol=1e-15)
        assert row["yaw"] == pytest.approx(float(quat_to_yaw(sb.pose_q[j])), abs=1e-12)
        assert row["pose_source"] == f"bag:{sb.pose_topic}"
        assert row["image_path"] == f"images/{sb.name}/{i:06d}.{row['image_path'][-3:]}"


# ----------------------------------------------------------------------------- real files

_SHA256 = {
    ("ros_numpy", "test.bag"): "1ceb0c08af82845d702a369ee7f1f583cb7694149cc5b276f937827eeec08c60",
    ("evo", "nav2_turtlebot.mcap"): (
        "56b182e06492094a21798c9bbc31ff4c60f5e4de44f72dea76e324c432f449c6"
    ),
    ("evo", "tf_example.bag"): "f2d32e00a3da8a02ac92a627235bffe674c60bac858ad55679a735d7c2fd6b28",
    ("evo", "tf_example", "tf_example.db3"): (
        "6781a89f3666909db716bf66618ddf6f011de33ce434197ee6ce7fbbefe33566"
    ),
    ("evo", "ROS_example.bag"): "b2e4ae2465d3a43933569f8b9b7b593730617ff8262f2e81b71674b3fe37c55b",
    ("rosbag2", "talker_mcap", "talker.mcap"): (
        "134c570d7713025b41cfc448519b376373e0c78bd57debadcb30186eaa3b111d"
    ),
    ("rosbag2", "talker_sqlite3", "talker.db3"): (
        "2753e17c8ffeb50fd44d1768014f0fadc05fc184006c2c042abb7fdbef52e084"
    ),
}


@pytest.mark.parametrize("parts", sorted(_SHA256), ids="/".join)
def test_real_fixture_is_untouched(parts: tuple[str, ...]) -> None:
    p = shared_fixture("bags", *parts)
    assert hashlib.sha256(p.read_bytes()).hexdigest() == _SHA256[parts]


def _topics(info: bags.BagInfo) -> dict[str, bags.TopicStats]:
    return {t.topic: t for t in info.topics}


def test_real_ros_numpy_zero_stamps_and_images() -> None:
    p = shared_fixture("bags", "ros_numpy", "test.bag")
    info = bag_info(p)
    assert info.format == "ros1" and info.message_count == 9 and len(info.topics) == 9
    t = _topics(info)
    assert t["/image"].msgtype == "sensor_msgs/msg/Image" and t["/image"].role == "image"
    assert t["/image"].has_header and t["/image"].zero_stamps == 1
    assert t["/image"].stamp_start_ns is None
    assert t["/pose"].has_header is False and t["/vector3"].has_header is False
    assert any("/image" in w and "zero" in w and "log" in w for w in info.warnings)
    with open_bag(p) as bag:
        it, ct = bag.topics["/image"], bag.topics["/compressedimage"]
        raw = next(r for _, _, r in bag.messages([it.name]))
        msg = bag.deserialize(raw, it)
        assert (msg.encoding, msg.width, msg.height, msg.step) == ("rgb8", 360, 240, 1080)
        img = decode_image(msg)
        assert img.shape == (240, 360, 3)
        np.testing.assert_array_equal(img.reshape(-1), np.asarray(msg.data))
        craw = next(r for _, _, r in bag.messages([ct.name]))
        rgba = decode_image(bag.deserialize(craw, ct))
        assert rgba.shape == (2, 2, 4)
        assert rgba[..., :3].reshape(4, 3).tolist() == [
            [255, 0, 0],
            [255, 255, 0],
            [0, 0xAA, 0x77],
            [0x33, 0x33, 0x33],
        ]


def test_real_ros_numpy_pose_without_header_is_refused(tmp_path: Path) -> None:
    p = shared_fixture("bags", "ros_numpy", "test.bag")
    with pytest.raises(BagError, match=r"/pose .*geometry_msgs/msg/Pose.*does not decode") as e:
        extract([p], tmp_path / "ds", image_topic="/image", pose_topic="/pose")
    assert "nav_msgs/msg/Odometry" in str(e.value)
    assert not (tmp_path / "ds").exists()


def test_real_nav2_mcap_clock_problem() -> None:
    p = shared_fixture("bags", "evo", "nav2_turtlebot.mcap")
    info = bag_info(p)
    assert (info.format, info.profile, info.message_count) == ("mcap", "ros2", 8197)
    t = _topics(info)
    assert {k: v.count for k, v in t.items()} == {
        "/odom": 2639,
        "/tf": 5422,
        "/tf_static": 1,
        "/amcl_pose": 135,
    }
    odom = t["/odom"]
    assert odom.stamp_clock == "sim"
    assert odom.stamp_start_ns == 928_800_000_000
    assert 1025e9 < (odom.stamp_end_ns or 0) < 1026.5e9
    assert (info.log_start_ns or 0) > bags.WALL_CLOCK_MIN_NS  # wall-clock log times
    off = odom.log_minus_stamp_median_ns or 0
    assert 1.77e18 < off < 1.79e18
    spread = (odom.log_minus_stamp_max_ns or 0) - (odom.log_minus_stamp_min_ns or 0)
    assert 0.5e9 < spread < 0.8e9
    assert any(
        w.startswith("header stamps of /amcl_pose, /odom, /tf are simulation time")
        for w in info.warnings
    )
    assert any(w.startswith("/amcl_pose: messages are recorded up to") for w in info.warnings)
    edges = {(e.parent, e.child) for e in t["/tf"].tf_edges}
    assert {("odom", "base_link"), ("map", "odom")} <= edges
    static = t["/tf_static"]
    assert static.zero_stamps == sum(e.count for e in static.tf_edges) > 20
    assert not any(w.startswith("/tf_static") for w in info.warnings)

    with open_bag(p) as bag:
        odom_track = read_poses(bag, "/odom")
        tf_track = read_poses(bag, "/tf", tf_frames="odom:base_link")
        amcl = read_poses(bag, "amcl_pose")  # the leading slash may be left out
    assert len(odom_track) == 2639 and odom_track.frame_id == "odom"
    assert odom_track.child_frame_id == "base_link"
    np.testing.assert_allclose(np.linalg.norm(odom_track.q, axis=1), 1.0, atol=1e-6)
    assert int(odom_track.stamp_ns[0]) == 928_800_000_000
    assert len(tf_track) > 1000 and tf_track.frame_id == "odom"
    assert len(amcl) == 135 and amcl.frame_id == "map"


def test_real_tf_example_same_in_ros1_and_ros2() -> None:
    b1 = shared_fixture("bags", "evo", "tf_example.bag")
    b2 = shared_fixture("bags", "evo", "tf_example")
    i1, i2 = bag_info(b1), bag_info(b2)
    assert (i1.format, i2.format) == ("ros1", "ros2-sqlite3")
    assert i1.message_count == i2.message_count == 518
    s1, s2 = _topics(i1), _topics(i2)
    for name in ("/tf", "/tf_static"):
        a, b = s1[name], s2[name]
        assert (a.count, a.stamp_start_ns, a.stamp_end_ns, a.tf_edges) == (
            b.count,
            b.stamp_start_ns,
            b.stamp_end_ns,
            b.tf_edges,
        )
    static = s1["/tf_static"]
    assert static.stamp_clock == "wall"
    assert 250e9 < (static.log_minus_stamp_median_ns or 0) < 260e9  # latched, published early
    with open_bag(b1) as r1, open_bag(b2) as r2:
        edge = s1["/tf"].tf_edges[0]
        p1 = read_poses(r1, "/tf", tf_frames=(edge.parent, edge.child))
        p2 = read_poses(r2, "/tf", tf_frames=f"{edge.parent}:{edge.child}")
    assert len(p1) == edge.count == 517
    np.testing.assert_array_equal(p1.stamp_ns, p2.stamp_ns)
    np.testing.assert_array_equal(p1.xyz, p2.xyz)
    np.testing.assert_array_equal(p1.q, p2.q)


def test_real_ros_example_pose_only_topics_without_slash() -> None:
    p = shared_fixture("bags", "evo", "ROS_example.bag")
    info = bag_info(p)
    t = _topics(info)
    assert {k: v.count for k, v in t.items()} == {
        "groundtruth": 12765,
        "ORB-SLAM": 8362,
        "S-PTAM": 5439,
    }
    assert all(
        v.msgtype == "geometry_msgs/msg/PoseStamped" and v.role == "pose" for v in t.values()
    )
    assert t["groundtruth"].log_minus_stamp_median_ns == 0  # log time == stamp here
    assert not info.warnings
    with open_bag(p) as bag:
        gt = read_poses(bag, "/groundtruth")
    assert len(gt) == 12765 and gt.topic == "groundtruth"
    with pytest.raises(BagError, match="image topic /camera not in .*groundtruth"):
        extract([p], Path("unused"), image_topic="/camera", pose_topic="groundtruth")


@pytest.mark.parametrize("name", ["talker_mcap", "talker_sqlite3"])
def test_real_rosbag2_talker(name: str) -> None:
    p = shared_fixture("bags", "rosbag2", name)
    info = bag_info(p)
    t = _topics(info)
    # rosbags' directory reader alone yields no messages for these (QoS mismatch).
    assert {k: v.count for k, v in t.items()} == {
        "/topic": 10,
        "/rosout": 10,
        "/parameter_events": 0,
    }
    assert info.message_count == 20
    assert t["/topic"].has_header is False
    assert t["/topic"].log_rate_hz is not None


def test_real_rosbag2_without_definitions(tmp_path: Path) -> None:
    src = shared_fixture("bags", "rosbag2", "talker_sqlite3")
    dst = tmp_path / "talker"
    shutil.copytree(src, dst)
    strip_definitions(dst / "talker.db3")
    info = bag_info(dst)
    assert _topics(info)["/topic"].count == 10
    assert _topics(info)["/topic"].defined  # standard type: from rosbags' type store


# ----------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", ALL_FORMATS)
def test_round_trip_every_format_approx(tmp_path: Path, fmt: str) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, encodings=("rgb8", "bgr8", "mono8", "mono16"))
    rep = _extract(sb, tmp_path / "ds")
    assert rep.frames == 12 and rep.sequences[0].time_base == "header"
    assert not rep.warnings
    ds = read_dataset(tmp_path / "ds")
    _check_approx_pairs(ds, sb)
    _check_images(ds, sb)
    assert set(ds.frames["sequence"]) == {sb.name}
    assert ds.card.units == "m"
    assert ds.card.provenance[-1].step == "bag-extract"
    assert set(bags.FRAME_COLUMNS) <= set(ds.card.columns)


def test_match_options_object_equals_single_options(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in")
    by_name = _extract(sb, tmp_path / "a", mode="interpolate", max_gap_ns=50_000_000)
    options = MatchOptions(mode="interpolate", max_gap_ns=50_000_000)
    by_object = _extract(sb, tmp_path / "b", match=options)
    # A single option given by name replaces the object's.
    replaced = _extract(
        sb,
        tmp_path / "c",
        match=MatchOptions(max_gap_ns=1),
        max_gap_ns=50_000_000,
        mode="interpolate",
    )
    a, b, c = (read_dataset(tmp_path / n) for n in "abc")
    assert a.frames.equals(b.frames) and a.frames.equals(c.frames)
    assert by_name.to_json() == by_object.to_json() == replaced.to_json()
    # The card records the same parameters, under the same keys, in the same order.
    params = b.card.provenance[-1].parameters
    assert list(params) == [
        "image_topic", "pose_topic", "mode", "age_penalty", "max_interval_ns", "queue_size",
        "flush", "max_gap_ns", "tf_frames", "image_format", "jpeg_quality", "layout",
    ]  # fmt: skip
    assert params["mode"] == "interpolate" and params["max_gap_ns"] == 50_000_000
    assert params["max_interval_ns"] == MatchOptions().max_interval_ns


def test_extract_report_protocol(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", zero_image_stamps=True)
    rep = _extract(sb, tmp_path / "ds", max_interval_ns=None)
    assert rep.warnings and all(isinstance(w, str) for w in rep.warnings)
    text = rep.summary()
    assert text.startswith(f"Wrote 12 frames from 1 recording(s) to {tmp_path / 'ds'}.")
    assert "matched on LOG TIMES" in text
    assert not any(w in text for w in rep.warnings)  # warnings are not in the summary
    assert rep.to_json() == read_dataset(tmp_path / "ds").card.provenance[-1].summary
    assert "warnings" not in rep.to_json()["sequences"][0]


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap-ros1"])
def test_round_trip_interpolate(tmp_path: Path, fmt: str) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt)
    rep = _extract(sb, tmp_path / "ds", mode="interpolate", max_gap_ns=50_000_000)
    assert rep.frames == 12
    f = read_dataset(tmp_path / "ds").frames
    for _, row in f.iterrows():
        t = int(sb.image_stamps[int(row["image_index"])])
        k = int(np.searchsorted(sb.pose_stamps, t)) - 1
        t0, t1 = sb.pose_stamps[k], sb.pose_stamps[k + 1]
        w = (t - t0) / (t1 - t0)
        xyz = sb.pose_xyz[k] + w * (sb.pose_xyz[k + 1] - sb.pose_xyz[k])
        q = slerp(sb.pose_q[k], sb.pose_q[k + 1], w)
        np.testing.assert_allclose([row.x, row.y, row.z], xyz, atol=1e-12)
        np.testing.assert_allclose([row.qw, row.qx, row.qy, row.qz], q, atol=1e-12)
        assert row["pose_dt_ns"] == min(t - t0, t1 - t)
        assert row["timestamp_ns"] == t


def test_interpolate_never_extrapolates_nor_bridges_gaps(tmp_path: Path) -> None:
    t0 = bags_t0 = 1_700_000_000_000_000_000
    sb = make_bag(tmp_path / "in", n_images=10, pose_range_ns=(t0 + 200_000_000, t0 + 700_000_000))
    assert bags_t0 + 200_000_000 == sb.pose_stamps[0]
    rep = _extract(sb, tmp_path / "ds", mode="interpolate")
    seq = rep.sequences[0]
    assert (seq.images, seq.frames) == (10, 5)
    assert seq.dropped_images == {
        "before the first pose (no extrapolation)": 2,
        "after the last pose (no extrapolation)": 3,
    }
    f = read_dataset(tmp_path / "ds").frames
    assert sorted(f["image_index"]) == [2, 3, 4, 5, 6]
    with pytest.raises(BagError, match=r"12 poses around the image max_gap_ns or more apart"):
        _extract(
            make_bag(tmp_path / "in2", name="b"),
            tmp_path / "ds2",
            mode="interpolate",
            max_gap_ns=10_000_000,
        )


@pytest.mark.parametrize(
    "encodings",
    [
        ("rgb8", "bgr8", "rgba8", "bgra8", "mono8", "mono16", "8UC1", "8UC3", "16UC1", "rgb16"),
        ("bgr16", "16UC3"),
        ("bayer_rggb8", "bayer_bggr8", "bayer_gbrg8", "bayer_grbg8"),
        ("yuv422", "uyvy", "yuyv", "yuv422_yuy2"),
    ],
    ids=["plain", "16-bit", "bayer", "yuv422"],
)
@pytest.mark.parametrize("pad,big", [(0, False), (7, True)], ids=["packed", "padded-be"])
def test_raw_encodings_round_trip(
    tmp_path: Path, encodings: tuple[str, ...], pad: int, big: bool
) -> None:
    sb = make_bag(tmp_path / "in", encodings=encodings, size=(16, 10), pad=pad, big_endian=big)
    _extract(sb, tmp_path / "ds")
    ds = read_dataset(tmp_path / "ds")
    assert (ds.frames["image_path"].str.endswith(".png")).all()
    assert list(ds.frames["image_encoding"]) == sb.encodings
    _check_images(ds, sb)


@pytest.mark.parametrize("fmt", ["ros1", "mcap"])
@pytest.mark.parametrize("kind", ["jpeg", "png"])
def test_compressed_images_passed_through(tmp_path: Path, fmt: str, kind: str) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, compressed=kind)
    for image_format in ("keep", "jpg" if kind == "jpeg" else "png"):
        out = tmp_path / f"ds-{image_format}"
        _extract(sb, out, image_format=image_format)
        ds = read_dataset(out)
        ext = "jpg" if kind == "jpeg" else "png"
        assert ds.frames["image_path"].str.endswith(f".{ext}").all()
        assert (ds.frames["image_encoding"] == f"compressed:{kind}").all()
        _check_images(ds, sb)  # byte-identical


def test_compressed_format_field_variants_and_reencode(tmp_path: Path) -> None:
    sb = make_bag(
        tmp_path / "in", compressed="jpeg", compressed_format="rgb8; jpeg compressed bgr8"
    )
    _extract(sb, tmp_path / "keep")
    ds = read_dataset(tmp_path / "keep")
    assert ds.frames["image_path"].str.endswith(".jpg").all()
    _check_images(ds, sb)
    _extract(sb, tmp_path / "png", image_format="png")
    ds = read_dataset(tmp_path / "png")
    for _, row in ds.frames.iterrows():
        got = cv2.imread(str(ds.root / row["image_path"]), cv2.IMREAD_UNCHANGED)
        want = cv2.imdecode(np.frombuffer(sb.expected[int(row["image_index"])], np.uint8), -1)
        np.testing.assert_array_equal(got, want)


def test_raw_to_jpg_and_16_bit_refused(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", encodings=("rgb8",))
    _extract(sb, tmp_path / "jpg", image_format="jpg", jpeg_quality=100)
    ds = read_dataset(tmp_path / "jpg")
    assert ds.frames["image_path"].str.endswith(".jpg").all()
    for _, row in ds.frames.iterrows():
        ok, want = cv2.imencode(
            ".jpg", sb.expected[int(row["image_index"])], [cv2.IMWRITE_JPEG_QUALITY, 100]
        )
        assert (ds.root / row["image_path"]).read_bytes() == want.tobytes()
    sb16 = make_bag(tmp_path / "in16", name="d16", encodings=("mono16",))
    with pytest.raises(BagError, match="16-bit image cannot be stored as JPEG"):
        _extract(sb16, tmp_path / "jpg16", image_format="jpg")
    assert not (tmp_path / "jpg16").exists()


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3"])
@pytest.mark.parametrize("pose_type", ["odometry", "pose_stamped", "pose_cov", "transform", "tf"])
def test_every_pose_type(tmp_path: Path, pose_type: str, fmt: str) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, pose_type=pose_type)
    rep = _extract(sb, tmp_path / "ds", tf_frames="odom:base_link" if pose_type == "tf" else None)
    assert rep.sequences[0].pose_frame == "odom"
    _check_approx_pairs(read_dataset(tmp_path / "ds"), sb)


def test_tf_needs_existing_frames(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", pose_type="tf")
    with pytest.raises(BagError, match="tf_frames='PARENT:CHILD'"):
        _extract(sb, tmp_path / "ds")
    with pytest.raises(BagError, match=r"no transform map -> base_link.*odom:base_link \(\d+\)"):
        _extract(sb, tmp_path / "ds", tf_frames="map:base_link")
    with pytest.raises(BagError, match="is not PARENT:CHILD"):
        _extract(sb, tmp_path / "ds", tf_frames="odom")
    # Leading slashes (ROS1 tf style) are ignored.
    assert _extract(sb, tmp_path / "ds", tf_frames="/odom:/base_link").frames == 12


def test_sim_time_stamps_match_on_header_not_log(tmp_path: Path) -> None:
    sim0 = 928_800_000_000
    sb = make_bag(tmp_path / "in", fmt="mcap", t0_ns=sim0, log_offset_ns=1_778_233_424_000_000_000)
    info = bag_info(sb.path)
    assert any("simulation time" in w for w in info.warnings)
    assert _topics(info)["/odom"].stamp_clock == "sim"
    rep = _extract(sb, tmp_path / "ds")
    assert rep.sequences[0].time_base == "header" and rep.frames == 12
    _check_approx_pairs(read_dataset(tmp_path / "ds"), sb)


def test_zero_image_stamps_fall_back_to_log_time(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", zero_image_stamps=True, log_offset_ns=0)
    info = bag_info(sb.path)
    assert any(
        w.startswith("every header stamp of /camera/image_raw is zero") for w in info.warnings
    )
    rep = _extract(sb, tmp_path / "ds", max_interval_ns=20_000_000)
    assert rep.sequences[0].time_base == "log"
    assert any("LOG (record) time" in w and "/camera/image_raw" in w for w in rep.warnings)
    f = read_dataset(tmp_path / "ds").frames
    assert len(f) == 12
    for _, row in f.iterrows():
        i = int(row["image_index"])
        assert row["timestamp_ns"] == sb.image_log[i] == row["log_time_ns"]
        j = int(np.argmin(np.abs(sb.pose_log - sb.image_log[i])))
        np.testing.assert_array_equal([row.x, row.y, row.z], sb.pose_xyz[j])


def test_stamp_problems_are_reported(tmp_path: Path) -> None:
    t0 = 1_700_000_000_000_000_000
    s = t0 + np.arange(10, dtype=np.int64) * 100_000_000 + 3_000_000
    s[4], s[5] = s[5], s[4]  # an inversion
    s[7] = s[6]  # a duplicate
    s[9] = 0  # a zero stamp
    sb = make_bag(tmp_path / "in", image_stamps_ns=s)
    t = _topics(bag_info(sb.path))["/camera/image_raw"]
    assert (t.zero_stamps, t.duplicate_stamps, t.inversions) == (1, 1, 1)
    rep = _extract(sb, tmp_path / "ds")
    seq = rep.sequences[0]
    assert seq.image_stamp_issues == {"zero": 1, "duplicate": 1, "inversions": 1}
    assert seq.dropped_images["zero header stamp"] == 1
    assert any("zero stamp" in w for w in rep.warnings)
    assert any("stamp inversions" in w for w in rep.warnings)
    f = read_dataset(tmp_path / "ds").frames
    assert 9 not in set(f["image_index"])
    # ApproximateTime uses each pose once: of the two images stamped alike, one gets the
    # nearest pose and the other the next nearest.
    assert len(f) == 9 and seq.frames == 9
    assert f["pose_stamp_ns"].is_unique
    for _, row in f.iterrows():
        i = int(row["image_index"])
        assert row["timestamp_ns"] == s[i]
        assert row["pose_dt_ns"] <= 4_000_000 or (i in (6, 7) and row["pose_dt_ns"] < 20_000_000)
    assert seq.images == 10
    assert seq.dropped_images == {"zero header stamp": 1}


def test_several_bags_and_merged_parts(tmp_path: Path) -> None:
    a = make_bag(tmp_path / "a", name="run_a", seed=1)
    b = make_bag(tmp_path / "b", fmt="mcap", name="run_b", seed=2)
    rep = extract([a.path, b.path], tmp_path / "ds", image_topic=a.image_topic, pose_topic="/odom")
    assert [s.sequence for s in rep.sequences] == ["run_a", "run_b"] and rep.frames == 24
    ds = read_dataset(tmp_path / "ds")
    assert ds.card.extra["bags"]["run_b"]["time_base"] == "header"
    for sb in (a, b):
        sub = ds.subset(sequence=sb.name)
        _check_approx_pairs(sub, sb)
        _check_images(sub, sb)
    # Two ROS1 parts of one recording: one sequence, image indices run on across parts.
    t0 = 1_700_000_000_000_000_000
    p1 = make_bag(tmp_path / "p", name="rec_0", t0_ns=t0, seed=3)
    p2 = make_bag(tmp_path / "p", name="rec_1", t0_ns=t0 + 5_000_000_000, seed=4)
    rep = extract(
        [[p1.path, p2.path]], tmp_path / "merged", image_topic=p1.image_topic, pose_topic="/odom"
    )
    assert rep.sequences[0].sequence == "rec_0" and rep.frames == 24
    f = read_dataset(tmp_path / "merged").frames
    assert sorted(f["image_index"]) == list(range(24))
    assert list(f["timestamp_ns"]) == sorted([*p1.image_stamps, *p2.image_stamps])
    same = make_bag(tmp_path / "c", name="run_a")
    with pytest.raises(BagError, match="both named 'run_a'"):
        extract([a.path, same.path], tmp_path / "x", image_topic=a.image_topic, pose_topic="/odom")
    with pytest.raises(BagError, match="only ROS1 .bag files can be read together"):
        extract([[a.path, b.path]], tmp_path / "x", image_topic=a.image_topic, pose_topic="/odom")


# ----------------------------------------------------------------------------- cheap stamps


def _count_deserialisations(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The topic of every message deserialised from now on, in order."""
    calls: list[str] = []
    real = bags.Bag.deserialize

    def counting(self: bags.Bag, raw: bytes, topic: bags.Topic) -> Any:
        calls.append(topic.name)
        return real(self, raw, topic)

    monkeypatch.setattr(bags.Bag, "deserialize", counting)
    return calls


@pytest.mark.parametrize(
    "fmt,be", [("ros1", False), ("sqlite3", False), ("sqlite3", True), ("mcap-ros1", False)]
)
def test_image_stamps_read_without_deserialising(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str, be: bool
) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, big_endian_cdr=be, n_images=20)
    calls = _count_deserialisations(monkeypatch)
    rep = _extract(sb, tmp_path / "ds")
    # One deserialisation checks the raw stamp layout; then one per image written.
    assert calls.count(sb.image_topic) == 1 + rep.frames
    # Poses too are read from the raw bytes after a first, checked, deserialisation.
    assert calls.count(sb.pose_topic) == 1
    _check_approx_pairs(read_dataset(tmp_path / "ds"), sb)


def test_raw_stamp_readers_agree_with_deserialisation(tmp_path: Path) -> None:
    for fmt in ("ros1", "mcap"):
        sb = make_bag(tmp_path / fmt, fmt=fmt, custom_topic=True)
        with open_bag(sb.path) as bag:
            for name in (sb.image_topic, sb.pose_topic, "/tick"):
                t = bag.topics[name]
                reader = bags.raw.Stamps(bag, t)
                for _, _, raw in bag.messages([name]):
                    assert reader(raw) == bags.raw.stamp_of(bag.deserialize(raw, t))
                assert reader.fast is not None
            assert bags.raw.Stamps(bag, bag.topics["/chatter"]).fast is None


def test_raw_stamp_parsers_read_bytes_4_to_12() -> None:
    stamp = 1_700_000_000 * 1_000_000_000 + 123
    ros1 = struct.pack("<III", 7, 1_700_000_000, 123) + b"rest"
    assert bags.raw.stamp_ros1(ros1) == stamp
    for order, flag in (("<", 1), (">", 0)):
        cdr = bytes([0, flag, 0, 0]) + struct.pack(f"{order}iI", 1_700_000_000, 123)
        assert bags.raw.stamp_cdr(cdr) == stamp
    # What a parser cannot read is one of RAW_ERRORS (the reader then deserialises).
    for bad in (bytes([0, 2, 0, 0]) + bytes(8), bytes([0, 1, 0])):
        with pytest.raises(bags.raw.RAW_ERRORS):
            bags.raw.stamp_cdr(bad)
    with pytest.raises(bags.raw.RAW_ERRORS):
        bags.raw.stamp_ros1(ros1[:9])


def _compressed_raw(ts: Any, ros1: bool, little: bool, frame: str, fmt: str, data: bytes) -> bytes:
    """A serialised CompressedImage (``ts`` built once per test: a new store recompiles)."""
    from tests.factories.bags import make_header

    msg = ts.types[bags.COMPRESSED](
        header=make_header(ts, 123_456_789_012, frame, ros1=ros1, seq=7),
        format=fmt,
        data=np.frombuffer(data, dtype=np.uint8),
    )
    if ros1:
        return bytes(ts.serialize_ros1(msg, bags.COMPRESSED))
    return bytes(ts.serialize_cdr(msg, bags.COMPRESSED, little_endian=little))


@pytest.mark.parametrize("ros1,little", [(True, True), (False, True), (False, False)])
def test_compressed_image_slicing_matches_deserialisation(ros1: bool, little: bool) -> None:
    from tests.factories.bags import make_typestore

    ts = make_typestore(ros1)
    parse = bags.raw.compressed_ros1 if ros1 else bags.raw.compressed_cdr
    deser = ts.deserialize_ros1 if ros1 else ts.deserialize_cdr
    rng = np.random.default_rng(3)
    # Every frame_id and format length mod 4 (CDR aligns each length to 4 counting from byte
    # 4), a multi-byte UTF-8 format, and data of every length mod 4 (CDR may pad the end).
    for n_frame in range(6):
        for fmt in ["", "j", "jp", "png", "jpeg", "rgb8; jpeg compressed bgr8", "jpég"]:
            for n_data in (0, 1, 2, 3, 4, 5, 1001):
                data = rng.integers(0, 256, n_data, dtype=np.uint8).tobytes()
                raw = _compressed_raw(ts, ros1, little, "f" * n_frame, fmt, data)
                got_fmt, got = parse(raw)
                back = deser(raw, bags.COMPRESSED)
                assert (got_fmt, bytes(got)) == (back.format, back.data.tobytes()) == (fmt, data)
                assert isinstance(got, memoryview) and got.obj is raw  # a view: no copy


@pytest.mark.parametrize("ros1,little", [(True, True), (False, True), (False, False)])
def test_compressed_image_slicing_refuses_what_deserialisation_refuses(
    ros1: bool, little: bool
) -> None:
    from tests.factories.bags import make_typestore

    ts = make_typestore(ros1)
    parse = bags.raw.compressed_ros1 if ros1 else bags.raw.compressed_cdr
    deser = ts.deserialize_ros1 if ros1 else ts.deserialize_cdr
    raw = _compressed_raw(ts, ros1, little, "cam", "jpeg", bytes(range(37)))
    variants = [raw[:cut] for cut in range(len(raw))]  # truncated anywhere
    variants += [raw + b"\0" * k for k in range(1, 9)]  # trailing bytes (CDR allows 3)
    variants.append(raw.replace(b"jpeg", b"jp\xffg"))  # a format that is not UTF-8
    variants.append(raw.replace(b"cam", b"c\xffm"))  # nor a frame_id
    if not ros1:
        variants.append(raw.replace(b"jpeg\0", b"jpegX"))  # no string terminator
        variants.append(raw.replace(b"cam\0", b"camX"))
    for v in variants:
        try:
            want: Any = deser(v, bags.COMPRESSED)
        except Exception:
            want = None
        try:
            fmt, data = parse(v)
        except bags.raw.RAW_ERRORS:
            assert want is None, f"{len(v)} bytes: deserialised but not sliced"
        else:
            assert want is not None, f"{len(v)} bytes: sliced but deserialisation refuses it"
            assert (fmt, bytes(data)) == (want.format, want.data.tobytes())


@pytest.mark.parametrize(
    "fmt,be", [("ros1", False), ("mcap", False), ("sqlite3", True), ("mcap-ros1", False)]
)
def test_compressed_images_are_sliced_not_deserialised(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str, be: bool
) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, compressed="jpeg", big_endian_cdr=be, n_images=20)
    calls = _count_deserialisations(monkeypatch)
    rep = _extract(sb, tmp_path / "ds")
    # One deserialisation checks the raw stamp layout, one the CompressedImage layout.
    assert rep.frames == 20 and calls.count(sb.image_topic) == 2
    ds = read_dataset(tmp_path / "ds")
    _check_images(ds, sb)  # byte-identical
    assert (ds.frames["image_encoding"] == "compressed:jpeg").all()
    umask = os.umask(0)
    os.umask(umask)
    for rel in ds.frames["image_path"]:  # the user's usual permissions, as write_bytes gives
        assert (ds.root / rel).stat().st_mode & 0o777 == 0o666 & ~umask


def test_compressed_slicing_falls_back_to_deserialising(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sb = make_bag(tmp_path / "in", compressed="png", n_images=10)
    calls = _count_deserialisations(monkeypatch)
    real = bags.raw.compressed_ros1
    # A layout that does not hold: the first message's check catches it, so every image is
    # deserialised.
    monkeypatch.setattr(bags.raw, "compressed_ros1", lambda raw: ("png", memoryview(raw)))
    _extract(sb, tmp_path / "wrong")
    assert calls.count(sb.image_topic) == 1 + 10
    _check_images(read_dataset(tmp_path / "wrong"), sb)

    # A message the raw reader cannot parse is deserialised on its own.
    seen: list[bytes] = []

    def flaky(raw: bytes) -> bags.raw.CompressedFields:
        seen.append(raw)
        if len(seen) == 4:
            raise ValueError("cannot parse this one")
        return real(raw)

    monkeypatch.setattr(bags.raw, "compressed_ros1", flaky)
    calls.clear()
    _extract(sb, tmp_path / "flaky")
    assert calls.count(sb.image_topic) == 3  # the stamp check, the layout check, image #3
    _check_images(read_dataset(tmp_path / "flaky"), sb)


# ----------------------------------------------------------------------------- decoding


def _msg(**kw: Any) -> Any:
    from types import SimpleNamespace

    return SimpleNamespace(**kw)


def _mosaic(pattern: str, rgb: tuple[int, int, int], h: int = 8, w: int = 8) -> np.ndarray:
    chan = {"R": rgb[0], "G": rgb[1], "B": rgb[2]}
    m = np.zeros((h, w), np.uint8)
    for k, c in enumerate(pattern):
        m[k // 2 :: 2, k % 2 :: 2] = chan[c]
    return m


@pytest.mark.parametrize("pattern", ["RGGB", "BGGR", "GBRG", "GRBG"])
def test_bayer_patterns_give_the_right_colour(pattern: str) -> None:
    rgb = (200, 100, 40)
    m = _mosaic(pattern, rgb)
    enc = f"bayer_{pattern.lower()}8"
    img = decode_image(
        _msg(encoding=enc, height=8, width=8, step=8, is_bigendian=0, data=m.reshape(-1))
    )
    assert img.shape == (8, 8, 3)
    np.testing.assert_allclose(img[2:6, 2:6].reshape(-1, 3).mean(0), rgb, atol=2)


@pytest.mark.parametrize("enc", ["yuv422", "uyvy", "yuyv", "yuv422_yuy2"])
def test_yuv422_gives_the_right_colour(enc: str) -> None:
    y, u, v = 120, 90, 170
    pair = [u, y, v, y] if enc in ("yuv422", "uyvy") else [y, u, y, v]
    data = np.tile(np.array(pair, np.uint8), 4 * 2)  # 4x2 image, 2 bytes per pixel
    img = decode_image(_msg(encoding=enc, height=2, width=4, step=8, is_bigendian=0, data=data))
    # BT.601, video range (what 4:2:2 cameras send and cv_bridge assumes).
    c, d, e = 1.164 * (y - 16), u - 128, v - 128
    want = [c + 1.596 * e, c - 0.391 * d - 0.813 * e, c + 2.018 * d]
    np.testing.assert_allclose(img.reshape(-1, 3).mean(0), np.clip(want, 0, 255), atol=3)


def test_mono16_endianness_and_padding() -> None:
    vals = np.array([[1, 258], [65535, 4660]], dtype=np.uint16)
    for big in (0, 1):
        raw = vals.astype(">u2" if big else "<u2").view(np.uint8).reshape(2, 4)
        padded = np.concatenate([raw, np.full((2, 3), 99, np.uint8)], 1).reshape(-1)
        img = decode_image(
            _msg(encoding="mono16", height=2, width=2, step=7, is_bigendian=big, data=padded)
        )
        assert img.dtype == np.uint16
        np.testing.assert_array_equal(img, vals)


def test_bad_raw_images() -> None:
    with pytest.raises(BagError, match="encoding '32FC1' is not supported.*rgb8"):
        decode_image(
            _msg(
                encoding="32FC1",
                height=1,
                width=1,
                step=4,
                is_bigendian=0,
                data=np.zeros(4, np.uint8),
            )
        )
    with pytest.raises(BagError, match="step 5"):
        decode_image(
            _msg(
                encoding="rgb8",
                height=2,
                width=2,
                step=5,
                is_bigendian=0,
                data=np.zeros(12, np.uint8),
            )
        )
    with pytest.raises(BagError, match="cannot be decoded"):
        decode_image(_msg(format="jpeg", data=np.frombuffer(b"not an image", np.uint8)))


# ----------------------------------------------------------------------------- kernel glue


def test_match_pairs_kernel() -> None:
    pose_t = np.arange(0, 1_000_000_000, 20_000_000, dtype=np.int64)
    xyz = np.stack([pose_t / 1e9, np.zeros(pose_t.size), np.zeros(pose_t.size)], 1)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (pose_t.size, 1))
    img = np.array([503_000_000, 103_000_000, 2_000_000_000], dtype=np.int64)  # unsorted
    rows, pxyz, _, ps, dt, dropped = match_pairs(img, pose_t, xyz, q, max_interval_ns=10_000_000)
    assert rows.tolist() == [0, 1]
    assert ps.tolist() == [500_000_000, 100_000_000] and dt.tolist() == [3_000_000, 3_000_000]
    assert sum(dropped.values()) == 1
    rows, pxyz, _, _, dt, dropped = match_pairs(img, pose_t, xyz, q, mode="interpolate")
    assert rows.tolist() == [0, 1]
    np.testing.assert_allclose(pxyz[:, 0], [0.503, 0.103])
    assert dropped == {"after the last pose (no extrapolation)": 1}


# ----------------------------------------------------------------------------- bad input


def test_missing_topic_lists_the_topics(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in")
    with pytest.raises(BagError) as e:
        _extract(sb, tmp_path / "ds", image_topic="/camera/rgb")
    msg = str(e.value)
    assert "image topic /camera/rgb not in" in msg
    assert "/camera/image_raw (sensor_msgs/msg/Image, 12 msgs)" in msg
    assert f"/odom (nav_msgs/msg/Odometry, {len(sb.pose_stamps)} msgs)" in msg
    assert not (tmp_path / "ds").exists()


def test_topic_of_a_type_we_do_not_decode(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in")
    with pytest.raises(BagError, match=r"pose topic /chatter .* std_msgs/msg/String.*must be one"):
        _extract(sb, tmp_path / "ds", pose_topic="/chatter")
    with pytest.raises(BagError, match=r"image topic /odom .*nav_msgs/msg/Odometry.*does not"):
        _extract(sb, tmp_path / "ds", image_topic="/odom", pose_topic="/camera/image_raw")
    assert not (tmp_path / "ds").exists()


def test_unknown_message_type_names_it_and_how_to_supply_it(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", fmt="sqlite3", custom_topic=True)
    strip_definitions(next(sb.path.glob("*.db3")))
    info = bag_info(sb.path)
    tick = _topics(info)["/tick"]
    assert not tick.defined and tick.has_header is None
    assert any(CUSTOM_TYPE in w and "typedefs=PATH" in w for w in info.warnings)
    with pytest.raises(BagError, match=rf"{CUSTOM_TYPE} \(and its definition .*typedefs=PATH"):
        _extract(sb, tmp_path / "ds", pose_topic="/tick")
    # Supplying the definition: a <package>/msg/<Type>.msg tree.
    d = tmp_path / "defs" / "my_msgs" / "msg"
    d.mkdir(parents=True)
    (d / "Tick.msg").write_text(CUSTOM_MSG)
    info = bag_info(sb.path, typedefs=bags.load_typedefs([tmp_path / "defs"]))
    tick = _topics(info)["/tick"]
    assert tick.defined and tick.has_header and tick.stamp_start_ns == sb.image_stamps[0]
    (tmp_path / "Loose.msg").write_text("int32 x\n")
    with pytest.raises(BagError, match="must be at <package>/msg/Loose.msg"):
        bags.load_typedefs([tmp_path / "Loose.msg"])


@pytest.mark.parametrize(
    "fmt,fix",
    [
        ("ros1", "rosbag reindex"),
        ("mcap", "mcap recover"),
        ("mcap-file", "mcap recover"),
        ("mcap-ros1", "mcap recover"),
        ("sqlite3", "ros2 bag reindex"),
    ],
)
def test_truncated_recordings_name_the_fix(tmp_path: Path, fmt: str, fix: str) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, n_images=30)
    bad = truncate_copy(sb.path, tmp_path / "cut")
    with pytest.raises(BagError, match=fix) as e:
        extract([bad], tmp_path / "ds", image_topic=sb.image_topic, pose_topic=sb.pose_topic)
    assert str(bad) in str(e.value)
    assert not (tmp_path / "ds").exists()
    assert not any(p.name.startswith(".ds") for p in tmp_path.iterdir())  # no temp left over
    with pytest.raises(BagError, match=fix):
        bag_info(bad)


def test_unindexed_mcap_is_read_by_scanning(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", fmt="mcap-ros1", mcap_indexed=False)
    info = bag_info(sb.path)
    n_pose = len(sb.pose_stamps)
    assert info.message_count == 12 + n_pose + 3 and _topics(info)["/odom"].count == n_pose
    _extract(sb, tmp_path / "ds")
    _check_approx_pairs(read_dataset(tmp_path / "ds"), sb)


@pytest.mark.parametrize("fmt", ["ros1", "sqlite3", "mcap"])
def test_empty_recording(tmp_path: Path, fmt: str) -> None:
    p = write_empty_bag(tmp_path / "in", fmt=fmt)
    assert bag_info(p).warnings == ("the recording contains no messages",)
    with pytest.raises(BagError, match="contains no messages"):
        extract([p], tmp_path / "ds", image_topic="/camera/image_raw", pose_topic="/odom")
    assert not (tmp_path / "ds").exists()


def test_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hi")
    with pytest.raises(BagError, match="is not a bag"):
        bag_info(tmp_path / "notes.txt")
    with pytest.raises(BagError, match="does not exist"):
        bag_info(tmp_path / "missing.bag")
    (tmp_path / "dir").mkdir()
    (tmp_path / "dir" / "x.db3").write_bytes(b"")
    with pytest.raises(BagError, match=r"without metadata.yaml.*ros2 bag reindex.*x.db3"):
        bag_info(tmp_path / "dir")
    (tmp_path / "fake.mcap").write_bytes(b"garbage" * 10)
    with pytest.raises(BagError, match=r"fake.mcap is not an MCAP file: it starts with b.garbage"):
        bag_info(tmp_path / "fake.mcap")
    (tmp_path / "rec.bag.active").write_bytes(b"")
    with pytest.raises(BagError, match="rosbag reindex"):
        bag_info(tmp_path / "rec.bag.active")


def test_no_pairs_explains_the_clocks(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", pose_stamp_offset_ns=-900 * 10**15)  # poses on another clock
    with pytest.raises(BagError, match="do not overlap: are the topics stamped with the same"):
        _extract(sb, tmp_path / "ds")
    with pytest.raises(BagError, match=r"no image .* was matched .*raise max_interval_ns"):
        _extract(make_bag(tmp_path / "in2", name="b"), tmp_path / "ds", max_interval_ns=1)
    assert not (tmp_path / "ds").exists()


def test_import_is_light() -> None:
    import subprocess
    import sys

    code = (
        "import sys, labeltools.bags; "
        "print(any(m.split('.')[0] in ('rosbags', 'mcap', 'cv2') for m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize("ros1,little", [(True, True), (False, True), (False, False)])
def test_raw_pose_parsers_match_deserialisation(ros1: bool, little: bool) -> None:
    from tests.factories.bags import make_header, make_pose_msg, make_typestore

    ts = make_typestore(ros1)
    rng = np.random.default_rng(5)
    for kind, msgtype in [
        ("odometry", bags.ODOMETRY),
        ("pose_stamped", bags.POSE_STAMPED),
        ("pose_cov", bags.POSE_COV),
        ("transform", bags.TRANSFORM),
    ]:
        for n in range(9):  # every string length mod 4 and 8
            msg = make_pose_msg(ts, kind, 123_456_789_012, rng.normal(size=3), rng.normal(size=4),
                            ros1, 7)  # fmt: skip
            msg.header = make_header(ts, 123_456_789_012, "f" * n, ros1=ros1, seq=7)
            if hasattr(msg, "child_frame_id"):
                msg.child_frame_id = "c" * (8 - n)
            if ros1:
                raw = bytes(ts.serialize_ros1(msg, msgtype))
                got = bags.raw.pose_ros1(raw, bags.raw.POSE_STRINGS[msgtype])
            else:
                raw = bytes(ts.serialize_cdr(msg, msgtype, little_endian=little))
                got = bags.raw.pose_cdr(raw, bags.raw.POSE_STRINGS[msgtype])
            back = ts.deserialize_ros1(raw, msgtype) if ros1 else ts.deserialize_cdr(raw, msgtype)
            pos, ori, _ = poses.pose_parts(msgtype, back)
            assert got == (
                bags.raw.stamp_of(back),
                (pos.x, pos.y, pos.z, ori.x, ori.y, ori.z, ori.w),
            ), (kind, n)


def test_a_fifo_is_refused_without_reading_it(tmp_path: Path) -> None:
    # A named pipe called .bag would block a reader forever (kept out of the bad-input
    # catalogue: its sandbox snapshot would read the pipe too).
    os.mkfifo(tmp_path / "live.bag")
    with pytest.raises(BagError, match=r"live\.bag is not a regular file"):
        bag_info(tmp_path / "live.bag")
    with pytest.raises(BagError, match=r"live\.bag is not a regular file"):
        extract([tmp_path / "live.bag"], tmp_path / "ds", image_topic="/a", pose_topic="/b")


@pytest.mark.parametrize(
    "kw,match",
    [
        ({"age_penalty": float("nan")}, "age_penalty must be a finite number"),
        ({"age_penalty": -1.0}, "age_penalty must be a finite number"),
        ({"max_interval_ns": 1 << 70}, "max_interval_ns must be an integer"),
        ({"max_interval_ns": 1.5}, "max_interval_ns must be an integer"),
        ({"queue_size": 0}, "queue_size must be an integer in \\[1,"),
        ({"max_gap_ns": 0}, "max_gap_ns must be an integer in \\[1,"),
        ({"jpeg_quality": 101}, "jpeg_quality must be an integer in \\[1, 100\\]"),
        ({"mode": "nearest"}, "unknown match mode"),
        ({"image_format": "bmp"}, "image format 'bmp'"),
    ],
)
def test_bad_parameters_are_parameter_errors(
    tmp_path: Path, kw: dict[str, Any], match: str
) -> None:
    with pytest.raises(ParameterError, match=match):
        extract(
            [tmp_path / "never-read.bag"], tmp_path / "ds", image_topic="/a", pose_topic="/b", **kw
        )
    if "image_format" not in kw and "jpeg_quality" not in kw:
        one = np.zeros(1, np.int64)
        with pytest.raises(ParameterError, match=match):
            match_pairs(one, one, np.zeros((1, 3)), np.array([[1.0, 0, 0, 0]]), **kw)
    assert not list(tmp_path.iterdir())


def test_damaged_pose_values_are_dropped_quietly() -> None:
    import warnings

    stamps = np.array([1, 2, 3, 4], np.int64)
    xyz = np.array([[0.0, 0, 0], [1e300, 0, 0], [0, 0, 0], [2e9, 0, 0]])
    q = np.array([[1.0, 0, 0, 0], [1, 0, 0, 0], [1e200, 1e200, 0, 0], [1, 0, 0, 0]])
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no overflow RuntimeWarning on stderr
        t, _, _, dropped = matching.clean_poses(stamps, xyz, q)
    assert t.tolist() == [1] and sum(dropped.values()) == 3


def test_clean_poses_with_a_mask_is_cleaning_the_masked_poses() -> None:
    rng = np.random.default_rng(7)
    n = 500
    stamps = rng.integers(1, 60, n).astype(np.int64)  # many duplicates, unsorted
    xyz = rng.normal(size=(n, 3))
    xyz[::37] = np.nan
    q = rng.normal(size=(n, 4))
    q[::41] = 0.0
    valid = rng.random(n) > 0.3
    got = matching.clean_poses(stamps, xyz, q, valid=valid)
    want = matching.clean_poses(stamps[valid], xyz[valid], q[valid])
    for a, b in zip(got[:3], want[:3], strict=True):
        assert np.array_equal(a, b)
    assert got[3] == want[3] and sum(got[3].values()) > 0


def test_error_text_quotes_bytes_briefly() -> None:
    try:
        (b"\xed" + bytes(range(200))).decode()
    except UnicodeDecodeError as exc:
        text = hints.exc_text(exc)
    assert text.startswith("UnicodeDecodeError: 'utf-8' codec can't decode byte 0xed")
    assert len(text) < 120
    long = hints.exc_text(RuntimeError("bad record " + repr(bytes(range(256)) * 4)))
    assert len(long) < 100 and long.endswith("...'")
    wrapped = hints.exc_text(
        RuntimeError("Bag index looks damaged: ('Header could not be read.',)")
    )
    assert wrapped == "RuntimeError: Bag index looks damaged: Header could not be read"
