"""Visual-localisation exports (Cambridge, 7-Scenes, TUM, COLMAP, kapture), read back.

Every format is read by a reader that is not ours where one exists (evo, kapture,
pycolmap; each test skips without its package) and by labeltools' own importers for
Cambridge and 7-Scenes, and the poses are compared with :func:`camera_poses` of the
frames: positions to 1e-9 m, rotations to 1e-9 rad.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labeltools.camera import Intrinsics, Mount, OnboardCamera, camera_poses
from labeltools.cli import COMMANDS
from labeltools.dataset import Dataset, Step, read_dataset, write_derived
from labeltools.errors import ConfigError, InputError, OutputError, ParameterError
from labeltools.exports import (
    export_7scenes,
    export_cambridge,
    export_colmap,
    export_kapture,
    export_tum,
)
from labeltools.exports._poses import colmap_camera, frame_names, seconds
from labeltools.geometry import quat_to_matrix
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset

SPLITS = ["train"] * 18 + ["val"] * 6 + ["test"] * 6
K = Intrinsics(32, 24, 30.0, 31.0, 15.5, 11.5)
K_DIST = Intrinsics(32, 24, 29.0, 29.5, 16.25, 11.75, (0.1, -0.05, 0.001, 0.002))
# A camera 0.3 m up and 0.1 m forward on the robot, looking ahead and pitched down 0.2 rad.
PITCH = (math.cos(0.1), 0.0, math.sin(0.1), 0.0)
MOUNTED = OnboardCamera(K, Mount.from_ros_body((0.1, 0.02, 0.3), PITCH))
POS_TOL = 1e-9  # metres
ROT_TOL = 1e-9  # radians


@pytest.fixture(autouse=True)
def _commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # The command slots belong to labeltools/cli/__init__.py; make sure export is there.
    monkeypatch.setitem(COMMANDS, "export", "export:export_group")


def _derive(
    src: Dataset,
    out: Path,
    frames: pd.DataFrame,
    *,
    camera: OnboardCamera | None,
    units: str | None = None,
) -> Path:
    card = dataclasses.replace(src.card, camera=camera, units=units or src.card.units)
    return write_derived(
        dataclasses.replace(src, card=card), frames, out, step=Step("test-derive", {})
    )


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("vl")
    make_dataset(base / "raw", n=30)  # mm, planar (x, y, yaw), no split, no camera
    return base


@pytest.fixture(scope="module")
def planar(base: Path) -> Path:
    """30 planar frames in mm, split 18/6/6, with intrinsics and a tilted, offset mount."""
    src = read_dataset(base / "raw")
    frames = src.frames.copy()
    frames["split"] = SPLITS
    return _derive(src, base / "planar", frames, camera=MOUNTED)


@pytest.fixture(scope="module")
def six_dof(base: Path) -> Path:
    """30 frames with z and random quaternions (mm), whose rows are camera poses."""
    src = read_dataset(base / "raw")
    rng = np.random.default_rng(7)
    frames = src.frames.copy()
    q = rng.normal(size=(len(frames), 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    frames["z"] = rng.normal(500.0, 100.0, len(frames))
    frames[["qw", "qx", "qy", "qz"]] = q
    frames["split"] = SPLITS
    return _derive(src, base / "six_dof", frames, camera=OnboardCamera(K_DIST, Mount.identity()))


@pytest.fixture(scope="module")
def bare(base: Path, planar: Path) -> Path:
    """The split planar frames with no onboard camera in the card."""
    src = read_dataset(planar)
    return _derive(src, base / "bare", src.frames, camera=None)


def _expected(path: Path) -> tuple[Dataset, np.ndarray, np.ndarray]:
    """The dataset and its camera-to-world rotations and camera centres in metres."""
    ds = read_dataset(path)
    r_wc, centre = camera_poses(ds.frames, ds.card.camera, ds.card.units)
    return ds, r_wc, centre * (1e-3 if ds.card.units == "mm" else 1.0)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between rotation matrices, accurate near 0 (unlike arccos of the trace)."""
    diff = np.linalg.norm(np.asarray(a) - np.asarray(b), axis=(-2, -1))
    return 2.0 * np.arcsin(np.clip(diff / (2.0 * math.sqrt(2.0)), 0.0, 1.0))


def _rows_by_id(ds: Dataset) -> dict[str, int]:
    return {fid: i for i, fid in enumerate(ds.frames["frame_id"].astype(str))}


# ----------------------------------------------------------------------------- Cambridge


@pytest.mark.parametrize("fixture", ["six_dof", "planar"])
def test_cambridge_round_trip_through_the_importer(
    fixture: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    from labeltools.importers import parse_cambridge

    path: Path = request.getfixturevalue(fixture)
    ds, r_wc, centre = _expected(path)
    if fixture == "six_dof":  # identity mount: the rows' own poses, scaled to metres
        np.testing.assert_allclose(centre[:, 2], ds.frames["z"].to_numpy() / 1000, rtol=1e-15)
    out, report = export_cambridge(path, tmp_path / "cam", copy_images=True)
    assert report.frames == 30 and {k: s.frames for k, s in report.splits.items()} == {
        "train": 18,
        "val": 6,
        "test": 6,
    }
    lines = (out / "dataset_val.txt").read_text().splitlines()
    assert len(lines) == 3 + 6 and lines[3].startswith("run1/000018.png ")

    frames, _ = parse_cambridge(out, check_images=True)
    # The importer reads train and test (as loaders of the original do): 24 frames.
    assert len(frames) == 24 and set(frames["split"].astype(str)) == {"train", "test"}
    assert set(frames["sequence"].astype(str)) == {"run1"}
    rows = [_rows_by_id(ds)[fid] for fid in frames["frame_id"]]
    assert frames["split"].astype(str).tolist() == ds.frames["split"].iloc[rows].tolist()
    got_c = frames[["x", "y", "z"]].to_numpy()
    assert np.abs(got_c - centre[rows]).max() <= POS_TOL
    got_r = quat_to_matrix(frames[["qw", "qx", "qy", "qz"]].to_numpy())
    assert _angle(got_r, r_wc[rows]).max() <= ROT_TOL
    assert not frames["quat_renormalized"].any()


def test_cambridge_lines_hold_world_to_camera(planar: Path, tmp_path: Path) -> None:
    _, r_wc, centre = _expected(planar)
    out, _ = export_cambridge(planar, tmp_path / "cam")
    first = (out / "dataset_train.txt").read_text().splitlines()[3].split()
    assert first[0] == "run1/000000.png"
    c = np.array(first[1:4], float)
    q_cw = np.array(first[4:8], float)
    np.testing.assert_allclose(c, centre[0], atol=1e-12)
    # W P Q R rotates world into camera: the transpose of R_wc.
    assert _angle(quat_to_matrix(q_cw), r_wc[0].T) <= ROT_TOL
    # The optical axis of the pitched camera points down, below the horizon.
    assert r_wc[0][2, 2] < -0.15


# ----------------------------------------------------------------------------- 7-Scenes


def test_7scenes_round_trip_through_the_importer(planar: Path, tmp_path: Path) -> None:
    from labeltools.importers import parse_7scenes

    ds, r_wc, centre = _expected(planar)
    out, report = export_7scenes(planar, tmp_path / "7s", copy_images=True)
    doc = json.loads((out / "export.json").read_text())
    assert doc["sequences"] == {
        "seq-01": {"sequence": "run1", "split": "train", "frames": 18},
        "seq-02": {"sequence": "run1", "split": "val", "frames": 6},
        "seq-03": {"sequence": "run1", "split": "test", "frames": 6},
    }
    assert (out / "TrainSplit.txt").read_text() == "sequence1\n"
    assert (out / "ValSplit.txt").read_text() == "sequence2\n"
    assert (out / "TestSplit.txt").read_text() == "sequence3\n"
    assert report.splits["test"].files == ("TestSplit.txt", "seq-03")

    frames, rep = parse_7scenes(out, require_images=True)
    assert len(frames) == 30 and rep.counts["sequences_unsplit"] == 1  # seq-02: val
    # seq-0N/frame-k is the k-th frame of that sequence's split, in frame order.
    by_split = {s: np.flatnonzero(ds.frames["split"] == s) for s in ("train", "val", "test")}
    folder_split = {k: v["split"] for k, v in doc["sequences"].items()}
    rows = []
    for fid in frames["frame_id"]:
        folder, name = fid.split("/")
        rows.append(int(by_split[folder_split[folder]][int(name.split("-")[1])]))
    # The importer reads TrainSplit/TestSplit only: the val folder comes back unsplit.
    want = [folder_split[f.split("/")[0]] for f in frames["frame_id"]]
    got = [None if pd.isna(v) else str(v) for v in frames["split"]]
    assert got == [None if s == "val" else s for s in want]
    got_c = frames[["x", "y", "z"]].to_numpy()
    assert np.abs(got_c - centre[rows]).max() <= POS_TOL
    got_r = quat_to_matrix(frames[["qw", "qx", "qy", "qz"]].to_numpy())
    assert _angle(got_r, r_wc[rows]).max() <= ROT_TOL


def test_7scenes_gives_each_sequence_and_split_a_folder(planar: Path, tmp_path: Path) -> None:
    src = read_dataset(planar)
    frames = src.frames.copy()
    frames["sequence"] = ["a"] * 10 + ["b"] * 20
    frames["split"] = ["train"] * 5 + ["test"] * 5 + ["train"] * 20
    path = _derive(src, tmp_path / "two", frames, camera=MOUNTED)
    out, _ = export_7scenes(path, tmp_path / "7s")
    doc = json.loads((out / "export.json").read_text())
    assert [(v["sequence"], v["split"], v["frames"]) for v in doc["sequences"].values()] == [
        ("a", "train", 5),
        ("b", "train", 20),
        ("a", "test", 5),
    ]
    assert (out / "TrainSplit.txt").read_text() == "sequence1\nsequence2\n"
    link = out / "seq-03" / "frame-000004.color.png"
    assert link.is_symlink() and os.path.samefile(link, read_dataset(path).image_paths()[9])


# ----------------------------------------------------------------------------- TUM


@pytest.mark.parametrize("pose", ["body", "camera"])
def test_tum_reads_back_with_evo(pose: str, planar: Path, tmp_path: Path) -> None:
    file_interface = pytest.importorskip(
        "evo.tools.file_interface", reason="evo reads TUM files (pip install evo)"
    )
    ds = read_dataset(planar)
    camera = ds.card.camera if pose == "camera" else OnboardCamera(mount=Mount.identity())
    r_wc, centre = camera_poses(ds.frames, camera, "mm")
    out, report = export_tum(planar, tmp_path / "tum", pose=pose)  # type: ignore[arg-type]
    assert report.splits["run1"].files == ("run1.txt",) and report.pose == pose
    traj = file_interface.read_tum_trajectory_file(str(out / "run1.txt"))
    assert traj.num_poses == 30
    t_ns = ds.frames["timestamp_ns"].to_numpy()
    np.testing.assert_allclose(traj.timestamps, t_ns / 1e9, rtol=0, atol=1e-6)
    assert np.abs(traj.positions_xyz - centre / 1000).max() <= POS_TOL
    assert _angle(quat_to_matrix(traj.orientations_quat_wxyz), r_wc).max() <= ROT_TOL
    if pose == "body":  # planar: z = 0 and a rotation about z by yaw
        np.testing.assert_array_equal(traj.positions_xyz[:, 2], 0.0)
        yaw = np.arctan2(r_wc[:, 1, 0], r_wc[:, 0, 0])
        np.testing.assert_allclose(yaw, ds.frames["yaw"].to_numpy(), atol=1e-12)


def test_tum_times_are_exact_and_sorted(base: Path, tmp_path: Path) -> None:
    assert seconds(1_700_000_000_123_456_789) == "1700000000.123456789"
    assert seconds(-1_500_000_000) == "-1.500000000"
    src = read_dataset(base / "raw")
    frames = src.frames.iloc[::-1].reset_index(drop=True)  # newest first
    path = _derive(src, tmp_path / "rev", frames, camera=None)
    out, _ = export_tum(path, tmp_path / "tum")
    lines = (out / "run1.txt").read_text().splitlines()
    assert lines[0].startswith("#")
    # evo splits on single spaces: 8 fields, no doubled or trailing delimiter.
    assert all(len(line.split(" ")) == 8 for line in lines[1:])
    stamps = [line.split(" ")[0] for line in lines[1:]]
    assert stamps == sorted(stamps) and stamps[1] == "1700000000.100000000"


def test_tum_refuses_frames_without_a_time(base: Path, tmp_path: Path) -> None:
    src = read_dataset(base / "raw")
    frames = src.frames.copy()
    frames["timestamp_ns"] = pd.array([None] * len(frames), dtype="Int64")
    path = _derive(src, tmp_path / "untimed", frames, camera=None)
    with pytest.raises(InputError, match=r"30 of 30 frames .* have no timestamp_ns"):
        export_tum(path, tmp_path / "tum")
    assert not (tmp_path / "tum").exists()
    with pytest.raises(ParameterError, match="pose must be"):
        export_tum(path, tmp_path / "tum", pose="robot")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- kapture


def test_kapture_loads_with_the_same_poses_and_camera(six_dof: Path, tmp_path: Path) -> None:
    kapture_csv = pytest.importorskip(
        "kapture.io.csv", reason="kapture reads kapture folders (pip install kapture)"
    )
    ds, r_wc, centre = _expected(six_dof)
    out, report = export_kapture(six_dof, tmp_path / "kap")
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["mapping", "query", "val"]
    for split, folder in (("train", "mapping"), ("val", "val"), ("test", "query")):
        kd = kapture_csv.kapture_from_dir(str(out / folder))
        cam = kd.sensors["onboard"]
        assert cam.camera_type.value == "OPENCV"
        assert cam.camera_params == [32, 24, 29.0, 29.5, 16.75, 12.25, 0.1, -0.05, 0.001, 0.002]
        rows = np.flatnonzero(ds.frames["split"] == split)
        assert len(kd.records_camera) == len(rows) == report.splits[split].frames
        for ts, i in enumerate(rows.tolist()):
            name = kd.records_camera[ts, "onboard"]
            assert name == f"{ds.frames['frame_id'].iat[i]}.png"
            image = out / folder / "sensors" / "records_data" / name
            assert os.path.samefile(image, ds.image_paths()[i])
            world_to_cam = kd.trajectories[ts, "onboard"]
            r_cw = quat_to_matrix(np.array(world_to_cam.r_raw))
            assert _angle(r_cw, r_wc[i].T) <= ROT_TOL
            c = np.array(world_to_cam.inverse().t_raw)
            assert np.abs(c - centre[i]).max() <= POS_TOL


# ----------------------------------------------------------------------------- COLMAP


@pytest.mark.parametrize("fixture", ["six_dof", "planar"])
def test_colmap_model_reads_with_pycolmap(
    fixture: str, request: pytest.FixtureRequest, tmp_path: Path
) -> None:
    pycolmap = pytest.importorskip("pycolmap", reason="pycolmap reads COLMAP models")
    path: Path = request.getfixturevalue(fixture)
    ds, r_wc, centre = _expected(path)
    k = ds.card.camera.intrinsics  # type: ignore[union-attr]
    out, _ = export_colmap(path, tmp_path / "colmap")
    by_name = {f"{fid}.png": i for i, fid in enumerate(ds.frames["frame_id"])}
    for split in ("train", "val", "test"):
        model = pycolmap.Reconstruction(str(out / "sparse" / split))
        (camera,) = model.cameras.values()
        assert (camera.width, camera.height) == (32, 24)
        want = [k.fx, k.fy, k.cx + 0.5, k.cy + 0.5, *k.distortion]
        assert camera.model.name == ("OPENCV" if k.distortion else "PINHOLE")
        np.testing.assert_array_equal(camera.params, want)
        rows = np.flatnonzero(ds.frames["split"] == split)
        assert sorted(im.name for im in model.images.values()) == sorted(
            f"{fid}.png" for fid in ds.frames["frame_id"].iloc[rows]
        )
        for image in model.images.values():
            i = by_name[image.name]
            assert image.image_id == i + 1
            c = np.asarray(image.projection_center())
            assert np.abs(c - centre[i]).max() <= POS_TOL * max(1.0, np.abs(centre[i]).max())
            pose = image.cam_from_world  # a property before pycolmap 3.12, then a method
            r_cw = np.asarray((pose() if callable(pose) else pose).rotation.matrix())
            assert _angle(r_cw, r_wc[i].T) <= ROT_TOL
            assert os.path.samefile(out / "images" / image.name, ds.image_paths()[i])


def test_colmap_query_lists_carry_the_intrinsics(six_dof: Path, tmp_path: Path) -> None:
    out, report = export_colmap(six_dof, tmp_path / "colmap")
    assert sorted(p.name for p in (out / "queries").iterdir()) == [
        "test_with_intrinsics.txt",
        "val_with_intrinsics.txt",
    ]
    camera = (out / "sparse" / "test" / "cameras.txt").read_text().splitlines()[-1]
    lines = (out / "queries" / "test_with_intrinsics.txt").read_text().splitlines()
    assert len(lines) == 6 and lines[0] == f"run1/000024.png {camera.split(' ', 1)[1]}"
    name, model, w, h, *params = lines[0].split(" ")
    assert (model, w, h) == ("OPENCV", "32", "24")
    assert [float(p) for p in params] == [29.0, 29.5, 16.75, 12.25, 0.1, -0.05, 0.001, 0.002]
    assert "queries/test_with_intrinsics.txt" in report.splits["test"].files
    assert not any("queries" in f for f in report.splits["train"].files)


def test_colmap_camera_models() -> None:
    assert colmap_camera(K) == ("PINHOLE", [30.0, 31.0, 16.0, 12.0])
    five = dataclasses.replace(K, distortion=(0.1, 0.0, 0.0, 0.0, 0.01))
    assert colmap_camera(five) == (
        "FULL_OPENCV",
        [30.0, 31.0, 16.0, 12.0, 0.1, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0],
    )
    zeros = dataclasses.replace(K, distortion=(0.0,) * 5)
    assert colmap_camera(zeros)[0] == "PINHOLE"
    tilted = dataclasses.replace(K, distortion=(0.1,) + (0.0,) * 12 + (0.001,))
    with pytest.raises(ConfigError, match="thin-prism/tilt"):
        colmap_camera(tilted)


# ----------------------------------------------------------------------------- shared rules


def test_millimetres_become_metres(planar: Path, tmp_path: Path) -> None:
    """The same scene in mm and in m exports to the same numbers (the mount scaled too)."""
    src = read_dataset(planar)
    frames = src.frames.copy()
    frames[["x", "y"]] = frames[["x", "y"]] / 1000
    metres = _derive(src, tmp_path / "m", frames, camera=MOUNTED, units="m")
    _, rep_mm = export_colmap(planar, tmp_path / "mm-out")
    _, rep_m = export_colmap(metres, tmp_path / "m-out")
    assert "metres (from mm)" in rep_mm.summary() and "(from" not in rep_m.summary()

    def numbers(out: Path) -> np.ndarray:
        lines = (out / "sparse" / "train" / "images.txt").read_text().splitlines()
        return np.array([line.split()[1:8] for line in lines if line and line[0] != "#"], float)

    a, b = numbers(tmp_path / "mm-out"), numbers(tmp_path / "m-out")
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)
    # The robot drove ~10 mm a frame: metres, not millimetres, in the files.
    assert 0.1 < np.abs(a[:, 4:]).max() < 2.0
    doc = json.loads((tmp_path / "mm-out" / "export.json").read_text())
    assert (doc["units"], doc["source_units"], doc["scale_to_metres"]) == ("m", "mm", 0.001)


def test_images_are_links_unless_copied(planar: Path, tmp_path: Path) -> None:
    ds = read_dataset(planar)
    linked, _ = export_cambridge(planar, tmp_path / "linked")
    copied, report = export_cambridge(planar, tmp_path / "copied", copy_images=True)
    a, b = linked / "run1" / "000003.png", copied / "run1" / "000003.png"
    assert a.is_symlink() and Path(os.readlink(a)).is_absolute()
    assert os.path.samefile(a, ds.image_paths()[3])
    assert not b.is_symlink() and b.read_bytes() == ds.image_paths()[3].read_bytes()
    assert report.images == "copied" and "images copied" in report.summary()


def test_missing_camera_parts_are_refused_before_writing(bare: Path, tmp_path: Path) -> None:
    for exporter in (export_cambridge, export_7scenes):
        with pytest.raises(ConfigError, match=r"needs the onboard camera's mount.* no mount"):
            exporter(bare, tmp_path / "x")
    for exporter in (export_colmap, export_kapture):
        with pytest.raises(ConfigError, match="intrinsics and mount.*no intrinsics and no mount"):
            exporter(bare, tmp_path / "x")
    intrinsics_only = OnboardCamera(K)
    with pytest.raises(ConfigError, match=r"has no mount: give onboard_camera=FILE"):
        export_colmap(bare, tmp_path / "x", onboard_camera=intrinsics_only)
    with pytest.raises(ConfigError, match=r"or export robot poses with pose='body'"):
        export_tum(bare, tmp_path / "x", pose="camera")
    assert not (tmp_path / "x").exists()
    # Given as a record, it fills what the card lacks.
    _, report = export_colmap(bare, tmp_path / "ok", onboard_camera=MOUNTED)
    assert report.frames == 30 and "fx=30" in report.camera


def test_unsplit_frames_follow_the_common_rule(planar: Path, tmp_path: Path) -> None:
    src = read_dataset(planar)
    frames = src.frames.copy()
    frames.loc[frames.index[:4], "split"] = None
    part = _derive(src, tmp_path / "part", frames, camera=MOUNTED)
    with pytest.raises(InputError, match=r"4 of 30 frames .* have no split"):
        export_kapture(part, tmp_path / "no")
    _, report = export_kapture(part, tmp_path / "yes", unsplit_as="unsplit")
    assert report.splits["unsplit"].frames == 4 and report.unsplit == 4
    assert (tmp_path / "yes" / "unsplit" / "sensors" / "trajectories.txt").is_file()
    assert "exported as 'unsplit'" in report.summary()
    with pytest.raises(InputError, match="would both be the kapture folder 'query'"):
        export_kapture(part, tmp_path / "clash", unsplit_as="query")


def test_frames_without_a_pose_are_refused(planar: Path, tmp_path: Path) -> None:
    src = read_dataset(planar)
    frames = src.frames.copy()
    frames.loc[5, "x"] = np.nan
    path = _derive(src, tmp_path / "nan", frames, camera=MOUNTED)
    with pytest.raises(InputError, match=r"1 of 30 frames .* no usable pose .* run1/000005"):
        export_cambridge(path, tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_frame_ids_become_safe_unique_names(planar: Path) -> None:
    src = read_dataset(planar)
    frames = src.frames.iloc[:4].copy()
    frames["frame_id"] = ["run1/a b", "run1/a,b", "x/../y", ".hidden"]
    names, changed = frame_names(dataclasses.replace(src, frames=frames), reserved=["run1"])
    assert names == ["run1_/a_b", "run1_/a_b-1", "run1_/x/_/y", "run1_/_hidden"]
    assert changed[0] == ("run1/a b", "run1_/a_b") and len(changed) == 3


def test_report_follows_the_step_report_protocol(planar: Path, tmp_path: Path) -> None:
    from labeltools._typing import StepReport

    _, report = export_7scenes(planar, tmp_path / "7s")
    shown: StepReport = report
    assert shown.warnings == ()
    assert shown.summary().startswith(
        "export 7scenes: 30 frames: train 18, val 6, test 6; camera poses in metres (from mm)"
    )
    doc = shown.to_json()
    assert doc["units"] == "m" and doc["splits"]["val"]["files"] == ["ValSplit.txt", "seq-02"]
    assert json.dumps(doc)


def test_same_dataset_same_files(planar: Path, tmp_path: Path) -> None:
    for exporter in (export_cambridge, export_7scenes, export_colmap, export_kapture):
        a, _ = exporter(planar, tmp_path / f"{exporter.__name__}-a")
        b, _ = exporter(planar, tmp_path / f"{exporter.__name__}-b")
        for f in a.rglob("*"):
            if f.is_file() and not f.is_symlink() and f.name != ".labeltools":
                assert f.read_bytes() == (b / f.relative_to(a)).read_bytes(), f


# ----------------------------------------------------------------------------- CLI


def _camera_file(path: Path, k: Intrinsics, *, mount: bool) -> Path:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("camera_matrix", k.matrix)
    fs.write("distortion_coefficients", np.array([list(k.distortion) or [0.0] * 5]))
    fs.write("image_width", k.width)
    fs.write("image_height", k.height)
    if mount:
        fs.write("mount_translation_m", np.array([[0.1, 0.02, 0.3]]))
        fs.write("mount_rotation", np.array([list(PITCH)]))
        fs.write("mount_convention", "ros")
    fs.release()
    return path


@pytest.mark.parametrize(
    ("fmt", "expect"),
    [
        ("cambridge", "dataset_test.txt"),
        ("7scenes", "seq-03/frame-000005.pose.txt"),
        ("tum", "run1.txt"),
        ("colmap", "sparse/test/images.txt"),
        ("kapture", "query/sensors/trajectories.txt"),
    ],
)
def test_cli_exports_end_to_end(fmt: str, expect: str, planar: Path, tmp_path: Path) -> None:
    out = tmp_path / fmt
    code, stdout, stderr = run_cli("export", fmt, planar, "-o", out)
    assert code == 0, stderr
    assert stdout.startswith(f"export {fmt}: 30 frames: ") and f"Wrote {out}." in stdout
    assert (out / expect).is_file() and (out / "README.md").is_file()
    assert json.loads((out / ".labeltools").read_text())["kind"] == "export"
    # An existing output: refused with one line, then replaced with --overwrite.
    code, _, stderr = run_cli("export", fmt, planar, "-o", out)
    assert code == 1 and stderr.startswith("error: ") and stderr.count("\n") == 1
    assert "already exists" in stderr and "--overwrite" in stderr
    code, _, stderr = run_cli("export", fmt, planar, "-o", out, "--overwrite")
    assert code == 0, stderr


@pytest.mark.parametrize("fmt", ["cambridge", "7scenes", "colmap", "kapture"])
def test_cli_refuses_a_missing_camera_in_one_line(fmt: str, bare: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    code, _, stderr = run_cli("export", fmt, bare, "-o", out)
    assert code == 1 and stderr.startswith("error: ") and stderr.count("\n") == 1
    assert f"export {fmt} needs the onboard camera's" in stderr
    assert "give --onboard-camera FILE" in stderr and "onboard_camera=" not in stderr
    assert not out.exists()


def test_cli_tum_camera_poses_need_the_mount(bare: Path, tmp_path: Path) -> None:
    code, _, stderr = run_cli("export", "tum", bare, "-o", tmp_path / "a", "--pose", "camera")
    assert code == 1 and stderr.count("\n") == 1 and "--pose body" in stderr
    code, stdout, stderr = run_cli("export", "tum", bare, "-o", tmp_path / "b")
    assert code == 0 and "body poses" in stdout, stderr


def test_cli_onboard_camera_file_goes_over_the_card(
    bare: Path, planar: Path, tmp_path: Path
) -> None:
    pycolmap = pytest.importorskip("pycolmap", reason="pycolmap reads COLMAP models")
    cam_file = _camera_file(tmp_path / "onboard.yaml", K_DIST, mount=True)
    out = tmp_path / "colmap"
    code, stdout, stderr = run_cli(
        "export", "colmap", bare, "-o", out, "--onboard-camera", cam_file
    )
    assert code == 0, stderr
    (camera,) = pycolmap.Reconstruction(str(out / "sparse" / "train")).cameras.values()
    np.testing.assert_array_equal(
        camera.params, [29.0, 29.5, 16.75, 12.25, 0.1, -0.05, 0.001, 0.002]
    )
    # The file's mount is the card's (MOUNTED), so the poses equal the planar export's.
    ref, _ = export_colmap(planar, tmp_path / "ref")
    assert (out / "sparse/val/images.txt").read_text() == (
        ref / "sparse/val/images.txt"
    ).read_text()
    # Intrinsics only in the file: the card's mount stays (none here), so still refused.
    code, _, stderr = run_cli(
        "export",
        "kapture",
        bare,
        "-o",
        tmp_path / "k",
        "--onboard-camera",
        _camera_file(tmp_path / "k.yaml", K, mount=False),
    )
    assert code == 1 and "has no mount" in stderr


def test_cli_refuses_unsplit_frames_and_the_input(base: Path, planar: Path, tmp_path: Path) -> None:
    raw = base / "raw"
    cam_file = _camera_file(tmp_path / "onboard.yaml", K, mount=True)
    code, _, stderr = run_cli(
        "export", "cambridge", raw, "-o", tmp_path / "a", "--onboard-camera", cam_file
    )
    assert code == 1 and "has no split" in stderr and "--unsplit-as train" in stderr
    code, stdout, stderr = run_cli(
        "export",
        "cambridge",
        raw,
        "-o",
        tmp_path / "b",
        "--onboard-camera",
        cam_file,
        "--unsplit-as",
        "train",
        "--copy-images",
    )
    assert code == 0, stderr
    assert sorted(p.name for p in (tmp_path / "b").glob("dataset_*.txt")) == ["dataset_train.txt"]
    assert not (tmp_path / "b" / "run1" / "000000.png").is_symlink()
    code, _, stderr = run_cli("export", "colmap", planar, "-o", planar / "colmap")
    assert code == 1 and "inside the input" in stderr and not (planar / "colmap").exists()


def test_library_names_parameters_not_flags(bare: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as err:
        export_colmap(bare, tmp_path / "x")
    assert "onboard_camera=FILE" in str(err.value) and "--onboard-camera" not in str(err.value)
    with pytest.raises(OutputError):
        export_colmap(bare, bare, onboard_camera=MOUNTED, overwrite=True)
