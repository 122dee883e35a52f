"""``labeltools split-rooms`` end to end, through the real entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pytest

from labeltools.dataset import Card, Step, open_writer, read_dataset
from tests.factories.cli import run_cli as run
from tests.test_zones import STATIONS4, blobs, corridor


def make_rooms_dataset(
    root: Path, *, units: str = "m", rooms: bool = True, nan_at: int | None = None
) -> Path:
    """A corridor with 4 stations, a 3-place office and a 5-frame closet; tiny images."""
    rng = np.random.default_rng(0)
    hall = corridor(seed=0)[0]
    office = blobs(rng, 3)[0] + np.array([0.0, 10.0])
    closet = rng.normal(0, 0.03, (5, 2)) + np.array([30.0, 30.0])
    xy = np.concatenate([hall, office, closet])
    if units == "mm":
        xy = xy * 1000.0
    n = len(xy)
    frames = pd.DataFrame(
        {
            "frame_id": [f"run1/{i:06d}" for i in range(n)],
            "sequence": "run1",
            "timestamp_ns": np.arange(n, dtype=np.int64) * 200_000_000,
            "image_path": [f"images/run1/{i:06d}.png" for i in range(n)],
            "x": xy[:, 0],
            "y": xy[:, 1],
            "yaw": np.zeros(n),
            "pose_source": "synthetic",
        }
    )
    if rooms:
        frames["room"] = ["corridor"] * len(hall) + ["office"] * len(office) + ["closet"] * 5
    card = Card(name="rooms", units=units).with_step(Step("factory", {"seed": 0}))  # type: ignore[arg-type]
    with open_writer(root) as w:
        (w.tmp / "images" / "run1").mkdir(parents=True)
        for rel in frames["image_path"]:
            (w.tmp / rel).write_bytes(b"\x89PNG not really")
        if nan_at is None:
            w.finish(frames, card)
        else:
            # pandas -> Arrow would store NaN as null; another tool may write a real NaN.
            x = frames.pop("x").to_numpy(copy=True)
            x[nan_at] = np.nan
            table = pa.Table.from_pandas(frames, preserve_index=False)
            w.finish(table.append_column("x", pa.array(x, from_pandas=False)), card)
    return root


@pytest.fixture(scope="module")
def rooms_ds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_rooms_dataset(tmp_path_factory.mktemp("in") / "ds")


def test_split_rooms_end_to_end(rooms_ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "zoned"
    before = sorted(p.name for p in rooms_ds.iterdir())
    code, stdout, stderr = run("split-rooms", str(rooms_ds), "-o", str(out))
    assert code == 0, stderr
    # The summary: per room the whole silhouette curve and the chosen k.
    assert "split-rooms: 3 room(s)" in stdout
    assert "corridor: " in stdout and "k = 4 (highest silhouette)" in stdout
    assert "office: " in stdout and "k = 3" in stdout
    assert "closet: 5 frames" in stdout and "one zone (too small for 2 zones" in stdout
    curve_lines = [line for line in stdout.splitlines() if "silhouette  2:" in line]
    assert len(curve_lines) == 2 and all("8:" in line for line in curve_lines)
    assert "4: " in curve_lines[0] and "*" in curve_lines[0]

    ds = read_dataset(out)
    zone = ds.frames["zone"]
    room = ds.frames["room"].astype(str)
    assert not zone.isna().any()
    assert sorted(zone[room == "corridor"].unique()) == [0, 1, 2, 3]
    assert sorted(zone[room == "office"].unique()) == [0, 1, 2]
    assert set(zone[room == "closet"]) == {0}
    # Zone ids run along the corridor.
    hall = ds.frames[room == "corridor"]
    means = hall.groupby("zone")["x"].mean().to_numpy()
    assert np.allclose(means, STATIONS4, atol=1.0)

    zones = json.loads((out / "zones.json").read_text())
    assert set(zones["rooms"]) == {"closet", "corridor", "office"}
    hall_info = zones["rooms"]["corridor"]
    assert hall_info["k"] == 4 and hall_info["selected_by"] == "silhouette"
    assert set(hall_info["scores"]) == {str(k) for k in range(2, 9)}
    assert max(hall_info["scores"], key=lambda k: hall_info["scores"][k]) == "4"
    assert sum(hall_info["zone_frames"]) == hall_info["frames"] == len(hall)
    assert zones["rooms"]["closet"]["k"] == 1 and "too small" in zones["rooms"]["closet"]["note"]
    assert zones["parameters"]["cell"] == 0.15 and zones["parameters"]["seed"] == 0

    card = json.loads((out / "dataset.json").read_text())
    last = card["provenance"][-1]
    assert last["step"] == "split-rooms"
    assert last["summary"]["rooms"]["corridor"]["k"] == 4
    assert last["inputs"]["dataset"].startswith("sha256:")
    assert card["counts"]["per_zone"]
    # Images are referenced where they are (no link); the input is untouched.
    first = ds.frames["image_path"].iat[0]
    assert not (out / "images").exists() and card["image_root"] == str(rooms_ds.resolve())
    assert read_dataset(out).image_paths()[0] == (rooms_ds / first).resolve()
    assert sorted(p.name for p in rooms_ds.iterdir()) == before


def test_same_input_same_zones(rooms_ds: Path, tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert run("split-rooms", str(rooms_ds), "-o", str(tmp_path / name), "--seed", "3")[0] == 0
    za = read_dataset(tmp_path / "a").frames["zone"]
    zb = read_dataset(tmp_path / "b").frames["zone"]
    assert za.equals(zb)
    ja = json.loads((tmp_path / "a" / "zones.json").read_text())
    jb = json.loads((tmp_path / "b" / "zones.json").read_text())
    assert ja == jb


def test_selected_rooms_axis_and_prefer_fewer(rooms_ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "axis"
    code, stdout, stderr = run(
        "split-rooms", str(rooms_ds), "--rooms", "corridor", "--axis", "auto",
        "--prefer-fewer", "0.5", "-o", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    assert "split-rooms: 1 room(s)" in stdout
    assert "k = 2 (fewest zones within --prefer-fewer of the best)" in stdout
    assert "cut along (1.000, " in stdout
    assert "not selected (zones kept as they were): closet, office" in stdout
    ds = read_dataset(out)
    room = ds.frames["room"].astype(str)
    assert ds.frames.loc[room != "corridor", "zone"].isna().all()
    hall = ds.frames[room == "corridor"].sort_values("x")
    assert (np.diff(hall["zone"].to_numpy(dtype=int)) >= 0).all()
    info = json.loads((out / "zones.json").read_text())
    assert info["rooms"]["corridor"]["selected_by"] == "prefer-fewer"
    assert len(info["rooms"]["corridor"]["cuts"]) == 1
    assert info["unselected_rooms"] == ["closet", "office"]


def test_min_zone_frames_and_k_range(rooms_ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "mz"
    code, stdout, stderr = run(
        "split-rooms", str(rooms_ds), "--rooms", "office,corridor", "--k-min", "2",
        "--k-max", "3", "--min-zone-frames", "1000", "-o", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    info = json.loads((out / "zones.json").read_text())
    assert set(info["rooms"]) == {"office", "corridor"}
    assert set(info["rooms"]["corridor"]["scores"]) == {"2", "3"}
    assert min(info["rooms"]["corridor"]["zone_frames"]) >= 1000
    assert info["rooms"]["office"]["k"] == 1
    assert "no k in 2..3 gives zones of at least 1000 frames" in stdout


def test_millimetre_dataset_uses_a_150_mm_cell(tmp_path: Path) -> None:
    src = make_rooms_dataset(tmp_path / "mm", units="mm")
    out = tmp_path / "out"
    code, stdout, stderr = run("split-rooms", str(src), "-o", str(out))
    assert code == 0, stderr
    assert "cells of 150 mm" in stdout and "k = 4" in stdout
    assert json.loads((out / "zones.json").read_text())["parameters"]["cell"] == 150.0


def test_dataset_without_rooms_is_one_room(tmp_path: Path) -> None:
    src = make_rooms_dataset(tmp_path / "noroom", rooms=False)
    out = tmp_path / "out"
    code, stdout, stderr = run("split-rooms", str(src), "-o", str(out), "--k-max", "6")
    assert code == 0, stderr
    assert "(all): " in stdout
    assert list(json.loads((out / "zones.json").read_text())["rooms"]) == ["(all)"]
    code, _, stderr = run("split-rooms", str(src), "-o", str(tmp_path / "x"), "--rooms", "CR-A")
    assert code == 1 and "no room column" in stderr


def test_features_xyyaw(rooms_ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "yaw"
    code, _, stderr = run(
        "split-rooms", str(rooms_ds), "--rooms", "office", "--features", "xyyaw", "-o", str(out)
    )
    assert code == 0, stderr
    params = json.loads((out / "zones.json").read_text())["parameters"]
    assert params["features"] == "xyyaw" and params["yaw_scale"] == 1.0


# ----------------------------------------------------------------------------- errors


def test_unknown_room_lists_the_rooms(rooms_ds: Path, tmp_path: Path) -> None:
    code, _, stderr = run(
        "split-rooms", str(rooms_ds), "--rooms", "CR-A", "-o", str(tmp_path / "o")
    )
    assert code == 1
    assert stderr.startswith("error: ")
    assert "no room 'CR-A'" in stderr
    assert "rooms are: closet (5 frames), corridor (" in stderr and "office (360 frames)" in stderr
    assert "Traceback" not in stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--k-min", "1"], "k-min must be at least 2"),
        (["--k-min", "4", "--k-max", "3"], "--k-max 3 is smaller than --k-min 4"),
        (["--axis", "z"], "'z' is not one of"),
        (["--rooms", " , "], "give room names"),
    ],
)
def test_bad_options_are_usage_errors(
    rooms_ds: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    code, _, stderr = run("split-rooms", str(rooms_ds), "-o", str(tmp_path / "o"), *args)
    assert code == 2
    assert message in stderr
    assert not (tmp_path / "o").exists()


def test_nan_positions_are_a_clear_error(tmp_path: Path) -> None:
    src = make_rooms_dataset(tmp_path / "nan", nan_at=12)
    code, _, stderr = run("split-rooms", str(src), "-o", str(tmp_path / "o"))
    assert code == 1
    assert "1 frame(s) of room corridor have NaN or infinite x/y" in stderr
    assert "run1/000012" in stderr and str(src) in stderr
    assert not (tmp_path / "o").exists()


def test_existing_output_needs_overwrite(rooms_ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "o"
    out.mkdir()
    code, _, stderr = run("split-rooms", str(rooms_ds), "--rooms", "office", "-o", str(out))
    assert code == 1 and "--overwrite" in stderr
    code, _, stderr = run(
        "split-rooms", str(rooms_ds), "--rooms", "office", "-o", str(out), "--overwrite"
    )
    assert code == 0, stderr
    assert (out / "zones.json").is_file()


def test_output_cannot_be_the_input(rooms_ds: Path) -> None:
    code, _, stderr = run("split-rooms", str(rooms_ds), "-o", str(rooms_ds), "--overwrite")
    assert code == 1 and "is the input" in stderr


def test_missing_dataset(tmp_path: Path) -> None:
    code, _, stderr = run("split-rooms", str(tmp_path / "nope"), "-o", str(tmp_path / "o"))
    assert code == 1 and "does not exist" in stderr


def test_help_has_an_example_and_imports_nothing_heavy() -> None:
    code, stdout, _ = run("split-rooms", "--help")
    assert code == 0 and "Example" in stdout and "--prefer-fewer" in stdout
    probe = (
        "import sys\n"
        "from labeltools.cli import cli\n"
        "try:\n    cli(['split-rooms', '--help'], prog_name='labeltools')\n"
        "except SystemExit:\n    pass\n"
        "print([m for m in ('sklearn', 'scipy') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_command_defaults_are_the_library_defaults() -> None:
    from labeltools.cli.zones import split_rooms
    from labeltools.zones import DEFAULT_FEATURES, ZoneOptions

    d = ZoneOptions()
    defaults = {p.name: p.default for p in split_rooms.params}
    assert defaults["k_min"] == d.k_min and defaults["k_max"] == d.k_max
    assert defaults["neighbors"] == d.n_neighbors == 10
    assert defaults["sample"] == d.sample == 5000
    assert defaults["max_representatives"] == d.max_representatives == 5000
    assert defaults["seed"] == d.seed
    assert defaults["prefer_fewer"] == d.prefer_fewer
    assert defaults["min_zone_frames"] == d.min_zone_frames
    assert defaults["features"] == DEFAULT_FEATURES and defaults["axis"] == "none"
