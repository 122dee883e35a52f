"""``merge_datasets`` and ``labeltools merge``: datasets of different recordings into one."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from labeltools.card import Card, Step
from labeltools.dataset import open_writer, read_dataset
from labeltools.errors import InputError, OutputError, SchemaError
from labeltools.merge import merge_datasets
from labeltools.parts import PARTS_DIR
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset, make_frames


def _two(tmp_path: Path) -> tuple[Path, Path]:
    """Two bag-extract-like datasets: one recording each, images under images/<sequence>/."""
    a = make_dataset(tmp_path / "a", seed=1, n=7, sequence="run1")
    b = make_dataset(tmp_path / "b", seed=2, n=5, sequence="run2")
    return a, b


def _sorted(df: pd.DataFrame) -> pd.DataFrame:
    out = df.sort_values("frame_id").reset_index(drop=True)
    for c in out.columns:
        if isinstance(out[c].dtype, pd.CategoricalDtype):
            out[c] = out[c].astype(str)
    return out


@pytest.mark.parametrize("layout", ["parts", "single"])
def test_merge_equals_one_dataset_of_both(tmp_path: Path, layout: str) -> None:
    a, b = _two(tmp_path)
    report = merge_datasets([a, b], tmp_path / "m", layout=layout)  # type: ignore[arg-type]
    assert report.frames == 12 and report.sequences == 2 and report.warnings == ()
    assert report.images_linked + report.images_copied == 12
    merged = read_dataset(tmp_path / "m")
    both = pd.concat([read_dataset(a).frames, read_dataset(b).frames], ignore_index=True)
    pd.testing.assert_frame_equal(_sorted(merged.frames), _sorted(both))
    assert (tmp_path / "m" / PARTS_DIR).is_dir() == (layout == "parts")
    # Image paths are unchanged and the images are there (hard links on one filesystem).
    for rel in merged.frames["image_path"]:
        assert os.path.samefile(tmp_path / "m" / rel, (a if "run1" in rel else b) / rel)
    card = json.loads((tmp_path / "m" / "dataset.json").read_text())
    step = card["provenance"][-1]
    assert step["step"] == "merge"
    assert step["parameters"] == {"inputs": [str(a), str(b)], "layout": layout}
    assert set(step["inputs"]) == {str(a), str(b)}
    per = step["summary"]["per_input"]
    assert [(p["rows"], p["sequences"]) for p in per] == [(7, ["run1"]), (5, ["run2"])]
    assert per[0]["provenance"][0]["step"] == "factory"
    assert card.get("layout") == ("parts" if layout == "parts" else None)
    if layout == "parts":  # each part keeps the provenance of the input it came from
        from labeltools.parts import card_parts, part_steps

        parts = card_parts(tmp_path / "m" / "dataset.json")
        assert parts is not None and [p.sequence for p in parts] == ["run1", "run2"]
        assert part_steps(tmp_path / "m", parts[1]) == per[1]["provenance"]


def test_merge_of_a_parts_dataset_and_validate(tmp_path: Path) -> None:
    a, b = _two(tmp_path)
    merge_datasets([a, b], tmp_path / "m")
    c = make_dataset(tmp_path / "c", seed=3, n=4, sequence="run3")
    merge_datasets([tmp_path / "m", c], tmp_path / "m2", layout="single")
    assert len(read_dataset(tmp_path / "m2")) == 16
    code, out, err = run_cli("validate", str(tmp_path / "m"))
    assert code == 0, err


def test_merge_refuses_unit_and_sequence_clashes(tmp_path: Path) -> None:
    a, b = _two(tmp_path)
    same = make_dataset(tmp_path / "same", seed=4, n=3, sequence="run1")
    with pytest.raises(InputError, match=r"sequence 'run1' is in both .*a and .*same") as err:
        merge_datasets([a, same], tmp_path / "m")
    assert "\n" not in str(err.value)
    frames = make_frames(np.random.default_rng(0), 3, sequence="metres")
    frames["image_path"] = "/abs/x.png"
    frames["frame_id"] = [f"m{i}" for i in range(3)]
    with open_writer(tmp_path / "m_units") as w:
        w.finish(frames, Card(name="m", units="m").with_step(Step("f", {})))
    with pytest.raises(InputError, match=r"a is in mm but .*m_units in m"):
        merge_datasets([a, tmp_path / "m_units"], tmp_path / "m")
    assert not (tmp_path / "m").exists()


def test_merge_names_the_two_inputs_that_clash(tmp_path: Path) -> None:
    a, b = _two(tmp_path)
    c = make_dataset(tmp_path / "c", seed=3, n=3, sequence="run2")
    with pytest.raises(InputError, match=r"sequence 'run2' is in both .*/b and .*/c;"):
        merge_datasets([a, b, c], tmp_path / "m")
    # Another sequence, but frame ids of run1.
    ds = read_dataset(make_dataset(tmp_path / "d", seed=4, n=2, sequence="run9"))
    frames = ds.frames.assign(frame_id=["run1/000000", "run1/000001"])
    with open_writer(tmp_path / "e") as w:
        for rel in frames["image_path"]:
            w.link_image(tmp_path / "d" / rel, rel[len("images/") :])
        w.finish(frames, ds.card)
    with pytest.raises(InputError, match=r"frame id 'run1/000000' is in both .*/a and .*/e;"):
        merge_datasets([b, a, tmp_path / "e"], tmp_path / "m")


def test_merge_refuses_a_column_in_one_input_only(tmp_path: Path) -> None:
    a, _ = _two(tmp_path)
    frames = make_frames(np.random.default_rng(0), 3, sequence="other").assign(note="x")
    frames["image_path"] = "/abs/x.png"
    with open_writer(tmp_path / "c") as w:
        w.finish(frames, Card(name="c", units="mm").with_step(Step("f", {})))
    with pytest.raises(SchemaError, match=r"column note is in .*c but not in .*a"):
        merge_datasets([a, tmp_path / "c"], tmp_path / "m")


def test_merge_refuses_shared_image_paths(tmp_path: Path) -> None:
    a, _ = _two(tmp_path)
    b = make_dataset(tmp_path / "b2", seed=5, n=3, sequence="run1")
    # Another sequence name, but images at run1's paths.
    ds = read_dataset(b)
    frames = ds.frames.assign(sequence="runX", frame_id=[f"x{i}" for i in range(3)])
    with open_writer(tmp_path / "c") as w:
        for rel in frames["image_path"]:
            w.link_image(b / rel, rel[len("images/") :])
        w.finish(frames, ds.card)
    with pytest.raises(InputError, match=r"image images/run1/000000.png is in both"):
        merge_datasets([a, tmp_path / "c"], tmp_path / "m")


def test_merge_never_replaces_an_input_and_overwrite_replaces_its_output(tmp_path: Path) -> None:
    a, b = _two(tmp_path)
    before = (a / "frames.parquet").read_bytes()
    with pytest.raises(OutputError):
        merge_datasets([a, b], a, overwrite=True)
    with pytest.raises(OutputError):
        merge_datasets([a, b], a / "inside")
    assert (a / "frames.parquet").read_bytes() == before
    merge_datasets([a, b], tmp_path / "m")
    with pytest.raises(OutputError, match="already exists"):
        merge_datasets([a, b], tmp_path / "m")
    merge_datasets([b, a], tmp_path / "m", overwrite=True, layout="single")
    assert (tmp_path / "m" / "frames.parquet").is_file()
    assert not (tmp_path / "m" / PARTS_DIR).exists()
    assert read_dataset(tmp_path / "m").frames["sequence"].astype(str).iat[0] == "run2"


def test_cli_merge(tmp_path: Path) -> None:
    a, b = _two(tmp_path)
    code, out, err = run_cli("merge", str(a), str(b), "-o", str(tmp_path / "m"))
    assert code == 0, err
    assert "merge: 2 datasets -> 12 frames of 2 sequences" in out
    assert f"Wrote {tmp_path / 'm'}." in out
    code, out, err = run_cli("merge", str(a), str(a / "."), "-o", str(tmp_path / "n"))
    assert code == 1 and "given twice" in err
    code, out, err = run_cli(
        "merge", str(a), str(b), "-o", str(tmp_path / "m"), "--overwrite", "--layout", "single"
    )
    assert code == 0, err
    assert (tmp_path / "m" / "frames.parquet").is_file()
