"""``labeltools sync`` end to end: onboard frames labelled from an aruco-track poses file."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from labeltools.dataset import read_dataset, read_table
from labeltools.errors import InputError
from labeltools.onboard import SyncOptions, read_onboard, sync_frames
from tests.factories.cli import run_cli as run

SEED = 7302
OFFSET_MS = 40


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("sync") / "session"
    code, _, err = run(
        "simulate",
        "-o",
        str(root),
        "--seed",
        str(SEED),
        "--frames",
        "120",
        "--onboard-offset-ms",
        str(OFFSET_MS),
    )
    assert code == 0, err
    code, _, err = run(
        "aruco-track",
        str(root / "overhead.mp4"),
        "--arena",
        str(root / "arena.toml"),
        "--camera",
        str(root / "camera.yaml"),
        "--times",
        str(root / "overhead_times.csv"),
        "-o",
        str(root / "poses.parquet"),
    )
    assert code == 0, err
    return root


def _errors(ds_path: Path, session: Path) -> np.ndarray:
    frames = read_dataset(ds_path).frames
    truth = read_table(session / "onboard_truth.parquet", kind="poses")
    m = frames.merge(
        truth, left_on="timestamp_ns", right_on="onboard_timestamp_ns", suffixes=("", "_t")
    )
    assert len(m) == len(frames)
    return np.hypot(m["x"] - m["x_t"], m["y"] - m["y_t"]).to_numpy()


def test_sync_with_the_right_offset(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    code, stdout, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(out),
    )
    assert code == 0, err
    n_onboard = len(list((session / "onboard").glob("*.png")))
    ds = read_dataset(out)
    f = ds.frames
    # Frames captured before the first / after the last overhead pose are not labelled.
    assert len(f) >= n_onboard - 2
    assert f"{len(f)} of {n_onboard} onboard frames labelled" in stdout
    err_mm = _errors(out, session)
    assert np.median(err_mm) <= 1.0
    from labeltools.tracking import evaluate

    m = evaluate(
        f,
        read_table(session / "onboard_truth.parquet", kind="poses"),
        on=("timestamp_ns", "onboard_timestamp_ns"),
    )
    assert m["n_frames"] == len(f) and m["pos_err_median"] == pytest.approx(np.median(err_mm))
    assert err_mm.max() < 3.0
    assert (f["pose_source"].astype(str) == "aruco").all()
    assert (f["pose_dt_ns"] >= 0).all() and (f["pose_dt_ns"] <= 17_000_000).all()
    assert ds.units == "mm"
    # Images are hard links into images/, relative paths.
    first = out / f["image_path"].iloc[0]
    assert f["image_path"].iloc[0].startswith("images/") and first.is_file()
    src = session / "onboard" / first.name
    assert first.stat().st_ino == src.stat().st_ino
    card = json.loads((out / "dataset.json").read_text())
    step = card["provenance"][-1]
    assert step["step"] == "sync" and step["parameters"]["offset_ms"] == OFFSET_MS
    assert card["extra"]["tracking"]["n_tracked"] == 120
    assert f["sequence"].astype(str).unique().tolist() == ["session"]


def test_wrong_offset_is_worse(session: Path, tmp_path: Path) -> None:
    code, _, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "poses.parquet"),
        "-o",
        str(tmp_path / "ds"),
    )
    assert code == 0, err
    right = tmp_path / "right"
    run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(right),
    )
    # The robot often stands still (then the offset does not matter): compare means.
    assert np.mean(_errors(tmp_path / "ds", session)) > 10 * np.mean(_errors(right, session))


def test_unlabelled_frames_are_counted_by_reason(session: Path, tmp_path: Path) -> None:
    poses = read_table(session / "poses.parquet", kind="poses")
    poses.attrs["units"] = "mm"
    lost = poses.copy()
    lost.loc[40:60, ["x", "y", "yaw"]] = np.nan
    lost["status"] = np.where(lost.index.isin(range(40, 61)), "lost", "tracked")
    out, rep = sync_frames(
        session / "onboard", lost, tmp_path / "ds", offset_ms=OFFSET_MS, max_gap_ms=100
    )
    n = len(read_dataset(out).frames)
    assert rep.n_labelled == n and rep.n_frames == n + sum(rep.dropped.values())
    assert sum(v for k, v in rep.dropped.items() if k in ("gap", "nan-neighbour")) >= 5
    assert "not labelled" in rep.summary()
    # Only 'tracked' rows are source poses: interpolated ones do not extend the reach.
    interp = poses.copy()
    interp["status"] = np.where(interp.index.isin(range(40, 61)), "interpolated", "tracked")
    _, rep2 = sync_frames(
        session / "onboard", interp, tmp_path / "ds2", offset_ms=OFFSET_MS, max_gap_ms=100
    )
    assert rep2.n_labelled == rep.n_labelled


def test_options_record_and_single_keywords_agree(session: Path, tmp_path: Path) -> None:
    poses = session / "poses.parquet"
    _, by_keyword = sync_frames(
        session / "onboard", poses, tmp_path / "a", offset_ms=OFFSET_MS, max_gap_ms=100
    )
    record = SyncOptions(offset_ms=OFFSET_MS, max_gap_ms=100)
    _, by_record = sync_frames(session / "onboard", poses, tmp_path / "b", options=record)
    # A keyword replaces the record's field.
    base = SyncOptions(offset_ms=0.0, max_gap_ms=100)
    _, mixed = sync_frames(
        session / "onboard", poses, tmp_path / "c", options=base, offset_ms=OFFSET_MS
    )
    assert by_keyword.to_json() == by_record.to_json() == mixed.to_json()
    frames = [read_dataset(tmp_path / d).frames for d in "abc"]
    pd.testing.assert_frame_equal(frames[0], frames[1])
    pd.testing.assert_frame_equal(frames[0], frames[2])
    with pytest.raises(TypeError, match="offset"):
        sync_frames(session / "onboard", poses, tmp_path / "d", offset=5)  # type: ignore[call-arg]
    assert not (tmp_path / "d").exists()


def test_no_frame_can_be_labelled(session: Path, tmp_path: Path) -> None:
    code, _, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        "-100000",
        "-o",
        str(tmp_path / "ds"),
    )
    assert code == 1
    assert "none of the" in err and "--offset-ms" in err and "after the last pose" not in err
    assert not (tmp_path / "ds").exists()


def test_csv_and_video_sources(session: Path, tmp_path: Path) -> None:
    names = sorted(p.name for p in (session / "onboard").glob("*.png"))[:12]
    csv = tmp_path / "frames.csv"
    # Paths in the CSV are relative to the CSV's folder.
    rel = [os.path.relpath(session / "onboard" / n, csv.parent) for n in names]
    pd.DataFrame({"image": rel, "timestamp_ns": [int(n[:-4]) for n in names]}).to_csv(
        csv, index=False
    )
    code, stdout, err = run(
        "sync",
        str(csv),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(tmp_path / "ds_csv"),
    )
    assert code == 0, err
    assert np.median(_errors(tmp_path / "ds_csv", session)) <= 1.0
    # A video of the same frames with a times file.
    video = tmp_path / "onboard.avi"
    first = cv2.imread(str(session / "onboard" / names[0]))
    h, w = first.shape[:2]
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    for n in names:
        writer.write(cv2.imread(str(session / "onboard" / n)))
    writer.release()
    times = tmp_path / "onboard_times.csv"
    pd.DataFrame({"frame": range(len(names)), "timestamp_ns": [int(n[:-4]) for n in names]}).to_csv(
        times, index=False
    )
    code, _, err = run(
        "sync",
        str(video),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(tmp_path / "ds_vid"),
    )
    assert code == 1 and "--times" in err
    code, stdout, err = run(
        "sync",
        str(video),
        "--poses",
        str(session / "poses.parquet"),
        "--times",
        str(times),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(tmp_path / "ds_vid"),
    )
    assert code == 0, err
    ds = read_dataset(tmp_path / "ds_vid")
    assert len(ds.frames) == len(names)
    assert np.median(_errors(tmp_path / "ds_vid", session)) <= 1.0
    img = ds.load_images(grayscale=True)
    assert img.shape == (len(names), h, w)
    assert "encoded as PNG" in stdout


def test_bad_frames_inputs(session: Path, tmp_path: Path) -> None:
    d = tmp_path / "frames"
    d.mkdir()
    cv2.imwrite(str(d / "img_0001.png"), np.zeros((8, 8), np.uint8))
    with pytest.raises(
        InputError, match="not named by their timestamp in ns .*img_0001.png.*image,timestamp_ns"
    ):
        read_onboard(d)
    bad_csv = tmp_path / "f.csv"
    bad_csv.write_text("path,stamp\nx.png,1\n")
    with pytest.raises(InputError, match="f.csv needs a header with columns image,timestamp_ns"):
        read_onboard(bad_csv)
    bad_csv.write_text("image,timestamp_ns\nmissing.png,1\n")
    with pytest.raises(InputError, match="f.csv, line 2: image .*missing.png does not exist"):
        read_onboard(bad_csv)
    code, _, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "truth.parquet"),
        "-o",
        str(tmp_path / "ds"),
    )
    # truth.parquet is a valid poses table, with units: it labels fine.
    assert code == 0, err
    not_poses = tmp_path / "x.parquet"
    not_poses.write_bytes(b"PAR1 nope")
    code, _, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(not_poses),
        "-o",
        str(tmp_path / "ds2"),
    )
    assert code == 1 and "x.parquet" in err


def test_skip_bad_images_leaves_them_out_and_counts_them(session: Path, tmp_path: Path) -> None:
    frames = tmp_path / "onboard"
    shutil.copytree(session / "onboard", frames)
    imgs = sorted(frames.glob("*.png"))
    imgs[5].write_bytes(imgs[5].read_bytes()[:1000])  # truncated
    imgs[9].write_bytes(b"")
    args = ["sync", str(frames), "--poses", str(session / "poses.parquet")]
    args += ["--offset-ms", str(OFFSET_MS)]
    code, _, err = run(*args, "-o", str(tmp_path / "refused"))
    assert code == 1 and imgs[5].name in err and "2 unreadable images in all" in err
    assert not (tmp_path / "refused").exists()
    code, stdout, err = run(*args, "--skip-bad-images", "-o", str(tmp_path / "ds"))
    assert code == 0, err
    names = set(read_dataset(tmp_path / "ds").frames["frame_id"])
    assert imgs[5].stem not in names and imgs[9].stem not in names
    assert "2 unreadable images" in stdout and "warning: left out 2 unreadable image(s)" in err
    card = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert card["provenance"][-1]["summary"]["dropped"]["bad-image"] == 2


def test_poses_without_units(session: Path, tmp_path: Path) -> None:
    poses = read_table(session / "poses.parquet", kind="poses")
    poses.attrs.clear()
    with pytest.raises(InputError, match="units"):
        sync_frames(session / "onboard", poses, tmp_path / "ds")
    out, rep = sync_frames(
        session / "onboard", poses, tmp_path / "ds", units="mm", offset_ms=OFFSET_MS
    )
    assert rep.n_labelled > 0 and read_dataset(out).units == "mm"


QUALITY = ("status", "reproj_err_px", "marker_px", "n_anchors")


def _nearest_rows(poses: pd.DataFrame, q: np.ndarray, source: np.ndarray) -> np.ndarray:
    """Row of the nearest source pose to each overhead time in ``q`` (earlier on a tie)."""
    t = poses["timestamp_ns"].to_numpy()
    rows = np.flatnonzero(source)
    d = np.abs(t[rows][None, :] - q[:, None])
    return rows[np.argmin(d, axis=1)]  # argmin takes the first (earlier) on a tie


def test_tracking_quality_columns_and_arena_in_the_card(session: Path, tmp_path: Path) -> None:
    out = tmp_path / "ds"
    code, _, err = run(
        "sync",
        str(session / "onboard"),
        "--poses",
        str(session / "poses.parquet"),
        "--offset-ms",
        str(OFFSET_MS),
        "-o",
        str(out),
    )
    assert code == 0, err
    ds = read_dataset(out)
    f = ds.frames
    poses = read_table(session / "poses.parquet", kind="poses")
    assert (poses["status"].astype(str) == "tracked").all()
    # Every overhead frame is tracked: no frame bridges a tracker gap.
    assert f["status"].astype(str).tolist() == ["tracked"] * len(f)
    q = f["timestamp_ns"].to_numpy() - OFFSET_MS * 1_000_000
    rows = _nearest_rows(poses, q, np.ones(len(poses), bool))
    for c in ("reproj_err_px", "marker_px", "n_anchors"):
        np.testing.assert_array_equal(f[c].to_numpy(), poses[c].to_numpy()[rows], err_msg=c)
    assert np.isfinite(f["reproj_err_px"]).all() and (f["n_anchors"] >= 3).all()
    card = json.loads((out / "dataset.json").read_text())
    for c in QUALITY:
        assert c in card["columns"] and "(undocumented)" not in card["columns"][c]
    arena = card["extra"]["arena"]
    assert arena["units"] == "mm" and arena["dictionary"] == "DICT_4X4_50"
    assert (arena["width"], arena["height"]) == (1200.0, 900.0)
    assert [a["id"] for a in arena["anchors"]] == [0, 1, 2, 3]
    assert arena["anchors"][0] == {"id": 0, "x": 80.0, "y": 80.0, "size": 70.0, "yaw_deg": 0.0}
    assert arena["robot"]["id"] == 7 and arena["robot"]["height"] == 150.0
    # The report reads it as an outline with four anchor markers.
    from labeltools.report import parse_arena

    parsed = parse_arena(ds.card.extra, ds.units)
    assert parsed.rect == (0.0, 0.0, 1200.0, 900.0) and parsed.anchor_ids == ("0", "1", "2", "3")


def test_status_marks_frames_interpolated_across_a_tracker_gap(
    session: Path, tmp_path: Path
) -> None:
    from labeltools.onboard import read_poses

    poses = read_poses(session / "poses.parquet")
    gap = range(40, 46)  # six overhead frames (~200 ms) the tracker only interpolated
    poses["status"] = np.where(poses.index.isin(gap), "interpolated", "tracked")
    poses.loc[42, "reproj_err_px"] = 99.0  # never a source: must not leak into the frames
    out, rep = sync_frames(
        session / "onboard", poses, tmp_path / "ds", offset_ms=OFFSET_MS, max_gap_ms=300
    )
    f = read_dataset(out).frames
    assert rep.n_labelled == len(f)
    t = poses["timestamp_ns"].to_numpy()
    q = f["timestamp_ns"].to_numpy() - OFFSET_MS * 1_000_000
    inside = (q > t[39]) & (q < t[46])
    assert inside.sum() >= 1
    status = f["status"].astype(str).to_numpy()
    assert (status[inside] == "interpolated").all() and (status[~inside] == "tracked").all()
    source = poses["status"].to_numpy() == "tracked"
    rows = _nearest_rows(poses, q, source)
    assert set(rows[inside]) <= {39, 46}
    for c in ("reproj_err_px", "marker_px", "n_anchors"):
        np.testing.assert_array_equal(f[c].to_numpy(), poses[c].to_numpy()[rows], err_msg=c)
    assert (f["reproj_err_px"] < 99.0).all()
    # evaluate() scores frames labelled across the gap separately.
    from labeltools.tracking import evaluate

    m = evaluate(
        f,
        read_table(session / "onboard_truth.parquet", kind="poses"),
        on=("timestamp_ns", "onboard_timestamp_ns"),
    )
    assert m["n_tracked"] == len(f) - inside.sum()
    assert np.isfinite(m["interp_pos_err_median"])


def test_poses_without_quality_columns_add_none(session: Path, tmp_path: Path) -> None:
    # truth.parquet is a plain poses table: no tracker columns, no arena in its metadata.
    out, _ = sync_frames(
        session / "onboard", session / "truth.parquet", tmp_path / "ds", offset_ms=OFFSET_MS
    )
    ds = read_dataset(out)
    assert not set(QUALITY) & set(ds.frames.columns)
    assert "arena" not in ds.card.extra and not set(QUALITY) & set(ds.card.columns)
    # A DataFrame straight from the tracker carries the arena in its attrs.
    from labeltools.tracking import track_video

    poses, report = track_video(
        session / "overhead.mp4",
        session / "arena.toml",
        camera=session / "camera.yaml",
        times=session / "overhead_times.csv",
    )
    assert poses.attrs["arena"] == report.arena and report.arena["anchors"]
    out2, _ = sync_frames(session / "onboard", poses, tmp_path / "ds2", offset_ms=OFFSET_MS)
    ds2 = read_dataset(out2)
    assert ds2.card.extra["arena"] == report.arena
    assert set(QUALITY) <= set(ds2.frames.columns)


def test_sync_says_how_its_images_got_into_the_dataset(tmp_path: Path) -> None:
    """Hard links share bytes with the source: the summary says so, and counts copies."""
    from labeltools.dataset import DatasetWriter
    from tests.factories.trees import blank_png

    src = tmp_path / "a.png"
    src.write_bytes(blank_png())
    (tmp_path / "w").mkdir()
    w = DatasetWriter(tmp_path / "w")
    w.link_image(src, "a.png")
    assert (w.linked, w.copied) == (1, 0)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(os, "link", _no_links)
        w.link_image(src, "b.png")
    assert (w.linked, w.copied) == (1, 1)
    assert (w.tmp / "images" / "b.png").read_bytes() == src.read_bytes()
    from labeltools.onboard import SyncReport, with_image_counts

    rep = with_image_counts(_report_stub(SyncReport), 3, 2)
    assert rep.images.startswith("3 hard-linked (shared with the source")
    assert "2 copied" in rep.summary()


def _no_links(src: object, dst: object) -> None:
    raise OSError(18, "Invalid cross-device link")


def _report_stub(cls: type) -> object:
    return cls(
        n_frames=5, n_labelled=5, dropped={}, offset_ms=0.0, max_gap_ms=200.0,
        n_source_poses=10, pose_dt_ms_median=1.0, pose_dt_ms_max=2.0, images="linked",
        frames_span_ns=(0, 1), poses_span_ns=(0, 1),
    )  # fmt: skip
