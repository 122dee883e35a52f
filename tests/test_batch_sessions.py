"""Several overhead sessions: aruco-track into a folder of poses tables, then sync of all
sessions into one dataset from a manifest; the same output on a pool as in-process."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from labeltools.dataset import read_dataset
from labeltools.synth import SessionInfo
from tests.factories.cli import run_cli
from tests.factories.sessions import make_session


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> list[SessionInfo]:
    root = tmp_path_factory.mktemp("sessions")
    return [make_session(root, f"s{i}", seed=i, n_frames=45) for i in (1, 2)]


def _manifest(path: Path, sessions: list[SessionInfo], tracks: Path) -> Path:
    rows = ["path,sequence,arena,camera,times,frames,poses,offset_ms"]
    for s in sessions:
        name = s.root.name
        rows.append(
            f"{s.video},{name},{s.arena_file},{s.camera_file},{s.times},{s.onboard_dir},"
            f"{tracks / (name + '.parquet')},0"
        )
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def test_several_videos_give_one_poses_file_each_as_a_single_run_would(
    tmp_path: Path, sessions: list[SessionInfo]
) -> None:
    manifest = _manifest(tmp_path / "sessions.csv", sessions, tmp_path / "tracks")
    outs = {}
    for workers in ("1", "2"):
        out = tmp_path / f"tracks{workers}"
        code, stdout, stderr = run_cli(
            "aruco-track", "--manifest", str(manifest), "--workers", workers, "-o", str(out)
        )
        assert code == 0, stdout + stderr
        assert "Tracked 2 session(s)" in stdout
        outs[workers] = {p.name: p.read_bytes() for p in sorted(out.glob("*.parquet"))}
    assert list(outs["1"]) == ["s1.parquet", "s2.parquet"]
    assert outs["1"] == outs["2"]
    s = sessions[0]
    single = tmp_path / "single.parquet"
    code, _, _ = run_cli(
        "aruco-track", str(s.video), "--arena", str(s.arena_file), "--camera",
        str(s.camera_file), "--times", str(s.times), "-o", str(single),
    )  # fmt: skip
    assert code == 0
    assert single.read_bytes() == outs["1"]["s1.parquet"]


def test_repeated_video_names_are_named_by_their_folder(
    tmp_path: Path, sessions: list[SessionInfo]
) -> None:
    s = sessions[0]
    code, stdout, stderr = run_cli(
        "aruco-track", *(str(x.video) for x in sessions), "--arena", str(s.arena_file),
        "--camera", str(s.camera_file), "-o", str(tmp_path / "t"),
    )  # fmt: skip
    assert code == 0, stdout + stderr
    assert sorted(p.name for p in (tmp_path / "t").glob("*.parquet")) == [
        "s1.parquet",
        "s2.parquet",
    ]


def test_times_with_several_videos_must_come_from_a_manifest(
    tmp_path: Path, sessions: list[SessionInfo]
) -> None:
    s = sessions[0]
    code, _, err = run_cli(
        "aruco-track", *(str(x.video) for x in sessions), "--arena", str(s.arena_file),
        "--times", str(s.times), "-o", str(tmp_path / "t"),
    )  # fmt: skip
    assert code == 2 and "--manifest" in err


def test_sync_of_a_manifest_is_one_dataset_of_the_sessions(
    tmp_path: Path, sessions: list[SessionInfo]
) -> None:
    tracks = tmp_path / "tracks"
    manifest = _manifest(tmp_path / "sessions.csv", sessions, tracks)
    code, stdout, stderr = run_cli("aruco-track", "--manifest", str(manifest), "-o", str(tracks))
    assert code == 0, stdout + stderr
    code, stdout, stderr = run_cli(
        "sync", "--manifest", str(manifest), "--workers", "2", "--layout", "parts",
        "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 0, stdout + stderr
    ds = read_dataset(tmp_path / "ds")
    assert list(ds.frames["sequence"].unique()) == ["s1", "s2"]
    assert ds.frames["frame_id"].str.match(r"^s[12]/\d+$").all()
    assert ds.frames["image_path"].str.match(r"^images/s[12]/").all()
    assert ds.card.units == read_dataset(tmp_path / "ds").card.units == "mm"
    assert ds.card.extra["arena"] and set(ds.card.extra["sessions"]) == {"s1", "s2"}
    # Each sequence has the labels a single sync of that session gives.
    for s in sessions:
        one = tmp_path / f"one_{s.root.name}"
        code, _, _ = run_cli(
            "sync", str(s.onboard_dir), "--poses", str(tracks / f"{s.root.name}.parquet"),
            "-o", str(one),
        )  # fmt: skip
        assert code == 0
        single = read_dataset(one).frames
        mine = ds.frames[ds.frames["sequence"] == s.root.name].reset_index(drop=True)
        assert (mine["frame_id"] == s.root.name + "/" + single["frame_id"]).all()
        cols = ["timestamp_ns", "x", "y", "yaw", "pose_dt_ns"]
        pd.testing.assert_frame_equal(mine[cols], single[cols])
    step = ds.card.provenance[-1]
    assert step.step == "sync" and [s["sequence"] for s in step.summary["sessions"]] == [
        "s1",
        "s2",
    ]


def test_sync_manifest_row_without_poses_names_the_row(
    tmp_path: Path, sessions: list[SessionInfo]
) -> None:
    manifest = tmp_path / "m.csv"
    manifest.write_text(f"path\n{sessions[0].onboard_dir}\n", encoding="utf-8")
    code, _, err = run_cli("sync", "--manifest", str(manifest), "-o", str(tmp_path / "ds"))
    assert code == 1 and "m.csv line 2: no poses" in err
