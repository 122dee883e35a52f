"""The exporters' options: validated once, given as an object, as keywords, or both."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from labeltools.camera import Intrinsics, Mount, OnboardCamera
from labeltools.dataset import Step, read_dataset, write_derived
from labeltools.errors import ParameterError
from labeltools.exports import (
    ExportOptions,
    ShardOptions,
    TumOptions,
    export_cambridge,
    export_hf,
    export_tum,
    export_webdataset,
)
from labeltools.exports.options import DEFAULT_SHARD_BYTES, resolve_options
from tests.factories.datasets import make_dataset

K = Intrinsics(fx=500.0, fy=505.0, cx=319.5, cy=239.5, width=640, height=480)
MOUNTED = OnboardCamera(
    K, Mount.from_ros_body((0.1, 0.0, 0.3), (math.cos(0.1), 0, math.sin(0.1), 0))
)


@pytest.fixture(scope="module")
def split(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """12 frames, 8 train and 4 test, no camera in the card."""
    base = tmp_path_factory.mktemp("options")
    src = read_dataset(make_dataset(base / "raw", n=12))
    frames = src.frames.copy()
    frames["split"] = ["train"] * 8 + ["test"] * 4
    return write_derived(src, frames, base / "split", step=Step("test-split", {}))


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda: ShardOptions(max_shard_bytes=0), "max_shard_bytes must be at least 1"),
        (lambda: ShardOptions(max_shard_bytes=1.5), "max_shard_bytes must be an integer"),
        (lambda: ShardOptions(max_shard_frames=0), "max_shard_frames must be at least 1"),
        (lambda: TumOptions(pose="robot"), "pose must be 'body' or 'camera'"),
    ],
)
def test_bad_values_are_refused_when_the_options_are_made(make: object, match: str) -> None:
    with pytest.raises(ParameterError, match=match):
        make()  # type: ignore[operator]


def test_defaults_are_the_documented_ones() -> None:
    assert ShardOptions().max_shard_bytes == DEFAULT_SHARD_BYTES == 500_000_000
    assert TumOptions().pose == "body"
    opts = ExportOptions()
    assert (opts.onboard_camera, opts.unsplit_as, opts.copy_images, opts.overwrite) == (
        None,
        None,
        False,
        False,
    )


def test_keywords_replace_the_fields_of_the_object() -> None:
    base = ExportOptions(unsplit_as="train", overwrite=True)
    opts = resolve_options(
        ExportOptions, base, {"unsplit_as": "unsplit"}, exporter="export_x", takes={"unsplit_as"}
    )
    assert (opts.unsplit_as, opts.overwrite) == ("unsplit", True)
    assert resolve_options(ExportOptions, base, {}, exporter="export_x", takes=()) is base
    # Another kind's object gives the fields the two share.
    shard = resolve_options(ShardOptions, base, {}, exporter="export_x", takes=())
    assert isinstance(shard, ShardOptions) and shard.unsplit_as == "train" and shard.overwrite


def test_an_unknown_keyword_names_the_valid_ones(split: Path, tmp_path: Path) -> None:
    with pytest.raises(TypeError, match=r"export_tum\(\) .* 'unsplit_as'; it takes .*pose"):
        export_tum(split, tmp_path / "t", unsplit_as="train")  # type: ignore[call-arg]
    with pytest.raises(TypeError, match=r"export_hf\(\) .* 'max_shard_frames'; it takes"):
        export_hf(split, tmp_path / "h", max_shard_frames=3)  # type: ignore[call-arg]
    with pytest.raises(TypeError, match="copy_images, onboard_camera, overwrite, progress"):
        export_cambridge(split, tmp_path / "c", pose="body")  # type: ignore[call-arg]
    assert not any(tmp_path.iterdir())


def test_an_options_object_serves_with_or_without_keywords(split: Path, tmp_path: Path) -> None:
    opts = ExportOptions(onboard_camera=MOUNTED, copy_images=True)
    _, by_object = export_cambridge(split, tmp_path / "a", opts)
    _, by_keywords = export_cambridge(
        split, tmp_path / "b", onboard_camera=MOUNTED, copy_images=True
    )
    assert by_object.images == by_keywords.images == "copied"
    assert (tmp_path / "a" / "dataset_train.txt").read_text() == (
        tmp_path / "b" / "dataset_train.txt"
    ).read_text()
    # The keywords win; fields a format has no use for (copy_images in TUM) are ignored.
    _, tum = export_tum(split, tmp_path / "t", TumOptions(onboard_camera=MOUNTED), pose="camera")
    assert tum.pose == "camera"
    _, tum = export_tum(split, tmp_path / "t2", opts)
    assert tum.pose == "body" and tum.images == "none"
    _, wds = export_webdataset(split, tmp_path / "w", opts, max_shard_frames=3)
    assert [len(s.files) for s in wds.splits.values()] == [3, 2]


def test_the_cli_defaults_are_the_options_defaults() -> None:
    from labeltools.cli.export import hf, tum

    assert {p.name: p.default for p in hf.params}["max_shard_mb"] * 1e6 == DEFAULT_SHARD_BYTES
    assert {p.name: p.default for p in tum.params}["pose"] == TumOptions().pose
