"""Image roots: derived datasets that reference their parent's images, and named roots."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

import labeltools as lt
from labeltools.card import Card, Step
from labeltools.dataset import open_writer, read_dataset
from labeltools.errors import InputError, OutputError, ParameterError, SchemaError
from labeltools.exports.hf import export_hf
from labeltools.image_roots import ENV_PREFIX, root_reference
from labeltools.importers import import_cold
from labeltools.merge import merge_datasets
from labeltools.parts import write_part
from labeltools.splits import split_dataset
from labeltools.thinning import thin_dataset
from labeltools.validate import validate_dataset
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset
from tests.factories.trees import (
    cambridge_line,
    make_cambridge_scene,
    make_cold_listing,
    make_cold_sequence,
)


def _card(path: Path) -> dict[str, object]:
    doc = json.loads((path / "dataset.json").read_text())
    assert isinstance(doc, dict)
    return doc


def _files(path: Path) -> list[str]:
    return sorted(str(p.relative_to(path)) for p in path.rglob("*") if p.is_file())


@pytest.fixture
def raw(tmp_path: Path) -> Path:
    return make_dataset(tmp_path / "raw", seed=3, n=40)


# ----------------------------------------------------------------------------- derived


@pytest.mark.parametrize("step", ["thin", "split"])
def test_default_references_the_parent_and_reads_the_same_pixels(
    raw: Path, tmp_path: Path, step: str
) -> None:
    def run(out: Path, **kw: object) -> Path:
        if step == "thin":
            return thin_dataset(raw, out, threshold=2, cell=50.0, **kw)[0]  # type: ignore[arg-type]
        return split_dataset(raw, out, by="random", **kw)[0]  # type: ignore[arg-type]

    ref = run(tmp_path / "ref")
    mat = run(tmp_path / "mat", materialize=True)
    assert not (ref / "images").exists()  # no image linked
    assert _card(ref)["image_root"] == "../raw"
    assert "image_root" not in _card(mat) and (mat / "images").is_dir()
    # The same frames (bytes), only the card differs.
    assert (ref / "frames.parquet").read_bytes() == (mat / "frames.parquet").read_bytes()
    a, b = read_dataset(ref), read_dataset(mat)
    assert all(str(p).startswith(str(raw.resolve())) for p in a.image_paths())
    np.testing.assert_array_equal(a.load_images(), b.load_images())
    assert validate_dataset(ref).ok


def test_chain_resolves_to_the_original_and_materialize_survives(raw: Path, tmp_path: Path) -> None:
    thin, _ = thin_dataset(raw, tmp_path / "thin", threshold=2, cell=50.0)
    split, _ = split_dataset(thin, tmp_path / "final", by="random")
    assert _card(split)["image_root"] == "../raw"  # not ../thin, which holds no image
    elsewhere = tmp_path / "deeper" / "final"
    split_dataset(thin, elsewhere, by="random")
    assert _card(elsewhere)["image_root"] == str(raw.resolve())  # not beside: absolute
    mat, _ = split_dataset(thin, tmp_path / "mat", by="random", materialize=True)
    pixels = read_dataset(split).load_images()
    shutil.rmtree(raw)
    np.testing.assert_array_equal(read_dataset(mat).load_images(), pixels)
    assert validate_dataset(mat).ok


def test_child_fails_clearly_when_the_parent_is_gone(raw: Path, tmp_path: Path) -> None:
    child, _ = thin_dataset(raw, tmp_path / "child", threshold=2, cell=50.0)
    raw.rename(tmp_path / "moved")
    ds = read_dataset(child)  # the frames still read
    with pytest.raises(InputError, match=r"image_root '\.\./raw'.*--materialize") as exc:
        ds.load_images()
    assert "\n" not in str(exc.value) and str(raw) in str(exc.value)
    with pytest.raises(InputError, match="--materialize"):
        split_dataset(child, tmp_path / "grandchild")
    with pytest.raises(InputError, match="--materialize"):
        split_dataset(child, tmp_path / "grandchild", materialize=True)
    report = validate_dataset(child)
    assert not report.ok and len(report.problems) == 1
    assert report.problems[0].check == "image-missing" and "../raw" in report.problems[0].message
    code, out, err = run_cli("validate", str(child))
    assert code == 1 and "--materialize" in out
    code, _, err = run_cli(
        "export", "hf", str(child), "--unsplit-as", "train", "-o", f"{tmp_path}/hf"
    )
    assert code == 1 and err.count("error:") == 1 and "--materialize" in err


def test_output_may_not_replace_the_folder_it_references(raw: Path, tmp_path: Path) -> None:
    child, _ = thin_dataset(raw, tmp_path / "child", threshold=2, cell=50.0)
    with pytest.raises(OutputError):
        split_dataset(child, raw, overwrite=True)
    assert (raw / "images").is_dir()


def test_cli_thin_split_default_and_materialize(raw: Path, tmp_path: Path) -> None:
    code, _, err = run_cli("thin", str(raw), "-n", "2", "-o", str(tmp_path / "t"))
    assert code == 0, err
    assert not (tmp_path / "t" / "images").exists()
    code, _, err = run_cli("split", str(tmp_path / "t"), "--materialize", "-o", str(tmp_path / "s"))
    assert code == 0, err
    assert (tmp_path / "s" / "images").is_dir() and "image_root" not in _card(tmp_path / "s")
    code, _, err = run_cli("split-rooms", str(tmp_path / "t"), "-o", str(tmp_path / "z"))
    assert code == 0, err
    assert _card(tmp_path / "z")["image_root"] == "../raw"
    assert not (tmp_path / "z" / "images").exists()


def test_validate_checks_the_referenced_images(raw: Path, tmp_path: Path) -> None:
    child, _ = split_dataset(raw, tmp_path / "child", by="random")
    gone = read_dataset(child).frames["image_path"].iat[3]
    (raw / gone).unlink()
    report = validate_dataset(child)
    assert [p.check for p in report.problems] == ["image-missing"]
    assert gone in report.problems[0].message and str(raw.resolve()) in report.problems[0].message
    assert any("image_root '../raw'" in f for f in report.image_folders)


def test_merge_of_referencing_datasets(tmp_path: Path) -> None:
    a = make_dataset(tmp_path / "a", seed=1, n=12, sequence="run1")
    b = make_dataset(tmp_path / "b", seed=2, n=12, sequence="run2")
    ta, _ = thin_dataset(a, tmp_path / "ta", threshold=100)
    tb, _ = thin_dataset(b, tmp_path / "tb", threshold=100)
    for layout in ("parts", "single"):
        out = tmp_path / f"m-{layout}"
        report = merge_datasets([ta, tb], out, layout=layout)
        assert report.images_linked + report.images_copied == 24
        assert "image_root" not in _card(out)
        want = np.concatenate([read_dataset(a).load_images(), read_dataset(b).load_images()])
        np.testing.assert_array_equal(read_dataset(out).load_images(), want)


def test_export_of_a_referencing_dataset(raw: Path, tmp_path: Path) -> None:
    child, _ = split_dataset(raw, tmp_path / "child", by="random", test=0.25, val=0.25)
    _, report = export_hf(child, tmp_path / "hf")
    table = pq.read_table(tmp_path / "hf" / "data")
    assert table.num_rows == 40 and report is not None
    src = read_dataset(child)
    by_id = dict(zip(src.frames["frame_id"], src.image_paths(), strict=True))
    ids, images = table.column("frame_id").to_pylist(), table.column("image").to_pylist()
    for fid, img in zip(ids, images, strict=True):
        assert img["bytes"] == by_id[fid].read_bytes()


def test_root_reference_rules(tmp_path: Path) -> None:
    (tmp_path / "raw").mkdir()
    assert root_reference(tmp_path / "raw", tmp_path / "child") == "../raw"
    assert root_reference(tmp_path / "raw", tmp_path / "x" / "c") == str(tmp_path / "raw")


# ----------------------------------------------------------------------------- named roots


def _cold_tree(base: Path) -> Path:
    rng = np.random.default_rng(7)
    return make_cold_sequence(base / "COLD", make_cold_listing(rng, 15))


def test_import_with_an_image_root_reads_from_a_moved_tree(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(ENV_PREFIX + "COLD", raising=False)
    seq = _cold_tree(tmp_path / "node-a")
    out = import_cold(seq, tmp_path / "ds", image_roots={"cold": tmp_path / "node-a" / "COLD"})
    card = _card(out)
    assert card["image_roots"] == {"cold": str((tmp_path / "node-a" / "COLD").resolve())}
    paths = pq.read_table(out / "frames.parquet").column("image_path").to_pylist()
    assert all(p.startswith("@cold/freiburg/partA/seq1_cloudy1/std_cam/") for p in paths)
    assert validate_dataset(out).ok
    shutil.move(tmp_path / "node-a" / "COLD", tmp_path / "mnt-COLD")
    moved = tmp_path / "mnt-COLD"
    # Without an override: one clear error naming the root, the card and the fix.
    ds = read_dataset(out)
    with pytest.raises(InputError, match=r"image root 'cold'.*--image-root cold=PATH") as exc:
        ds.image_paths()
    assert "\n" not in str(exc.value) and "dataset.json" in str(exc.value)
    code, _, err = run_cli(
        "export", "hf", str(out), "--unsplit-as", "train", "-o", str(tmp_path / "e")
    )
    assert code == 1 and err.count("error:") == 1 and ENV_PREFIX + "COLD" in err
    # With the argument, the env var, the CLI flag.
    a = read_dataset(out, image_roots={"cold": moved}).image_paths()
    assert all(p.is_file() and str(p).startswith(str(moved)) for p in a)
    monkeypatch.setenv(ENV_PREFIX + "COLD", str(moved))
    assert read_dataset(out).image_paths() == a
    assert validate_dataset(out).ok
    monkeypatch.delenv(ENV_PREFIX + "COLD")
    code, outp, err = run_cli("validate", str(out), "--image-root", f"cold={moved}")
    assert code == 0, outp + err
    code, _, err = run_cli(
        "export", "hf", str(out), "--unsplit-as", "train", "--image-root", f"cold={moved}",
        "-o", str(tmp_path / "e2"),
    )  # fmt: skip
    assert code == 0, err
    # A derived dataset keeps the @cold paths and records the root this run used.
    thin, _ = thin_dataset(out, tmp_path / "thin", threshold=3, image_roots={"cold": moved})
    assert _card(thin)["image_roots"] == {"cold": str(moved)}
    assert "image_root" not in _card(thin)  # no dataset-relative image to reference
    assert all(p.is_file() for p in read_dataset(thin).image_paths())


def test_default_import_is_unchanged_and_bad_roots_are_refused(tmp_path: Path) -> None:
    seq = _cold_tree(tmp_path)
    out = import_cold(seq, tmp_path / "ds")
    assert "image_roots" not in _card(out)
    assert all(p.startswith("/") for p in read_dataset(out).frames["image_path"])
    with pytest.raises(ParameterError, match="holds none of the imported images"):
        import_cold(seq, tmp_path / "x", image_roots={"cold": tmp_path / "elsewhere"})
    with pytest.raises(ParameterError, match="not a name"):
        import_cold(seq, tmp_path / "x", image_roots={"7scenes": tmp_path})
    code, _, err = run_cli(
        "import", "cold", str(seq), "--image-root", "cold", "-o", str(tmp_path / "y")
    )
    assert code == 2 and "NAME=PATH" in err
    code, _, err = run_cli(
        "import", "cold", str(seq), "--image-root", f"cold={tmp_path / 'COLD'}",
        "-o", str(tmp_path / "z"),
    )  # fmt: skip
    assert code == 0, err
    assert _card(tmp_path / "z")["image_roots"] == {"cold": str((tmp_path / "COLD").resolve())}


def test_unknown_or_climbing_named_paths_are_refused(tmp_path: Path) -> None:
    frames = read_dataset(make_dataset(tmp_path / "src", n=3)).frames
    for bad, why in (
        ("@nope/a.png", "not defined"),
        ("@cold/../../etc/passwd", "climbs out"),
        ("@cold", "not @NAME/PATH"),
    ):
        f = frames.copy()
        f.loc[1, "image_path"] = bad
        out = tmp_path / f"ds{len(why)}"
        card = Card(name="x", units="mm", image_roots={"cold": str(tmp_path)})
        with open_writer(out) as w:
            w.finish(f, card.with_step(Step("test", {})))
        with pytest.raises(SchemaError, match=why):
            read_dataset(out)


def test_parts_layout_with_image_roots(tmp_path: Path) -> None:
    tree = tmp_path / "tree"
    rng = np.random.default_rng(5)
    for seq in ("run1", "run2"):
        for i in range(4):
            p = tree / seq / f"{i}.png"
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(rng.integers(0, 255, 64, dtype=np.uint8).tobytes())
    frames = read_dataset(make_dataset(tmp_path / "src", n=8)).frames
    frames["sequence"] = ["run1"] * 4 + ["run2"] * 4
    frames["frame_id"] = [f"f{i}" for i in range(8)]
    frames["image_path"] = [f"@tree/run{1 + i // 4}/{i % 4}.png" for i in range(8)]
    card = Card(name="parts", units="mm", image_roots={"tree": str(tmp_path / "old")})
    out = tmp_path / "parts"
    with open_writer(out) as w:
        parts = [
            write_part(w.tmp, s, frames[frames["sequence"] == s], units="mm")
            for s in ("run1", "run2")
        ]
        w.finish_parts(card.with_step(Step("test", {})), parts)
    assert _card(out)["layout"] == "parts" and _card(out)["image_roots"] == {
        "tree": str(tmp_path / "old")
    }
    with pytest.raises(InputError, match="image root 'tree'"):
        read_dataset(out).image_paths()
    ds = read_dataset(out, image_roots={"tree": tree})
    assert [p.read_bytes() for p in ds.image_paths()] == [
        (tree / f"run{1 + i // 4}" / f"{i % 4}.png").read_bytes() for i in range(8)
    ]
    # A dataset derived from a parts dataset that holds images references it.
    merged = merge_datasets(
        [
            make_dataset(tmp_path / "a", n=5, sequence="a"),
            make_dataset(tmp_path / "b", n=5, sequence="b"),
        ],
        tmp_path / "m",
    ).output
    child, _ = thin_dataset(merged, tmp_path / "mchild", threshold=100)
    assert _card(child)["image_root"] == "../m"
    assert len(lt.read_dataset(child).load_images()) == 10


def test_cambridge_import_with_an_image_root(tmp_path: Path) -> None:
    from labeltools.importers import import_cambridge

    rng = np.random.default_rng(11)
    lines = [
        cambridge_line(f"seq1/frame{i:05d}.png", rng.normal(0, 5, 3), [1.0, 0.0, 0.0, 0.0])
        for i in range(6)
    ]
    scene = make_cambridge_scene(tmp_path / "data", train=lines[:4], test=lines[4:])
    out = import_cambridge(scene, tmp_path / "ds", image_roots={"cambridge": tmp_path / "data"})
    paths = read_dataset(out).frames["image_path"].tolist()
    assert paths[0] == "@cambridge/KingsCollege/seq1/frame00000.png"
    shutil.move(tmp_path / "data", tmp_path / "moved")
    ds = read_dataset(out, image_roots={"cambridge": tmp_path / "moved"})
    assert all(p.is_file() for p in ds.image_paths())


def test_report_of_a_child_whose_parent_is_gone_says_why(raw: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from labeltools.report import write_report

    child, _ = split_dataset(raw, tmp_path / "child", by="random")
    shutil.rmtree(raw)
    res = write_report(read_dataset(child), tmp_path / "rep")
    assert not any(f.startswith("contact_") for f in res.figures)
    assert "--materialize" in " ".join(res.skipped.values())
