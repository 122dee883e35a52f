"""thin and split on a folder (read as Arrow, written from Arrow) give the same dataset as the
pandas path (a :class:`Dataset` in memory): frames.parquet bytes, card, images; and the fast
paths under them (one memory-mapped read that is also fingerprinted, string codes without a
Python string per row, card counts from dictionary codes) give what the plain ones give."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

import labeltools.frames_arrow
from labeltools._codes import dictionary_strings, str_codes, used_codes
from labeltools.card import fingerprint, fingerprint_bytes
from labeltools.dataset import Card, open_writer, read_dataset
from labeltools.errors import InputError
from labeltools.frames_arrow import bytes_found, bytes_hold, card_counts, read_hashed
from labeltools.schema import validate
from labeltools.splits import assign_splits, split_dataset
from labeltools.tables import read_arrow
from labeltools.thinning import thin_dataset
from tests.factories.frames import make_frames, to_arrow


def _frames(seed: int, *, null_times: bool) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    f = make_frames(rng, n=3000, n_sequences=4, rooms=("A", "B"), nan_poses=7)
    i = np.arange(len(f))
    # Shared images under images/, the others outside it (kept as they are, not linked).
    f["image_path"] = [
        f"images/{s}/{k % 40:03d}.png" if k % 3 else p
        for k, (s, p) in enumerate(zip(f["sequence"], f["image_path"], strict=True))
    ]
    # Extra columns of types the pandas round trip changes (float32 NaN, nullable ints,
    # strings with nulls, categoricals), and nulls in optional declared columns.
    f["extra_f32"] = np.where(i % 5 == 0, np.nan, 1.5).astype(np.float32)
    f["extra_str"] = [None if k % 7 == 0 else f"s{k % 13}" for k in i]
    f["extra_i8"] = pd.array([None if k % 11 == 0 else k % 100 for k in i], dtype="Int8")
    f["extra_cat"] = pd.Categorical([f"c{k % 4}" for k in i])
    f["z"] = np.where(i % 4 == 0, np.nan, 2.0)
    f["zone"] = pd.array([None if k % 9 == 0 else k % 12 for k in i], dtype="Int32")
    if null_times:
        f.loc[10:20, "timestamp_ns"] = None
    return f


def _write(root: Path, frames: pd.DataFrame) -> Path:
    with open_writer(root) as w:
        for rel in sorted({p for p in frames["image_path"] if p.startswith("images/")}):
            w.write_image_bytes(rel[len("images/") :], rel.encode())
        w.finish(to_arrow(frames), Card(name="e2e", units="mm"))
    return root


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("e2e")
    plain = _write(base / "plain", _frames(1, null_times=False))
    gaps = _write(base / "gaps", _frames(2, null_times=True))
    # A split dataset: thinning it carries split values (and their dictionary) forward.
    split = base / "split"
    split_dataset(read_dataset(plain), split, by="sequence", stratify="room")
    return {"plain": plain, "gaps": gaps, "split": split}


def _same(ref: Path, new: Path) -> None:
    assert (new / "frames.parquet").read_bytes() == (ref / "frames.parquet").read_bytes()
    cards = [json.loads((p / "dataset.json").read_text()) for p in (ref, new)]
    for c in cards:
        c.pop("written_utc")
    assert cards[0] == cards[1]
    assert (new / ".labeltools").read_text() == (ref / ".labeltools").read_text()

    def files(r: Path) -> list[str]:
        return sorted(str(p.relative_to(r)) for p in r.rglob("*") if p.is_file())

    assert files(new) == files(ref)


STEPS: list[tuple[str, str, dict[str, Any]]] = [
    ("thin", "plain", {"threshold": 5, "cell": 100.0}),
    ("thin", "gaps", {"threshold": 3, "cell": 200.0, "by_sequence": True, "seed": 1}),
    ("thin", "split", {"threshold": 4}),
    ("split", "plain", {}),
    ("split", "plain", {"gap_s": 2.0, "stratify": "room", "seed": 4}),
    ("split", "gaps", {"by": "sequence", "test": 0.25, "val": 0.25}),
    ("split", "plain", {"folds": 3, "stratify": "room"}),
    ("split", "split", {"by": "sequence", "folds": 2}),
]


@pytest.mark.parametrize(("step", "source", "kwargs"), STEPS)
def test_folder_path_matches_the_pandas_path(
    sources: dict[str, Path], tmp_path: Path, step: str, source: str, kwargs: dict[str, Any]
) -> None:
    fn: Any = thin_dataset if step == "thin" else split_dataset
    src = sources[source]
    ref, new = tmp_path / "ref", tmp_path / "new"
    kwargs = {**kwargs, "materialize": True}
    _, rep_ref = fn(read_dataset(src), ref, **kwargs)  # in memory: the pandas path
    _, rep_new = fn(src, new, **kwargs)  # a folder: read and written as Arrow
    assert rep_new == rep_ref
    _same(ref, new)
    # Images are hard-linked (they share their bytes with the source).
    img = next((new / "images").rglob("*.png"))
    # (the "split" source references plain's images: they are linked from there)
    held = read_dataset(src).image_roots().resolve(str(img.relative_to(new)))
    assert os.path.samefile(img, held)
    assert read_dataset(new).frames.equals(read_dataset(ref).frames)


def test_counts_match_the_card(sources: dict[str, Path]) -> None:
    frames = read_dataset(sources["split"]).frames
    frames["fold"] = pd.array([k % 11 for k in range(len(frames))], dtype="Int16")
    table = validate(frames, "frames").table
    assert card_counts(table) == Card(name="x").to_json(frames)["counts"]
    assert list(card_counts(table)["per_zone"]) == sorted(str(z) for z in range(12))


def test_missing_image_named_as_on_the_pandas_path(
    sources: dict[str, Path], tmp_path: Path
) -> None:
    src = tmp_path / "src"
    frames = _frames(3, null_times=False)
    _write(src, frames)
    (src / "images" / "run02" / "007.png").unlink()
    messages = []
    for i, given in enumerate((read_dataset(src), src)):
        with pytest.raises(InputError, match="images/run02/007.png of frame run02-") as exc:
            split_dataset(given, tmp_path / f"out{i}", by="sequence", materialize=True)
        messages.append(str(exc.value))
        assert not (tmp_path / f"out{i}").exists()
    assert messages[0] == messages[1]


# ----------------------------------------------------------------------------- fast paths


def test_read_hashed_matches_the_plain_read_and_fingerprint(sources: dict[str, Path]) -> None:
    path = sources["plain"] / "frames.parquet"
    table, fp = read_hashed(path)
    plain = read_arrow(path, kind="frames")
    assert table.schema.equals(plain.schema, check_metadata=True)
    assert table.to_pandas().equals(plain.to_pandas())  # (NaN poses: equal as NaN)
    assert fp.result() == fingerprint(sources["plain"]) == fingerprint(path)
    assert fp.result().startswith("sha256:")


def test_fingerprint_bytes_matches_fingerprint_whole_and_partial(tmp_path: Path) -> None:
    data = np.random.default_rng(5).bytes((32 << 20) + 12345)  # over the partial threshold
    path = tmp_path / "blob.bin"
    path.write_bytes(data)
    for limit in (1 << 10, 64 << 20):  # partial (size, head, tail), then whole
        want = fingerprint(path, full_limit=limit)
        assert fingerprint_bytes(memoryview(data), full_limit=limit) == want
    assert fingerprint(path, full_limit=1 << 10).startswith("partial-sha256:")
    assert fingerprint_bytes(memoryview(b"abc")) == fingerprint(_small(tmp_path, b"abc"))


def _small(tmp_path: Path, data: bytes) -> Path:
    p = tmp_path / "small.bin"
    p.write_bytes(data)
    return p


def test_read_hashed_names_an_unreadable_file(tmp_path: Path) -> None:
    bad = tmp_path / "frames.parquet"
    bad.write_bytes(b"not parquet at all")
    with pytest.raises(InputError, match="frames.parquet is not a readable Parquet file"):
        read_hashed(bad)
    with pytest.raises(InputError, match="does not exist"):
        read_hashed(tmp_path / "missing.parquet")


def _str_codes_cases() -> dict[str, pd.Series]:
    rng = np.random.default_rng(7)
    unsorted = ["c2", "b", "a", "c10"]
    return {
        "categorical": pd.Series(pd.Categorical(rng.choice(unsorted, 500), categories=unsorted)),
        "str": pd.Series(rng.choice(["x", "y", "z"], 500)).astype("str"),
        "object": pd.Series(list(rng.choice(np.array([1, "1", "a", 2.5], dtype=object), 500))),
        "int": pd.Series(rng.integers(0, 20, 500)),
        "nullable int": pd.Series(pd.array(rng.integers(0, 5, 500), dtype="Int16")),
        "empty": pd.Series([], dtype=object),
    }


@pytest.mark.parametrize("case", list(_str_codes_cases()))
def test_str_codes_are_np_unique_of_the_strings(case: str) -> None:
    s = _str_codes_cases()[case]
    names, inverse = np.unique(s.astype(str).to_numpy(), return_inverse=True)
    codes, got = str_codes(s)
    assert list(got) == list(names)
    assert codes.tolist() == inverse.reshape(-1).tolist()
    rows = np.flatnonzero(np.arange(len(s)) % 3 == 0)
    sub_names, sub_inv = np.unique(s.astype(str).to_numpy()[rows], return_inverse=True)
    sub_codes, sub_got = used_codes(codes[rows], got)
    assert list(sub_got) == list(sub_names)
    assert sub_codes.tolist() == sub_inv.reshape(-1).tolist()


def test_str_codes_with_nulls_take_the_null_name() -> None:
    s = pd.Series(pd.Categorical([None if i % 7 == 0 else f"r{i % 3}" for i in range(200)]))
    want = s.astype(object).where(s.notna(), "<null>").astype(str).to_numpy()
    names, inverse = np.unique(want, return_inverse=True)
    codes, got = str_codes(s, null="<null>")
    assert list(got) == list(names) and "<null>" in list(got)
    assert codes.tolist() == inverse.reshape(-1).tolist()


def test_dictionary_strings_is_the_schema_cast() -> None:
    values = np.asarray(["val", "train", "test", "train", "val"] * 40, dtype=object)
    want = pa.array(values, type=pa.string()).cast(pa.dictionary(pa.int32(), pa.string()))
    got = dictionary_strings(values)
    assert got.equals(want)
    assert got.dictionary.to_pylist() == ["val", "train", "test"]


def test_split_is_the_same_for_a_categorical_sequence(sources: dict[str, Path]) -> None:
    # Sequence codes follow the names as strings, not a categorical's category order, so
    # the block start of every sequence is its own.
    frames = read_dataset(sources["gaps"]).frames
    frames = frames[frames["timestamp_ns"].notna()].reset_index(drop=True)
    as_str = frames.assign(sequence=frames["sequence"].astype(str))
    order = sorted(set(as_str["sequence"]), reverse=True)
    as_cat = frames.assign(sequence=pd.Categorical(as_str["sequence"], categories=order))
    cases: list[dict[str, Any]] = [{}, {"block_s": 3.0, "gap_s": 1.0, "stratify": "room"}]
    for kwargs in cases:
        a, b = assign_splits(as_str, **kwargs), assign_splits(as_cat, **kwargs)
        assert a.values.tolist() == b.values.tolist()
        assert a.report == b.report
    assert a.report.gap_dropped != dict.fromkeys(a.report.gap_dropped, 0)


def test_card_counts_sum_codes_of_chunks_with_their_own_dictionaries() -> None:
    one = pa.array(["a", "b", None, "a"]).dictionary_encode()
    two = pa.array(["b", "c", "b"]).dictionary_encode()
    table = pa.table({"sequence": pa.chunked_array([one, two])})
    assert card_counts(table) == {"frames": 7, "per_sequence": {"a": 2, "b": 3, "c": 1}}


def _plain_found(col: pa.ChunkedArray, needles: tuple[bytes, ...]) -> set[bytes]:
    """The needles in each chunk's value bytes, joined into one Python ``bytes``."""
    found: set[bytes] = set()
    for chunk in col.chunks:
        joined = b"".join(v.encode() for v in chunk.to_pylist() if v is not None)
        found |= {n for n in needles if n in joined}
    return found


@pytest.mark.parametrize("block", [1, 2, 5, 64, 1 << 18])
def test_bytes_found_is_a_search_of_the_joined_values(
    monkeypatch: pytest.MonkeyPatch, block: int
) -> None:
    # Small blocks put needles across every block boundary; slices and large strings
    # start the values' bytes away from the buffer's start.
    monkeypatch.setattr(labeltools.frames_arrow, "_SCAN_BLOCK", block)
    rng = np.random.default_rng(11)
    for trial in range(300):
        n = int(rng.integers(0, 30))
        values = [
            "".join(rng.choice(list("ab./\\@"), size=int(rng.integers(0, 9)))) for _ in range(n)
        ]
        arr = pa.array(values, type=pa.large_string() if trial % 2 else pa.string())
        if n > 4 and trial % 3 == 0:
            arr = arr.slice(2, n - 3)
        col = pa.chunked_array([arr, arr.slice(0, len(arr) // 2)], type=arr.type)
        for needles in ((b"..", b"\\", b"@"), (b"@",), (b"..",), (b"a./",)):
            want = _plain_found(col, needles)
            assert bytes_found(col, needles) == want, (values, needles)
            assert bytes_hold(col, needles) == bool(want)
