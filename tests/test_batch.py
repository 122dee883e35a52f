"""Many recordings in one run (bag-extract): the same parts on every executor, --keep-going,
--resume after a kill, --shard + merge, and the work folder's life."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from labeltools._io import work_path
from labeltools._parallel import ParallelOptions
from labeltools.bags import extract
from labeltools.batch import BatchOptions
from labeltools.dataset import read_dataset
from labeltools.errors import BagError
from tests.factories.bags import make_bag
from tests.factories.cli import run_cli

TOPICS = {"image_topic": "/camera/image_raw", "pose_topic": "/odom"}


def _bags(root: Path, n: int = 4, **kw: Any) -> list[Path]:
    fmts = ("ros1", "mcap", "sqlite3", "ros1")
    return [
        make_bag(root, fmt=fmts[i % 4], seed=i, name=f"run{i}", n_images=10 + i, **kw).path
        for i in range(n)
    ]


def _files(root: Path) -> dict[str, bytes]:
    """Every file of an output folder but the card (it names the output and the time)."""
    return {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "dataset.json"
    }


def _bad_bag(root: Path) -> Path:
    root.mkdir(parents=True, exist_ok=True)
    bad = root / "broken.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)
    return bad


# ----------------------------------------------------------------------------- executors


def test_parts_are_byte_identical_in_process_and_on_a_pool(tmp_path: Path) -> None:
    bags = _bags(tmp_path / "in")
    outs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}" / "ds"
        rep = extract(
            bags,
            out,
            **TOPICS,
            batch=BatchOptions(parallel=ParallelOptions(workers=workers), layout="parts"),
        )
        assert len(rep.sequences) == 4
        outs[workers] = _files(out)
    parts = [k for k in outs[1] if k.startswith("frames/part-")]
    assert len(parts) == 4
    assert outs[1] == outs[2]
    ds = read_dataset(tmp_path / "w2" / "ds")
    assert list(ds.frames["sequence"].unique()) == ["run0", "run1", "run2", "run3"]


def test_single_layout_is_the_same_dataset_as_before(tmp_path: Path) -> None:
    """One frames.parquet from parts equals the rows of the parts layout, in input order."""
    bags = _bags(tmp_path / "in", n=3)
    extract(bags, tmp_path / "single", **TOPICS)
    extract(bags, tmp_path / "parts", **TOPICS, batch=BatchOptions(layout="parts"))
    a = read_dataset(tmp_path / "single").frames
    b = read_dataset(tmp_path / "parts").frames
    assert a.equals(b)
    assert (tmp_path / "single" / "frames.parquet").is_file()
    assert not (tmp_path / "single" / "frames").exists()


def test_dask_local_cluster_gives_the_same_parts(tmp_path: Path, dask_address: str) -> None:
    bags = _bags(tmp_path / "in", n=3)
    extract(bags, tmp_path / "pool", **TOPICS, batch=BatchOptions(layout="parts"))
    batch = BatchOptions(parallel=ParallelOptions(cluster=dask_address), layout="parts")
    extract(bags, tmp_path / "dask", **TOPICS, batch=batch)
    assert _files(tmp_path / "pool") == _files(tmp_path / "dask")


# ----------------------------------------------------------------------------- failures


def test_without_keep_going_a_bad_recording_writes_nothing(tmp_path: Path) -> None:
    bags = [*_bags(tmp_path / "in", n=2), _bad_bag(tmp_path / "in")]
    with pytest.raises(BagError, match="broken.bag"):
        extract(bags, tmp_path / "ds", **TOPICS)
    assert not (tmp_path / "ds").exists()


def test_keep_going_lists_the_bad_recording_and_writes_the_others(tmp_path: Path) -> None:
    bags = [*_bags(tmp_path / "in", n=2), _bad_bag(tmp_path / "in")]
    code, out, err = run_cli(
        "bag-extract", *map(str, bags), "--image-topic", TOPICS["image_topic"],
        "--pose-topic", TOPICS["pose_topic"], "--keep-going", "--workers", "2",
        "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 3, out + err
    assert "1 recording FAILED" in out and "broken.bag" in out
    ds = read_dataset(tmp_path / "ds")
    assert sorted(ds.frames["sequence"].unique()) == ["run0", "run1"]
    failed = ds.card.provenance[-1].summary["failed"]
    assert [f["sequence"] for f in failed] == ["broken"]
    assert "broken.bag" in failed[0]["input"] and failed[0]["error"]


def test_every_recording_failing_is_an_error(tmp_path: Path) -> None:
    bad = _bad_bag(tmp_path / "in")
    with pytest.raises(Exception, match="every recording failed"):
        extract([bad], tmp_path / "ds", **TOPICS, batch=BatchOptions(keep_going=True))
    assert not (tmp_path / "ds").exists()
    assert not work_path((tmp_path / "ds").resolve()).exists()


# ----------------------------------------------------------------------------- resume


def test_finished_parts_are_kept_after_a_failure_and_reused_by_resume(tmp_path: Path) -> None:
    good = _bags(tmp_path / "in", n=3)
    bad = _bad_bag(tmp_path / "in")
    out = tmp_path / "ds"
    with pytest.raises(BagError):
        extract([*good, bad], out, **TOPICS)
    work = work_path(out.resolve())
    assert work.is_dir() and not out.exists()  # kept for --resume, not the output
    bad.unlink()
    make_bag(tmp_path / "in", fmt="ros1", seed=9, name="broken", n_images=8)  # repaired
    rep = extract([*good, bad], out, **TOPICS, batch=BatchOptions(resume=True))
    assert rep.reused == 3 and len(rep.sequences) == 4
    assert not work.exists()
    fresh = tmp_path / "fresh"
    extract([*good, bad], fresh, **TOPICS)
    assert read_dataset(out).frames.equals(read_dataset(fresh).frames)


def test_a_run_without_resume_sweeps_the_work_folder(tmp_path: Path) -> None:
    good = _bags(tmp_path / "in", n=2)
    out = tmp_path / "ds"
    with pytest.raises(BagError):
        extract([*good, _bad_bag(tmp_path / "in")], out, **TOPICS)
    assert work_path(out.resolve()).is_dir()
    rep = extract(good, out, **TOPICS)
    assert rep.reused == 0 and not work_path(out.resolve()).exists()


def test_resume_redoes_a_part_whose_input_or_file_changed(tmp_path: Path) -> None:
    good = _bags(tmp_path / "in", n=3)
    out = tmp_path / "ds"
    with pytest.raises(BagError):
        extract([*good, _bad_bag(tmp_path / "in")], out, **TOPICS)
    work = work_path(out.resolve())
    part = next((work / "frames").glob("part-run1*.parquet"))
    part.write_bytes(part.read_bytes()[:-10])  # damaged
    shutil.rmtree(good[2])  # run2 (a ROS2 bag folder) re-recorded
    make_bag(tmp_path / "in", fmt="sqlite3", seed=42, name="run2", n_images=7)
    rep = extract(good, out, **TOPICS, batch=BatchOptions(resume=True))
    assert rep.reused == 1  # run0 only
    assert read_dataset(out).frames.groupby("sequence").size()["run2"] <= 7


def test_resume_after_sigkill_finishes_without_redoing_finished_parts(tmp_path: Path) -> None:
    bags = _bags(tmp_path / "in", n=6, size=(320, 240))
    out = tmp_path / "ds"
    args = [
        sys.executable, "-m", "labeltools", "bag-extract", *map(str, bags),
        "--image-topic", TOPICS["image_topic"], "--pose-topic", TOPICS["pose_topic"],
        "--layout", "parts", "-o", str(out),
    ]  # fmt: skip
    env = {**os.environ, "LABELTOOLS_PROGRESS": "none"}
    proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    done = work_path(out.resolve()) / ".parts"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and proc.poll() is None:
        if done.is_dir() and len(list(done.glob("*.json"))) >= 2:
            break
        time.sleep(0.005)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    finished = len(list(done.glob("*.json")))
    assert finished >= 2 and not out.exists()
    code, stdout, stderr = run_cli(*args[3:], "--resume")
    assert code == 0, stdout + stderr
    assert f"{finished} recordings reused" in stdout
    fresh = tmp_path / "fresh"
    code, _, _ = run_cli(*args[3:-2], "-o", str(fresh))
    assert code == 0
    assert _files(out) == _files(fresh)


# ----------------------------------------------------------------------------- shards


def test_shards_merged_equal_the_unsharded_run(tmp_path: Path) -> None:
    bags = _bags(tmp_path / "in", n=5)
    base = ["--image-topic", TOPICS["image_topic"], "--pose-topic", TOPICS["pose_topic"]]
    glob = str(tmp_path / "in" / "run*")
    outs = []
    for i in (1, 2, 3):
        out = tmp_path / f"shard{i}"
        code, stdout, stderr = run_cli(
            "bag-extract", glob, *base, "--shard", f"{i}/3", "--layout", "parts", "-o", str(out)
        )
        assert code == 0, stdout + stderr
        outs.append(str(out))
    seqs = [set(read_dataset(o).frames["sequence"]) for o in outs]
    assert sum(len(s) for s in seqs) == 5 and set.union(*seqs) == {f"run{i}" for i in range(5)}
    code, stdout, stderr = run_cli("merge", *outs, "--layout", "parts", "-o", str(tmp_path / "m"))
    assert code == 0, stdout + stderr
    code, _, _ = run_cli(
        "bag-extract", *map(str, bags), *base, "--layout", "parts", "-o", str(tmp_path / "all")
    )
    assert code == 0
    merged = _files(tmp_path / "m")
    whole = _files(tmp_path / "all")
    assert {k: v for k, v in merged.items() if k.startswith("images/")} == {
        k: v for k, v in whole.items() if k.startswith("images/")
    }
    a = read_dataset(tmp_path / "m").frames.sort_values("frame_id", ignore_index=True)
    b = read_dataset(tmp_path / "all").frames.sort_values("frame_id", ignore_index=True)
    assert a.equals(b)


def test_a_shard_with_no_recording_is_refused(tmp_path: Path) -> None:
    bags = _bags(tmp_path / "in", n=2)
    code, _, err = run_cli(
        "bag-extract", *map(str, bags), "--image-topic", "/x", "--pose-topic", "/y",
        "--shard", "3/3", "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 2 and "shard 3/3 holds no recording" in err


# ----------------------------------------------------------------------------- manifest


def test_manifest_rows_give_sequence_names_and_topics(tmp_path: Path) -> None:
    a = make_bag(tmp_path / "in", fmt="ros1", seed=1, name="a", n_images=9)
    b = make_bag(tmp_path / "in", fmt="mcap", seed=2, name="b", n_images=9, image_topic="/cam2")
    manifest = tmp_path / "runs.csv"
    manifest.write_text(
        "# two robots\npath,sequence,image_topic\n"
        f"in/{a.path.name},alpha,\nin/{b.path.name},beta,/cam2\n",
        encoding="utf-8",
    )
    code, stdout, stderr = run_cli(
        "bag-extract", "--manifest", str(manifest), "--image-topic", TOPICS["image_topic"],
        "--pose-topic", TOPICS["pose_topic"], "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 0, stdout + stderr
    ds = read_dataset(tmp_path / "ds")
    assert list(ds.frames["sequence"].unique()) == ["alpha", "beta"]
    bags = ds.card.extra["bags"]
    assert bags["beta"]["image_topic"] == "/cam2" and bags["alpha"]["image_topic"] != "/cam2"


def test_a_manifest_without_topics_needs_the_flags(tmp_path: Path) -> None:
    a = make_bag(tmp_path / "in", name="a")
    manifest = tmp_path / "runs.csv"
    manifest.write_text(f"path\n{a.path}\n", encoding="utf-8")
    code, _, err = run_cli("bag-extract", "--manifest", str(manifest), "-o", str(tmp_path / "d"))
    assert code == 2 and "--image-topic is needed" in err and "runs.csv" in err


def test_card_records_the_layout_and_not_the_executor(tmp_path: Path) -> None:
    bags = _bags(tmp_path / "in", n=2)
    extract(bags, tmp_path / "ds", **TOPICS, batch=BatchOptions(
        parallel=ParallelOptions(workers=2), layout="parts"))  # fmt: skip
    card = json.loads((tmp_path / "ds" / "dataset.json").read_text())
    params = card["provenance"][-1]["parameters"]
    assert params["layout"] == "parts" and "workers" not in params


def test_progress_counts_recordings_on_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("LABELTOOLS_PROGRESS", "plain")
    monkeypatch.setenv("LABELTOOLS_PROGRESS_INTERVAL", "0")
    bags = _bags(tmp_path / "in", n=3)
    code, out, err = run_cli(
        "bag-extract", *map(str, bags), "--image-topic", TOPICS["image_topic"],
        "--pose-topic", TOPICS["pose_topic"], "--workers", "2", "-o", str(tmp_path / "ds"),
    )  # fmt: skip
    assert code == 0, out + err
    lines = [ln for ln in err.splitlines() if ln.startswith("extracting images:")]
    assert any("3/3 recordings" in ln for ln in lines), err
    assert any("1/3 recordings" in ln for ln in lines), err
