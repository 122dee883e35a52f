"""The overlapped session path writes the serial path's bytes, and its faster steps agree.

``render_session`` encodes the video on a thread while the next frames render and writes
the tables and onboard images on another; the trajectory is drawn through a cheaper
``_Region.clear`` and ``_advance``. These tests hold each to the path it replaced: the
files of a session, byte for byte, the trajectory's arrays bit for bit, and every answer
of the clearance test. Speed is measured by ``benchmarks/bench_synth.py``.
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import labeltools.synth as synth
from labeltools.synth import session as S
from labeltools.synth import trajectory as T
from labeltools.synth.scene import ARENA_HEIGHT, ARENA_WIDTH, keep_out


def _digest(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _serial(out: Path, spec: synth.SessionSpec) -> None:
    S._render(out, spec, overwrite=False, progress=None, overlap=False)


@pytest.mark.parametrize(
    "spec",
    [
        synth.SessionSpec(seed=4, n_frames=40, width=320, height=240),
        synth.SessionSpec(seed=9, n_frames=31, width=256, height=192, distort=True, occlude=False),
    ],
    ids=["plain", "distorted"],
)
def test_overlapped_session_is_the_serial_session_byte_for_byte(
    tmp_path: Path, spec: synth.SessionSpec, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Video, times, truth, onboard images and session.json: the same files, same bytes,
    as every step in turn with the reference trajectory (the path before the overlap)."""
    counted: list[int] = []
    info = synth.render_session(tmp_path / "now", spec, progress=counted.append)
    with monkeypatch.context() as m:
        m.setattr(T._Region, "clear", T._Region._clear_reference)
        m.setattr(T, "_advance", T._advance_reference)
        _serial(tmp_path / "before", spec)
    now, before = _digest(tmp_path / "now"), _digest(tmp_path / "before")
    assert sorted(now) == sorted(before)
    assert len(now) == 9 + info.n_onboard  # eight files, the marker, the images
    assert [k for k in now if now[k] != before[k]] == []
    assert sum(counted) == spec.n_frames and set(counted) == {1}


def test_a_different_frame_changes_the_video_bytes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The comparison above can fail: one frame's noise redrawn changes the video."""
    spec = synth.SessionSpec(seed=4, n_frames=12, width=160, height=120)
    _serial(tmp_path / "a", spec)
    saved = synth.OverheadRenderer.render
    calls = [0]

    def render(self: synth.OverheadRenderer, *args: Any, **kw: Any) -> np.ndarray:
        calls[0] += 1
        if calls[0] == 6:
            kw["rng"] = np.random.default_rng(123)
        return saved(self, *args, **kw)

    monkeypatch.setattr(synth.OverheadRenderer, "render", render)
    synth.render_session(tmp_path / "b", spec)
    a, b = _digest(tmp_path / "a"), _digest(tmp_path / "b")
    assert a[S.VIDEO] != b[S.VIDEO]
    assert a[S.TRUTH] == b[S.TRUTH]


class _FailingWriter:
    """A ``cv2.VideoWriter`` stand-in whose ``fail``-th write raises."""

    def __init__(self, fail: int) -> None:
        self.fail, self.frames = fail, 0

    def write(self, img: np.ndarray) -> None:
        self.frames += 1
        if self.frames == self.fail:
            raise OSError("disk full")


def test_encoder_hands_the_writers_error_to_the_rendering_thread() -> None:
    writer = _FailingWriter(fail=3)
    enc = S._Encoder(writer, depth=2)
    img = np.zeros((4, 4, 3), np.uint8)
    with pytest.raises(OSError, match="disk full"):
        for _ in range(100):
            enc.write(img)
    err = enc.stop()
    assert isinstance(err, OSError)
    assert writer.frames == 3  # nothing written after the failure


def test_encoder_writes_every_frame_in_order() -> None:
    got: list[int] = []

    class Writer:
        def write(self, img: np.ndarray) -> None:
            got.append(int(img[0, 0, 0]))

    enc = S._Encoder(Writer(), depth=3)
    for i in range(50):
        enc.write(np.full((2, 2, 3), i, np.uint8))
    assert enc.stop() is None
    assert got == list(range(50))


def test_a_failed_video_write_fails_the_session_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def boom(img: np.ndarray) -> None:
        raise OSError("encoder gave up")

    real = S._Encoder.__init__

    def init(self: S._Encoder, writer: Any, *, depth: int = 4) -> None:
        real(self, writer, depth=depth)
        self._writer = type("W", (), {"write": staticmethod(boom)})()

    monkeypatch.setattr(S._Encoder, "__init__", init)
    spec = synth.SessionSpec(seed=1, n_frames=10, width=160, height=120)
    with pytest.raises(OSError, match="encoder gave up"):
        synth.render_session(tmp_path / "s", spec)
    assert not (tmp_path / "s").exists()


# ----------------------------------------------------------------------------- trajectory


def _region() -> T._Region:
    spec = synth.SessionSpec()
    arena = spec.arena()
    bounds = (140.0, 140.0, ARENA_WIDTH - 140.0, ARENA_HEIGHT - 140.0)
    return T._Region(bounds, keep_out(arena, spec.camera(arena)))


_REGION = _region()
_CURV = st.one_of(
    st.just(0.0),
    st.just(-0.0),
    st.floats(-1 / 60, 1 / 60),
    st.floats(-1e-12, 1e-12),
)


@given(
    x=st.floats(100.0, ARENA_WIDTH - 100.0),
    y=st.floats(100.0, ARENA_HEIGHT - 100.0),
    heading=st.floats(-4 * math.pi, 4 * math.pi),
    dist=st.floats(0.0, 500.0),
    curv=_CURV,
)
def test_clear_is_the_reference(
    x: float, y: float, heading: float, dist: float, curv: float
) -> None:
    r = _REGION
    assert r.clear(x, y, heading, dist, curv) == r._clear_reference(x, y, heading, dist, curv)


def test_clear_agrees_near_every_edge_and_disc() -> None:
    """Paths ending a hair inside and outside each edge and keep-out disc."""
    r = _REGION
    x0, y0, x1, y1 = r.bounds
    rng = np.random.default_rng(5)
    cases = 0
    targets = [(x0, 450.0), (x1, 450.0), (600.0, y0), (600.0, y1)]
    targets += [(a + math.sqrt(r2), b) for a, b, r2 in r.keep_out]
    for tx, ty in targets:
        for _ in range(200):
            heading = float(rng.uniform(-math.pi, math.pi))
            dist = float(rng.uniform(20.0, 300.0))
            eps = float(rng.choice([-1e-9, -1e-6, 0.0, 1e-6, 1e-9]))
            sx = tx - (dist + eps) * math.cos(heading)
            sy = ty - (dist + eps) * math.sin(heading)
            for curv in (0.0, 1e-3, -1e-3):
                got = r.clear(sx, sy, heading, dist, curv)
                assert got == r._clear_reference(sx, sy, heading, dist, curv)
                cases += 1
    assert cases > 1000


@given(
    x=st.floats(-2000.0, 2000.0),
    y=st.floats(-2000.0, 2000.0),
    th=st.floats(-10.0, 10.0),
    v=st.floats(0.0, 400.0),
    w=st.one_of(st.just(0.0), st.floats(-3.0, 3.0)),
)
def test_advance_is_the_arc_bit_for_bit(x: float, y: float, th: float, v: float, w: float) -> None:
    assert T._advance(x, y, th, v, w, 2e-3) == T._advance_reference(x, y, th, v, w, 2e-3)


@pytest.mark.parametrize("seed", [0, 3, 17])
def test_make_trajectory_is_the_reference_bit_for_bit(
    seed: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    region = _REGION
    kw: dict[str, Any] = {
        "rate_hz": 30.0,
        "bounds": region.bounds,
        "keep_out": [(a, b, math.sqrt(r2)) for a, b, r2 in region.keep_out],
    }
    fast = T.make_trajectory(np.random.default_rng(seed), 450, **kw)
    monkeypatch.setattr(T._Region, "clear", T._Region._clear_reference)
    monkeypatch.setattr(T, "_advance", T._advance_reference)
    ref = T.make_trajectory(np.random.default_rng(seed), 450, **kw)
    for name in ("x", "y", "theta", "v", "omega"):
        assert getattr(fast, name).tobytes() == getattr(ref, name).tobytes(), name


def test_frames_render_on_one_opencv_thread_while_encoding_and_the_count_comes_back(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """While the encoder thread keeps a core busy, OpenCV renders with one thread (its own
    workers would take turns with the encoder on that core); afterwards, and after a
    failure, the caller's thread count is what it was."""
    import cv2

    seen: list[int] = []
    saved = synth.OverheadRenderer.render

    def render(self: synth.OverheadRenderer, *args: Any, **kw: Any) -> np.ndarray:
        seen.append(cv2.getNumThreads())
        return saved(self, *args, **kw)

    monkeypatch.setattr(synth.OverheadRenderer, "render", render)
    before = cv2.getNumThreads()
    cv2.setNumThreads(2)
    try:
        spec = synth.SessionSpec(seed=4, n_frames=6, width=160, height=120)
        synth.render_session(tmp_path / "a", spec)
        assert seen == [1] * 6
        assert cv2.getNumThreads() == 2
        seen.clear()
        _serial(tmp_path / "b", spec)  # the serial path leaves OpenCV's threads alone
        assert seen == [2] * 6

        def broken(self: synth.OverheadRenderer, *args: Any, **kw: Any) -> np.ndarray:
            raise OSError("render failed")

        monkeypatch.setattr(synth.OverheadRenderer, "render", broken)
        with pytest.raises(OSError, match="render failed"):
            synth.render_session(tmp_path / "c", spec)
        assert cv2.getNumThreads() == 2
    finally:
        cv2.setNumThreads(before)


def test_an_interrupt_while_rendering_waits_for_the_side_writer_then_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Ctrl-C during the video: the tables and onboard images still being written on the
    side thread are waited for before the temporary folder goes, so nothing is left."""
    import time

    def slow_side(tmp: Path, *args: Any) -> None:
        time.sleep(0.5)
        (tmp / "onboard").mkdir(parents=True, exist_ok=True)  # as the onboard writer does
        (tmp / "onboard" / "late.txt").write_text("written after the interrupt")

    def interrupted(*args: Any, **kwargs: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(S, "_write_tables_and_onboard", slow_side)
    monkeypatch.setattr(S, "_write_video", interrupted)
    spec = synth.SessionSpec(seed=4, n_frames=6, width=160, height=120)
    with pytest.raises(KeyboardInterrupt):
        synth.render_session(tmp_path / "s", spec)
    assert list(tmp_path.iterdir()) == []
