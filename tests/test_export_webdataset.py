"""``labeltools export webdataset``: tar shards per split, read back with ``webdataset``."""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from labeltools.cli import COMMANDS
from labeltools.dataset import Step, read_dataset, write_derived
from labeltools.errors import ParameterError
from labeltools.exports import export_webdataset, plan_shards
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset

wds = pytest.importorskip("webdataset")

SPLITS = ["train"] * 18 + ["val"] * 6 + ["test"] * 6


@pytest.fixture(autouse=True)
def _commands(monkeypatch: pytest.MonkeyPatch) -> None:
    # The command slots belong to labeltools/cli/__init__.py; make sure they are there.
    monkeypatch.setitem(COMMANDS, "export", "export:export_group")


@pytest.fixture(scope="module")
def final(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """30 frames with PNG images: 18 train, 6 val, 6 test; rooms and zones set."""
    base = tmp_path_factory.mktemp("wds")
    src = read_dataset(make_dataset(base / "raw", n=30))
    frames = src.frames.copy()
    frames["split"] = SPLITS
    frames["room"] = ["A"] * 15 + ["B"] * 15
    frames["zone"] = np.arange(30, dtype=np.int32) % 3
    return write_derived(src, frames, base / "final", step=Step("test-split", {}), materialize=True)


def test_webdataset_reads_every_sample_back(final: Path, tmp_path: Path) -> None:
    out = tmp_path / "wds"
    _, report = export_webdataset(final, out, max_shard_frames=7)
    ds = read_dataset(final)
    doc = json.loads((out / "export.json").read_text())
    assert doc["units"] == "mm" and doc["splits"]["train"]["shards"] == [
        "train-000000.tar",
        "train-000001.tar",
        "train-000002.tar",
    ]
    assert doc["splits"]["train"]["url"] == "train-{000000..000002}.tar"
    for name in ("train", "val", "test"):
        url = str(out / doc["splits"][name]["url"])
        pipeline = wds.WebDataset(url, shardshuffle=False).decode("rgb8")
        samples = list(pipeline.to_tuple("__key__", "png", "json"))
        mine = ds.frames[ds.frames["split"] == name].reset_index(drop=True)
        assert len(samples) == len(mine) == report.splits[name].frames
        assert [m["frame_id"] for _, _, m in samples] == mine["frame_id"].tolist()
        assert [k for k, _, _ in samples] == [f"{i:08d}" for i in range(len(mine))]
        key, image, meta = samples[-1]
        row = mine.iloc[-1]
        np.testing.assert_array_equal(
            image, cv2.cvtColor(cv2.imread(str(final / row["image_path"])), cv2.COLOR_BGR2RGB)
        )
        assert meta["pose"]["x"] == row["x"] and meta["pose"]["yaw"] == row["yaw"]
        assert meta["pose"]["z"] is None  # NaN / unknown -> null (strict JSON)
        assert meta["timestamp_ns"] == int(row["timestamp_ns"])
        assert (meta["room"], meta["zone"], meta["split"]) == (row["room"], row["zone"], name)
        assert meta["units"] == "mm" and meta["image_path"] == row["image_path"]
    # Tar members: <key>.png then <key>.json, fixed owner and time.
    with tarfile.open(out / "val-000000.tar") as tar:
        members = tar.getmembers()
    assert [m.name for m in members[:2]] == ["00000000.png", "00000000.json"]
    assert {(m.mtime, m.uid, m.uname) for m in members} == {(0, 0, "")}
    assert "WebDataset export" in (out / "README.md").read_text()


def test_shard_size_bound(final: Path, tmp_path: Path) -> None:
    limit = 11_264 + 5 * 4_500  # 10 kB tar padding + five ~2.4 kB samples with headers
    _, report = export_webdataset(final, tmp_path / "w", max_shard_bytes=limit)
    sizes = [(tmp_path / "w" / f).stat().st_size for s in report.splits.values() for f in s.files]
    assert len(report.splits["train"].files) > 1 and max(sizes) <= limit


def test_cli_export_webdataset(final: Path, tmp_path: Path) -> None:
    out = tmp_path / "wds"
    code, stdout, stderr = run_cli(
        "export", "webdataset", final, "-o", out, "--max-shard-frames", "10"
    )
    assert code == 0, stderr
    assert stdout.startswith("export webdataset: 30 frames: train 18 (2 shards")
    assert sorted(p.name for p in out.glob("*.tar")) == [
        "test-000000.tar",
        "train-000000.tar",
        "train-000001.tar",
        "val-000000.tar",
    ]
    code, _, stderr = run_cli("export", "webdataset", final, "-o", out, "--max-shard-frames", "0")
    assert code == 2
    raw = final.parent / "raw"
    code, _, stderr = run_cli("export", "webdataset", raw, "-o", tmp_path / "r")
    assert code == 1 and stderr.startswith("error: ") and "no split" in stderr
    code, stdout, _ = run_cli(
        "export", "webdataset", raw, "-o", tmp_path / "r", "--unsplit-as", "train"
    )
    assert code == 0 and "30 frame(s) without a split exported as 'train'" in stdout
    assert [p.name for p in (tmp_path / "r").glob("*.tar")] == ["train-000000.tar"]


@given(
    st.lists(st.integers(0, 50), max_size=40),
    st.integers(1, 60),
    st.one_of(st.none(), st.integers(1, 10)),
)
def test_plan_shards_partitions_in_order_within_bounds(
    sizes: list[int], max_bytes: int, max_frames: int | None
) -> None:
    plan = plan_shards(sizes, max_bytes=max_bytes, max_frames=max_frames)
    assert [i for a, b in plan for i in range(a, b)] == list(range(len(sizes)))
    for a, b in plan:
        assert b > a
        assert b - a == 1 or sum(sizes[a:b]) <= max_bytes  # one oversized item may stand alone
        assert max_frames is None or b - a <= max_frames
    # Greedy: no shard could have taken the next item.
    for (a, b), (c, _) in itertools.pairwise(plan):
        assert sum(sizes[a : c + 1]) > max_bytes or (max_frames and b - a == max_frames)


def test_plan_shards_refuses_bad_bounds() -> None:
    with pytest.raises(ParameterError):
        plan_shards([1], max_bytes=0)
    with pytest.raises(ParameterError):
        plan_shards([1], max_bytes=10, max_frames=0)


def test_importing_exports_and_help_stay_light() -> None:
    code = (
        "import sys\n"
        "import labeltools, labeltools.exports, labeltools.validate\n"
        "from labeltools.cli import cli, COMMANDS\n"
        "COMMANDS.setdefault('export', 'export:export_group')\n"
        "COMMANDS.setdefault('validate', 'validate:validate')\n"
        "for args in (['export', '--help'], ['export', 'hf', '--help'], ['validate', '-h']):\n"
        "    try:\n        cli(args, prog_name='labeltools')\n"
        "    except SystemExit:\n        pass\n"
        "heavy = ('datasets', 'webdataset', 'PIL', 'cv2', 'torch')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
