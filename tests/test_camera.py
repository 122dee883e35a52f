"""The onboard camera model: records, the camera file, the card, camera poses, its sources."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labeltools.camera import (
    ROS_BODY_TO_OPTICAL,
    Intrinsics,
    Mount,
    OnboardCamera,
    camera_poses,
    read_onboard_camera,
    save_onboard_camera,
)
from labeltools.card import Card
from labeltools.dataset import read_dataset
from labeltools.errors import ConfigError, SchemaError
from labeltools.geometry import quat_from_yaw, quat_to_matrix
from labeltools.synth.onboard import ONBOARD_CAMERA_Z, onboard_view, simulated_camera
from tests.factories.cli import run_cli
from tests.factories.trees import make_7scenes_scene, make_cambridge_scene

CAM = OnboardCamera(
    Intrinsics(640, 480, 500.0, 510.0, 319.5, 239.5, (0.1, -0.05, 0.001, 0.002, 0.0)),
    Mount((0.1, -0.02, 0.3), (0.5, -0.5, 0.5, -0.5)),
    {"intrinsics": "test", "mount": "test"},
)


# ------------------------------------------------------------------ records and the card


def test_card_round_trips_the_camera_and_old_cards_have_none() -> None:
    card = Card(name="x", camera=CAM)
    doc = json.loads(json.dumps(card.to_json()))
    assert doc["onboard_camera"]["mount"]["translation_m"] == [0.1, -0.02, 0.3]
    assert Card.from_json(doc).camera == CAM
    del doc["onboard_camera"]
    assert Card.from_json(doc).camera is None
    assert "onboard_camera" not in Card(name="x").to_json()


def test_a_malformed_card_camera_is_a_schema_error() -> None:
    doc = Card(name="x", camera=CAM).to_json()
    doc["onboard_camera"]["intrinsics"]["fx"] = -1
    with pytest.raises(SchemaError, match="onboard_camera"):
        Card.from_json(doc)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"width": 0}, "image size"),
        ({"fx": 0.0}, "focal"),
        ({"cx": math.nan}, "non-finite"),
        ({"distortion": (0.1, 0.2, 0.3)}, "4, 5, 8, 12 or 14"),
    ],
)
def test_intrinsics_are_checked(kwargs: dict[str, object], match: str) -> None:
    base: dict[str, object] = {
        "width": 640, "height": 480, "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0,
    }  # fmt: skip
    with pytest.raises(ConfigError, match=match):
        Intrinsics(**{**base, **kwargs})  # type: ignore[arg-type]


def test_mount_rotation_must_be_a_unit_quaternion_and_is_made_canonical() -> None:
    with pytest.raises(ConfigError, match="unit quaternion"):
        Mount((0, 0, 0), (1.0, 1.0, 0.0, 0.0))
    assert Mount((0, 0, 0), (-1.0, 0.0, 0.0, 0.0)).rotation == (1.0, 0.0, 0.0, 0.0)


def test_ros_body_frame_turns_into_the_optical_frame() -> None:
    r = quat_to_matrix(np.asarray(ROS_BODY_TO_OPTICAL))
    # Optical z (forward) is body x; optical x (right) is body -y; optical y (down) is -z.
    assert np.allclose(r[:, 2], [1, 0, 0])
    assert np.allclose(r[:, 0], [0, -1, 0])
    assert np.allclose(r[:, 1], [0, 0, -1])
    # A camera frame yawed 90 deg left on the robot looks along body +y.
    m = Mount.from_ros_body((0, 0, 0), tuple(quat_from_yaw(math.pi / 2)))
    assert np.allclose(quat_to_matrix(np.asarray(m.rotation))[:, 2], [0, 1, 0])


# ------------------------------------------------------------------ the camera file


def test_camera_file_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    save_onboard_camera(CAM, path)
    back = read_onboard_camera(path)
    assert back.intrinsics == CAM.intrinsics
    assert back.mount is not None and CAM.mount is not None
    assert np.allclose(back.mount.translation_m, CAM.mount.translation_m, atol=1e-15)
    assert np.allclose(back.mount.rotation, CAM.mount.rotation, atol=1e-15)
    assert back.source == {"intrinsics": "cam.yaml", "mount": "cam.yaml"}


def test_camera_file_ros_convention_and_no_mount(tmp_path: Path) -> None:
    k = "camera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
    k += "  data: [500., 0., 320., 0., 500., 240., 0., 0., 1.]\n"
    head = "%YAML:1.0\n---\nimage_width: 640\nimage_height: 480\n" + k
    (tmp_path / "plain.yaml").write_text(head)
    plain = read_onboard_camera(tmp_path / "plain.yaml")
    assert plain.mount is None and plain.intrinsics is not None
    assert plain.intrinsics.fx == 500.0
    ros = head + "mount_translation_m: [0.2, 0.0, 0.1]\nmount_convention: ros\n"
    (tmp_path / "ros.yaml").write_text(ros)
    mount = read_onboard_camera(tmp_path / "ros.yaml").mount
    assert mount is not None
    assert np.allclose(mount.rotation, ROS_BODY_TO_OPTICAL)
    assert mount.translation_m == (0.2, 0.0, 0.1)


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        ("", "image_width"),
        ("image_width: 640\nimage_height: 480\nmount_rotation: [1., 0., 0., 0.]\n", "without"),
        ("image_width: 640\nimage_height: 480\nmount_translation_m: [0., 0.]\n", "3 values"),
        (
            "image_width: 640\nimage_height: 480\nmount_translation_m: [0., 0., 0.]\n"
            "mount_convention: enu\n",
            "optical or ros",
        ),
    ],
)
def test_bad_camera_files_are_refused(tmp_path: Path, extra: str, match: str) -> None:
    text = "%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n"
    text += "  data: [500., 0., 320., 0., 500., 240., 0., 0., 1.]\n" + extra
    (tmp_path / "c.yaml").write_text(text)
    with pytest.raises(ConfigError, match=match):
        read_onboard_camera(tmp_path / "c.yaml")


# ------------------------------------------------------------------ camera poses


def test_camera_poses_compose_body_pose_and_mount() -> None:
    rng = np.random.default_rng(3)
    frames = pd.DataFrame(
        {"x": rng.uniform(0, 5, 6), "y": rng.uniform(0, 5, 6), "yaw": rng.uniform(-3, 3, 6)}
    )
    r_wc, c = camera_poses(frames, CAM, "m")
    assert CAM.mount is not None
    r_bc = quat_to_matrix(np.asarray(CAM.mount.rotation))
    for i, row in frames.iterrows():
        r_wb = quat_to_matrix(quat_from_yaw(row["yaw"]))
        assert np.allclose(r_wc[i], r_wb @ r_bc, atol=1e-12)
        expect = np.array([row["x"], row["y"], 0.0]) + r_wb @ np.asarray(CAM.mount.translation_m)
        assert np.allclose(c[i], expect, atol=1e-12)
    # Millimetre datasets get the mount scaled; positions are the dataset's own.
    r_mm, c_mm = camera_poses(frames.assign(x=frames.x * 1000, y=frames.y * 1000), CAM, "mm")
    assert np.allclose(r_mm, r_wc) and np.allclose(c_mm, c * 1000)


def test_camera_poses_use_the_quaternion_where_given_and_identity_mount_is_exact() -> None:
    q = np.array([[0.8, 0.2, 0.4, 0.4]])
    q /= np.linalg.norm(q)
    frames = pd.DataFrame(
        {"x": [1.5], "y": [2.5], "z": [0.7], "yaw": [0.0],
         "qw": q[:, 0], "qx": q[:, 1], "qy": q[:, 2], "qz": q[:, 3]}
    )  # fmt: skip
    r_wc, c = camera_poses(frames, OnboardCamera(mount=Mount.identity()), "m")
    assert np.array_equal(r_wc[0], quat_to_matrix(q[0]))
    assert np.array_equal(c[0], [1.5, 2.5, 0.7])


def test_camera_poses_without_a_mount_say_how_to_give_one() -> None:
    frames = pd.DataFrame({"x": [0.0], "y": [0.0], "yaw": [0.0]})
    with pytest.raises(ConfigError, match="--onboard-camera"):
        camera_poses(frames, None)
    with pytest.raises(ConfigError, match="mount"):
        camera_poses(frames, OnboardCamera(intrinsics=CAM.intrinsics))


# ------------------------------------------------------------------ the simulated camera


def test_simulated_camera_projects_where_the_renderer_draws() -> None:
    """The wall's top edge straight ahead lands on the row the camera model predicts."""
    cam = simulated_camera()
    assert cam.intrinsics is not None
    x, y, yaw = 400.0, 300.0, 0.3
    img = onboard_view(x, y, yaw, arena_width=1200.0, arena_height=900.0)
    # Straight ahead the ray meets the wall x = 1200 or y = 900, whichever is first.
    t = min((1200.0 - x) / math.cos(yaw), (900.0 - y) / math.sin(yaw))
    top = np.array([x + t * math.cos(yaw), y + t * math.sin(yaw), 300.0])  # wall height 300 mm
    r_wc, c = camera_poses(pd.DataFrame({"x": [x], "y": [y], "yaw": [yaw]}), cam, "mm")
    p_cam = r_wc[0].T @ (top - c[0])
    u, v, _ = cam.intrinsics.matrix @ (p_cam / p_cam[2])
    assert abs(u - cam.intrinsics.cx) < 1e-9  # straight ahead is the principal point column
    column = img[:, round(cam.intrinsics.cx)].astype(int)
    sky = np.array([225, 215, 205])
    first_wall_row = int(np.argmax(np.abs(column - sky).sum(axis=1) > 30))
    assert abs(first_wall_row - v) <= 1.0
    assert c[0][2] == pytest.approx(ONBOARD_CAMERA_Z)


# ------------------------------------------------------------------ sources of the camera


def test_sync_puts_the_onboard_camera_in_the_card_and_later_steps_keep_it(
    session_with_poses: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    onboard, poses, camera_file = session_with_poses
    raw = tmp_path / "raw"
    code, _, err = run_cli(
        "sync", str(onboard), "--poses", str(poses), "--onboard-camera", str(camera_file),
        "-o", str(raw),
    )  # fmt: skip
    assert code == 0, err
    ds = read_dataset(raw)
    assert ds.card.camera is not None
    assert ds.card.camera.intrinsics == simulated_camera().intrinsics
    assert "onboard_camera" in ds.card.provenance[-1].inputs
    thinned = tmp_path / "thin"
    assert run_cli("thin", str(raw), "--threshold", "3", "-o", str(thinned))[0] == 0
    assert read_dataset(thinned).card.camera == ds.card.camera


def test_sync_refuses_to_write_over_its_camera_file(
    session_with_poses: tuple[Path, Path, Path],
) -> None:
    onboard, poses, camera_file = session_with_poses
    before = camera_file.read_bytes()
    code, _, err = run_cli(
        "sync", str(onboard), "--poses", str(poses), "--onboard-camera", str(camera_file),
        "-o", str(camera_file), "--overwrite",
    )  # fmt: skip
    assert code == 1 and err.count("error:") == 1, err
    assert camera_file.read_bytes() == before


@pytest.fixture(scope="module")
def session_with_poses(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    from tests.factories.sessions import make_session

    base = tmp_path_factory.mktemp("cam")
    info = make_session(base)
    poses = base / "poses.parquet"
    code, _, err = run_cli(
        "aruco-track", str(info.video), "--arena", str(info.arena_file), "--camera",
        str(info.camera_file), "--times", str(info.times), "-o", str(poses),
    )  # fmt: skip
    assert code == 0, err
    return info.onboard_dir, poses, info.onboard_camera_file


def test_importers_record_the_camera(tmp_path: Path) -> None:
    from labeltools.importers import import_7scenes, import_cambridge

    scene = make_7scenes_scene(tmp_path / "7s", {1: [np.eye(4)], 2: [np.eye(4)]})
    cam7 = read_dataset(import_7scenes(scene, tmp_path / "o7")).card.camera
    assert cam7 is not None and cam7.mount == Mount.identity()
    assert cam7.intrinsics is not None and (cam7.intrinsics.fx, cam7.intrinsics.cx) == (585, 320)
    line = "seq1/frame00001.png 1.0 2.0 3.0 1.0 0.0 0.0 0.0"
    kings = make_cambridge_scene(
        tmp_path / "cb", train=[line], test=[line.replace("1.png", "2.png")]
    )
    camc = read_dataset(import_cambridge(kings, tmp_path / "oc")).card.camera
    assert camc is not None and camc.mount == Mount.identity() and camc.intrinsics is None
