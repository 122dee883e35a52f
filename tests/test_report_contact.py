"""The report's contact sheets: seeded thumbnails per split and per zone."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labeltools.card import Step
from labeltools.dataset import read_dataset, write_derived
from labeltools.report.contact import PER_GROUP, sample_groups
from tests.factories.datasets import make_dataset

pytest.importorskip("matplotlib")


def test_sample_is_seeded_capped_and_in_time_order() -> None:
    n = 50
    frames = pd.DataFrame(
        {
            "split": ["train"] * 30 + ["test"] * 15 + [None] * 5,
            "timestamp_ns": np.arange(n)[::-1].astype(np.int64),  # time runs backwards
        }
    )
    a = sample_groups(frames, "split", seed=1)
    assert list(a) == ["train", "test", "(none)"]
    assert all(len(rows) <= PER_GROUP for rows in a.values())
    assert len(a["(none)"]) == 5
    for rows in a.values():
        t = frames["timestamp_ns"].to_numpy()[rows]
        assert np.all(np.diff(t) > 0)
    assert {k: v.tolist() for k, v in sample_groups(frames, "split", seed=1).items()} == {
        k: v.tolist() for k, v in a.items()
    }
    assert sample_groups(frames, "split", seed=2)["train"].tolist() != a["train"].tolist()


def test_report_has_contact_sheets_per_split_and_zone(tmp_path: Path) -> None:
    from labeltools.report import write_report

    src = read_dataset(make_dataset(tmp_path / "raw", n=24))
    frames = src.frames.copy()
    frames["split"] = ["train"] * 14 + ["val"] * 5 + ["test"] * 5
    frames["zone"] = np.arange(24, dtype=np.int32) % 3
    ds = read_dataset(write_derived(src, frames, tmp_path / "split", step=Step("split", {})))
    # One image unreadable: the sheet says so instead of failing.
    bad = ds.image_paths()[0]
    bad.write_bytes(b"not an image")
    res = write_report(ds, tmp_path / "rep")
    html = (tmp_path / "rep" / "index.html").read_text()
    assert "contact_split.png" in res.figures and "contact_zone.png" in res.figures
    assert "Images per split" in html and "Images per zone" in html
    for name in ("contact_split.png", "contact_zone.png"):
        assert (tmp_path / "rep" / name).stat().st_size > 1000


def test_a_dataset_whose_images_are_gone_skips_the_sheets_with_the_reason(
    tmp_path: Path,
) -> None:
    import shutil

    from labeltools.report import write_report

    root = make_dataset(tmp_path / "raw", n=12)
    shutil.rmtree(root / "images")
    res = write_report(read_dataset(root), tmp_path / "rep")
    assert not any(f.startswith("contact_") for f in res.figures)
    assert "no sampled image could be read" in " ".join(res.skipped.values())
