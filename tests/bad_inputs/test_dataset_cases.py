"""Bad-input catalogue: datasets and the steps that read them (thin, split, split-rooms,
report, info), simulate, demo and schemas, and the output rules every command shares.

Each case builds its inputs in a sandbox and returns the command line; the harness
checks one ``error:`` line, the exit code and that the sandbox is byte-identical.
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from labeltools.dataset import Card, Step, write_dataset
from tests.bad_inputs.harness import assert_refused
from tests.factories.datasets import make_dataset, make_frames

Builder = Callable[[Path], list[str]]


@pytest.fixture(scope="module")
def base(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_dataset(tmp_path_factory.mktemp("base") / "ds", n=30)


def _ds(sb: Path, base: Path) -> Path:
    return Path(shutil.copytree(base, sb / "ds"))


def _set_image_path(ds: Path, row: int, value: str) -> None:
    """Edit one image_path in place, keeping the file's schema and labeltools metadata."""
    import pyarrow as pa

    table = pq.read_table(ds / "frames.parquet")
    i = table.schema.get_field_index("image_path")
    paths = table.column(i).to_pylist()
    paths[row] = value
    table = table.set_column(i, table.schema.field(i), pa.array(paths, type=pa.string()))
    pq.write_table(table, ds / "frames.parquet")


def _card(ds: Path, change: Callable[[dict[str, object]], object]) -> None:
    doc = json.loads((ds / "dataset.json").read_text())
    (ds / "dataset.json").write_text(json.dumps(change(doc)))


def _thin(ds: Path, out: Path, *extra: str) -> list[str]:
    return ["thin", str(ds), "--threshold", "1", "-o", str(out), *extra]


# ----------------------------------------------------------------------------- dataset files


def garbage_parquet(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "frames.parquet").write_bytes(os.urandom(2000))
    return _thin(ds, sb / "out")


def foreign_parquet(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    pd.DataFrame({"frame_id": ["a"], "x": [1.0]}).to_parquet(ds / "frames.parquet")
    return _thin(ds, sb / "out")


def card_missing(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "dataset.json").unlink()
    return _thin(ds, sb / "out")


def card_not_json(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "dataset.json").write_text("{name: oops")
    return _thin(ds, sb / "out")


def card_is_a_list(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "dataset.json").write_text("[1, 2, 3]")
    return _thin(ds, sb / "out")


def card_future_version(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    _card(ds, lambda d: {**d, "schema_version": "9.0"})
    return _thin(ds, sb / "out")


def card_without_version(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    _card(ds, lambda d: {k: v for k, v in d.items() if k != "schema_version"})
    return _thin(ds, sb / "out")


def card_bad_units(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    _card(ds, lambda d: {**d, "units": "furlongs"})
    return _thin(ds, sb / "out")


def image_path_climbs_out(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "victim.txt").write_text("do not touch")

    _set_image_path(ds, 0, "images/../../victim.txt")
    return _thin(ds, sb / "out")


def image_missing(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "images" / "run1" / "000003.png").unlink()
    # --materialize links the images, so it needs them; without it the output references the
    # input's images and `labeltools validate` (or the first read) names the missing one.
    return ["thin", str(ds), "--threshold", "30", "--materialize", "-o", str(sb / "out")]


def zones_json_garbage(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "zones.json").write_bytes(b"\x00\x01garbage")
    return ["split", str(ds), "--by", "random", "-o", str(sb / "out")]


def zones_json_a_list(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (ds / "zones.json").write_text("[]")
    return ["split", str(ds), "--by", "random", "-o", str(sb / "out")]


def dataset_is_a_file(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return ["info", str(ds / "frames.parquet")]


def all_poses_nan(sb: Path, base: Path) -> list[str]:
    frames = make_frames(np.random.default_rng(0), 10)
    frames["x"] = np.nan
    write_dataset(frames, sb / "nan", card=Card(name="nan", units="mm").with_step(Step("t", {})))
    return _thin(sb / "nan", sb / "out")


# ----------------------------------------------------------------------------- options


def thin_cell_nan(sb: Path, base: Path) -> list[str]:
    return _thin(_ds(sb, base), sb / "out", "--cell", "nan")


def thin_cell_tiny(sb: Path, base: Path) -> list[str]:
    return _thin(_ds(sb, base), sb / "out", "--cell", "1e-300")


def split_test_nan(sb: Path, base: Path) -> list[str]:
    return ["split", str(_ds(sb, base)), "--test", "nan", "-o", str(sb / "out")]


def split_block_overflow(sb: Path, base: Path) -> list[str]:
    return ["split", str(_ds(sb, base)), "--block-s", "1e308", "-o", str(sb / "out")]


def split_fractions_too_big(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return ["split", str(ds), "--test", "0.6", "--val", "0.6", "-o", str(sb / "out")]


def split_many_folds(sb: Path, base: Path) -> list[str]:
    return ["split", str(_ds(sb, base)), "--folds", "1000", "-o", str(sb / "out")]


def split_stratify_unknown(sb: Path, base: Path) -> list[str]:
    return ["split", str(_ds(sb, base)), "--stratify", "nosuch", "-o", str(sb / "out")]


def zones_cell_nan(sb: Path, base: Path) -> list[str]:
    return ["split-rooms", str(_ds(sb, base)), "--cell", "nan", "-o", str(sb / "out")]


def zones_prefer_fewer_nan(sb: Path, base: Path) -> list[str]:
    return ["split-rooms", str(_ds(sb, base)), "--prefer-fewer", "nan", "-o", str(sb / "out")]


def zones_unknown_room(sb: Path, base: Path) -> list[str]:
    return ["split-rooms", str(_ds(sb, base)), "--rooms", "nosuch", "-o", str(sb / "out")]


def simulate_offset_nan(sb: Path, base: Path) -> list[str]:
    return ["simulate", "--onboard-offset-ms", "nan", "--out", str(sb / "s")]


def simulate_offset_huge(sb: Path, base: Path) -> list[str]:
    return ["simulate", "--onboard-offset-ms", "1e30", "--out", str(sb / "s")]


def simulate_camera_height_huge(sb: Path, base: Path) -> list[str]:
    return ["simulate", "--camera-height", "1e300", "--out", str(sb / "s")]


def report_predictions_not_parquet(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return ["report", str(ds), "--predictions", str(ds / "dataset.json"), "-o", str(sb / "r")]


def report_compare_not_a_dataset(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "empty").mkdir()
    return ["report", str(ds), "--compare", str(sb / "empty"), "-o", str(sb / "r")]


def schemas_export_over_a_foreign_file(sb: Path, base: Path) -> list[str]:
    (sb / "schemas").mkdir()
    (sb / "schemas" / "frames.schema.json").write_text('{"mine": true}')
    return ["schemas", "export", str(sb / "schemas")]


# ----------------------------------------------------------------------------- outputs


def out_is_input(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return _thin(ds, ds, "--overwrite")


def out_is_input_via_dots(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return _thin(ds, ds / "images" / ".." / "..", "--overwrite")


def out_contains_input(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return _thin(ds, sb, "--overwrite")


def out_inside_input(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return _thin(ds, ds / "thinned")


def out_is_input_via_symlink(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "alias").symlink_to(ds)
    return _thin(ds, sb / "alias", "--overwrite")


def report_into_its_dataset(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return ["report", str(ds), "-o", str(ds), "--overwrite"]


def split_into_parent(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return ["split", str(ds), "--by", "random", "-o", str(sb), "--overwrite"]


def out_exists(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    shutil.copytree(base, sb / "out")
    return _thin(ds, sb / "out")


def out_foreign_folder(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "home" / "thesis").mkdir(parents=True)
    (sb / "home" / "thesis" / "ch1.tex").write_text("years of work")
    return _thin(ds, sb / "home", "--overwrite")


def out_dataset_with_user_files(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    shutil.copytree(base, sb / "out")
    (sb / "out" / "notes.md").write_text("mine")
    return _thin(ds, sb / "out", "--overwrite")


def out_other_kind(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "rep").mkdir()
    (sb / "rep" / ".labeltools").write_text(
        json.dumps({"kind": "report", "entries": ["index.html"]})
    )
    (sb / "rep" / "index.html").write_text("<html>labeltools report</html>")
    return _thin(ds, sb / "rep", "--overwrite")


def out_under_a_file(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "afile").write_text("x")
    return _thin(ds, sb / "afile" / "out")


def out_symlink(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    (sb / "link").symlink_to(sb / "nowhere")
    return _thin(ds, sb / "link", "--overwrite")


def out_not_utf8(sb: Path, base: Path) -> list[str]:
    ds = _ds(sb, base)
    return _thin(ds, Path(os.fsdecode(os.fsencode(str(sb)) + b"/out\xff")))


def demo_over_a_user_folder(sb: Path, base: Path) -> list[str]:
    (sb / "work").mkdir()
    (sb / "work" / "data.bin").write_bytes(b"precious")
    return ["demo", str(sb / "work"), "--overwrite"]


def simulate_over_a_user_folder(sb: Path, base: Path) -> list[str]:
    (sb / "s").mkdir()
    (sb / "s" / "video.mp4").write_bytes(b"my recording")
    return ["simulate", "--frames", "30", "--out", str(sb / "s"), "--overwrite"]


def another_writer_holds_the_output(sb: Path, base: Path) -> list[str]:
    """A lock held by a live process (this one, through an open fd) on the output."""
    import fcntl

    ds = _ds(sb, base)
    lock = sb / ".out.lock"
    lock.write_text(json.dumps({"pid": os.getpid(), "command": "labeltools thin", "started": 0}))
    fd = os.open(lock, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX)
    _HELD.append(fd)
    return _thin(ds, sb / "out")


_HELD: list[int] = []


def case(
    case_id: str, build: Callable[[Path, Path], list[str]], expect: str, code: int = 1
) -> object:
    """One catalogue row: its id, the builder, the error-line pattern, the exit code."""
    return pytest.param(build, expect, code, id=case_id)


CASES = [
    # dataset files
    case("garbage-parquet", garbage_parquet, r"frames\.parquet is not a readable Parquet"),
    case("foreign-parquet", foreign_parquet, r"frames\.parquet: no labeltools schema version"),
    case("card-missing", card_missing, r"dataset\.json is missing"),
    case("card-not-json", card_not_json, r"dataset\.json is not a valid dataset card"),
    case("card-list", card_is_a_list, r"dataset\.json holds JSON list, not an object"),
    case("card-v9", card_future_version, r"dataset\.json: schema version 9\.0 is not readable"),
    case("card-no-version", card_without_version, r"dataset\.json: schema_version is None"),
    case("card-units", card_bad_units, r"dataset\.json: card units 'furlongs'"),
    case(
        "path-traversal", image_path_climbs_out, r"row 0 .*images/\.\./\.\./victim\.txt.*climbs out"
    ),
    case(
        "image-missing",
        image_missing,
        r"image images/run1/000003\.png of frame run1/000003 is missing.*restore",
    ),
    case("zones-garbage", zones_json_garbage, r"zones\.json is not valid JSON.*split-rooms"),
    case("zones-list", zones_json_a_list, r"zones\.json is not a zones file"),
    case(
        "dataset-is-file",
        dataset_is_a_file,
        r"frames\.parquet is a file, not a dataset folder.*give its folder",
    ),
    case("all-nan-poses", all_poses_nan, r"`thin` kept no frame.*nonfinite_pose_dropped 10"),
    # options
    case("thin-cell-nan", thin_cell_nan, r"--cell.*not a finite number", 2),
    case("thin-cell-tiny", thin_cell_tiny, r"cell 1e-300 is too small"),
    case("split-test-nan", split_test_nan, r"--test.*not a finite number", 2),
    case("split-block-1e308", split_block_overflow, r"--block-s.*not in the range", 2),
    case("split-fractions", split_fractions_too_big, r"leaves nothing for train"),
    case(
        "split-1000-folds",
        split_many_folds,
        r"cannot fill 1000 fold parts \(0, \.\.\., 999\); use shorter",
    ),
    case("split-stratify", split_stratify_unknown, r"cannot stratify by 'nosuch'"),
    case("zones-cell-nan", zones_cell_nan, r"--cell.*not a finite number", 2),
    case("zones-prefer-nan", zones_prefer_fewer_nan, r"--prefer-fewer.*not a finite number", 2),
    case("zones-unknown-room", zones_unknown_room, r"no room 'nosuch'"),
    case("sim-offset-nan", simulate_offset_nan, r"--onboard-offset-ms.*not a finite number", 2),
    case("sim-offset-1e30", simulate_offset_huge, r"--onboard-offset-ms.*not in the range", 2),
    case("sim-height-1e300", simulate_camera_height_huge, r"--camera-height.*not in the range", 2),
    case(
        "report-predictions",
        report_predictions_not_parquet,
        r"dataset\.json is not a readable Parquet",
    ),
    case("report-compare", report_compare_not_a_dataset, r"empty is not a labeltools dataset"),
    case(
        "schemas-foreign",
        schemas_export_over_a_foreign_file,
        r"frames\.schema\.json exists and is not a labeltools schema file",
    ),
    # outputs
    case("out-is-input", out_is_input, r"output .*ds is the input"),
    case("out-dots", out_is_input_via_dots, r"contains the input"),
    case("out-contains-input", out_contains_input, r"contains the input .*ds.*destroy"),
    case("out-inside-input", out_inside_input, r"lies inside the input folder"),
    case("out-symlink-to-input", out_is_input_via_symlink, r"is the input"),
    case("report-into-dataset", report_into_its_dataset, r"is the input"),
    case("split-into-parent", split_into_parent, r"contains the input"),
    case(
        "out-exists", out_exists, r"out already exists; choose another output or pass --overwrite"
    ),
    case("out-foreign", out_foreign_folder, r"home exists and was not written by labeltools"),
    case("out-user-files", out_dataset_with_user_files, r"did not write \(notes\.md\)"),
    case("out-other-kind", out_other_kind, r"is a labeltools report, not a dataset"),
    case("out-under-file", out_under_a_file, r"afile is a file, not a folder"),
    case("out-symlink", out_symlink, r"is a symbolic link"),
    case("out-not-utf8", out_not_utf8, r"out\\xff is not a valid UTF-8 name"),
    case("demo-foreign", demo_over_a_user_folder, r"work exists and was not written by labeltools"),
    case(
        "simulate-foreign",
        simulate_over_a_user_folder,
        r"s exists and was not written by labeltools",
    ),
    case(
        "out-locked",
        another_writer_holds_the_output,
        rf"being written by another labeltools run \(pid {os.getpid()}",
    ),
]


@pytest.mark.parametrize(("build", "expect", "code"), CASES)
def test_bad_input_is_one_error_line_and_changes_nothing(
    tmp_path: Path, base: Path, build: Builder, expect: str, code: int
) -> None:
    sb = tmp_path / "sb"
    sb.mkdir()
    try:
        args = build(sb, base)  # type: ignore[call-arg]
        assert_refused(sb, args, expect=expect, code=code)
    finally:
        while _HELD:
            os.close(_HELD.pop())
