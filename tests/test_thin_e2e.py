"""thin and split on a folder (read as Arrow, written from Arrow) give the same dataset as the
pandas path (a :class:`Dataset` in memory): frames.parquet bytes, card, images."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from labeltools.dataset import Card, open_writer, read_dataset
from labeltools.errors import InputError
from labeltools.frames_arrow import card_counts
from labeltools.schema import validate
from labeltools.splits import split_dataset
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
