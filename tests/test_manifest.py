"""Manifests (CSV and TOML), command-line globs and shards (labeltools.manifest)."""

from __future__ import annotations

import dataclasses
import os
import random
import re
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from labeltools.errors import ConfigError, InputError, ParameterError
from labeltools.manifest import (
    MANIFEST_COLUMNS,
    Recording,
    Shard,
    check_columns,
    expand_inputs,
    parse_shard,
    read_manifest,
)


def touch(root: Path, *names: str) -> list[Path]:
    out = []
    for name in names:
        p = root / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(b"x")
        out.append(p)
    return out


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def same(a: Recording, b: Recording) -> bool:
    """Equal but for where they were read from."""
    return dataclasses.replace(a, row=0, source=None) == dataclasses.replace(b, row=0, source=None)


@pytest.fixture
def session(tmp_path: Path) -> Path:
    """A folder with bags, an arena and a calibration, manifests to be written in it."""
    touch(tmp_path, "bags/hall_2.bag", "bags/hall_1.bag", "bags/lab_0.bag", "bags/lab_1.bag")
    touch(tmp_path, "arenas/hall.toml", "cam.yaml")
    return tmp_path


CSV = """\
# recordings of May
path,sequence,arena,offset_ms,tf_frames,camera

bags/hall_*.bag,,arenas/hall.toml,,,
   # a comment after blanks, with a "quote, which opens no cell
bags/lab_0.bag;bags/lab_1.bag,lab_morning,,12.5,"map,base_link",cam.yaml
"""

TOML = """\
[[recording]]
path = "bags/hall_*.bag"
arena = "arenas/hall.toml"

[[recording]]
path = ["bags/lab_0.bag", "bags/lab_1.bag"]
sequence = "lab_morning"
offset_ms = 12.5
tf_frames = "map,base_link"
camera = "cam.yaml"
"""


def test_columns_are_the_recording_fields() -> None:
    names = [f.name for f in dataclasses.fields(Recording)]
    assert ["path", *names[1:-2]] == [c.name for c in MANIFEST_COLUMNS]
    assert names[0] == "paths" and names[-2:] == ["row", "source"]
    assert all(c.description for c in MANIFEST_COLUMNS)


def test_csv_and_toml_give_the_same_recordings(session: Path) -> None:
    from_csv = read_manifest(write(session / "runs.csv", CSV))
    from_toml = read_manifest(write(session / "runs.toml", TOML))
    assert len(from_csv) == len(from_toml) == 3
    assert all(same(a, b) for a, b in zip(from_csv, from_toml, strict=True))
    hall1, hall2, lab = from_csv
    assert [hall1.path.name, hall2.path.name] == ["hall_1.bag", "hall_2.bag"]  # sorted
    assert hall1.sequence is None and hall1.arena == session / "arenas/hall.toml"
    assert hall1.offset_ms is None and hall1.settings() == {"arena": hall1.arena}
    assert lab.paths == (session / "bags/lab_0.bag", session / "bags/lab_1.bag")
    assert lab.path == lab.paths[0]
    assert (lab.sequence, lab.offset_ms, lab.tf_frames) == ("lab_morning", 12.5, "map,base_link")
    # Lines as an editor numbers them (comments and blanks count); TOML tables by number.
    assert [r.row for r in from_csv] == [4, 4, 6]
    assert [r.row for r in from_toml] == [1, 1, 2]
    assert lab.where == f"{session / 'runs.csv'} line 6"
    assert from_toml[2].where.endswith("runs.toml recording 2")


def test_relative_paths_resolve_against_the_manifest_folder(
    session: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    write(session / "lists/runs.csv", "path,arena\n../bags/hall_1.bag,../arenas/hall.toml\n")
    elsewhere = session / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    (rec,) = read_manifest(Path("..") / "lists" / "runs.csv")
    assert rec.path.resolve() == (session / "bags/hall_1.bag").resolve()
    assert rec.arena is not None and rec.arena.resolve() == (session / "arenas/hall.toml")
    assert rec.path.is_absolute()


def test_absolute_paths_and_a_byte_order_mark(session: Path) -> None:
    bag = session / "bags/hall_1.bag"
    p = session / "runs.csv"
    p.write_bytes(b"\xef\xbb\xbf" + f"path\n{bag}\n".encode())
    assert read_manifest(p)[0].path == bag


def test_a_trailing_semicolon_makes_every_match_a_part(session: Path) -> None:
    (rec,) = read_manifest(write(session / "runs.csv", "path,sequence\nbags/lab_*.bag;,lab\n"))
    assert [p.name for p in rec.paths] == ["lab_0.bag", "lab_1.bag"]


def test_recursive_glob_and_literal_brackets(session: Path) -> None:
    touch(session, "deep/a/x.mcap", "deep/b/c/y.mcap", "odd/run[1].bag")
    recs = read_manifest(write(session / "m.toml", '[[recording]]\npath = "deep/**/*.mcap"\n'))
    assert [r.path.name for r in recs] == ["x.mcap", "y.mcap"]
    recs = read_manifest(write(session / "m.csv", "path\nodd/run[1].bag\n"))
    assert recs[0].path.name == "run[1].bag"


def test_a_manifest_folder_named_like_a_pattern(tmp_path: Path) -> None:
    root = tmp_path / "run[1]"
    touch(root, "b.bag", "a.bag")
    recs = read_manifest(write(root / "runs.csv", "path\n*.bag\n"))
    assert [r.path for r in recs] == [root / "a.bag", root / "b.bag"]


def test_check_exists_false_or_by_column(session: Path) -> None:
    text = "path,poses\nbags/hall_1.bag,out/poses.parquet\n"
    m = write(session / "runs.csv", text)
    with pytest.raises(ConfigError, match=r"line 2: poses 'out/poses.parquet' does not exist"):
        read_manifest(m)
    assert read_manifest(m, check_exists=False)[0].poses == session / "out/poses.parquet"
    assert read_manifest(m, check_exists={"path", "arena"})[0].path.name == "hall_1.bag"
    with pytest.raises(ParameterError, match="unknown columns"):
        read_manifest(m, check_exists={"pose"})


# Each case: manifest name, text, what the one-line message must hold.
MANIFEST_ERRORS = [
    (
        "runs.csv",
        "path,offset_ms\nbags/hall_1.bag,12\n\nbags/hall_2.bag,abc\n",
        r"runs.csv line 4: offset_ms 'abc' is not a number of milliseconds; give one like 12.5",
    ),
    (
        "runs.csv",
        "path,offset_ms\nbags/hall_1.bag,nan\n",
        r"line 2: offset_ms 'nan' is not a number",
    ),
    (
        "runs.csv",
        "path,offset_ms\nbags/hall_1.bag,1e12\n",
        r"line 2: offset_ms '1e12'.*at most 1e9",
    ),
    (
        "runs.csv",
        "path,arena,offest_ms\n",
        r"line 1: unknown column 'offest_ms'.*columns are path, "
        r"sequence, image_topic",
    ),
    (
        "runs.csv",
        "# no header\nbags/hall_1.bag\n",
        r"line 2: unknown column 'bags/hall_1.bag' in "
        r"the header \(the first row names the columns\)",
    ),
    ("runs.csv", "sequence\nhall\n", r"line 1: the header has no 'path' column"),
    ("runs.csv", "path,path\n", r"line 1: column 'path' is in the header twice"),
    (
        "runs.csv",
        "path,tf_frames\nbags/hall_1.bag,map,base_link\n",
        r"line 2: 3 cells but the header names 2 columns; quote cells holding commas",
    ),
    ("runs.csv", "path,sequence\n,hall\n", r"line 2: no path; give the recording's file"),
    (
        "runs.csv",
        "path\n\nbags/none_*.bag\n",
        r"line 3: path 'bags/none_\*.bag' matches nothing in "
        r".*bags; fix the pattern or remove the row",
    ),
    (
        "runs.csv",
        "path\nbags/gone.bag\n",
        r"line 2: path 'bags/gone.bag' does not exist \(looked "
        r"for .*gone.bag\)",
    ),
    (
        "runs.csv",
        "path,arena\nbags/hall_1.bag,arenas/lab.toml\n",
        r"line 2: arena 'arenas/lab.toml' does not exist",
    ),
    (
        "runs.csv",
        "path,sequence\nbags/hall_*.bag,hall\n",
        r"line 2: path 'bags/hall_\*.bag' matches "
        r"2 recordings but sequence 'hall' names one; leave sequence empty",
    ),
    (
        "runs.csv",
        "path,sequence\nbags/hall_1.bag,hall\nbags/hall_2.bag,hall\n",
        r"line 3: sequence 'hall' is also line 2's; sequence names must be unique",
    ),
    (
        "runs.csv",
        "path\nbags/hall_*.bag\nbags/../bags/hall_2.bag\n",
        r"line 3: path .*hall_2.bag is given again \(line 2 has it as .*\); list each",
    ),
    (
        "runs.csv",
        "path\nbags/lab_0.bag;bags/lab_0.bag\n",
        r"line 2: path .*lab_0.bag is given again",
    ),
    (
        "runs.csv",
        "path,sequence\nbags/hall_1.bag,hall 1\n",
        r"line 2: sequence 'hall 1' may hold only letters.*rename it like 'hall_1'",
    ),
    (
        "runs.csv",
        "path,image_topic\nbags/hall_1.bag,/cam image\n",
        r"image_topic '/cam image' holds "
        r"a blank",
    ),
    (
        "runs.csv",
        "path,tf_frames\nbags/hall_1.bag,map\n",
        r"line 2: tf_frames 'map' is not "
        r"TARGET,SOURCE",
    ),
    ("runs.csv", 'path\n"bags/hall_1.bag\n', r"line 2: not valid CSV"),
    ("runs.csv", "# only a comment\npath\n", r"runs.csv lists no recordings"),
    ("runs.txt", "path\n", r"manifest .*runs.txt is neither .csv nor .toml"),
    (
        "runs.toml",
        "[[recording]]\npath = 'bags/hall_1.bag'\n[[recording]]\npath = 'bags/h.bag'\n"
        "offest_ms = 3\n",
        r"runs.toml recording 2: unknown key 'offest_ms'; keys are path, sequence",
    ),
    (
        "runs.toml",
        "[[recording]]\npath = 'bags/hall_1.bag'\noffset_ms = '12'\n",
        r"recording 1: offset_ms '12' is not a number",
    ),
    (
        "runs.toml",
        "[[recording]]\npath = 'bags/hall_1.bag'\noffset_ms = true\n",
        r"recording 1: offset_ms True is not a number",
    ),
    (
        "runs.toml",
        "[[recording]]\npath = 'bags/hall_1.bag'\narena = 3\n",
        r"recording 1: arena must be text, got 3",
    ),
    ("runs.toml", "[[recording]]\npath = 3\n", r"recording 1: path must be text or a list"),
    ("runs.toml", "[[recording]]\narena = 'arenas/hall.toml'\n", r"recording 1: no path"),
    (
        "runs.toml",
        "[recording]\npath = 'a.bag'\n",
        r"top-level 'recording'; a TOML manifest holds "
        r"only \[\[recording\]\] tables",
    ),
    ("runs.toml", "path = 'a.bag'\n", r"unexpected top-level 'path'"),
    ("runs.toml", "[[recording]\n", r"runs.toml is not valid TOML"),
]


@pytest.mark.parametrize(("name", "text", "message"), MANIFEST_ERRORS)
def test_errors_name_the_row_column_and_fix(
    session: Path, name: str, text: str, message: str
) -> None:
    with pytest.raises(ConfigError) as info:
        read_manifest(write(session / name, text))
    msg = str(info.value)
    assert "\n" not in msg
    assert re.search(message, msg), msg
    assert str(session / name) in msg


def test_missing_manifest(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=r"manifest .*runs.csv does not exist"):
        read_manifest(tmp_path / "runs.csv")


def test_check_columns(session: Path) -> None:
    recs = read_manifest(write(session / "runs.csv", CSV))
    check_columns(recs, used={"arena", "camera", "offset_ms", "tf_frames"}, command="x")
    with pytest.raises(ConfigError, match=r"line 6: aruco-track does not use column 'offset_ms'"):
        check_columns(recs, used={"arena", "camera", "times", "tf_frames"}, command="aruco-track")


# ----------------------------------------------------------------------------- inputs


def test_expand_inputs_order_dedup_and_literals(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    touch(tmp_path, "runs/b.bag", "runs/a.bag", "runs/c.mcap", "z.bag")
    (tmp_path / "runs/ros2_bag").mkdir()
    monkeypatch.chdir(tmp_path)
    got = expand_inputs(["z.bag", "runs/*.bag", "./runs/a.bag", "missing.bag", "runs/?.mcap"])
    assert got == tuple(Path(p) for p in ("z.bag", "runs/a.bag", "runs/b.bag", "missing.bag",
                                          "runs/c.mcap"))  # fmt: skip
    assert expand_inputs(["runs/*"])[-1] == Path("runs/ros2_bag")  # folders are recordings too
    assert expand_inputs(["runs/[ab].bag"]) == (Path("runs/a.bag"), Path("runs/b.bag"))
    absolute = expand_inputs([str(tmp_path / "runs" / "*.bag")])
    assert absolute == (tmp_path / "runs/a.bag", tmp_path / "runs/b.bag")


def test_expand_inputs_recursive(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    touch(tmp_path, "d/x.mcap", "d/e/y.mcap", "d/e/f/z.mcap", "d/e/f/z.txt")
    monkeypatch.chdir(tmp_path)
    got = expand_inputs(["d/**/*.mcap"])
    assert got == (Path("d/e/f/z.mcap"), Path("d/e/y.mcap"), Path("d/x.mcap"))


def test_expand_inputs_no_match(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "runs").mkdir()
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError) as info:
        expand_inputs(["runs/*.bag"], what="bag")
    msg = str(info.value)
    assert msg.startswith("no bag matches 'runs/*.bag' (searched ")
    assert f"{tmp_path / 'runs'})" in msg and "\n" not in msg
    with pytest.raises(InputError, match=r"\(searched .*gone, which is not a folder\)"):
        expand_inputs(["gone/**/*.mcap"])


# ----------------------------------------------------------------------------- shards


def test_parse_shard() -> None:
    assert parse_shard("2/8") == Shard(2, 8) and str(parse_shard(" 2 / 8 ")) == "2/8"
    assert str(Shard(1, 1)) == "1/1"
    with pytest.raises(ParameterError, match=r"shards are numbered from 1 \(1/8 .. 8/8\); with a "
                       r"0-based task id give \$\(\(SLURM_ARRAY_TASK_ID\+1\)\)/8"):  # fmt: skip
        parse_shard("0/8")
    with pytest.raises(ParameterError, match=r"shard 9/8 does not exist.*1/8 .. 8/8"):
        parse_shard("9/8")
    with pytest.raises(ParameterError, match=r"N is the number of jobs, at least 1"):
        parse_shard("1/0")
    for bad in ("2", "2/", "a/8", "-1/8", "2/8/1", "1.5/8", "", "\u0663/8"):
        with pytest.raises(ParameterError, match=r"is not I/N;.*like 2/8"):
            parse_shard(bad)


def test_shard_selects_every_nth_of_the_sorted_keys() -> None:
    items = [f"run{i:02d}" for i in range(10)]
    random.Random(0).shuffle(items)
    assert Shard(2, 3).select(items, key=str) == ["run01", "run04", "run07"]
    with pytest.raises(ParameterError, match=r"two items have the shard key 'a'"):
        Shard(1, 2).select(["a", "b", "a"], key=str)


@settings(derandomize=True)
@given(
    keys=st.lists(st.text(max_size=6), unique=True, max_size=60),
    n=st.integers(1, 20),
    seed=st.integers(0, 2**32 - 1),
)
def test_shards_partition_balanced_and_order_free(keys: list[str], n: int, seed: int) -> None:
    items = [(k, i) for i, k in enumerate(keys)]
    shuffled = items[:]
    random.Random(seed).shuffle(shuffled)
    parts = [Shard(i, n).select(items, key=lambda it: it[0]) for i in range(1, n + 1)]
    again = [Shard(i, n).select(shuffled, key=lambda it: it[0]) for i in range(1, n + 1)]
    assert parts == again
    flat = [it for part in parts for it in part]
    assert sorted(flat) == sorted(items) and len(flat) == len(items)
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1


def test_recordings_shard_by_path(session: Path) -> None:
    recs = read_manifest(write(session / "runs.csv", CSV))
    chosen = [r for i in (1, 2) for r in Shard(i, 2).select(recs, key=lambda r: r.key)]
    assert sorted(r.key for r in chosen) == sorted(r.key for r in recs)
    assert os.path.basename(Shard(1, 2).select(recs, key=lambda r: r.key)[0].key) == "hall_1.bag"
