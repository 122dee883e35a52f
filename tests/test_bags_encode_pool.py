"""bag-extract's encode pool and its pass-1 writes of CompressedImages kept as they are: the
output is byte-identical with and without them, errors and Ctrl-C behave as in one thread,
and the pool keeps order and bounds what is in flight."""

from __future__ import annotations

import errno
import json
import os
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from labeltools import bags
from labeltools.bags import extract
from labeltools.bags.images import DEFAULT_ENCODE_WORKERS, EncodePool, ImageFiles
from labeltools.dataset import read_dataset
from labeltools.errors import BagError, ParameterError
from tests.factories.bags import T0_NS as T0
from tests.factories.bags import SyntheticBag, make_bag


def _extract(sb: SyntheticBag, out: Path, **kw: Any) -> Any:
    return extract([sb.path], out, image_topic=sb.image_topic, pose_topic=sb.pose_topic, **kw)


def _output(root: Path) -> dict[str, bytes]:
    """Every file of a dataset folder: relative path -> bytes (``written_utc`` blanked)."""
    files = {
        p.relative_to(root).as_posix(): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }
    card = json.loads(files["dataset.json"])
    card["written_utc"] = ""  # the one thing that differs from run to run
    files["dataset.json"] = json.dumps(card, indent=2).encode()
    return files


def _leftovers(parent: Path, name: str) -> list[str]:
    return sorted(p.name for p in parent.iterdir() if name in p.name)


# ----------------------------------------------------------------------------- byte identity

CASES = [
    pytest.param("ros1", {"encodings": ("rgb8", "mono16", "bgra8", "bayer_rggb8")}, "keep",
                 id="ros1-raw-mixed-png"),
    pytest.param("mcap", {"encodings": ("rgb8",), "pad": 3}, "jpg", id="mcap-raw-padded-jpg"),
    pytest.param("sqlite3", {"encodings": ("mono8", "16UC1"), "big_endian": True}, "png",
                 id="sqlite3-raw-big-endian-png"),
    pytest.param("mcap-ros1", {"compressed": "jpeg"}, "keep", id="mcap-ros1-jpeg-kept"),
    pytest.param("ros1", {"compressed": "jpeg"}, "png", id="ros1-jpeg-to-png"),
    pytest.param("mcap", {"compressed": "png"}, "jpg", id="mcap-png-to-jpg"),
]  # fmt: skip


@pytest.mark.parametrize("fmt,images,image_format", CASES)
def test_output_is_byte_identical_with_and_without_the_pool(
    tmp_path: Path, fmt: str, images: dict[str, Any], image_format: str
) -> None:
    sb = make_bag(tmp_path / "in", fmt=fmt, n_images=23, size=(48, 32), **images)
    outputs = {}
    for workers in (1, 2, 3):
        out = tmp_path / f"workers-{workers}" / "ds"  # the card names the output: same name
        rep = _extract(sb, out, image_format=image_format, encode_workers=workers)
        assert rep.frames > 15
        outputs[workers] = _output(out)
    serial = outputs[1]
    assert sum(name.startswith("images/") for name in serial) == rep.frames
    for workers in (2, 3):
        assert outputs[workers].keys() == serial.keys()
        for name, data in serial.items():  # images, frames.parquet, dataset.json, marker
            assert outputs[workers][name] == data, f"{name} differs with {workers} workers"


def test_the_default_pool_is_what_extract_uses(tmp_path: Path) -> None:
    sb = make_bag(tmp_path / "in", n_images=12)
    _extract(sb, tmp_path / "default" / "ds")
    _extract(sb, tmp_path / "serial" / "ds", encode_workers=1)
    assert _output(tmp_path / "default" / "ds") == _output(tmp_path / "serial" / "ds")
    assert 1 <= DEFAULT_ENCODE_WORKERS <= 2
    # The worker count changes nothing in the output, so the card does not record it.
    card = json.loads((tmp_path / "default" / "ds" / "dataset.json").read_text())
    assert "encode_workers" not in json.dumps(card)


@pytest.mark.parametrize("bad", [0, -1, 65, True, 1.5, "2"])
def test_encode_workers_out_of_range_is_refused_before_reading(tmp_path: Path, bad: Any) -> None:
    with pytest.raises(ParameterError, match="encode_workers must be an integer in"):
        extract([tmp_path / "missing.bag"], tmp_path / "ds", image_topic="/c", pose_topic="/o",
                encode_workers=bad)  # fmt: skip


# ----------------------------------------------------------------------------- errors, Ctrl-C


@pytest.mark.parametrize("workers", [1, 2, 3])
def test_a_worker_error_is_the_first_bad_image_as_in_one_thread(
    tmp_path: Path, workers: int
) -> None:
    # Images 2 and 6 are damaged: only a decode notices, and decoding runs in the workers.
    sb = make_bag(tmp_path / "in", compressed="png", n_images=14, damage_images=(2, 6))
    before = os.fstat(2)
    with pytest.raises(BagError) as err:
        _extract(sb, tmp_path / "ds", image_format="jpg", encode_workers=workers)
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(f"{sb.path}: image message 3 on {sb.image_topic} (image_index 2): ")
    assert "cannot be decoded" in text and "damaged" in text
    assert _leftovers(tmp_path, "ds") == []  # nothing written, no temporary folder left
    # Workers took turns redirecting fd 2 to catch libpng's complaints: it is restored.
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)


def test_decodes_on_several_threads_each_catch_their_own_libpng_complaint() -> None:
    import cv2
    import numpy as np

    from labeltools.bags.images import encode_compressed

    rng = np.random.default_rng(0)
    png = cv2.imencode(".png", rng.integers(0, 256, (64, 64, 3), dtype=np.uint8))[1].tobytes()
    damaged = png[:60] + bytes(len(png) - 60)  # the header is fine, the data is not
    before = os.fstat(2)
    errors: list[str] = []

    def decode_many() -> None:
        for _ in range(40):
            try:
                encode_compressed(damaged, "png", "jpg", quality=90, where="image")
            except BagError as exc:
                errors.append(str(exc))

    threads = [threading.Thread(target=decode_many) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    after = os.fstat(2)
    assert (after.st_dev, after.st_ino) == (before.st_dev, before.st_ino)  # fd 2 restored
    assert len(errors) == 160
    assert len(set(errors)) == 1, set(errors)  # each names libpng's complaint, no other's


@pytest.mark.parametrize("workers", [1, 2])
def test_ctrl_c_during_extraction_leaves_nothing_behind(tmp_path: Path, workers: int) -> None:
    sb = make_bag(tmp_path / "in", n_images=30, size=(64, 48))
    seen = 0

    def progress(n: int) -> None:
        nonlocal seen
        seen += n
        if seen == 9:  # mid-way through pass 2, with encodes in flight
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _extract(sb, tmp_path / "ds", encode_workers=workers, progress=progress)
    time.sleep(0.2)  # a worker still running would write after this
    assert _leftovers(tmp_path, "ds") == []
    assert not [t for t in threading.enumerate() if t.name.startswith("labeltools-encode")]


@pytest.mark.parametrize("compressed", [None, "jpeg"])
def test_progress_counts_every_image_message_once(tmp_path: Path, compressed: str | None) -> None:
    # Poses for the middle images only.
    sb = make_bag(tmp_path / "in", n_images=17, compressed=compressed,
                  pose_range_ns=(T0 + 300_000_000, T0 + 1_000_000_000))  # fmt: skip
    counts: list[int] = []
    rep = _extract(sb, tmp_path / "ds", encode_workers=2, progress=counts.append)
    assert rep.frames < 17 and sum(counts) == 17


# ----------------------------------------------------------------------------- pass-1 writes


def _recording(real: Any, reads: list[list[str]]) -> Any:
    def messages(self: bags.Bag, topics: Any) -> Any:
        reads.append(sorted(topics))
        return real(self, topics)

    return messages


@pytest.mark.parametrize("fmt", ["ros1", "mcap", "mcap-ros1"])
def test_kept_images_are_read_once_and_unmatched_ones_deleted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, fmt: str
) -> None:
    # Poses cover images 3..9 of 14: the others are written in pass 1, then deleted.
    sb = make_bag(tmp_path / "in", fmt=fmt, compressed="jpeg", n_images=14,
                  pose_range_ns=(T0 + 300_000_000, T0 + 900_000_000))  # fmt: skip
    reads: list[list[str]] = []
    for cls in (bags.opening._RosbagsBag, bags.opening._McapBag):
        monkeypatch.setattr(cls, "messages", _recording(cls.messages, reads))
    rep = _extract(sb, tmp_path / "ds")
    assert 0 < rep.frames < 14
    assert sum(sb.image_topic in topics for topics in reads) == 1  # no second pass over it
    ds = read_dataset(tmp_path / "ds")
    on_disk = sorted(p.relative_to(ds.root).as_posix() for p in (ds.root / "images").rglob("*.*"))
    assert on_disk == sorted(ds.frames["image_path"])
    for _, row in ds.frames.iterrows():
        assert (ds.root / row["image_path"]).read_bytes() == sb.expected[row["image_index"]]
    assert (ds.frames["image_encoding"] == "compressed:jpeg").all()


def test_kept_images_written_before_a_refusal_leave_nothing_behind(tmp_path: Path) -> None:
    far = T0 + 3600 * 10**9  # poses an hour after the images: nothing pairs
    sb = make_bag(tmp_path / "in", compressed="jpeg", n_images=8,
                  pose_range_ns=(far, far + 10**9))  # fmt: skip
    with pytest.raises(BagError, match="no image on /camera/image_raw was matched"):
        _extract(sb, tmp_path / "ds")
    assert _leftovers(tmp_path, "ds") == []


def test_a_full_disk_in_pass_1_falls_back_to_writing_the_matched_images(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    sb = make_bag(tmp_path / "in", compressed="jpeg", n_images=14,
                  pose_range_ns=(T0 + 300_000_000, T0 + 900_000_000))  # fmt: skip
    _extract(sb, tmp_path / "plain" / "ds")
    real = ImageFiles.write
    calls = 0

    def full_once(self: ImageFiles, name: str, data: Any) -> str:
        nonlocal calls
        calls += 1
        if calls == 6:  # pass 1, mid-way: the unmatched images may have filled the disk
            real(self, name, bytes(data)[:10])  # a partial file, as a full disk leaves
            raise OSError(errno.ENOSPC, "No space left on device", name)
        return real(self, name, data)

    monkeypatch.setattr(ImageFiles, "write", full_once)
    counts: list[int] = []
    rep = _extract(sb, tmp_path / "full" / "ds", progress=counts.append)
    assert calls == 6 + rep.frames  # pass 2 wrote the matched ones only
    assert sum(counts) == 14
    assert _output(tmp_path / "full" / "ds") == _output(tmp_path / "plain" / "ds")


def test_a_damaged_unmatched_image_is_still_ignored(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Image 0 gets no pose; its message cannot be parsed nor deserialised: as before the
    # pass-1 writes, only a matched image's message must be readable.
    sb = make_bag(tmp_path / "in", compressed="jpeg", n_images=10,
                  pose_range_ns=(T0 + 300_000_000, T0 + 900_000_000))  # fmt: skip
    real = bags.raw.CompressedData.__call__
    seen = 0

    def first_is_damaged(self: Any, raw: bytes) -> Any:
        nonlocal seen
        seen += 1
        if seen == 1:
            raise BagError("a CompressedImage message on /camera/image_raw cannot be deserialised")
        return real(self, raw)

    monkeypatch.setattr(bags.raw.CompressedData, "__call__", first_is_damaged)
    rep = _extract(sb, tmp_path / "ds")
    assert 0 < rep.frames < 10
    ds = read_dataset(tmp_path / "ds")
    for _, row in ds.frames.iterrows():
        assert (ds.root / row["image_path"]).read_bytes() == sb.expected[row["image_index"]]


# ----------------------------------------------------------------------------- the pool


def test_pool_returns_results_in_order_with_bounded_work_in_flight() -> None:
    lock = threading.Lock()
    in_flight = 0
    most = 0

    def job(i: int) -> Any:
        def run() -> int:
            nonlocal in_flight, most
            with lock:
                in_flight += 1
                most = max(most, in_flight)
            time.sleep(0.002 * (i % 3))  # finish out of order
            with lock:
                in_flight -= 1
            return i

        return run

    got: list[int] = []
    queued_most = 0
    with EncodePool[int](3) as pool:
        for i in range(40):
            got += pool.submit(job(i))
            queued_most = max(queued_most, len(pool._pending))
        got += pool.finish()
    assert got == list(range(40))
    assert queued_most <= 6 and most <= 3


def test_pool_of_one_runs_each_job_when_given() -> None:
    ran: list[int] = []
    with EncodePool[int](1) as pool:
        assert pool.submit(lambda: ran.append(1) or 1) == [1]
        assert ran == [1] and pool.finish() == []


def test_an_earlier_job_error_wins_over_a_later_caller_error() -> None:
    def bad() -> int:
        raise BagError("image 1 is damaged")

    with pytest.raises(BagError, match="image 1 is damaged") as err, EncodePool[int](2) as pool:
        pool.submit(lambda: 0)
        pool.submit(bad)
        raise BagError("message 5 cannot be read")
    assert "message 5" in str(err.value.__cause__)


def test_a_job_error_is_not_replaced_by_a_later_job_error() -> None:
    def fail(text: str, delay: float) -> Any:
        def run() -> int:
            time.sleep(delay)
            raise BagError(text)

        return run

    with pytest.raises(BagError, match="first"), EncodePool[int](2) as pool:
        pool.submit(fail("first", 0.02))
        pool.submit(fail("second", 0.0))
        pool.finish()


def test_leaving_the_pool_waits_for_running_jobs_and_drops_queued_ones() -> None:
    started: list[int] = []
    finished: list[int] = []

    def job(i: int) -> Any:
        def run() -> int:
            started.append(i)
            time.sleep(0.05)
            finished.append(i)
            return i

        return run

    with pytest.raises(KeyboardInterrupt), EncodePool[int](2) as pool:
        for i in range(4):
            pool.submit(job(i))
        raise KeyboardInterrupt
    done = list(finished)
    assert sorted(done) == sorted(started)  # whatever started, finished before the exit
    time.sleep(0.15)
    assert finished == done  # and nothing ran after it


def test_cli_encode_workers_gives_the_same_dataset_and_refuses_zero(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from labeltools.cli import cli

    sb = make_bag(tmp_path / "in", fmt="ros1", n_images=12, size=(48, 32), encodings=("rgb8",))
    outputs = []
    for workers in ("1", "2"):
        out = tmp_path / f"w{workers}" / "ds"
        args = [str(sb.path), "--image-topic", sb.image_topic, "--pose-topic", sb.pose_topic]
        r = CliRunner().invoke(cli, ["bag-extract", *args, "--encode-workers", workers, "-o", out])
        assert r.exit_code == 0, r.output
        outputs.append(_output(out))
    assert outputs[0] == outputs[1]
    r = CliRunner().invoke(
        cli,
        ["bag-extract", str(sb.path), "--image-topic", sb.image_topic, "--pose-topic",
         sb.pose_topic, "--encode-workers", "0", "-o", str(tmp_path / "zero")],
    )  # fmt: skip
    assert r.exit_code == 2 and "--encode-workers" in r.output
    assert not (tmp_path / "zero").exists()
