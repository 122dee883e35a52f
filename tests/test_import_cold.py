"""COLD importer: real places.lst listings plus generated trees."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from labeltools.cli import cli
from labeltools.dataset import read_dataset, read_table
from labeltools.errors import InputError, OutputExistsError, ParameterError
from labeltools.importers import ImportReport, import_cold, parse_cold, parse_odometry_tdf
from labeltools.importers.cold import parse_room_label, sequence_name
from tests.conftest import shared_fixture
from tests.factories.trees import (
    cold_tree_from_fixture,
    cure_odometry_record,
    make_cold_listing,
    make_cold_sequence,
    move_and_link,
    relink,
    write_blank_images,
)

FREIBURG1 = ("cold", "freiburg", "seq1_cloudy1")
FREIBURG2 = ("cold", "freiburg", "seq2_cloudy1")
LJUBLJANA1 = ("cold", "ljubljana", "seq1_cloudy1")


def _listing(*parts: str) -> Path:
    return shared_fixture(*parts, "localization", "places.lst")


def _reference(listing: Path) -> list[tuple[int, float, float, float, str]]:
    """An independent, obviously-correct parse: str methods, int arithmetic, float()."""
    out = []
    for line in listing.read_text().splitlines():
        if not line.strip():
            continue
        name, label = line.split()
        stem = name.rsplit(".", 1)[0]
        t, x, y, a = stem.split("_")
        sec, frac = t[1:].split(".")
        ns = int(sec) * 10**9 + int(frac.ljust(9, "0"))
        out.append((ns, float(x[1:]) + 0.0, float(y[1:]) + 0.0, float(a[1:]), label))
    return out


# ----------------------------------------------------------------------------- real listings


@pytest.mark.parametrize(
    ("parts", "n", "rooms"),
    [
        (FREIBURG1, 1459, {"CR-A": 741, "PA-A": 202, "2PO1-A": 157, "ST-A": 153, "TL-A": 206}),
        (
            FREIBURG2,
            2146,
            {"1PO-A": 138, "2PO1-A": 187, "2PO2-A": 115, "CR-A": 1017, "LO-A": 146,
             "PA-A": 227, "ST-A": 138, "TL-A": 178},
        ),
        (LJUBLJANA1, 2112, {"2PO": 110, "CR": 1642, "LAB": 145, "PA": 78, "TL": 137}),
    ],
)  # fmt: skip
def test_real_listing_counts_and_rooms(
    parts: tuple[str, ...], n: int, rooms: dict[str, int]
) -> None:
    seqdir = shared_fixture(*parts)
    frames, report = parse_cold(seqdir, part="A")
    assert len(frames) == n == report.frames == report.count("lines")
    assert frames["room"].astype(str).value_counts().to_dict() == rooms
    assert report.count("bad_lines_skipped") == 0
    assert frames["frame_id"].is_unique
    assert report.per_sequence == {f"{parts[1]}/partA/{parts[2]}": n}


@pytest.mark.parametrize("parts", [FREIBURG1, FREIBURG2, LJUBLJANA1])
def test_real_listing_every_pose_exact(parts: tuple[str, ...]) -> None:
    frames, _ = parse_cold(shared_fixture(*parts), part="A")
    ref = _reference(_listing(*parts))
    assert frames["timestamp_ns"].tolist() == [r[0] for r in ref]
    assert frames["x"].tolist() == [r[1] for r in ref]
    assert frames["y"].tolist() == [r[2] for r in ref]
    assert frames["yaw"].tolist() == [r[3] for r in ref]
    assert frames["room"].astype(str).tolist() == [r[4] for r in ref]


def test_real_sample_lines() -> None:
    frames, _ = parse_cold(
        [shared_fixture(*FREIBURG1), shared_fixture(*FREIBURG2), shared_fixture(*LJUBLJANA1)],
        part="A",
    )
    first = frames.iloc[0]
    assert first["timestamp_ns"] == 1152886489631946000
    assert (first["x"], first["y"], first["yaw"]) == (0.200554, 0.000158, 0.000639)
    assert first["room"] == "CR-A"
    assert (first["room_category"], first["room_part"]) == ("CR", "A")
    assert first["sequence"] == "freiburg/partA/seq1_cloudy1"
    assert first["frame_id"] == (
        "freiburg/partA/seq1_cloudy1/t1152886489.631946_x0.200554_y0.000158_a0.000639"
    )
    assert first["image_path"].endswith(
        "freiburg/seq1_cloudy1/std_cam/t1152886489.631946_x0.200554_y0.000158_a0.000639.jpeg"
    )
    assert Path(first["image_path"]).is_absolute()
    assert math.isnan(first["z"])
    assert first["pose_source"] == "cold-filename"
    # the quaternion is the rotation by yaw about +z
    assert first["qw"] == pytest.approx(math.cos(0.000639 / 2), abs=1e-15)
    assert first["qz"] == pytest.approx(math.sin(0.000639 / 2), abs=1e-15)
    assert first["qx"] == first["qy"] == 0.0

    # '-0.000000' (Freiburg seq2, first line) is stored as +0.0
    row = frames[frames["frame_id"].str.contains("t1152889564.947042")].iloc[0]
    assert row["y"] == 0.0 and not math.copysign(1.0, row["y"]) < 0
    assert row["yaw"] == 0.0 and row["x"] == 0.2

    # '_x22_' (Ljubljana, %g style): an integer coordinate
    row = frames[frames["frame_id"].str.contains("t1151922718.314922")].iloc[0]
    assert row["x"] == 22.0 and row["y"] == -1.57571 and row["yaw"] == -1.60816
    assert (row["room"], row["room_category"]) == ("LAB", "LAB")
    assert row["room_part"] is None or (
        isinstance(row["room_part"], float) and math.isnan(row["room_part"])
    )

    # 2PO1-A: two-person office no. 1 in part A
    row = frames[frames["room"] == "2PO1-A"].iloc[0]
    assert (row["room_category"], row["room_part"]) == ("2PO", "A")


def test_real_listing_without_images_reports_them_missing() -> None:
    seqdir = shared_fixture(*FREIBURG1)
    frames, report = parse_cold(seqdir, part="A")
    assert report.count("images_missing") == 1459
    assert not frames["image_exists"].any()
    assert "1459 listed image(s) missing" in report.summary()
    with pytest.raises(InputError, match="1459 listed image"):
        parse_cold(seqdir, part="A", require_images=True)


def test_real_listing_repeated_poses_counted_not_dropped() -> None:
    parts = LJUBLJANA1
    frames, report = parse_cold(shared_fixture(*parts), part="A")
    ref = _reference(_listing(*parts))
    expected = sum(ref[i][1:4] == ref[i - 1][1:4] for i in range(1, len(ref)))
    assert expected > 0
    assert report.count("poses_repeated") == expected == int(frames["pose_repeated"].sum())
    assert len(frames) == len(ref)
    # the listing ends with three identical poses: the last two are repeats
    assert frames["pose_repeated"].tail(2).all()


def test_fixture_layout_imports_without_flags_part_null_and_hinted() -> None:
    # The fixtures use the community (ROCS) layout COLD/<lab>/<seq>/, with no part folder.
    seqdir = shared_fixture(*FREIBURG1)
    frames, report = parse_cold(seqdir)
    assert report.per_sequence == {"freiburg/seq1_cloudy1": 1459}
    assert set(frames["sequence"].astype(str)) == {"freiburg/seq1_cloudy1"}
    assert "part is null (its room labels all end in -A: pass part='A'" in report.summary()
    assert sequence_name(seqdir) == "freiburg/seq1_cloudy1"
    assert sequence_name(seqdir, part="A") == "freiburg/partA/seq1_cloudy1"
    assert sequence_name(seqdir, part="partB") == "freiburg/partB/seq1_cloudy1"
    _, report = parse_cold(shared_fixture(*LJUBLJANA1))  # labels without -A/-B: no hint
    assert "part is null (pass part='A' or part='B' to record it)" in report.summary()


def test_real_listing_with_generated_images(tmp_path: Path) -> None:
    seqdir = cold_tree_from_fixture(
        tmp_path, _listing(*FREIBURG1), lab="freiburg", part="partA", seq="seq1_cloudy1"
    )
    frames, report = parse_cold(seqdir, require_images=True)
    assert report.count("images_missing") == 0 and report.count("images_unlisted") == 0
    assert frames["image_exists"].all()
    assert all(Path(p).is_file() for p in frames["image_path"].head(20))


# ----------------------------------------------------------------------------- generated trees


def test_number_formats_all_accepted(tmp_path: Path) -> None:
    lines = [
        "t1152886489.631946_x0.200554_y-0.000000_a0.000639.jpeg CR-A",
        "t1152886489.835959_x22_y-1.57571_a-1.60816.jpeg CR-A",
        "t1152886490.040076_x1e-05_y-2.5E+01_a3.jpeg CR-A",
        "t1152886490.243983_x+1.5_y.25_a-0.0000001.jpeg CR-A",
        "t1152886490.447999_x-7_y0_a-0.jpeg CR-A",
        "t1152886490.651000_x1.2345678_y12.34567_a1.234567e-07.jpeg CR-A",
    ]
    seqdir = make_cold_sequence(tmp_path, lines)
    frames, _ = parse_cold(seqdir)
    assert frames["x"].tolist() == [0.200554, 22.0, 1e-05, 1.5, -7.0, 1.2345678]
    assert frames["y"].tolist() == [0.0, -1.57571, -25.0, 0.25, 0.0, 12.34567]
    assert frames["yaw"].tolist() == [0.000639, -1.60816, 3.0, -1e-07, 0.0, 1.234567e-07]
    zeros = np.concatenate([frames["y"][frames["y"] == 0], frames["yaw"][frames["yaw"] == 0]])
    assert len(zeros) == 3 and not np.signbit(zeros).any()


def test_timestamps_are_exact_integers_never_floats(tmp_path: Path) -> None:
    lines = [
        "t1152886489.631946_x0_y0_a0.jpeg CR",
        "t1152886489.123456789_x0_y1_a0.jpeg CR",
        "t10.5_x0_y2_a0.jpeg CR",
        "t9000000000.000001_x0_y3_a0.jpeg CR",
    ]
    frames, report = parse_cold(make_cold_sequence(tmp_path, lines))
    assert frames["timestamp_ns"].tolist() == [
        1152886489631946000,
        1152886489123456789,
        10500000000,
        9000000000000001000,
    ]
    # the float route would have been wrong here
    assert int(float("1152886489.631946") * 1e9) != 1152886489631946000
    assert frames["timestamp_ns"].dtype == np.int64
    assert report.count("timestamps_not_increasing") == 2


def test_timestamp_out_of_range_is_a_bad_line(tmp_path: Path) -> None:
    lines = ["t1.0_x0_y0_a0.jpeg CR", "t99999999999.0_x0_y0_a0.jpeg CR"]
    seqdir = make_cold_sequence(tmp_path, lines)
    with pytest.raises(InputError, match=r"places.lst:2: timestamp out of range"):
        parse_cold(seqdir)
    lines = ["t1.0_x0_y0_a0.jpeg CR", "t1.0123456789_x0_y1_a0.jpeg CR"]
    seqdir = make_cold_sequence(tmp_path / "b", lines)
    with pytest.raises(InputError, match=r"more than 9 decimals"):
        parse_cold(seqdir)


def test_room_labels() -> None:
    assert parse_room_label("CR-A") == ("CR", "A")
    assert parse_room_label("2PO1-A") == ("2PO", "A")
    assert parse_room_label("2PO2-B") == ("2PO", "B")
    assert parse_room_label("1PO-A") == ("1PO", "A")
    assert parse_room_label("LAB") == ("LAB", None)
    assert parse_room_label("CNR") == ("CNR", None)
    assert parse_room_label("KT-B") == ("KT", "B")
    assert parse_room_label("XYZ-B") == ("XYZ", "B")
    assert parse_room_label("HALL") == ("HALL", None)


def test_unknown_room_category_kept_and_counted(tmp_path: Path) -> None:
    lines = ["t1.0_x0_y0_a0.jpeg HALL-A", "t2.0_x0_y1_a0.jpeg CR-A", "t3.0_x0_y2_a0.jpeg HALL-A"]
    frames, report = parse_cold(make_cold_sequence(tmp_path, lines))
    assert frames["room_category"].astype(str).tolist() == ["HALL", "CR", "HALL"]
    assert report.count("rooms_unknown_category") == 2
    assert report.examples["rooms_unknown_category"] == ("HALL-A",)


def test_missing_and_unlisted_images(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(0), 20)
    names = [ln.split()[0] for ln in lines]
    seqdir = make_cold_sequence(
        tmp_path, lines, images=names[3:], extra_images=["t9.000000_x0_y0_a0.jpeg", "x.png"]
    )
    frames, report = parse_cold(seqdir)
    assert len(frames) == 20  # missing images are kept, not dropped
    assert report.count("images_missing") == 3
    assert frames["image_exists"].tolist() == [False] * 3 + [True] * 17
    assert report.count("images_unlisted") == 2
    assert names[0] in " ".join(report.examples["images_missing"])
    text = report.summary()
    assert "3 listed image(s) missing" in text and "2 image(s) on disk not in the listing" in text
    with pytest.raises(InputError, match="3 listed image"):
        parse_cold(seqdir, require_images=True)


def test_consecutive_duplicates_kept_and_counted(tmp_path: Path) -> None:
    lines = [
        "t1.0_x1_y1_a0.5.jpeg CR",
        "t2.0_x1_y1_a0.5.jpeg CR",
        "t3.0_x1_y1_a0.5.jpeg CR",
        "t4.0_x1_y2_a0.5.jpeg CR",
        "t5.0_x1_y1_a0.5.jpeg CR",
    ]
    frames, report = parse_cold(make_cold_sequence(tmp_path, lines))
    assert frames["pose_repeated"].tolist() == [False, True, True, False, False]
    assert report.count("poses_repeated") == 2 and len(frames) == 5


def test_blank_lines_crlf_and_no_final_newline(tmp_path: Path) -> None:
    lines = ["t1.0_x1_y1_a0.jpeg CR", "", "   ", "t2.0_x1_y2_a0.jpeg PA \t"]
    seqdir = make_cold_sequence(tmp_path, lines, newline="\r\n", final_newline=False)
    frames, report = parse_cold(seqdir)
    assert frames["room"].astype(str).tolist() == ["CR", "PA"]
    assert report.count("blank_lines") == 2


def test_malformed_line_names_file_line_and_text(tmp_path: Path) -> None:
    lines = ["t1.0_x1_y1_a0.jpeg CR", "t2.0_x1_y_a0.jpeg CR", "t3.0_x1_y3_a0.jpeg CR extra"]
    seqdir = make_cold_sequence(tmp_path, lines)
    with pytest.raises(InputError) as err:
        parse_cold(seqdir)
    msg = str(err.value)
    assert "places.lst:2:" in msg and "'t2.0_x1_y_a0.jpeg CR'" in msg
    assert "does not carry a pose" in msg and "skip_bad_lines=True" in msg
    assert "1 more bad line" in msg
    frames, report = parse_cold(seqdir, skip_bad_lines=True)
    assert len(frames) == 1
    assert report.count("bad_lines_skipped") == 2
    assert [b.line for b in report.skipped] == [2, 3]
    assert "expected 2 fields" in report.skipped[1].reason
    assert "places.lst:2" in report.summary()


def test_image_listed_twice(tmp_path: Path) -> None:
    lines = ["t1.0_x1_y1_a0.jpeg CR", "t2.0_x1_y2_a0.jpeg CR", "t1.0_x1_y1_a0.jpeg PA"]
    seqdir = make_cold_sequence(tmp_path, lines)
    with pytest.raises(InputError, match=r"places.lst:3: image listed again \(first at line 1\)"):
        parse_cold(seqdir)
    frames, report = parse_cold(seqdir, skip_bad_lines=True)
    assert frames["room"].astype(str).tolist() == ["CR", "CR"]
    assert report.count("duplicate_images_skipped") == 1


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("../../etc/t1.0_x1_y1_a0.jpeg", "climbs out of the dataset root"),
        ("/etc/t1.0_x1_y1_a0.jpeg", "is absolute"),
    ],
)
def test_listing_paths_cannot_escape(tmp_path: Path, name: str, message: str) -> None:
    lines = ["t2.0_x1_y1_a0.jpeg CR", f"{name} CR"]
    seqdir = make_cold_sequence(tmp_path, lines, images=False)
    with pytest.raises(InputError, match=rf"places.lst:2: path .* {message}"):
        parse_cold(seqdir, skip_bad_lines=True)  # refused, never skipped


def test_listing_names_with_directories_are_malformed(tmp_path: Path) -> None:
    lines = ["t2.0_x1_y1_a0.jpeg CR", "sub/t1.0_x1_y1_a0.jpeg CR"]
    seqdir = make_cold_sequence(tmp_path, lines, images=False)
    with pytest.raises(InputError, match=r"places.lst:2: .*does not carry a pose"):
        parse_cold(seqdir)
    frames, report = parse_cold(seqdir, skip_bad_lines=True)
    assert len(frames) == 1 and report.count("bad_lines_skipped") == 1


def test_yaw_wrapped_only_when_out_of_range(tmp_path: Path) -> None:
    lines = ["t1.0_x0_y0_a3.5.jpeg CR", "t2.0_x0_y1_a-3.14159.jpeg CR", "t3.0_x0_y2_a-4.jpeg CR"]
    frames, report = parse_cold(make_cold_sequence(tmp_path, lines))
    assert frames["yaw"].iloc[0] == pytest.approx(3.5 - 2 * math.pi)
    assert frames["yaw"].iloc[1] == -3.14159  # in range: bit-exact
    assert frames["yaw"].iloc[2] == pytest.approx(-4 + 2 * math.pi)
    assert report.count("yaw_wrapped") == 2


def test_lab_and_part_from_path(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(1), 5)
    d = make_cold_sequence(
        tmp_path, lines, lab="COLD-Saarbruecken", part="partB", seq="seq3_night1"
    )
    assert sequence_name(d) == "saarbruecken/partB/seq3_night1"
    assert sequence_name(d, lab="Stockholm") == "stockholm/partB/seq3_night1"
    d2 = make_cold_sequence(tmp_path / "x", lines, lab="freiburg_part_a", part=None, seq="seq1")
    assert sequence_name(d2) == "freiburg/partA/seq1"
    d3 = make_cold_sequence(tmp_path / "y", lines, lab="somewhere", part="partA", seq="seq1")
    assert sequence_name(d3) == "somewhere/partA/seq1"  # unknown lab: the folder's name
    assert sequence_name(d3, lab="ljubljana") == "ljubljana/partA/seq1"
    with pytest.raises(ParameterError, match="not a COLD part"):
        sequence_name(d3, lab="x", part="C")
    with pytest.raises(ParameterError, match="not a valid name"):
        sequence_name(d3, lab="../x")


@pytest.mark.parametrize(
    ("part", "expected"),
    [("partA", "freiburg/partA/seq1_cloudy1"), (None, "freiburg/seq1_cloudy1")],
    ids=["part-folder", "community-layout"],
)
def test_both_layouts_import_without_flags(tmp_path: Path, part: str | None, expected: str) -> None:
    lines = make_cold_listing(np.random.default_rng(7), 6)
    d = make_cold_sequence(tmp_path / "COLD", lines, lab="freiburg", part=part)
    reports: list[ImportReport] = []
    out = import_cold(d, tmp_path / "ds", on_report=reports.append)
    assert reports[0].per_sequence == {expected: 6}
    ds = read_dataset(out)
    assert set(ds.frames["sequence"].astype(str)) == {expected}
    assert ds.frames["frame_id"].str.startswith(expected + "/").all()
    card = json.loads((out / "dataset.json").read_text())
    assert card["extra"]["parts"] == {expected: "A" if part else None}
    assert ("part is null" in reports[0].summary()) is (part is None)


def test_mixed_layouts_one_dataset(tmp_path: Path) -> None:
    rng = np.random.default_rng(8)
    a = make_cold_sequence(tmp_path / "COLD", make_cold_listing(rng, 3), part="partB")
    b = make_cold_sequence(tmp_path / "COLD", make_cold_listing(rng, 4), lab="ljubljana", part=None)
    _, report = parse_cold([a, b])
    assert report.per_sequence == {"freiburg/partB/seq1_cloudy1": 3, "ljubljana/seq1_cloudy1": 4}
    _, report = parse_cold([a, b], part="A")  # --part wins over the path, for every sequence
    assert list(report.per_sequence) == [
        "freiburg/partA/seq1_cloudy1",
        "ljubljana/partA/seq1_cloudy1",
    ]


def test_unknown_lab_from_folder_name_with_warning(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(9), 3)
    d = make_cold_sequence(tmp_path / "COLD", lines, lab="KTH Stockholm", part=None, seq="seq1")
    frames, report = parse_cold(d)
    assert report.per_sequence == {"kth-stockholm/seq1": 3}
    warnings = report.warnings
    assert len(warnings) == 1
    assert "'KTH Stockholm' is not a known COLD lab" in warnings[0]
    assert "Pass lab=" in warnings[0]
    assert "the folder name 'KTH Stockholm'" in warnings[0]
    assert "KTH Stockholm" not in report.summary()  # warnings are not in the summary
    _, report = parse_cold(d, lab="kth")  # named: no warning
    assert report.per_sequence == {"kth/seq1": 3} and not report.warnings
    # a sequence right below the COLD folder: the lab is that folder's name
    d2 = make_cold_sequence(tmp_path / "x", lines, lab="COLD", part=None, seq="seq2")
    assert sequence_name(d2) == "cold/seq2"


def test_cli_shows_the_unknown_lab_warning(tmp_path: Path) -> None:
    from tests.bad_inputs.harness import run_subprocess

    lines = make_cold_listing(np.random.default_rng(10), 2)
    d = make_cold_sequence(tmp_path / "COLD", lines, lab="mylab", part=None)
    out = run_subprocess(["import", "cold", str(d), "-o", str(tmp_path / "ds")])
    assert out.code == 0, out.stderr
    assert "warning:" in out.stderr and "'mylab' is not a known COLD lab" in out.stderr
    assert "Pass --lab ... to name it" in out.stderr
    assert "(mylab/seq1_cloudy1: 2)" in out.stdout


def test_several_sequences_one_dataset(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    a = make_cold_sequence(tmp_path, make_cold_listing(rng, 30), seq="seq1_cloudy1")
    b = make_cold_sequence(tmp_path, make_cold_listing(rng, 40, style="g"), seq="seq2_night1")
    same = make_cold_listing(rng, 10)
    c = make_cold_sequence(tmp_path, same, lab="ljubljana", seq="seq1_cloudy1")
    d = make_cold_sequence(tmp_path, same, lab="ljubljana", seq="seq2_cloudy1")
    frames, report = parse_cold([a, b, c, d])
    assert report.per_sequence == {
        "freiburg/partA/seq1_cloudy1": 30,
        "freiburg/partA/seq2_night1": 40,
        "ljubljana/partA/seq1_cloudy1": 10,
        "ljubljana/partA/seq2_cloudy1": 10,
    }
    assert frames["frame_id"].is_unique  # same image names in c and d, distinct ids
    with pytest.raises(InputError, match="both sequence"):
        parse_cold([a, a])


def test_omni_camera(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(3), 8)
    d = make_cold_sequence(tmp_path, lines, camera="omni")
    frames, report = parse_cold(d, camera="omni", require_images=True)
    assert all("/omni_cam/" in p for p in frames["image_path"])
    _, report_std = parse_cold(d)
    assert report_std.count("images_missing") == 8


def test_linked_tree_and_camera_folder_keep_working(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(11), 4)
    d = make_cold_sequence(tmp_path / "COLD", lines)
    move_and_link(d / "std_cam", tmp_path / "disk2" / "std_cam")  # camera folder elsewhere
    frames, report = parse_cold(d, require_images=True)
    assert frames["image_exists"].all()
    move_and_link(tmp_path / "COLD", tmp_path / "disk3" / "COLD")  # whole tree elsewhere
    frames, _ = parse_cold(d, require_images=True)
    assert frames["image_exists"].all()
    # a link to a file inside the tree (another camera folder) is fine too
    name = lines[0].split()[0]
    (d / "omni_cam").mkdir()
    (d / "std_cam" / name).rename(d / "omni_cam" / name)
    relink(d / "std_cam" / name, d.resolve() / "omni_cam" / name)
    frames, _ = parse_cold(d, require_images=True)
    assert frames["image_exists"].all()


@pytest.mark.parametrize("dangling", [False, True])
def test_image_linked_out_of_the_tree_is_refused(tmp_path: Path, dangling: bool) -> None:
    lines = make_cold_listing(np.random.default_rng(12), 4)
    d = make_cold_sequence(tmp_path / "COLD", lines)
    elsewhere = tmp_path / "elsewhere" / "img.jpeg"
    if not dangling:
        write_blank_images(elsewhere.parent, [elsewhere.name])
    name = lines[2].split()[0]
    relink(d / "std_cam" / name, elsewhere)
    with pytest.raises(InputError) as err:
        parse_cold(d, skip_bad_lines=True)  # refused, never skipped
    msg = str(err.value)
    assert f"places.lst:3: {d / 'std_cam' / name} is a symbolic link to {elsewhere}" in msg
    assert "outside the imported tree" in msg and "link the whole folder" in msg
    # an unlisted link out of the tree is not imported, so it does not matter
    (d / "std_cam" / name).unlink()
    relink(d / "std_cam" / "t9.0_x0_y0_a0.jpeg", elsewhere)
    frames, report = parse_cold(d)
    assert len(frames) == 4 and report.count("images_missing") == 1


@pytest.mark.parametrize(
    ("line", "reason"),
    [
        ("t1.0_xnan_y0_a0.jpeg CR", r"x 'nan' is not a number"),
        ("t1.0_x0_yinf_a0.jpeg CR", r"y 'inf' is not a number"),
        ("t1.0_x0_y0_a1,5.jpeg CR", r"yaw \(a\) '1,5' is not a number"),
        ("tnow_x0_y0_a0.jpeg CR", r"time 'tnow' is not t<seconds>.<fraction>"),
        ("t1.0_x0_y0_a0 CR", r"does not carry a pose"),
        ("t1.0_x1e999_y0_a0.jpeg CR", r"number out of range"),
        ("t1.0_x0_y0_a0.jpeg", r"expected 2 fields '<image> <room label>', found 1"),
    ],
)
def test_bad_pose_fields_named(tmp_path: Path, line: str, reason: str) -> None:
    d = make_cold_sequence(tmp_path, ["t0.5_x0_y0_a0.jpeg CR", line], images=False)
    with pytest.raises(InputError, match=rf"places.lst:2: .*{reason}"):
        parse_cold(d)


@pytest.mark.parametrize("lines", [[], ["", "  \t"]], ids=["empty", "blank"])
def test_no_records_is_an_error(tmp_path: Path, lines: list[str]) -> None:
    d = make_cold_sequence(tmp_path, lines, images=False)
    with pytest.raises(InputError, match=r"places.lst: no records .*no frames to import"):
        parse_cold(d)


def test_every_line_skipped_is_an_error(tmp_path: Path) -> None:
    d = make_cold_sequence(tmp_path, ["junk", "t1.0_xq_y0_a0.jpeg CR"], images=False)
    with pytest.raises(InputError, match=r"all 2 record line\(s\) are bad and were skipped"):
        parse_cold(d, skip_bad_lines=True)


def test_one_empty_sequence_among_others_warns(tmp_path: Path) -> None:
    a = make_cold_sequence(tmp_path, make_cold_listing(np.random.default_rng(13), 3))
    b = make_cold_sequence(tmp_path, [], seq="seq2_night1", images=False)
    frames, report = parse_cold([a, b])
    assert len(frames) == 3 and report.per_sequence["freiburg/partA/seq2_night1"] == 0
    assert any("no records" in w for w in report.warnings)


def test_empty_odometry_is_an_error(tmp_path: Path) -> None:
    d = make_cold_sequence(tmp_path, make_cold_listing(np.random.default_rng(14), 3), odometry=[])
    with pytest.raises(InputError, match=r"odom.tdf: no odometry records .*drop odometry=True"):
        import_cold(d, tmp_path / "ds", odometry=True)
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("kind", ["missing", "file"])
def test_seqdir_missing_or_a_file(tmp_path: Path, kind: str) -> None:
    p = tmp_path / "seq1"
    if kind == "file":
        p.write_text("x")
    with pytest.raises(InputError, match="does not exist" if kind == "missing" else "is a file"):
        parse_cold(p)


def test_lab_folder_passed_instead_of_sequences(tmp_path: Path) -> None:
    make_cold_sequence(tmp_path / "COLD", ["t1.0_x0_y0_a0.jpeg CR"], part=None)
    with pytest.raises(InputError, match=r"holds sequences, pass them instead: .*seq1_cloudy1"):
        parse_cold(tmp_path / "COLD" / "freiburg", lab="freiburg")


def test_not_a_sequence_dir(tmp_path: Path) -> None:
    (tmp_path / "freiburg" / "partA" / "seq1").mkdir(parents=True)
    with pytest.raises(InputError, match="localization/places.lst"):
        parse_cold(tmp_path / "freiburg" / "partA" / "seq1")


def test_not_utf8(tmp_path: Path) -> None:
    d = make_cold_sequence(tmp_path, ["t1.0_x0_y0_a0.jpeg CR"])
    (d / "localization" / "places.lst").write_bytes(b"t1.0_x0_y0_a0.jpeg CR\n\xff\xfe\n")
    with pytest.raises(InputError, match=r"places.lst:2: not UTF-8"):
        parse_cold(d)


# ----------------------------------------------------------------------------- odometry


def test_odometry_fields_decoded_from_header_counts(tmp_path: Path) -> None:
    records = [
        cure_odometry_record(1152886489, 500000, (0.1, 0.2, 0.0, 0.3)),
        cure_odometry_record(1152886489, 550000, (0.15, 0.25, 0.0, -0.4), shorts=(7, 8, 9)),
        cure_odometry_record(1152886489, 600000, (22, -1, 0.5, 3.0), extra=()),
        cure_odometry_record(1152886489, 650000, (1, 2, 0, 4.0), extra=(1, 2, 3, 4, 5)),
    ]
    path = tmp_path / "odom.tdf"
    path.write_text("\r\n".join(records))
    poses, skipped, layouts = parse_odometry_tdf(path, sequence="freiburg/partA/seq1")
    assert poses["timestamp_ns"].tolist() == [
        1152886489500000000, 1152886489550000000, 1152886489600000000, 1152886489650000000,
    ]  # fmt: skip
    assert poses["x"].tolist() == [0.1, 0.15, 22.0, 1.0]
    assert poses["y"].tolist() == [0.2, 0.25, -1.0, 2.0]
    assert poses["z"].tolist() == [0.0, 0.0, 0.5, 0.0]
    assert poses["yaw"].tolist()[:3] == [0.3, -0.4, 3.0]
    assert poses["yaw"].iloc[3] == pytest.approx(4.0 - 2 * math.pi)
    assert skipped == ()
    assert layouts == {"12/0/6": 1, "12/3/6": 1, "12/0/4": 1, "12/0/9": 1}


def test_odometry_bad_records(tmp_path: Path) -> None:
    good = cure_odometry_record(10, 0, (1, 2, 0, 0.5))
    lines = [
        good,
        "12 0 0 11 0 1 0 6 1 2 0 0.5 0",  # announces 6 doubles, has 5
        "12 0 0 12 0 1",  # truncated header
        "12 0 0 13 0 1 0 4 1 2 nan 0.5",
        "12 0 0 14 0 1 0 2 1 2",  # too few doubles for a pose
        "12 0 0 15 1000000 1 0 4 1 2 0 0",
    ]
    path = tmp_path / "odom.tdf"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as err:
        parse_odometry_tdf(path)
    assert "odom.tdf:2: header announces 0 integer(s) and 6 number(s)" in str(err.value)
    poses, skipped, _ = parse_odometry_tdf(path, skip_bad_lines=True)
    assert len(poses) == 1
    reasons = {b.line: b.reason for b in skipped}
    assert sorted(reasons) == [2, 3, 4, 5, 6]
    assert "at least 8 header fields" in reasons[3]
    assert "not a number" in reasons[4]
    assert "at least 4 numbers" in reasons[5]
    assert "microseconds" in reasons[6]


# ----------------------------------------------------------------------------- writing, CLI


def test_import_cold_writes_dataset(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    odo = [cure_odometry_record(1152886489, 50000 * i, (0.01 * i, 0, 0, 0)) for i in range(12)]
    d = make_cold_sequence(tmp_path / "tree", make_cold_listing(rng, 25), odometry=odo)
    reports: list[ImportReport] = []
    out = import_cold(d, tmp_path / "ds", odometry=True, on_report=reports.append)
    ds = read_dataset(out)
    assert len(ds) == 25 and ds.units == "m"
    assert set(ds.frames["pose_source"]) == {"cold-filename"}
    card = json.loads((out / "dataset.json").read_text())
    for col in ("room_category", "room_part", "image_exists", "pose_repeated"):
        assert col in card["columns"] and card["columns"][col] != "(undocumented)"
    step = card["provenance"][0]
    assert step["step"] == "import cold"
    assert step["parameters"]["odometry"] is True
    assert all(v.startswith("sha256:") for v in step["inputs"].values())
    assert any(k.endswith("odom.tdf") for k in step["inputs"])
    assert step["summary"]["counts"]["odometry_records"] == 12
    poses = read_table(out / "odometry.parquet", kind="poses")
    assert len(poses) == 12 and set(poses["sequence"]) == {"freiburg/partA/seq1_cloudy1"}
    assert reports[0].count("odometry_records") == 12
    with pytest.raises(OutputExistsError):
        import_cold(d, out)
    import_cold(d, out, overwrite=True)


def test_import_odometry_missing_file(tmp_path: Path) -> None:
    d = make_cold_sequence(tmp_path, make_cold_listing(np.random.default_rng(5), 3))
    with pytest.raises(InputError, match="odom.tdf not found"):
        import_cold(d, tmp_path / "ds", odometry=True)
    assert not (tmp_path / "ds").exists()


def test_cli_import_cold_real_fixture(tmp_path: Path) -> None:
    seqs = [str(shared_fixture(*FREIBURG1)), str(shared_fixture(*LJUBLJANA1))]
    out = tmp_path / "ds"
    r = CliRunner().invoke(cli, ["import", "cold", *seqs, "--part", "A", "-o", str(out)])
    assert r.exit_code == 0, r.output
    assert "Imported 3571 frame(s)" in r.stdout and "3571 listed image(s) missing" in r.stdout
    ds = read_dataset(out)
    assert ds.frames["sequence"].astype(str).value_counts().to_dict() == {
        "ljubljana/partA/seq1_cloudy1": 2112,
        "freiburg/partA/seq1_cloudy1": 1459,
    }
    r = CliRunner().invoke(cli, ["import", "cold", seqs[0], "-o", str(tmp_path / "x")])
    assert r.exit_code == 0, r.output  # the fixtures' layout needs no flags
    assert "Imported 1459 frame(s) from 1 COLD sequence(s) (freiburg/seq1_cloudy1: 1459)" in (
        r.stdout
    )
    card = json.loads((tmp_path / "x" / "dataset.json").read_text())
    assert card["extra"]["parts"] == {"freiburg/seq1_cloudy1": None}
    r = CliRunner().invoke(
        cli,
        ["import", "cold", seqs[0], "--part", "A", "--require-images", "-o", str(tmp_path / "y")],
    )
    assert r.exit_code == 1 and "missing on disk" in r.stderr
    assert r.stderr.startswith(f"error: {seqs[0]}/localization/places.lst:1: image ")
    assert not (tmp_path / "y").exists()


def test_cli_help_has_examples() -> None:
    for sub in ("cold", "cambridge", "7scenes"):
        r = CliRunner().invoke(cli, ["import", sub, "--help"])
        assert r.exit_code == 0 and "Example" in r.stdout


def test_10k_line_listing_is_fast(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(6), 10_000, style="mixed")
    d = make_cold_sequence(tmp_path, lines, images=False)
    write_blank_images(d / "std_cam", [ln.split()[0] for ln in lines[:100]])
    parse_cold(d)  # warm up imports
    t0 = time.perf_counter()
    frames, report = parse_cold(d)
    elapsed = time.perf_counter() - t0
    assert len(frames) == 10_000 and report.count("images_missing") == 9_900
    assert elapsed < 1.0, f"parsing 10k lines took {elapsed:.3f} s"


# ----------------------------------------------------------------------------- parallel


def _four_sequences(root: Path) -> list[Path]:
    rng = np.random.default_rng(11)
    return [
        make_cold_sequence(root, make_cold_listing(rng, 20 + 7 * i), seq=f"seq{i + 1}_cloudy1")
        for i in range(4)
    ]


@pytest.mark.parametrize("where", ["pool", "dask"])
def test_sequences_parsed_on_workers_give_the_same_dataset(
    tmp_path: Path, where: str, request: pytest.FixtureRequest
) -> None:
    from labeltools._parallel import ParallelOptions

    seqs = _four_sequences(tmp_path / "tree")
    if where == "dask":
        parallel = ParallelOptions(cluster=request.getfixturevalue("dask_address"))
    else:
        parallel = ParallelOptions(workers=2)
    serial = import_cold(seqs, tmp_path / "serial")
    there = import_cold(seqs, tmp_path / where, parallel=parallel)
    assert (there / "frames.parquet").read_bytes() == (serial / "frames.parquet").read_bytes()
    cards = [json.loads((d / "dataset.json").read_text())["provenance"] for d in (serial, there)]
    assert cards[0][0]["parameters"] == cards[1][0]["parameters"]  # where it ran is not a result
    assert cards[0][0]["summary"] == cards[1][0]["summary"]


def test_a_bad_sequence_on_a_worker_is_the_same_error(tmp_path: Path) -> None:
    from labeltools._parallel import ParallelOptions

    seqs = _four_sequences(tmp_path / "tree")
    listing = seqs[2] / "localization" / "places.lst"
    listing.write_text(listing.read_text() + "not-a-cold-image.jpeg CR-A\n")
    with pytest.raises(InputError) as serial:
        parse_cold(seqs)
    with pytest.raises(InputError) as pooled:
        parse_cold(seqs, parallel=ParallelOptions(workers=2))
    assert str(pooled.value) == str(serial.value) and "places.lst:" in str(serial.value)


def test_cli_import_cold_workers(tmp_path: Path) -> None:
    seqs = [str(p) for p in _four_sequences(tmp_path / "tree")]
    runner = CliRunner()
    one = runner.invoke(cli, ["import", "cold", *seqs, "-o", str(tmp_path / "one")])
    args = ["import", "cold", *seqs, "--workers", "2", "-o", str(tmp_path / "two")]
    two = runner.invoke(cli, args)
    assert one.exit_code == two.exit_code == 0, two.output
    a, b = (tmp_path / n / "frames.parquet" for n in ("one", "two"))
    assert a.read_bytes() == b.read_bytes()
    assert two.output.replace("two", "one") == one.output
