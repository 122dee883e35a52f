"""Dataset directories: round trip, atomic writes, refusal to clobber, determinism, images."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given
from hypothesis import strategies as st

import labeltools as lt
from labeltools import dataset as dsmod
from labeltools.dataset import Card, Step, read_dataset, write_dataset, write_derived
from labeltools.errors import InputError, OutputError, OutputExistsError, SchemaError
from tests.factories.datasets import make_dataset, make_frames


def test_roundtrip_keeps_values_and_extras(tmp_path: Path) -> None:
    frames = make_frames(np.random.default_rng(1), 10)
    frames["brightness"] = np.linspace(0, 1, 10)
    card = Card(name="t", units="mm", columns={"brightness": "mean grey level"})
    write_dataset(frames, tmp_path / "ds", card=card)
    ds = read_dataset(tmp_path / "ds")
    assert len(ds) == 10 and ds.units == "mm"
    np.testing.assert_array_equal(ds.frames["x"].to_numpy(), frames["x"].to_numpy())
    assert ds.frames["timestamp_ns"].astype("int64").tolist() == frames["timestamp_ns"].tolist()
    assert "brightness" in ds.frames.columns
    card_json = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    assert card_json["counts"]["frames"] == 10
    assert card_json["columns"]["brightness"] == "mean grey level"
    assert card_json["conventions"]["quaternion"].startswith("w-first")


def test_undocumented_extra_columns_are_declared_in_card(tmp_path: Path) -> None:
    frames = make_frames(np.random.default_rng(1), 3)
    frames["mystery"] = 1
    write_dataset(frames, tmp_path / "ds", card=Card(name="t"))
    assert read_dataset(tmp_path / "ds").card.columns["mystery"] == "(undocumented)"


def test_existing_output_refused_then_overwritten(tmp_path: Path) -> None:
    frames = make_frames(np.random.default_rng(1), 3)
    write_dataset(frames, tmp_path / "ds", card=Card(name="a"))
    with pytest.raises(OutputExistsError, match="--overwrite"):
        write_dataset(frames, tmp_path / "ds", card=Card(name="b"))
    assert read_dataset(tmp_path / "ds").card.name == "a"
    write_dataset(frames, tmp_path / "ds", card=Card(name="b"), overwrite=True)
    assert read_dataset(tmp_path / "ds").card.name == "b"
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]


@pytest.mark.parametrize("exc", [RuntimeError("disk full"), KeyboardInterrupt()])
def test_failure_mid_write_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, exc: BaseException
) -> None:
    frames = make_frames(np.random.default_rng(1), 3)
    real = dsmod.write_parquet

    def broken(table: pa.Table, path: Path, **kw: object) -> None:
        real(table, path, **kw)  # the file is half there...
        raise exc

    monkeypatch.setattr(dsmod, "write_parquet", broken)
    with pytest.raises(type(exc)):
        write_dataset(frames, tmp_path / "ds", card=Card(name="t"))
    assert list(tmp_path.iterdir()) == []


def test_failure_during_overwrite_keeps_old_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    frames = make_frames(np.random.default_rng(1), 3)
    write_dataset(frames, tmp_path / "ds", card=Card(name="old"))
    monkeypatch.setattr(dsmod, "write_parquet", lambda *a, **k: (_ for _ in ()).throw(OSError()))
    with pytest.raises(OSError):
        write_dataset(frames, tmp_path / "ds", card=Card(name="new"), overwrite=True)
    assert read_dataset(tmp_path / "ds").card.name == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["ds"]


def test_same_input_same_bytes(tmp_path: Path) -> None:
    frames = make_frames(np.random.default_rng(7), 50)
    card = Card(name="t").with_step(Step("x", {"seed": 3}))
    write_dataset(frames, tmp_path / "a", card=card)
    write_dataset(frames, tmp_path / "b", card=card)
    assert (tmp_path / "a/frames.parquet").read_bytes() == (
        tmp_path / "b/frames.parquet"
    ).read_bytes()


def test_wrong_schema_version(tmp_path: Path) -> None:
    write_dataset(make_frames(np.random.default_rng(1), 3), tmp_path / "ds", card=Card(name="t"))
    p = tmp_path / "ds" / "frames.parquet"
    t = pq.read_table(p)
    meta = dict(t.schema.metadata)
    meta[b"labeltools.schema_version"] = b"99.0"
    pq.write_table(t.replace_schema_metadata(meta), p)
    with pytest.raises(SchemaError, match=r"schema version 99.0 is not readable"):
        read_dataset(tmp_path / "ds")


def test_foreign_parquet_and_missing_column_on_disk(tmp_path: Path) -> None:
    (tmp_path / "ds").mkdir()
    (tmp_path / "ds" / "dataset.json").write_text(json.dumps({"name": "x", "units": "m"}))
    pq.write_table(pa.table({"a": [1]}), tmp_path / "ds" / "frames.parquet")
    with pytest.raises(SchemaError, match="not written by labeltools"):
        read_dataset(tmp_path / "ds")
    write_dataset(make_frames(np.random.default_rng(1), 3), tmp_path / "ok", card=Card(name="t"))
    p = tmp_path / "ok" / "frames.parquet"
    t = pq.read_table(p)
    pq.write_table(t.drop(["image_path"]), p)
    with pytest.raises(SchemaError, match="missing required column.*image_path"):
        read_dataset(tmp_path / "ok")


def test_not_a_dataset(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        read_dataset(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="frames.parquet is missing"):
        read_dataset(tmp_path / "empty")


def test_subset_and_image_paths(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "ds", n=6)
    ds = lt.read_dataset(root)
    sub = ds.subset(frame_id=["run1/000001", "run1/000003"])
    assert sub.frames["frame_id"].tolist() == ["run1/000001", "run1/000003"]
    assert all(p.is_absolute() and p.is_file() for p in sub.image_paths())
    with pytest.raises(InputError, match="no such column"):
        ds.subset(nope=1)


def _split_ds(
    n: int = 30, parts: tuple[str, ...] = ("train", "train", "val", "test")
) -> lt.Dataset:
    frames = make_frames(np.random.default_rng(2), n)
    frames["split"] = pd.Series([parts[i % len(parts)] for i in range(n)], dtype=object)
    frames.loc[0, "split"] = None  # excluded frames have no split
    frames["room"] = [f"R{i % 13}" for i in range(n)]
    return lt.Dataset(frames=frames, card=Card(name="t", units="mm"), root=Path("/data/t"))


def test_splits_partition_the_split_frames_and_always_name_three_parts() -> None:
    ds = _split_ds()
    parts = ds.splits()
    assert list(parts) == ["train", "val", "test"]
    assert {k: len(v) for k, v in parts.items()} == {"train": 15, "val": 7, "test": 7}
    ids = [set(p.frames["frame_id"]) for p in parts.values()]
    assert set.union(*ids) == set(ds.frames["frame_id"].iloc[1:])
    assert sum(map(len, ids)) == len(ds) - 1  # disjoint; the frame with no split is in none
    assert parts["val"].frames.index.tolist() == list(range(7))
    assert parts["test"].root == ds.root and parts["test"].card == ds.card
    no_val = _split_ds(parts=("train", "test", "holdout")).splits()
    assert list(no_val) == ["train", "val", "test", "holdout"] and len(no_val["val"]) == 0
    train, val, test, _ = no_val.values()
    assert len(train) + len(test) == 19
    unsplit = dataclasses.replace(ds, frames=ds.frames.drop(columns="split"))
    for d in (unsplit, dataclasses.replace(ds, frames=ds.frames.assign(split=None))):
        with pytest.raises(InputError, match="no train/val/test split.*labeltools split"):
            d.splits()


@given(st.lists(st.sampled_from(["train", "val", "test", "extra", None]), min_size=2, max_size=40))
def test_splits_always_partition_the_frames_with_a_split(values: list[str | None]) -> None:
    frames = make_frames(np.random.default_rng(0), len(values))  # (needs >= 2 frames)
    frames["split"] = pd.Series(values, dtype=object)
    ds = lt.Dataset(frames=frames, card=Card(name="p"))
    if all(v is None for v in values):
        with pytest.raises(InputError):
            ds.splits()
        return
    parts = ds.splits()
    assert list(parts)[:3] == ["train", "val", "test"]
    ids = [f for p in parts.values() for f in p.frames["frame_id"]]
    assert sorted(ids) == sorted(frames["frame_id"][frames["split"].notna()])
    for name, part in parts.items():
        assert (part.frames["split"] == name).all()


def test_subset_refuses_values_that_do_not_occur() -> None:
    ds = _split_ds()
    with pytest.raises(
        InputError,
        match=r"no frame of dataset /data/t has split 'training'; the split values "
        r"that occur are 'train' \(15\), 'val' \(7\), 'test' \(7\)$",
    ):
        ds.subset(split="training")
    with pytest.raises(InputError, match=r"has room 'R99'; .*'R1' \(3\).*, and 3 more$"):
        ds.subset(room=["R1", "R99"])
    with pytest.raises(InputError, match=r"has sequence 1; .* are 'run1' \(30\)$"):
        ds.subset(sequence=["run1", 1])
    with pytest.raises(InputError, match="every pose_source is null"):
        dataclasses.replace(ds, frames=ds.frames.assign(pose_source=None)).subset(pose_source="x")
    # Each value occurs, the combination does not: an empty subset, not an error.
    assert len(ds.subset(split="test", room="R0")) == 0
    sub = ds.subset(split=("val", "test"), room={"R1", "R2"})
    f = ds.frames
    expected = f[f["split"].isin(["val", "test"]) & f["room"].isin(["R1", "R2"])]
    assert sub.frames["frame_id"].tolist() == expected["frame_id"].tolist() and len(sub) == 4


def test_repr_is_short() -> None:
    ds = _split_ds()
    text = repr(ds)
    assert text == (
        "Dataset('t': 30 frames in mm, splits train 15 / val 7 / test 7, 13 rooms, "
        "1 sequence, root /data/t)"
    )
    bare = lt.Dataset(frames=make_frames(np.random.default_rng(0), 3), card=Card(name="b"))
    assert repr(bare) == "Dataset('b': 3 frames in m, 1 sequence, not on disk)"


def test_load_images_shapes(tmp_path: Path) -> None:
    ds = lt.read_dataset(make_dataset(tmp_path / "ds", n=5, size=(32, 24)))
    rgb = ds.load_images()
    assert rgb.shape == (5, 24, 32, 3) and rgb.dtype == np.uint8
    grey = ds.load_images(size=(16, 12), grayscale=True)
    assert grey.shape == (5, 12, 16)
    batches = list(ds.iter_images(batch_size=2))
    assert [len(b) for b in batches] == [2, 2, 1]
    np.testing.assert_array_equal(np.concatenate(batches), rgb)


def test_load_images_missing_and_corrupt_named(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "ds", n=3)
    (root / "images/run1/000001.png").write_bytes(b"not a png")
    with pytest.raises(InputError, match=r"000001.png of frame run1/000001 is corrupt"):
        lt.read_dataset(root).load_images()
    (root / "images/run1/000001.png").unlink()
    with pytest.raises(InputError, match=r"000001.png of frame run1/000001 does not exist"):
        lt.read_dataset(root).load_images()


def test_write_derived_links_images_and_appends_provenance(tmp_path: Path) -> None:
    src = lt.read_dataset(make_dataset(tmp_path / "ds", n=6))
    keep = src.frames.iloc[::2].reset_index(drop=True)
    out = write_derived(
        src, keep, tmp_path / "out", step=Step("thin", {"threshold": 1}), materialize=True
    )
    ds2 = lt.read_dataset(out)
    assert len(ds2) == 3
    assert [s.step for s in ds2.card.provenance] == ["factory", "thin"]
    assert all(p.is_file() and str(p).startswith(str(out.resolve())) for p in ds2.image_paths())
    assert ds2.load_images().shape[0] == 3
    with pytest.raises(OutputError, match="is the input"):
        write_derived(src, keep, tmp_path / "ds", step=Step("x", {}), overwrite=True)


def test_readable_by_plain_tools(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "ds", n=4)
    path = root / "frames.parquet"
    df = pd.read_parquet(path)
    assert len(df) == 4 and df["x"].dtype == np.float64
    assert pq.read_table(path).num_rows == 4
    duckdb = pytest.importorskip("duckdb")
    n = duckdb.sql(
        f"SELECT count(*) FROM read_parquet('{path}') WHERE sequence = 'run1'"
    ).fetchall()
    assert n == [(4,)]


def test_fingerprint_stable_and_content_based(tmp_path: Path) -> None:
    a = tmp_path / "a.bin"
    a.write_bytes(b"hello")
    f1 = dsmod.fingerprint(a)
    assert f1 == dsmod.fingerprint(a) and f1.startswith("sha256:")
    a.write_bytes(b"hellp")
    assert dsmod.fingerprint(a) != f1


def test_write_derived_extra_files_and_sidecars_carried(tmp_path: Path) -> None:
    src = lt.read_dataset(make_dataset(tmp_path / "ds", n=4))
    write_derived(
        src,
        src.frames,
        tmp_path / "z",
        step=Step("split-rooms", {}),
        extra_files={"zones.json": b"{}"},
    )
    z = lt.read_dataset(tmp_path / "z")
    out = write_derived(z, z.frames.iloc[:2], tmp_path / "t", step=Step("thin", {}))
    assert (out / "zones.json").read_bytes() == b"{}"
    with pytest.raises(ValueError, match="plain, unreserved"):
        write_derived(
            z, z.frames, tmp_path / "u", step=Step("x", {}), extra_files={"frames.parquet": b""}
        )


def test_outputs_get_umask_permissions(tmp_path: Path) -> None:
    import os

    old = os.umask(0o022)
    try:
        root = make_dataset(tmp_path / "ds", n=2)
    finally:
        os.umask(old)
    assert root.stat().st_mode & 0o777 == 0o755
    assert (root / "frames.parquet").stat().st_mode & 0o777 == 0o644


def test_fingerprint_of_a_folder_hashes_its_files_with_the_same_limit(tmp_path: Path) -> None:
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("a")
    big = bag / "data.db3"
    big.write_bytes(b"\0" * (40 << 20))
    full = dsmod.fingerprint(bag)
    partial = dsmod.fingerprint(bag, full_limit=1 << 20)
    assert full.startswith("dir-sha256:") and partial.startswith("dir-sha256:")
    assert full != partial  # the 40 MiB file was hashed by size + ends under the lower limit
    assert dsmod.fingerprint(big, full_limit=1 << 20).startswith("partial-sha256:")
