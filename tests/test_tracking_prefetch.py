"""Decoding ahead in a thread (``TrackConfig.prefetch``) changes nothing but the speed.

The serial path (``prefetch=0``) is the reference: the same poses table column by
column, the same report, the same frames in the same order, the same errors with the
same messages, and no reader thread left behind after an error, Ctrl-C or an early exit.
"""

from __future__ import annotations

import dataclasses
import functools
import gc
import json
import threading
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from labeltools.errors import InputError, ParameterError
from labeltools.synth import SessionInfo
from labeltools.tracking import TrackConfig, TrackReport, track_video
from labeltools.tracking.frames import iter_frames, read_ahead
from tests.factories.sessions import make_session
from tests.test_tracking_render import Session
from tests.test_tracking_render import make_session as make_frames_session

CFG = TrackConfig(calib_frames=15)
READER = "labeltools-frames"


def _readers() -> set[threading.Thread]:
    return {t for t in threading.enumerate() if t.name == READER}


def _assert_readers_stop(before: set[threading.Thread]) -> None:
    """Reader threads started since ``before`` end (joined with a timeout, never a hang)."""
    for t in _readers() - before:
        t.join(timeout=10.0)
        assert not t.is_alive(), "the frame reader thread did not stop"


@pytest.fixture(scope="module")
def video_session(tmp_path_factory: pytest.TempPathFactory) -> SessionInfo:
    """The simulator's session: an mp4v video (decoded as its luma plane) and a times CSV."""
    return make_session(tmp_path_factory.mktemp("prefetch"), n_frames=60, seed=3)


@pytest.fixture(scope="module")
def frames_session(tmp_path_factory: pytest.TempPathFactory) -> Session:
    """A directory of PNG frames named by ns, robot hidden for a few frames."""
    return make_frames_session(
        tmp_path_factory.mktemp("prefetch_dir"),
        n_frames=30,
        seed=5,
        hide_robot=frozenset({7, 8, 20}),
    )


def _report_fields(report: TrackReport) -> str:
    """The report as JSON text (exact floats, NaN included), without its run time."""
    d = report.to_json()
    del d["elapsed_s"]
    return json.dumps(d, sort_keys=True)


def _assert_same_run(
    a: tuple[pd.DataFrame, TrackReport], b: tuple[pd.DataFrame, TrackReport]
) -> None:
    (pa, ra), (pb, rb) = a, b
    assert list(pa.columns) == list(pb.columns)
    for col in pa.columns:  # every column, bit for bit (NaN where NaN)
        pd.testing.assert_series_equal(pa[col], pb[col], check_exact=True, obj=col)
        va, vb = pa[col].to_numpy(), pb[col].to_numpy()
        if va.dtype.kind == "f":
            assert va.tobytes() == vb.tobytes(), col
    assert pa.attrs == pb.attrs
    assert _report_fields(ra) == _report_fields(rb)


@pytest.mark.parametrize("prefetch", [1, 3])
def test_video_poses_equal_the_serial_path(video_session: SessionInfo, prefetch: int) -> None:
    s = video_session
    runs = [
        track_video(
            s.video,
            s.arena_file,
            camera=s.camera_file,
            times=s.times,
            config=dataclasses.replace(CFG, prefetch=p),
        )
        for p in (0, prefetch)
    ]
    poses = runs[0][0]
    assert len(poses) == 60 and (poses["status"] == "tracked").sum() > 40
    _assert_same_run(runs[0], runs[1])


def test_image_dir_poses_equal_the_serial_path(frames_session: Session) -> None:
    s = frames_session
    serial, ahead = (
        track_video(
            s.frames,
            s.arena_path,
            camera=s.camera_path,
            config=dataclasses.replace(CFG, prefetch=p),
        )
        for p in (0, 2)
    )
    assert (serial[0]["status"] != "tracked").any()  # the hidden frames are in the test
    _assert_same_run(serial, ahead)


def test_default_decodes_ahead() -> None:
    assert TrackConfig().prefetch > 0


@pytest.mark.parametrize("bad", [-1, 65, 1.5, True, None])
def test_prefetch_is_validated(bad: object) -> None:
    with pytest.raises(ParameterError, match="prefetch="):
        TrackConfig(prefetch=bad)  # type: ignore[arg-type]


@pytest.mark.parametrize("grey", [False, True])
def test_frames_come_in_the_same_order_with_the_same_pixels(
    video_session: SessionInfo, grey: bool
) -> None:
    def read(prefetch: int) -> list[tuple[int, int, bytes, tuple[int, ...]]]:
        return [
            (i, ts, img.tobytes(), img.shape)
            for i, ts, img in iter_frames(video_session.video, grey=grey, prefetch=prefetch)
        ]

    serial = read(0)
    assert [i for i, *_ in serial] == list(range(60))
    for depth in (1, 2, 4):
        assert read(depth) == serial


# ----------------------------------------------------------------------------- errors


def _outcome(path: Path, prefetch: int, **kw: object) -> tuple[list[int], str]:
    """The frame indices yielded before the error, and its message."""
    seen: list[int] = []
    with pytest.raises(InputError) as exc:
        for i, _, _ in iter_frames(path, prefetch=prefetch, **kw):  # type: ignore[arg-type]
            seen.append(i)
    return seen, str(exc.value)


def _png_dir(d: Path, n: int) -> Path:
    d.mkdir()
    for i in range(n):
        img = np.full((24, 32), 20 * i, np.uint8)
        cv2.imwrite(str(d / f"{1000 + i}.png"), img)
    return d


def test_a_corrupt_frame_fails_the_same_way(tmp_path: Path) -> None:
    d = _png_dir(tmp_path / "frames", 6)
    data = (d / "1003.png").read_bytes()
    (d / "1003.png").write_bytes(data[:-20])  # cut before IEND
    before = _readers()
    serial = _outcome(d, 0)
    assert serial[0] == [0, 1, 2] and "(frame 3) is truncated" in serial[1]
    assert _outcome(d, 3) == serial
    _assert_readers_stop(before)


def test_a_truncated_video_fails_the_same_way(tmp_path: Path, video_session: SessionInfo) -> None:
    cut = tmp_path / "cut.mp4"
    data = video_session.video.read_bytes()
    cut.write_bytes(data[: len(data) // 2])  # an mp4 cut short has no index
    before = _readers()
    serial = _outcome(cut, 0)
    assert serial[0] == [] and "cut.mp4" in serial[1]
    assert _outcome(cut, 3) == serial
    _assert_readers_stop(before)


def test_a_short_times_file_fails_after_the_same_frames(video_session: SessionInfo) -> None:
    times = np.arange(1, 41, dtype=np.int64)  # 40 rows for 60 frames
    serial = _outcome(video_session.video, 0, times=times)
    assert serial[0] == list(range(40)) and "has 40 rows but video" in serial[1]
    assert _outcome(video_session.video, 2, times=times) == serial


def test_errors_of_the_source_are_re_raised_in_order() -> None:
    boom = RuntimeError("frame 3 is corrupt")

    def source() -> Iterator[tuple[int, int, np.ndarray]]:
        for i in range(3):
            yield i, i, np.zeros((2, 2), np.uint8)
        raise boom

    before = _readers()
    got: list[int] = []
    with pytest.raises(RuntimeError) as exc:
        for i, _, _ in read_ahead(source(), depth=2):
            got.append(i)
    assert exc.value is boom and got == [0, 1, 2]
    _assert_readers_stop(before)


# ----------------------------------------------------------------------------- stopping


def test_ctrl_c_during_tracking_stops_the_reader(video_session: SessionInfo) -> None:
    s = video_session
    calls = []

    def progress(n: int) -> None:
        calls.append(n)
        raise KeyboardInterrupt

    before = _readers()
    with pytest.raises(KeyboardInterrupt):
        track_video(
            s.video,
            s.arena_file,
            camera=s.camera_file,
            times=s.times,
            config=CFG,
            progress=progress,
        )
    assert calls == [10]
    _assert_readers_stop(before)


def test_an_error_in_the_tracker_stops_the_reader(video_session: SessionInfo) -> None:
    s = video_session

    def progress(n: int) -> None:
        raise ValueError("stop here")

    before = _readers()
    with pytest.raises(ValueError, match="stop here"):
        track_video(s.video, s.arena_file, times=s.times, config=CFG, progress=progress)
    _assert_readers_stop(before)


def test_early_exit_stops_the_reader(video_session: SessionInfo) -> None:
    before = _readers()
    frames = iter_frames(video_session.video, prefetch=2)
    for i, _, _ in frames:
        if i == 1:
            break
    frames.close()
    _assert_readers_stop(before)
    # An abandoned generator is closed when it is collected.
    frames = iter_frames(video_session.video, prefetch=2)
    next(frames)
    del frames
    gc.collect()
    _assert_readers_stop(before)


def test_memory_is_bounded_by_the_queue() -> None:
    made = 0
    depth = 2

    def source() -> Iterator[tuple[int, int, np.ndarray]]:
        nonlocal made
        for i in range(1000):
            made += 1
            yield i, i, np.zeros((2, 2), np.uint8)

    before = _readers()
    frames = read_ahead(source(), depth=depth)
    next(frames)
    # The reader fills the queue and waits: at most depth in the queue, one waiting to
    # go in, one handed out. Waiting longer can only let it make more, never fewer.
    for t in _readers() - before:
        t.join(timeout=0.5)
    assert made <= depth + 2
    frames.close()
    _assert_readers_stop(before)


@pytest.mark.parametrize("prefetch", [0, 2])
def test_the_reader_thread_runs_only_when_asked(video_session: SessionInfo, prefetch: int) -> None:
    s = video_session
    before = _readers()
    during: list[int] = []

    def progress(n: int) -> None:
        during.append(len(_readers() - before))

    cfg = dataclasses.replace(CFG, prefetch=prefetch)
    track_video(s.video, s.arena_file, times=s.times, config=cfg, progress=progress)
    # At frame 10 of 60 the reader, at most 2 frames ahead, is still decoding.
    assert during[0] == (1 if prefetch else 0) and max(during) <= 1
    _assert_readers_stop(before)


@pytest.mark.parametrize("threads", [1, 3])
def test_decoding_threads_do_not_change_the_frames(
    video_session: SessionInfo, threads: int
) -> None:
    """FFmpeg's thread count (``decode_threads``) changes only the speed."""
    want = [(i, t, f.copy()) for i, t, f in iter_frames(video_session.video, prefetch=0)]
    got = list(iter_frames(video_session.video, prefetch=0, decode_threads=threads))
    assert [(i, t) for i, t, _ in got] == [(i, t) for i, t, _ in want]
    for (_, _, a), (_, _, b) in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("threads", [1, 2, 4])
def test_tracking_detects_on_half_of_opencvs_threads(
    video_session: SessionInfo, threads: int
) -> None:
    """While the frames are tracked OpenCV has the half that FFmpeg's decoder does not
    take (at least one thread each); its own setting is back afterwards, and the poses
    are those of any thread count."""
    s = video_session
    track = functools.partial(
        track_video, s.video, s.arena_file, camera=s.camera_file, times=s.times, config=CFG
    )
    seen: list[int] = []
    before = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        poses, _ = track(progress=lambda _n: seen.append(cv2.getNumThreads()))
        assert seen and set(seen) == {max(1, threads - threads // 2)}
        assert cv2.getNumThreads() == threads
    finally:
        cv2.setNumThreads(before)
    pd.testing.assert_frame_equal(poses, track()[0])
