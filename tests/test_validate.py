"""``labeltools validate`` / ``validate_dataset``: every problem found, listed, exit 1."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from labeltools.cli import COMMANDS
from labeltools.dataset import Step, read_dataset, write_derived
from labeltools.errors import InputError, ParameterError
from labeltools.validate import (
    check_image_bytes,
    check_image_header,
    decode_image,
    leakage,
    validate_dataset,
)
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset

SPLITS = ["train"] * 18 + ["val"] * 6 + ["test"] * 6


@pytest.fixture(autouse=True)
def _commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # The command slot belongs to labeltools/cli/__init__.py; make sure it is there.
    monkeypatch.setitem(COMMANDS, "validate", "validate:validate")


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("validate")
    src = read_dataset(make_dataset(base / "raw", n=30))
    frames = src.frames.copy()
    frames["split"] = SPLITS
    return write_derived(src, frames, base / "final", step=Step("test-split", {}), materialize=True)


@pytest.fixture
def ds(clean: Path, tmp_path: Path) -> Path:
    """A private copy (real files, not links) to break."""
    return Path(shutil.copytree(clean, tmp_path / "ds"))


def _image(ds: Path, i: int) -> Path:
    return ds / "images" / "run1" / f"{i:06d}.png"


def _set_splits(ds: Path, splits: list[str], *, extra_row: int | None = None) -> None:
    """Rewrite frames.parquet by hand (as a user might), keeping its types and metadata.

    ``extra_row``: append a copy of that row (same frame id) with the last split value.
    """
    table = pq.read_table(ds / "frames.parquet")
    if extra_row is not None:
        table = pa.concat_tables([table, table.slice(extra_row, 1)])
    i = table.schema.get_field_index("split")
    col = pa.array(splits, pa.string()).dictionary_encode()
    table = table.set_column(i, table.schema.field(i).with_type(col.type), col)
    pq.write_table(table, ds / "frames.parquet")


def test_clean_dataset_passes_with_a_summary(clean: Path) -> None:
    report = validate_dataset(clean)
    assert report.ok and report.frames == 30 and report.images_checked == 30
    assert report.per_split == {"train": 18, "val": 6, "test": 6}
    assert report.image_sizes == {"32x24": 30}
    # Test frames follow the train frames at 10 Hz: 0.7 .. 1.2 s after the last train one
    # (val sits in between), median 0.95 s.
    assert report.leakage is not None and report.leakage.median_s == pytest.approx(0.95)
    code, stdout, stderr = run_cli("validate", clean)
    assert code == 0 and stderr == ""
    assert ": OK" in stdout.splitlines()[0] and "950 ms" in stdout
    full = validate_dataset(clean, full=True)
    assert full.ok and full.image_sizes == {"32x24": 30}


def test_missing_and_corrupt_images_are_listed(ds: Path) -> None:
    _image(ds, 3).unlink()
    _image(ds, 4).write_bytes(b"not an image at all")
    data = _image(ds, 5).read_bytes()
    _image(ds, 5).write_bytes(data[: len(data) // 2])  # an interrupted copy
    report = validate_dataset(ds)
    assert not report.ok
    assert report.counts == {"image-missing": 1, "image-corrupt": 2}
    by = report.by_check()
    assert by["image-missing"][0].frame_id == "run1/000003"
    assert "not a PNG or JPEG" in by["image-corrupt"][0].message
    assert "truncated PNG" in by["image-corrupt"][1].message
    code, stdout, stderr = run_cli("validate", ds)
    assert code == 1
    assert "images/run1/000003.png (frame run1/000003) does not exist" in stdout
    assert stderr.strip() == (
        f"error: {ds} failed validation: 3 problem(s) (1 image-missing, 2 image-corrupt)"
    )


def test_damaged_pixel_data_needs_full(ds: Path) -> None:
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    data = bytearray(buf.tobytes())
    mid = len(data) // 2
    data[mid : mid + 64] = bytes(64)  # inside IDAT: header and IEND intact
    path = _image(ds, 7)
    path.write_bytes(bytes(data))
    assert validate_dataset(ds).ok
    full = validate_dataset(ds, full=True)
    assert full.counts == {"image-corrupt": 1}
    assert full.problems[0].frame_id == "run1/000007"
    code, stdout, _ = run_cli("validate", ds, "--full")
    assert code == 1 and "does not decode" in stdout


def test_wrong_schema_versions_are_found_and_images_still_checked(ds: Path) -> None:
    table = pq.read_table(ds / "frames.parquet")
    meta = dict(table.schema.metadata)
    meta[b"labeltools.schema_version"] = b"2.0"
    pq.write_table(table.replace_schema_metadata(meta), ds / "frames.parquet")
    _image(ds, 0).unlink()
    report = validate_dataset(ds)
    assert report.counts == {"dataset": 1, "image-missing": 1}
    assert "schema version 2.0 is not readable" in report.problems[0].message
    # The card's own version is checked too.
    pq.write_table(table, ds / "frames.parquet")
    card = json.loads((ds / "dataset.json").read_text())
    card["schema_version"] = "7.1"
    (ds / "dataset.json").write_text(json.dumps(card))
    report = validate_dataset(ds)
    assert "dataset" in report.counts and "schema version 7.1" in report.problems[0].message
    code, stdout, stderr = run_cli("validate", ds)
    assert code == 1 and "dataset (1):" in stdout and "1 dataset" in stderr


def test_overlapping_splits_are_found(ds: Path) -> None:
    # The same frame id in train and test (frames.parquet edited by hand).
    _set_splits(ds, [*SPLITS, "test"], extra_row=2)
    report = validate_dataset(ds)
    assert report.counts["split-overlap"] == 1
    (p,) = report.by_check()["split-overlap"]
    assert p.frame_id == "run1/000002" and "in train and test" in p.message
    code, stdout, _ = run_cli("validate", ds)
    assert code == 1 and "split-overlap (1):" in stdout


def test_one_image_in_two_splits_is_found(ds: Path) -> None:
    # A test frame whose file is a train frame's image (copied under a new name by hand).
    shutil.copyfile(_image(ds, 1), _image(ds, 25))
    table = pq.read_table(ds / "frames.parquet")
    paths = table.column("image_path").to_pylist()
    paths[25] = paths[1]
    i = table.schema.get_field_index("image_path")
    table = table.set_column(i, table.schema.field(i), pa.array(paths, pa.string()))
    pq.write_table(table, ds / "frames.parquet")
    report = validate_dataset(ds)
    assert report.counts == {"image-shared": 1}
    assert "used by frames in train and test" in report.problems[0].message
    assert report.problems[0].frame_id == "run1/000001"


def test_split_names_sidecars_card_counts_and_min_gap(ds: Path) -> None:
    _set_splits(ds, [s.replace("val", "validation") for s in SPLITS])
    (ds / "zones.json").write_text("{not json")
    card = json.loads((ds / "dataset.json").read_text())
    card["counts"]["frames"] = 31
    (ds / "dataset.json").write_text(json.dumps(card))
    report = validate_dataset(ds, min_gap_s=5)
    assert report.counts == {"dataset": 1, "card-counts": 1, "split-name": 1, "leakage": 1}
    by = report.by_check()
    assert "zones.json is not valid JSON" in by["dataset"][0].message
    assert "'validation' (6 frames)" in by["split-name"][0].message
    assert "31 frames but frames.parquet holds 30" in by["card-counts"][0].message
    assert "below the 5 s" in by["leakage"][0].message


def test_long_lists_are_capped_with_counts(ds: Path) -> None:
    for i in range(14):
        _image(ds, i).unlink()
    code, stdout, _ = run_cli("validate", ds, "--max-listed", "3")
    assert code == 1
    assert "image-missing (14):" in stdout and "... and 11 more" in stdout
    assert stdout.count("does not exist") == 3
    code, stdout, _ = run_cli("validate", ds, "--json")
    doc = json.loads(stdout)
    assert doc["ok"] is False and doc["counts"] == {"image-missing": 14}
    assert len(doc["problems"]) == 14


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        validate_dataset(tmp_path / "nope")
    with pytest.raises(ParameterError):
        validate_dataset(tmp_path, min_gap_s=float("nan"))
    code, _, stderr = run_cli("validate", tmp_path / "nope")
    assert code == 1 and stderr.count("\n") == 1 and "does not exist" in stderr
    code, stdout, stderr = run_cli("validate", tmp_path)  # a folder that is no dataset
    assert code == 1 and "frames.parquet is missing" in stdout + stderr


def test_header_checks_on_jpeg(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    img = rng.integers(0, 256, (30, 40, 3), dtype=np.uint8)
    ok, buf = cv2.imencode(".jpg", img)
    assert ok
    data = buf.tobytes()
    good = check_image_bytes(data)
    assert good.ok and (good.format, good.width, good.height) == ("jpeg", 40, 30)
    cut = check_image_bytes(data[: len(data) - 200])
    assert not cut.ok and "truncated JPEG" in cut.reason
    p = tmp_path / "a.jpg"
    p.write_bytes(data)
    assert check_image_header(p).ok and decode_image(p).ok
    assert check_image_header(tmp_path / "none.jpg").reason == "does not exist"
    assert not check_image_bytes(b"").ok


def test_leakage_figure() -> None:
    t = 1_000_000_000 * np.arange(10, dtype=np.int64)
    frames = pd.DataFrame(
        {
            "sequence": ["a"] * 5 + ["b"] * 5,
            "timestamp_ns": pd.array(t, dtype="Int64"),
            "split": [
                "train",
                "train",
                "test",
                "test",
                "train",
                "test",
                "test",
                "val",
                "val",
                "val",
            ],
        }
    )
    leak = leakage(frames)
    # Sequence a: tests at 2 s and 3 s, trains at 0, 1, 4 s -> gaps 1 s, 1 s. Sequence b has
    # no train frame: those 2 test frames are not near any.
    assert (leak.test_frames, leak.near_train, leak.median_s, leak.min_s) == (4, 2, 1.0, 1.0)
