"""The fast overhead renderer gives the reference renderer's bytes.

``OverheadRenderer.render`` takes cheaper steps than ``_render_reference`` (the robot's
region kept while it stands still, row-only upsampling, a one-channel marker warp with a
constant border, supersampling only where the robot is drawn, gain and noise on worker
threads). These tests hold every step, and whole frames, to the reference's bytes. Speed
is measured by ``benchmarks/bench_synth.py``, never asserted here.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import labeltools.synth as synth
from labeltools.synth import paint as P
from labeltools.synth import renderer as R


def _renderer(
    *, width: int = 1280, height: int = 720, distort: bool = False, supersample: int = 4
) -> synth.OverheadRenderer:
    arena = synth.default_arena()
    cam = synth.place_camera(
        arena,
        image_width=width,
        image_height=height,
        distortion=synth.DEFAULT_DISTORTION if distort else None,
    )
    return synth.OverheadRenderer(
        arena, cam, rng=np.random.default_rng(11), supersample=supersample, occluded_anchor=1
    )


def _same_frame(ren: synth.OverheadRenderer, x: float, y: float, yaw: float, **kw: Any) -> None:
    """render() and _render_reference() agree byte for byte and draw the same numbers."""
    seed = kw.pop("seed", 0)
    a_rng, b_rng = np.random.default_rng(seed), np.random.default_rng(seed)
    a = ren.render(x, y, yaw, rng=a_rng, **kw)
    b = ren._render_reference(x, y, yaw, rng=b_rng, **kw)
    assert a.dtype == b.dtype == np.uint8 and a.shape == b.shape == (ren.height, ren.width, 3)
    diff = np.argwhere(np.any(a != b, axis=2))
    assert len(diff) == 0, f"pose {(x, y, yaw)}: {len(diff)} pixels differ, first {diff[:3]}"
    assert a_rng.bit_generator.state == b_rng.bit_generator.state


@pytest.fixture(scope="module")
def full() -> synth.OverheadRenderer:
    return _renderer()


@pytest.fixture(scope="module")
def distorted() -> synth.OverheadRenderer:
    return _renderer(width=640, height=480, distort=True)


# ----------------------------------------------------------------------------- frames


@given(
    x=st.floats(-250.0, 1450.0),
    y=st.floats(-250.0, 1150.0),
    yaw=st.floats(-math.pi, math.pi),
    occluded=st.booleans(),
    time_s=st.floats(0.0, 200.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_render_is_the_reference_at_any_pose(
    full: synth.OverheadRenderer,
    x: float,
    y: float,
    yaw: float,
    occluded: bool,
    time_s: float,
    seed: int,
) -> None:
    """Anywhere: on the table, half off the image, beyond it."""
    _same_frame(full, x, y, yaw, occluded=occluded, time_s=time_s, seed=seed)


@given(
    x=st.floats(-150.0, 1350.0),
    y=st.floats(-150.0, 1050.0),
    yaw=st.floats(-math.pi, math.pi),
    occluded=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_distorted_render_is_the_reference(
    distorted: synth.OverheadRenderer, x: float, y: float, yaw: float, occluded: bool, seed: int
) -> None:
    _same_frame(distorted, x, y, yaw, occluded=occluded, seed=seed)


@pytest.mark.parametrize(
    ("width", "height", "distort", "supersample"),
    [(161, 121, False, 3), (320, 240, True, 1), (200, 150, False, 2), (243, 181, True, 5)],
)
def test_other_sizes_and_supersampling_are_the_reference(
    width: int, height: int, distort: bool, supersample: int
) -> None:
    """Odd image widths (vector tails), every supersampling branch, both geometries."""
    ren = _renderer(width=width, height=height, distort=distort, supersample=supersample)
    rng = np.random.default_rng(3)
    poses = [(600.0, 450.0, 0.3), (-40.0, 30.0, 2.0), (1190.0, 880.0, -1.0)]
    poses += [tuple(v) for v in rng.uniform((0, 0, -3), (1200, 900, 3), (6, 3))]
    for i, (x, y, yaw) in enumerate(poses):
        _same_frame(ren, float(x), float(y), float(yaw), occluded=i % 2 == 1, seed=i)


def test_a_driven_session_is_the_reference_frame_by_frame() -> None:
    """A real drive (stops included, so the kept region is reused), both clocks alike."""
    ren = _renderer(width=640, height=480)
    n = 90
    traj = synth.make_trajectory(np.random.default_rng(1), n, rate_hz=30.0)
    poses = traj.pose_at(traj.sample_times(n, rate_hz=30.0))
    assert np.any(np.all(poses[1:] == poses[:-1], axis=1)), "expected the robot to stop"
    fast_rng, ref_rng = np.random.default_rng(8), np.random.default_rng(8)
    for i, (x, y, yaw) in enumerate(poses):
        t, occ = i / 30.0, 30 <= i < 50
        a = ren.render(float(x), float(y), float(yaw), rng=fast_rng, time_s=t, occluded=occ)
        b = ren._render_reference(
            float(x), float(y), float(yaw), rng=ref_rng, time_s=t, occluded=occ
        )
        np.testing.assert_array_equal(a, b, err_msg=f"frame {i}")


def test_standing_still_reuses_the_region_and_keeps_noise_fresh(
    full: synth.OverheadRenderer,
) -> None:
    a = full.render(500.0, 400.0, 1.0, rng=np.random.default_rng(1))
    b = full.render(500.0, 400.0, 1.0, rng=np.random.default_rng(2))
    assert full._last_region is not None and full._last_region[0] == (False, 500.0, 400.0, 1.0)
    assert np.mean(a != b) > 0.3  # new noise every frame
    _same_frame(full, 500.0, 400.0, 1.0, seed=2)
    _same_frame(full, 500.0, 400.0, 1.0, occluded=True, seed=2)  # other background


def test_frames_are_independent_arrays(full: synth.OverheadRenderer) -> None:
    a = full.render(500.0, 400.0, 1.0, rng=np.random.default_rng(1))
    keep = a.copy()
    full.render(700.0, 300.0, -1.0, rng=np.random.default_rng(2))
    np.testing.assert_array_equal(a, keep)


def test_a_forked_child_renders_with_its_own_workers(full: synth.OverheadRenderer) -> None:
    """Worker threads do not survive fork; the child must start its own, not wait forever."""
    import multiprocessing

    full.render(400.0, 300.0, 0.5, rng=np.random.default_rng(0))  # parent's workers run
    want = full._render_reference(400.0, 300.0, 0.5, rng=np.random.default_rng(0)).tobytes()
    ctx = multiprocessing.get_context("fork")
    recv, send = ctx.Pipe(duplex=False)

    def child() -> None:
        send.send(full.render(400.0, 300.0, 0.5, rng=np.random.default_rng(0)).tobytes())

    proc = ctx.Process(target=child)
    proc.start()
    got = recv.recv() if recv.poll(60) else None
    proc.join(10)
    if proc.is_alive():
        proc.kill()
    assert got == want


# ----------------------------------------------------------------------------- steps


@pytest.mark.parametrize("s", [1, 2, 3, 4, 5, 8])
def test_upsample_is_nearest_exact(s: int) -> None:
    img = np.random.default_rng(s).integers(0, 256, (37, 53, 3), dtype=np.uint8)
    want = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST_EXACT)
    np.testing.assert_array_equal(P._upsample(img, s), want)


def test_constant_border_warp_is_the_replicated_one() -> None:
    """Around the quiet zone (a uniform paper ring) both borders give the same bytes."""
    src = P.MarkerSource("DICT_4X4_50", 7)
    assert src.border == P.PAPER_LEVEL
    rng = np.random.default_rng(0)
    for _ in range(80):
        k = int(rng.integers(8, 50))
        grey = src.upsampled_grey(k)
        th, sc = rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 1.25)
        h = np.array(
            [
                [sc * math.cos(th), -sc * math.sin(th), rng.uniform(-40, 40)],
                [sc * math.sin(th), sc * math.cos(th), rng.uniform(-40, 40)],
                [rng.uniform(-3e-4, 3e-4), rng.uniform(-3e-4, 3e-4), 1.0],
            ]
        )
        size = (int(rng.integers(50, 500)), int(rng.integers(50, 500)))
        want = P._warp_grey(grey, h, size, None)
        np.testing.assert_array_equal(P._warp_grey(grey, h, size, src.border), want)
        bgr = cv2.warpPerspective(
            src.upsampled(k), h, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
        for c in range(3):
            np.testing.assert_array_equal(bgr[..., c], want)


@pytest.mark.parametrize("pool", [False, True])
@pytest.mark.parametrize("s", [1, 3, 4, 6])
def test_fast_paint_is_paint(s: int, pool: bool) -> None:
    """Polygons and markers anywhere, also cut by the region's edges."""
    from concurrent.futures import ThreadPoolExecutor

    rng = np.random.default_rng(s)
    src = P.MarkerSource("DICT_4X4_50", 3)
    workers = ThreadPoolExecutor(1) if pool else None
    try:
        for trial in range(25):
            img = rng.integers(0, 256, (90, 120, 3), dtype=np.uint8)
            rect = P.Rect(
                int(rng.integers(0, 20)), int(rng.integers(0, 20)), 120, int(rng.integers(60, 90))
            )
            origin = (int(rng.integers(-50, 50)), int(rng.integers(-50, 50)))
            ref_img, fast_img = img.copy(), img.copy()
            ref = P.Paint(ref_img, rect, s, origin=origin)
            fast = P.FastPaint(fast_img, rect, s, origin=origin, pool=workers)
            centre = rng.uniform((0, 0), (130, 100)) + origin
            pts = centre + rng.uniform(-40, 40, (int(rng.integers(3, 9)), 2))
            cx, cy = (float(v) for v in centre)
            a = P.src_to_plane(cx, cy, trial * 0.4, size=40.0, cells=src.cells, n_px=src.n)
            for paint in (ref, fast):
                paint.polygon(pts, (10, 200, 30), hull=True)
                paint.polygon(pts[:3] * 0.9 + centre * 0.1, (250, 5, 99))
                paint.marker(src, a)
            ref.done()
            fast.done()
            np.testing.assert_array_equal(fast_img, ref_img, err_msg=f"trial {trial}")
    finally:
        if workers is not None:
            workers.shutdown()


def test_gain_and_noise_do_not_depend_on_the_slice() -> None:
    """What redoing the robot's region alone relies on: OpenCV's vector and scalar code
    give every (pixel, noise) pair the same value, whatever slice it comes in."""
    a, n = np.meshgrid(np.arange(256, dtype=np.uint8), np.arange(129, dtype=np.uint8))
    a, n = a.reshape(1, -1), n.reshape(1, -1)
    rng = np.random.default_rng(0)
    for gain in rng.normal(1.0, 0.03, 30):
        whole = R._gain_and_noise(a, float(gain), n)
        start = 0
        for length in rng.integers(1, 40, 200):
            part = np.s_[:, start : start + length]
            np.testing.assert_array_equal(
                R._gain_and_noise(a[part], float(gain), n[part]), whole[part]
            )
            start += int(length)
