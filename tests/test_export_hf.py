"""``labeltools export hf`` / ``to_hf``: the Hub layout, read back with ``datasets``."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest

from labeltools.cli import COMMANDS
from labeltools.dataset import Dataset, Step, read_dataset, write_derived
from labeltools.errors import DependencyError, InputError
from labeltools.exports import export_hf, to_hf
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset

datasets = pytest.importorskip("datasets")
yaml = pytest.importorskip("yaml")

SPLITS = ["train"] * 18 + ["val"] * 6 + ["test"] * 6


@pytest.fixture(autouse=True)
def _commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # The command slots belong to labeltools/cli/__init__.py; make sure they are there.
    monkeypatch.setitem(COMMANDS, "export", "export:export_group")
    monkeypatch.setitem(COMMANDS, "validate", "validate:validate")


@pytest.fixture(scope="module")
def final(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames with PNG images: 18 train, 6 val, 6 test (in time order)."""
    base = tmp_path_factory.mktemp("hf")
    src = read_dataset(make_dataset(base / "raw", n=30))
    frames = src.frames.copy()
    frames["split"] = SPLITS
    return write_derived(src, frames, base / "final", step=Step("test-split", {}), materialize=True)


def _rgb(path: Path) -> np.ndarray:
    return cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)


def test_load_dataset_gives_the_splits_and_images(final: Path, tmp_path: Path) -> None:
    out = tmp_path / "hf"
    # ~2.4 kB images and a bound of 6 images' worth: several train shards.
    path, report = export_hf(final, out, max_shard_bytes=16_384 + 6 * 2_950)
    assert path == out and report.frames == 30
    ds = read_dataset(final)
    want = {name: len(part) for name, part in ds.splits().items() if len(part)}
    assert want == ds.frames["split"].astype(str).value_counts().to_dict()

    dd = datasets.load_dataset(str(out), cache_dir=str(tmp_path / "cache"))
    assert isinstance(dd, datasets.DatasetDict)
    assert {k: len(v) for k, v in dd.items()} == want
    assert list(dd) == ["train", "val", "test"]
    assert isinstance(dd["test"].features["image"], datasets.Image)
    # Rows keep the frames' order, ids and poses; the embedded image is the original.
    for name, part in dd.items():
        mine = ds.frames[ds.frames["split"].astype(str) == name].reset_index(drop=True)
        assert part["frame_id"] == mine["frame_id"].tolist()
        np.testing.assert_array_equal(np.asarray(part["x"]), mine["x"].to_numpy())
        np.testing.assert_array_equal(np.asarray(part["yaw"]), mine["yaw"].to_numpy())
        assert set(part["split"]) == {name}
    row = dd["test"][0]
    first_test = ds.frames.index[ds.frames["split"] == "test"][0]
    np.testing.assert_array_equal(
        np.asarray(row["image"].convert("RGB")), _rgb(ds.image_paths()[first_test])
    )
    assert row["timestamp_ns"] == int(ds.frames["timestamp_ns"].iat[first_test])
    assert "image_path" not in dd["train"].column_names

    # Hub layout: data/<split>-0000k-of-0000n.parquet, each within the bound, listed in
    # the README's YAML per split.
    files = sorted(p.relative_to(out).as_posix() for p in (out / "data").iterdir())
    assert all(re.fullmatch(r"data/(train|val|test)-\d{5}-of-\d{5}\.parquet", f) for f in files)
    assert len(report.splits["train"].files) == 3
    assert "data/train-00002-of-00003.parquet" in files
    assert max((out / f).stat().st_size for f in files) <= 16_384 + 6 * 2_950
    text = (out / "README.md").read_text()
    front = yaml.safe_load(text.split("---")[1])
    (config,) = front["configs"]
    listed = {d["split"]: d["path"] for d in config["data_files"]}
    assert listed == {k: list(v.files) for k, v in report.splits.items()}
    # The human card: counts, units, provenance, the leakage figure, the HF trap.
    assert "| test | 6 | 1 |" in text and "millimetres" in text and "`test-split`" in text
    assert "nearest train frame" in text and 'into a single "train" split' in text


def test_to_hf_matches_the_export(final: Path) -> None:
    dd = to_hf(final)
    assert {k: len(v) for k, v in dd.items()} == {"train": 18, "val": 6, "test": 6}
    assert isinstance(dd["train"].features["image"], datasets.Image)
    assert dd["val"][0]["image"].size == (32, 24)
    assert dd["val"][0]["frame_id"] == "run1/000018"


def test_to_hf_without_datasets_names_the_extra(
    final: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "datasets", None)  # import datasets -> ImportError
    with pytest.raises(DependencyError, match=r"labeltools\[hf\]"):
        to_hf(final)


def test_unsplit_frames_are_refused_unless_named(final: Path, tmp_path: Path) -> None:
    src = read_dataset(final)
    frames = src.frames.copy()
    frames.loc[frames.index[:4], "split"] = None
    part = write_derived(src, frames, tmp_path / "part", step=Step("unsplit4", {}))
    with pytest.raises(InputError, match=r"4 of 30 frames .* have no split"):
        export_hf(part, tmp_path / "no")
    assert not (tmp_path / "no").exists()
    _, report = export_hf(part, tmp_path / "yes", unsplit_as="unsplit")
    assert {k: s.frames for k, s in report.splits.items()} == {
        "train": 14,
        "val": 6,
        "test": 6,
        "unsplit": 4,
    }
    assert report.unsplit == 4 and "exported as 'unsplit'" in report.summary()
    table = pq.read_table(tmp_path / "yes" / "data" / "unsplit-00000-of-00001.parquet")
    assert set(table.column("split").to_pylist()) == {"unsplit"}
    with pytest.raises(InputError, match="cannot name a split"):
        export_hf(part, tmp_path / "bad", unsplit_as="no/way")


def test_report_follows_the_step_report_protocol(final: Path, tmp_path: Path) -> None:
    from labeltools._typing import StepReport

    _, report = export_hf(final, tmp_path / "hf")
    shown: StepReport = report
    assert shown.warnings == ()
    assert shown.summary().startswith("export hf: 30 frames: train 18 (1 shard, ")
    assert "Wrote" not in shown.summary()  # the CLI adds it (report_done)
    doc = shown.to_json()
    assert doc["frames"] == 30 and doc["path"] == str(tmp_path / "hf")
    assert {k: v["frames"] for k, v in doc["splits"].items()} == {"train": 18, "val": 6, "test": 6}
    assert doc["splits"]["train"]["files"] == ["data/train-00000-of-00001.parquet"]
    assert json.dumps(doc)


def test_library_errors_name_parameters(final: Path, tmp_path: Path) -> None:
    raw = read_dataset(final)
    raw = Dataset(frames=raw.frames.drop(columns="split"), card=raw.card, root=raw.root)
    with pytest.raises(InputError, match=r"pass unsplit_as='train' to export") as err:
        export_hf(raw, tmp_path / "x")
    assert "--unsplit-as" not in str(err.value)


def test_same_dataset_same_bytes(final: Path, tmp_path: Path) -> None:
    export_hf(final, tmp_path / "a")
    export_hf(final, tmp_path / "b")
    for f in (tmp_path / "a").rglob("*"):
        if f.is_file() and f.name != ".labeltools":
            assert f.read_bytes() == (tmp_path / "b" / f.relative_to(tmp_path / "a")).read_bytes()


def test_cli_export_hf_end_to_end(final: Path, tmp_path: Path) -> None:
    out = tmp_path / "hf"
    code, stdout, stderr = run_cli("export", "hf", final, "-o", out, "--max-shard-mb", "0.03")
    assert code == 0, stderr
    assert stdout.startswith("export hf: 30 frames: train 18 (")
    assert f"Wrote {out}." in stdout
    marker = json.loads((out / ".labeltools").read_text())
    assert marker["kind"] == "export"
    # An existing output: refused, then replaced with --overwrite (it is an export).
    code, _, stderr = run_cli("export", "hf", final, "-o", out)
    assert code == 1 and stderr.startswith("error: ") and "--overwrite" in stderr
    code, _, stderr = run_cli("export", "hf", final, "-o", out, "--overwrite")
    assert code == 0, stderr
    # Never inside the input; never over a dataset.
    code, _, stderr = run_cli("export", "hf", final, "-o", final / "hf")
    assert code == 1 and "inside the input" in stderr and not (final / "hf").exists()
    code, _, stderr = run_cli("export", "hf", final, "-o", final, "--overwrite")
    assert code == 1 and stderr.count("\n") == 1


def test_cli_refuses_bad_inputs_with_one_line(final: Path, tmp_path: Path) -> None:
    raw = final.parent / "raw"
    code, _, stderr = run_cli("export", "hf", raw, "-o", tmp_path / "a")
    assert code == 1 and "has no split" in stderr and "--unsplit-as train" in stderr
    assert stderr.count("\n") == 1 and not (tmp_path / "a").exists()
    code, _, stderr = run_cli("export", "hf", final, "-o", tmp_path / "b", "--max-shard-mb", "nan")
    assert code == 2 and "not a finite number" in stderr
    broken = tmp_path / "broken"
    src = read_dataset(final)
    write_derived(src, src.frames, broken, step=Step("copy", {}), materialize=True)
    (broken / src.frames["image_path"].iat[3]).unlink()
    bad = broken / src.frames["image_path"].iat[5]
    bad.unlink()  # a hard link to the fixture's image: never write through it
    bad.write_bytes(b"\x89PNG\r\n\x1a\n cut")
    code, _, stderr = run_cli("export", "hf", broken, "-o", tmp_path / "c")
    assert code == 1 and "1 of 30 images are missing" in stderr and "run1/000003" in stderr
    assert not (tmp_path / "c").exists()
    ds = read_dataset(broken)
    frames = ds.frames.drop(index=3).reset_index(drop=True)
    code, _, stderr = run_cli(
        "export", "hf", _save(ds, frames, tmp_path / "d"), "-o", tmp_path / "e"
    )
    assert code == 1 and "frame run1/000005" in stderr and "PNG" in stderr
    assert not (tmp_path / "e").exists()


def _save(ds: Dataset, frames: object, out: Path) -> Path:
    return write_derived(ds, frames, out, step=Step("drop", {}))  # type: ignore[arg-type]
