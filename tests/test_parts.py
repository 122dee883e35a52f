"""The parts layout: part names, write_part (also in a worker process), finish_parts, reading."""

from __future__ import annotations

import hashlib
import json
import multiprocessing
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeltools._io import recognise
from labeltools.card import fingerprint
from labeltools.dataset import Card, Step, open_writer, read_dataset, write_dataset
from labeltools.errors import InputError, OutputError, ParameterError, SchemaError
from labeltools.parts import PARTS_DIR, PartInfo, part_file_name, part_sequence, write_part
from labeltools.validate import validate_dataset
from tests.factories.datasets import make_dataset, make_frames

CARD = Card(name="parts", units="mm").with_step(Step("factory", {"seed": 0}))
SEQS = ("run-b", "run-a", "run/c")


def _frames(seed: int = 0) -> list[pd.DataFrame]:
    rng = np.random.default_rng(seed)
    return [make_frames(rng, 6, sequence=s) for s in SEQS]


def _write(root: Path, layout: str = "parts", seed: int = 0) -> list[PartInfo]:
    with open_writer(root) as w:
        infos = [write_part(w.tmp, str(d["sequence"].iat[0]), d, units="mm") for d in _frames(seed)]
        w.finish_parts(CARD, infos, layout=layout)  # type: ignore[arg-type]
    return infos


def _sha(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


# ----------------------------------------------------------------------------- names


def test_part_names_escape_what_is_unsafe() -> None:
    assert part_file_name("run1") == "part-run1.parquet"
    assert part_file_name("a/b\\c%d") == "part-a%2Fb%5Cc%25d.parquet"
    assert part_file_name(".hidden") == "part-%2Ehidden.parquet"
    assert part_file_name("nul\x00") == "part-nul%00.parquet"
    assert part_file_name("dot.") == "part-dot%2E.parquet"
    assert part_file_name("Größe") == "part-Größe.parquet"
    for bad in ("", "x" * 300):
        with pytest.raises(ParameterError):
            part_file_name(bad)


@given(st.lists(st.text(min_size=1, max_size=30), min_size=1, max_size=8, unique=True))
def test_part_names_round_trip_and_never_collide(seqs: list[str]) -> None:
    names = [part_file_name(s) for s in seqs]
    assert len(set(names)) == len(seqs)
    for s, n in zip(seqs, names, strict=True):
        assert part_sequence(n) == s
        assert "/" not in n and "\\" not in n and "\x00" not in n
        assert not n[len("part-") :].startswith(".")


def test_part_sequence_refuses_names_it_does_not_write() -> None:
    for bad in ("frames.parquet", "part-a%2.parquet", "part-a%2f.parquet", "part-a/b.parquet"):
        with pytest.raises(ValueError):
            part_sequence(bad)


# ----------------------------------------------------------------------------- writing


def test_write_part_is_deterministic_and_checks_the_sequence(tmp_path: Path) -> None:
    d = _frames()[0]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a = write_part(tmp_path / "a", "run-b", d, units="mm")
    b = write_part(tmp_path / "b", "run-b", d, units="mm")
    assert a == b and a.rows == 6 and a.file == "frames/part-run-b.parquet"
    assert (tmp_path / "a" / a.file).read_bytes() == (tmp_path / "b" / b.file).read_bytes()
    assert a.sha256 == _sha(tmp_path / "a" / a.file)
    assert [n for n in os.listdir(tmp_path / "a" / PARTS_DIR)] == ["part-run-b.parquet"]
    with pytest.raises(SchemaError, match="sequence 'run-b', not 'other'"):
        write_part(tmp_path / "a", "other", d, units="mm")
    with pytest.raises(SchemaError, match="frame_id"):
        write_part(tmp_path / "a", "run-b", d.drop(columns="frame_id"), units="mm")


def test_write_part_refuses_a_name_that_differs_only_in_case(tmp_path: Path) -> None:
    rng = np.random.default_rng(1)
    write_part(tmp_path, "Run", make_frames(rng, 3, sequence="Run"), units="mm")
    if not (tmp_path / PARTS_DIR / "part-run.parquet").exists():
        pytest.skip("this filesystem tells letter case apart")
    with pytest.raises(OutputError, match="differ only in letter case"):
        write_part(tmp_path, "run", make_frames(rng, 3, sequence="run"), units="mm")


def test_write_part_refuses_a_case_clash_on_a_case_insensitive_filesystem(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import labeltools._rename

    rng = np.random.default_rng(1)
    write_part(tmp_path, "Run", make_frames(rng, 3, sequence="Run"), units="mm")

    def exists(src: Path, dst: Path) -> None:  # what such a filesystem says for part-run
        raise FileExistsError(dst)

    monkeypatch.setattr(labeltools._rename, "move_noreplace", exists)
    with pytest.raises(OutputError, match="part-run.parquet would replace part-Run.parquet"):
        write_part(tmp_path, "run", make_frames(rng, 3, sequence="run"), units="mm")
    assert os.listdir(tmp_path / PARTS_DIR) == ["part-Run.parquet"]  # no temporary left
    write_part(tmp_path, "Run", make_frames(rng, 2, sequence="Run"), units="mm")  # a retry
    assert len(read_parquet_rows(tmp_path / PARTS_DIR / "part-Run.parquet")) == 2


def read_parquet_rows(path: Path) -> pd.DataFrame:
    return pd.read_parquet(path)


def test_an_empty_parts_dataset_when_allowed(tmp_path: Path) -> None:
    with open_writer(tmp_path / "ds") as w:
        w.finish_parts(CARD, [], allow_empty=True)
    ds = read_dataset(tmp_path / "ds")
    assert len(ds) == 0 and "frame_id" in ds.frames.columns


def _worker(args: tuple[str, str, int]) -> PartInfo:
    root, seq, seed = args
    frames = make_frames(np.random.default_rng(seed), 5, sequence=seq)
    return write_part(Path(root), seq, frames, units="mm")


def test_write_part_in_worker_processes(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("spawn")
    with open_writer(tmp_path / "ds") as w:
        with ctx.Pool(2) as pool:
            infos = pool.map(_worker, [(str(w.tmp), s, i) for i, s in enumerate(SEQS)])
        w.finish_parts(CARD, infos)
    ds = read_dataset(tmp_path / "ds")
    assert ds.frames["sequence"].astype(str).unique().tolist() == list(SEQS)
    assert len(ds) == 15


# ----------------------------------------------------------------------------- finishing


def test_single_and_parts_read_the_same_and_single_equals_finish(tmp_path: Path) -> None:
    infos = _write(tmp_path / "parts", "parts")
    _write(tmp_path / "single", "single")
    write_dataset(pd.concat(_frames(), ignore_index=True), tmp_path / "finish", card=CARD)
    assert not (tmp_path / "single" / PARTS_DIR).exists()
    assert (tmp_path / "single" / "frames.parquet").read_bytes() == (
        tmp_path / "finish" / "frames.parquet"
    ).read_bytes()
    parts = read_dataset(tmp_path / "parts")
    single = read_dataset(tmp_path / "single")
    pd.testing.assert_frame_equal(parts.frames, single.frames)
    # Rows come in the card's part order, not the sorted file order.
    assert parts.frames["sequence"].astype(str).unique().tolist() == list(SEQS)
    card = json.loads((tmp_path / "parts" / "dataset.json").read_text())
    assert card["layout"] == "parts"
    assert card["parts"] == [i.to_json() for i in infos]
    assert card["counts"]["frames"] == 18
    assert card["counts"]["per_sequence"] == {s: 6 for s in sorted(SEQS)}
    single_card = json.loads((tmp_path / "single" / "dataset.json").read_text())
    assert "layout" not in single_card and "parts" not in single_card
    assert recognise(tmp_path / "parts") == "dataset"


def test_finish_parts_checks_the_parts_on_disk(tmp_path: Path) -> None:
    frames = _frames()
    with (
        pytest.raises(InputError, match="part-run-a.parquet is missing"),
        open_writer(tmp_path / "a") as w,
    ):
        infos = [write_part(w.tmp, s, d, units="mm") for s, d in zip(SEQS, frames, strict=True)]
        (w.tmp / infos[1].file).unlink()
        w.finish_parts(CARD, infos)
    with (
        pytest.raises(InputError, match="part-run-b.parquet is not one of the 2 parts"),
        open_writer(tmp_path / "b") as w,
    ):
        infos = [write_part(w.tmp, s, d, units="mm") for s, d in zip(SEQS, frames, strict=True)]
        w.finish_parts(CARD, infos[1:])
    with (
        pytest.raises(InputError, match="part-run-b.parquet changed"),
        open_writer(tmp_path / "c") as w,
    ):
        infos = [write_part(w.tmp, s, d, units="mm") for s, d in zip(SEQS, frames, strict=True)]
        write_part(w.tmp, SEQS[0], frames[0].iloc[:3], units="mm")
        w.finish_parts(CARD, infos)
    with (
        pytest.raises(SchemaError, match="do not have the same columns.*only the second has"),
        open_writer(tmp_path / "d") as w,
    ):
        w1 = write_part(w.tmp, SEQS[0], frames[0], units="mm")
        w2 = write_part(w.tmp, SEQS[1], frames[1].assign(note="x"), units="mm")
        w.finish_parts(CARD, [w1, w2])
    with pytest.raises(InputError, match="kept no frame"), open_writer(tmp_path / "e") as w:
        w.finish_parts(CARD, [])
    assert not any((tmp_path / n).exists() for n in "abcde")


def test_finish_parts_refuses_sequences_that_differ_only_in_case(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    frames = {s: make_frames(rng, 3, sequence=s) for s in ("Run", "run")}
    (tmp_path / "x").mkdir()
    infos = [write_part(tmp_path / "x", s, d, units="mm") for s, d in frames.items()]
    if len(os.listdir(tmp_path / "x" / PARTS_DIR)) < 2:
        pytest.skip("this filesystem ignores letter case")
    with (
        pytest.raises(InputError, match="differ only in letter case"),
        open_writer(tmp_path / "a") as w,
    ):
        parts = [write_part(w.tmp, s, d, units="mm") for s, d in frames.items()]
        w.finish_parts(CARD, parts)
    with open_writer(tmp_path / "b") as w:  # one frames.parquet can hold both
        parts = [write_part(w.tmp, s, d, units="mm") for s, d in frames.items()]
        w.finish_parts(CARD, parts, layout="single")
    assert len(read_dataset(tmp_path / "b")) == 6 and infos[0].sequence == "Run"


def test_a_parts_dataset_without_its_marker_is_still_recognised(tmp_path: Path) -> None:
    _write(tmp_path / "ds")
    (tmp_path / "ds" / ".labeltools").unlink()
    assert recognise(tmp_path / "ds") == "dataset"
    write_dataset(pd.concat(_frames(1), ignore_index=True), tmp_path / "ds", card=CARD,
                  overwrite=True)  # fmt: skip
    assert recognise(tmp_path / "ds") == "dataset"


def test_part_info_from_json_is_equal(tmp_path: Path) -> None:
    import dataclasses

    info = _write(tmp_path / "ds")[0]
    again = PartInfo(**json.loads(json.dumps(dataclasses.asdict(info))))
    assert again == info and hash(again) == hash(info)


def test_finish_parts_removes_a_killed_workers_temporary_file(tmp_path: Path) -> None:
    with open_writer(tmp_path / "ds") as w:
        infos = [write_part(w.tmp, s, d, units="mm") for s, d in zip(SEQS, _frames(), strict=True)]
        (w.tmp / PARTS_DIR / ".part-run-x.parquet.abcdefgh.tmp").write_bytes(b"half")
        w.finish_parts(CARD, infos)
    assert len(os.listdir(tmp_path / "ds" / PARTS_DIR)) == 3


# ----------------------------------------------------------------------------- reading


@pytest.mark.parametrize("damage", ["missing", "extra", "modified"])
def test_a_damaged_part_is_refused_naming_the_file(tmp_path: Path, damage: str) -> None:
    infos = _write(tmp_path / "ds")
    part = tmp_path / "ds" / infos[1].file
    if damage == "missing":
        part.unlink()
        want = r"part .*part-run-a\.parquet listed in dataset\.json is missing"
    elif damage == "extra":
        (part.parent / "part-zzz.parquet").write_bytes(part.read_bytes())
        want = r"part-zzz\.parquet is not a part listed in dataset\.json"
    else:
        data = bytearray(part.read_bytes())
        data[len(data) // 2] ^= 0xFF
        part.write_bytes(bytes(data))
        want = r"part .*part-run-a\.parquet was modified"
    with pytest.raises(InputError, match=want) as err:
        read_dataset(tmp_path / "ds")
    assert "\n" not in str(err.value)
    report = validate_dataset(tmp_path / "ds")
    assert not report.ok and report.counts.get("dataset") == 1


def _with_images(tmp_path: Path, seqs: tuple[str, ...] = ("run1", "run2")) -> Path:
    """A parts dataset with real images: the factory's datasets, one part each."""
    infos = []
    with open_writer(tmp_path / "ds") as w:
        for i, seq in enumerate(seqs):
            src = read_dataset(make_dataset(tmp_path / f"src{i}", seed=i, n=8, sequence=seq))
            for rel in src.frames["image_path"]:
                w.link_image(src.root / rel, rel[len("images/") :])
            infos.append(write_part(w.tmp, seq, src.frames, units="mm"))
        w.finish_parts(src.card, infos)
    return tmp_path / "ds"


def test_validate_passes_on_a_parts_dataset(tmp_path: Path) -> None:
    _with_images(tmp_path, ("run1",))
    report = validate_dataset(tmp_path / "ds")
    assert report.ok, report.format()
    assert report.frames == 8 and report.images_checked == 8


def test_validate_counts_rows_of_every_part(tmp_path: Path) -> None:
    _write(tmp_path / "ds")
    card_path = tmp_path / "ds" / "dataset.json"
    doc = json.loads(card_path.read_text())
    doc["counts"]["frames"] = 17
    card_path.write_text(json.dumps(doc))
    report = validate_dataset(tmp_path / "ds")
    assert "card-counts" in report.counts


def test_fingerprint_of_a_single_file_dataset_is_unchanged(tmp_path: Path) -> None:
    make_dataset(tmp_path / "ds", n=5)
    frames = tmp_path / "ds" / "frames.parquet"
    assert fingerprint(tmp_path / "ds") == "sha256:" + _sha(frames)


def test_fingerprint_of_a_parts_dataset_hashes_its_sorted_parts(tmp_path: Path) -> None:
    infos = _write(tmp_path / "ds")
    h = hashlib.sha256()
    for i in sorted(infos, key=lambda i: i.file):
        h.update(f"{Path(i.file).name}\0sha256:{i.sha256}\n".encode())
    assert fingerprint(tmp_path / "ds") == "parts-sha256:" + h.hexdigest()
    _write(tmp_path / "again", seed=1)
    assert fingerprint(tmp_path / "again") != fingerprint(tmp_path / "ds")


def test_overwrite_replaces_a_parts_dataset(tmp_path: Path) -> None:
    _write(tmp_path / "ds")
    write_dataset(pd.concat(_frames(1), ignore_index=True), tmp_path / "ds", card=CARD,
                  overwrite=True)  # fmt: skip
    assert (tmp_path / "ds" / "frames.parquet").is_file()
    assert not (tmp_path / "ds" / PARTS_DIR).exists()


def test_thin_reads_a_parts_dataset_and_writes_one_file(tmp_path: Path) -> None:
    from labeltools.thinning import thin_dataset

    _with_images(tmp_path)
    out, report = thin_dataset(tmp_path / "ds", tmp_path / "thin", threshold=2, cell=50.0)
    assert report.frames_before == 16 and report.frames_after < 16
    assert (out / "frames.parquet").is_file() and not (out / PARTS_DIR).exists()
    card = json.loads((out / "dataset.json").read_text())
    assert "layout" not in card
    assert card["provenance"][-1]["inputs"]["dataset"].startswith("parts-sha256:")
    assert len(read_dataset(out)) == report.frames_after
