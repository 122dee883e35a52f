"""The report's overhead frames: detected markers and the anchors through the fitted camera."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from labeltools.dataset import read_dataset
from labeltools.report.overhead import overhead_samples
from tests.factories.cli import run_cli

pytest.importorskip("matplotlib")


def test_samples_spread_over_the_video() -> None:
    assert overhead_samples(300) == [50, 150, 250]
    assert overhead_samples(2) == [0, 1]
    assert overhead_samples(0) == []


@pytest.fixture(scope="module")
def tracked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from tests.factories.sessions import make_session

    base = tmp_path_factory.mktemp("ovh")
    info = make_session(base)
    poses = base / "poses.parquet"
    for args in (
        ["aruco-track", str(info.video), "--arena", str(info.arena_file), "--camera",
         str(info.camera_file), "--times", str(info.times), "-o", str(poses)],
        ["sync", str(info.onboard_dir), "--poses", str(poses), "-o", str(base / "raw")],
    ):  # fmt: skip
        code, _, err = run_cli(*args)
        assert code == 0, err
    return base


def test_tracking_dataset_gets_overhead_frames(tracked: Path, tmp_path: Path) -> None:
    from labeltools.report import write_report

    res = write_report(read_dataset(tracked / "raw"), tmp_path / "rep")
    assert "overhead_frames.png" in res.figures
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "markers detected" not in html  # titles are in the PNG, the caption in the page
    assert "Green: markers OpenCV detects (DICT_4X4_50)" in html
    assert "red: the anchors projected" in html


def test_a_moved_video_is_said_not_an_error(tracked: Path, tmp_path: Path) -> None:
    from labeltools.report import write_report

    ds = read_dataset(tracked / "raw")
    extra = dict(ds.card.extra)
    extra["tracking"] = {**extra["tracking"], "source": str(tmp_path / "gone.mp4")}
    moved = dataclasses.replace(ds, card=dataclasses.replace(ds.card, extra=extra))
    res = write_report(moved, tmp_path / "rep")
    assert "overhead_frames.png" not in res.figures
    assert "is not there any more" in " ".join(res.skipped.values())


def test_other_datasets_have_no_overhead_section(tmp_path: Path) -> None:
    from labeltools.report import write_report
    from tests.factories.datasets import make_dataset

    res = write_report(read_dataset(make_dataset(tmp_path / "ds", n=10)), tmp_path / "rep")
    assert "overhead frames" not in res.skipped
    assert "Overhead frames" not in (tmp_path / "rep" / "index.html").read_text()
