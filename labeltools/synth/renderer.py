"""The overhead renderer: markers warped with the homography of their plane, supersampled.

Each marker's bit pattern (``cv2.aruco.generateImageMarker``) is warped with the
homography of its plane (the robot marker's plane is z = robot height) at ``supersample``
x resolution, with a source resolution matched so bilinear edges tile, then box-filtered
down, so every pixel gets its ink coverage; with distortion the undistorted render is
remapped through the exact inverse of the radial model. Sensor effects follow: mild blur,
a per-frame lighting gain (flicker) and Gaussian noise.

Per frame only the robot's region is painted, over backgrounds built once.
``OverheadRenderer.render`` gets there by cheaper steps (:class:`FastPaint`, worker
threads) that give byte for byte the frames of ``_render_reference``, the straightforward
path kept beside it: ``tests/test_synth_render_speed.py`` holds them together and
``benchmarks/bench_synth.py`` times one against the other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, TypeAlias

import numpy as np

from labeltools._typing import FloatArray, UInt8Array
from labeltools.arena import AnchorSpec, ArenaSpec, marker_corners
from labeltools.errors import ParameterError
from labeltools.synth.paint import (
    BASE_COLOR,
    BLUR_SIGMA,
    FLICKER,
    INK_LEVEL,
    NOISE_SIGMA,
    NOSE_COLOR,
    PAPER_LEVEL,
    PLATE_COLOR,
    FastPaint,
    MarkerSource,
    Paint,
    Rect,
    Scratch,
    Undistort,
    anchor_supersample,
    apply_h,
    homogeneous,
    src_to_plane,
)
from labeltools.synth.scene import (
    ROBOT_NOSE,
    ROBOT_PLATE,
    SynthCamera,
    arena_size,
    marker_pose,
    printed_side,
)

if TYPE_CHECKING:
    from concurrent.futures import Executor

_World: TypeAlias = tuple[FloatArray, FloatArray, FloatArray, float, float, float]

__all__ = [
    "BLUR_SIGMA",
    "FLICKER",
    "INK_LEVEL",
    "NOISE_SIGMA",
    "PAPER_LEVEL",
    "OverheadRenderer",
    "anchor_supersample",
]


@dataclass(frozen=True)
class _Background:
    canvas: UInt8Array
    """Undistorted render (the output itself without distortion)."""
    sharp: UInt8Array
    """Output-geometry image before blur."""
    blurred: UInt8Array
    work: UInt8Array
    """Scratch copy of ``canvas`` (restored after each frame)."""


def _restore(bg: _Background, crect: Rect) -> None:
    """Put the canvas back into ``bg.work`` over ``crect`` (after painting there)."""
    bg.work[crect.y0 : crect.y1, crect.x0 : crect.x1] = bg.canvas[
        crect.y0 : crect.y1, crect.x0 : crect.x1
    ]


def _gain_and_noise(
    img: UInt8Array, gain: float, noise: UInt8Array, *, out: UInt8Array | None = None
) -> UInt8Array:
    """``img * gain + noise - 64``, rounded and saturated: the sensor of every frame."""
    import cv2

    res = cv2.addWeighted(img, gain, noise, 1.0, -64.0, dst=out, dtype=cv2.CV_8U)
    return np.asarray(res, dtype=np.uint8)


@dataclass(frozen=True, eq=False)
class _RobotShape:
    """The robot in canvas pixels: its box, plate top, foot, nose and marker homography."""

    rect: Rect
    top: FloatArray
    bottom: FloatArray
    nose: FloatArray
    marker: FloatArray
    """Marker source pixels -> canvas pixels (3x3)."""


@dataclass(frozen=True, eq=False)
class _Region:
    """Pixels ``[y0:y1, x0:x1]`` of a frame before gain and noise (the robot's region)."""

    x0: int
    y0: int
    x1: int
    y1: int
    pixels: UInt8Array


class OverheadRenderer:
    """Renders overhead frames of an arena, with the robot at any pose.

    Static parts (floor, anchors, occlusion patch, distortion maps, noise bank) are built
    once; each :meth:`render` only paints the robot's region, so a frame costs a few
    milliseconds plus full-frame gain and noise.
    """

    def __init__(
        self,
        arena: ArenaSpec,
        camera: SynthCamera,
        *,
        rng: np.random.Generator,
        supersample: int = 4,
        noise_sigma: float = NOISE_SIGMA,
        blur_sigma: float = BLUR_SIGMA,
        flicker: float = FLICKER,
        occluded_anchor: int | None = None,
    ) -> None:
        if supersample < 1:
            raise ParameterError(f"supersample must be >= 1, got {supersample}")
        self.arena, self.camera, self.supersample = arena, camera, supersample
        self.width = int(camera.spec.image_width or 0)
        self.height = int(camera.spec.image_height or 0)
        k1, k2 = camera.distortion
        self._undist = Undistort(camera) if (k1 or k2) else None
        if self._undist is not None:
            kc, csize = self._undist.camera_matrix, self._undist.size
        else:
            kc, csize = camera.spec.camera_matrix, (self.width, self.height)
        self._kc, self._csize = kc, csize
        self._proj = kc @ np.column_stack([camera.rotation, camera.translation])
        self._blur_sigma = blur_sigma
        self._blur_r = max(1, math.ceil(3 * blur_sigma)) if blur_sigma > 0 else 0
        self._robot_src = MarkerSource(arena.dictionary, arena.robot.id)

        canvas = self._floor(rng)
        static_s = anchor_supersample(supersample)
        for a in arena.anchors:
            src = MarkerSource(arena.dictionary, a.id)
            self._paint_marker(canvas, src, (a.x, a.y, a.yaw), size=a.size, z=0.0, s=static_s)
        self._bg = {False: self._background(canvas)}
        self.occluded_anchor = occluded_anchor
        if occluded_anchor is not None:
            anchor = arena.anchor(occluded_anchor)
            if anchor is None:
                raise ParameterError(f"occluded_anchor {occluded_anchor} is not an anchor id")
            occ = canvas.copy()
            self._paint_patch(occ, anchor, static_s)
            self._bg[True] = self._background(occ)

        self._noise_pad = 32
        shape = (3, self.height + self._noise_pad, self.width + self._noise_pad, 3)
        noise = rng.standard_normal(shape, dtype=np.float32) * noise_sigma
        # Stored offset by +64 as uint8 so gain and noise are one cv2.addWeighted.
        self._noise = (np.clip(np.round(noise), -64, 64) + 64).astype(np.uint8)
        self._flicker = (
            flicker,
            float(rng.uniform(0.3, 1.2)),
            float(rng.uniform(0, 2 * math.pi)),
        )
        self._pool: Executor | None = None
        self._pool_pid = 0
        self._scratch = Scratch()
        self._robot_plane = camera.plane_homography(arena.robot.height, kc)
        self._last_region: tuple[tuple[bool, float, float, float], _Region | None] | None = None

    # -- static parts

    def _floor(self, rng: np.random.Generator) -> UInt8Array:
        import cv2

        cw, ch = self._csize
        w, h = arena_size(self.arena)
        # World rectangle the canvas sees: back-project its border onto z = 0.
        us = np.linspace(0, cw - 1, 33)
        vs = np.linspace(0, ch - 1, 33)
        border = np.concatenate(
            [
                np.column_stack([us, np.zeros_like(us)]),
                np.column_stack([us, np.full_like(us, ch - 1)]),
                np.column_stack([np.zeros_like(vs), vs]),
                np.column_stack([np.full_like(vs, cw - 1), vs]),
            ]
        )
        h_floor = self.camera.plane_homography(0.0, self._kc)
        world = apply_h(np.asarray(np.linalg.inv(h_floor), dtype=np.float64), border)
        pad = 2000.0
        wx0 = max(-pad, float(world[:, 0].min()) - 50)
        wx1 = min(w + pad, float(world[:, 0].max()) + 50)
        wy0 = max(-pad, float(world[:, 1].min()) - 50)
        wy1 = min(h + pad, float(world[:, 1].max()) + 50)
        res = 2.0
        tw, th = math.ceil((wx1 - wx0) / res), math.ceil((wy1 - wy0) / res)
        gx = wx0 + (np.arange(tw) + 0.5) * res
        gy = wy0 + (np.arange(th) + 0.5) * res
        xx, yy = np.meshgrid(gx, gy)

        def lowfreq(cell: float) -> FloatArray:
            coarse = rng.standard_normal((th // int(cell / res) + 2, tw // int(cell / res) + 2))
            return np.asarray(
                cv2.resize(coarse.astype(np.float32), (tw, th), interpolation=cv2.INTER_CUBIC),
                dtype=np.float64,
            )

        tex = np.empty((th, tw, 3), dtype=np.float64)
        tex[:] = (66.0, 72.0, 78.0)
        tex += 7.0 * lowfreq(300.0)[..., None]
        rim = 30.0
        in_rim = (xx > -rim) & (xx < w + rim) & (yy > -rim) & (yy < h + rim)
        tex[in_rim] = (58.0, 104.0, 148.0)
        inside = (xx >= 0) & (xx <= w) & (yy >= 0) & (yy <= h)
        mat = np.array([182.0, 188.0, 192.0]) + 5.0 * lowfreq(150.0)[..., None]
        tex[inside] = mat[inside]
        tape = 19.0
        lines = [
            (w * 0.25, h / 2 - tape / 2, w * 0.75, h / 2 + tape / 2),
            (w * 0.22 - tape / 2, h * 0.3, w * 0.22 + tape / 2, h * 0.7),
            (w * 0.78 - tape / 2, h * 0.3, w * 0.78 + tape / 2, h * 0.7),
        ]
        for x0, y0, x1, y1 in lines:
            tex[(xx >= x0) & (xx <= x1) & (yy >= y0) & (yy <= y1)] = (38.0, 38.0, 40.0)
        tex += rng.normal(0.0, 2.5, (th, tw, 1))
        texture = np.clip(np.round(tex), 0, 255).astype(np.uint8)
        tex_to_world = np.array(
            [[res, 0.0, wx0 + 0.5 * res], [0.0, res, wy0 + 0.5 * res], [0, 0, 1.0]]
        )
        canvas = cv2.warpPerspective(
            texture,
            h_floor @ tex_to_world,
            (cw, ch),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return np.asarray(canvas, dtype=np.uint8)

    def _paint_marker(
        self,
        canvas: UInt8Array,
        src: MarkerSource,
        pose: tuple[float, float, float],
        *,
        size: float,
        z: float,
        s: int,
        paint: Paint | None = None,
    ) -> None:
        x, y, yaw = pose
        a = src_to_plane(x, y, yaw, size=size, cells=src.cells, n_px=src.n)
        to_px = self.camera.plane_homography(z, self._kc) @ a
        if paint is None:
            n = src.n
            quad = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
            rect = Rect.around(apply_h(to_px, quad), *self._csize)
            p = Paint(canvas, rect, s)
            p.marker(src, to_px)
            p.done()
        else:
            paint.marker(src, to_px)

    def _paint_patch(self, canvas: UInt8Array, anchor: AnchorSpec, s: int) -> None:
        side = printed_side(anchor.size) * 1.45
        world = marker_corners(anchor.x + 3.0, anchor.y - 2.0, side, anchor.yaw + 0.21)
        inner = marker_corners(anchor.x + 3.0, anchor.y - 2.0, side - 8.0, anchor.yaw + 0.21)
        px = self._project_canvas(world)
        p = Paint(canvas, Rect.around(px, *self._csize), s)
        p.polygon(px, (104, 108, 110))
        p.polygon(self._project_canvas(inner), (126, 131, 134))
        p.done()

    def _background(self, canvas: UInt8Array) -> _Background:
        import cv2

        sharp: UInt8Array
        if self._undist is None:
            sharp = canvas
        else:
            sharp = np.asarray(
                cv2.remap(
                    canvas,
                    self._undist.map_x,
                    self._undist.map_y,
                    cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                ),
                dtype=np.uint8,
            )
        return _Background(canvas, sharp, self._blur(sharp), canvas.copy())

    def _blur(self, img: UInt8Array) -> UInt8Array:
        import cv2

        if self._blur_r == 0:
            return img.copy()
        k = 2 * self._blur_r + 1
        return np.asarray(cv2.GaussianBlur(img, (k, k), self._blur_sigma), dtype=np.uint8)

    def _project_canvas(self, pts: FloatArray) -> FloatArray:
        p = np.column_stack([pts, np.ones(len(pts))]) @ self._proj.T
        return np.asarray(p[:, :2] / p[:, 2:3], dtype=np.float64)

    # -- per frame

    def _robot_world(self, x: float, y: float, yaw: float) -> _World:
        """Plate top and foot outlines, nose (world x, y) and the marker pose."""
        c, s = math.cos(yaw), math.sin(yaw)
        rot = np.array([[c, -s], [s, c]])
        plate = ROBOT_PLATE @ rot.T + (x, y)
        nose = ROBOT_NOSE @ rot.T + (x, y)
        mx, my, m_yaw = marker_pose(self.arena.robot, x, y, yaw)
        return plate, 0.93 * (plate - (x, y)) + (x, y), nose, mx, my, m_yaw

    def _paint_robot(self, paint: Paint, x: float, y: float, yaw: float) -> None:
        z = self.arena.robot.height
        plate, foot, nose, mx, my, m_yaw = self._robot_world(x, y, yaw)
        top = self._project_canvas(np.column_stack([plate, np.full(len(plate), z)]))
        bottom = self._project_canvas(np.column_stack([foot, np.zeros(len(foot))]))
        if z > 0:
            paint.polygon(np.vstack([top, bottom]), BASE_COLOR, hull=True)
        paint.polygon(top, PLATE_COLOR)
        paint.polygon(self._project_canvas(np.column_stack([nose, np.full(3, z)])), NOSE_COLOR)
        self._paint_marker(
            paint.img,
            self._robot_src,
            (mx, my, m_yaw),
            size=self.arena.robot.size,
            z=z,
            s=paint.s,
            paint=paint,
        )

    def _robot_shape(self, x: float, y: float, yaw: float) -> _RobotShape:
        """What :meth:`_robot_rect` and :meth:`_paint_robot` compute, with less overhead.

        The same products of the same matrices, so the same numbers.
        """
        z = self.arena.robot.height
        plate, foot, nose, mx, my, m_yaw = self._robot_world(x, y, yaw)
        top_h, bottom_h = homogeneous(plate, z), homogeneous(foot, 0.0)
        proj_t = self._proj.T
        both = np.vstack([top_h, bottom_h]) @ proj_t
        top, bottom, tip = top_h @ proj_t, bottom_h @ proj_t, homogeneous(nose, z) @ proj_t
        src = self._robot_src
        a = src_to_plane(mx, my, m_yaw, size=self.arena.robot.size, cells=src.cells, n_px=src.n)
        return _RobotShape(
            rect=Rect.around_fast(both[:, :2] / both[:, 2:3], *self._csize, margin=2),
            top=top[:, :2] / top[:, 2:3],
            bottom=bottom[:, :2] / bottom[:, 2:3],
            nose=tip[:, :2] / tip[:, 2:3],
            marker=self._robot_plane @ a,
        )

    def _paint_robot_fast(self, paint: FastPaint, shape: _RobotShape) -> None:
        """:meth:`_paint_robot` from a :meth:`_robot_shape`."""
        if self.arena.robot.height > 0:
            paint.polygon(np.vstack([shape.top, shape.bottom]), BASE_COLOR, hull=True)
        paint.polygon(shape.top, PLATE_COLOR)
        paint.polygon(shape.nose, NOSE_COLOR)
        paint.marker(self._robot_src, shape.marker)

    def _robot_rect(self, x: float, y: float, yaw: float) -> Rect:
        z = self.arena.robot.height
        plate, foot, *_ = self._robot_world(x, y, yaw)
        pts = np.vstack(
            [
                np.column_stack([plate, np.full(len(plate), z)]),
                np.column_stack([foot, np.zeros(len(foot))]),
            ]
        )
        return Rect.around(self._project_canvas(pts), *self._csize, margin=2)

    def render(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        rng: np.random.Generator,
        time_s: float = 0.0,
        occluded: bool = False,
    ) -> UInt8Array:
        """One BGR frame (height, width, 3) with the robot at (x, y, yaw).

        ``rng`` draws this frame's sensor noise and flicker; ``time_s`` drives the slow part
        of the flicker; ``occluded`` covers ``occluded_anchor`` with a grey patch.

        The frame is byte for byte that of :meth:`_render_reference` (the straightforward
        path, kept as the oracle of the differential tests and the baseline of
        ``benchmarks/bench_synth.py``). It gets there with cheaper steps
        (:class:`FastPaint`), the robot's region reused while the robot stands still, and
        two worker threads (OpenCV releases the GIL): one applies gain and noise to the
        background while the robot is painted, one warps its marker.
        """
        from concurrent import futures

        key = occluded and self.occluded_anchor is not None
        bg = self._bg[key]
        # No drawing below uses rng, so drawing first gives the reference's numbers.
        gain, noise = self._sensor(rng, time_s)
        pool = self._workers()
        whole = pool.submit(_gain_and_noise, bg.blurred, gain, noise)
        try:
            region = self._robot_region(key, x, y, yaw, pool)
        finally:
            futures.wait([whole])
        out = whole.result()
        if region is not None:
            # Gain and noise are per pixel (and OpenCV's vector and scalar paths agree), so
            # the robot's region can be redone on its own over the background's result.
            where = np.s_[region.y0 : region.y1, region.x0 : region.x1]
            _gain_and_noise(region.pixels, gain, noise[where], out=out[where])
        return out

    def _workers(self) -> Executor:
        """Two worker threads, started on first use (again in a forked child, which does
        not inherit the parent's threads)."""
        import os
        from concurrent.futures import ThreadPoolExecutor

        if self._pool is None or self._pool_pid != os.getpid():
            self._pool = ThreadPoolExecutor(2, thread_name_prefix="labeltools-render")
            self._pool_pid = os.getpid()
        return self._pool

    def _sensor(self, rng: np.random.Generator, time_s: float) -> tuple[float, UInt8Array]:
        """This frame's lighting gain and noise window (+64), drawn as the reference does."""
        amp, freq, phase = self._flicker
        gain = (
            1.0
            + amp * math.sin(2 * math.pi * freq * time_s + phase)
            + float(rng.normal(0.0, amp / 3))
        )
        bank = int(rng.integers(len(self._noise)))
        dx, dy = (int(v) for v in rng.integers(0, self._noise_pad + 1, 2))
        return gain, self._noise[bank, dy : dy + self.height, dx : dx + self.width]

    def _robot_region(
        self, key: bool, x: float, y: float, yaw: float, pool: Executor | None
    ) -> _Region | None:
        """The blurred robot region of the frame (before gain and noise), or None if none.

        The last one is kept: a robot standing still (about a tenth of a session's frames)
        costs no painting.
        """
        pose = (key, x, y, yaw)
        if self._last_region is not None and self._last_region[0] == pose:
            return self._last_region[1]
        region = self._paint_robot_region(self._bg[key], x, y, yaw, pool)
        self._last_region = (pose, region)
        return region

    def _paint_robot_region(
        self, bg: _Background, x: float, y: float, yaw: float, pool: Executor | None
    ) -> _Region | None:
        """The robot part of :meth:`_render_reference`, through :class:`FastPaint`."""
        w, h, r = self.width, self.height, self._blur_r
        shape = self._robot_shape(x, y, yaw)
        crect = shape.rect
        if crect.empty:
            return None
        if self._undist is None:
            e = crect.grow(2 * r, w, h)
            sharp = bg.sharp[e.y0 : e.y1, e.x0 : e.x1].copy()
            whole = Rect(0, 0, e.x1 - e.x0, e.y1 - e.y0)
            paint = FastPaint(
                sharp,
                whole,
                self.supersample,
                origin=(e.x0, e.y0),
                pool=pool,
                scratch=self._scratch,
            )
            self._paint_robot_fast(paint, shape)
            paint.done()
        else:
            try:
                paint = FastPaint(
                    bg.work, crect, self.supersample, pool=pool, scratch=self._scratch
                )
                self._paint_robot_fast(paint, shape)
                paint.done()
                e, sharp = self._through_lens(bg.work, crect)
            finally:
                _restore(bg, crect)
        return None if e.empty else self._blurred_region(sharp, e)

    def _through_lens(self, work: UInt8Array, crect: Rect) -> tuple[Rect, UInt8Array]:
        """The output pixels that canvas ``crect`` of ``work`` reaches, grown by the blur's
        reach, and their sharp values (``work`` remapped through the lens)."""
        import cv2

        assert self._undist is not None
        e = self._distorted_rect(crect).grow(2 * self._blur_r, self.width, self.height)
        sharp = cv2.remap(
            work,
            self._undist.map_x[e.y0 : e.y1, e.x0 : e.x1],
            self._undist.map_y[e.y0 : e.y1, e.x0 : e.x1],
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        return e, np.asarray(sharp, dtype=np.uint8)

    def _blurred_region(self, sharp: UInt8Array, e: Rect) -> _Region:
        """``sharp`` (output pixels ``e``) blurred, less the border the blur cannot reach
        from inside ``e`` (none at the image's edges)."""
        w, h, r = self.width, self.height, self._blur_r
        blurred = self._blur(sharp)
        ix0 = e.x0 + (r if e.x0 > 0 else 0)
        iy0 = e.y0 + (r if e.y0 > 0 else 0)
        ix1 = e.x1 - (r if e.x1 < w else 0)
        iy1 = e.y1 - (r if e.y1 < h else 0)
        pixels = blurred[iy0 - e.y0 : iy1 - e.y0, ix0 - e.x0 : ix1 - e.x0]
        return _Region(ix0, iy0, ix1, iy1, pixels)

    def _render_reference(
        self,
        x: float,
        y: float,
        yaw: float,
        *,
        rng: np.random.Generator,
        time_s: float = 0.0,
        occluded: bool = False,
    ) -> UInt8Array:
        """:meth:`render` the straightforward way: the specification of its bytes.

        Slow (every step at full cost, the whole frame copied); the differential tests
        and ``benchmarks/bench_synth.py`` compare :meth:`render` with it.
        """
        import cv2

        bg = self._bg[occluded and self.occluded_anchor is not None]
        w, h, r = self.width, self.height, self._blur_r
        crect = self._robot_rect(x, y, yaw)
        frame = bg.blurred.copy()
        if not crect.empty:
            if self._undist is None:
                e = crect.grow(2 * r, w, h)
                sharp = bg.sharp[e.y0 : e.y1, e.x0 : e.x1].copy()
                whole = Rect(0, 0, e.x1 - e.x0, e.y1 - e.y0)
                paint = Paint(sharp, whole, self.supersample, origin=(e.x0, e.y0))
                self._paint_robot(paint, x, y, yaw)
                paint.done()
            else:
                paint = Paint(bg.work, crect, self.supersample)
                self._paint_robot(paint, x, y, yaw)
                paint.done()
                e, sharp = self._through_lens(bg.work, crect)
                _restore(bg, crect)
            if not e.empty:
                reg = self._blurred_region(sharp, e)
                frame[reg.y0 : reg.y1, reg.x0 : reg.x1] = reg.pixels
        amp, freq, phase = self._flicker
        gain = (
            1.0
            + amp * math.sin(2 * math.pi * freq * time_s + phase)
            + float(rng.normal(0.0, amp / 3))
        )
        bank = int(rng.integers(len(self._noise)))
        dx, dy = (int(v) for v in rng.integers(0, self._noise_pad + 1, 2))
        noise = self._noise[bank, dy : dy + h, dx : dx + w]
        out = cv2.addWeighted(frame, gain, noise, 1.0, -64.0, dtype=cv2.CV_8U)
        return np.asarray(out, dtype=np.uint8)

    def _distorted_rect(self, crect: Rect) -> Rect:
        assert self._undist is not None
        n = 24
        tx = np.linspace(crect.x0 - 0.5, crect.x1 - 0.5, n)
        ty = np.linspace(crect.y0 - 0.5, crect.y1 - 0.5, n)
        border = np.concatenate(
            [
                np.column_stack([tx, np.full(n, ty[0])]),
                np.column_stack([tx, np.full(n, ty[-1])]),
                np.column_stack([np.full(n, tx[0]), ty]),
                np.column_stack([np.full(n, tx[-1]), ty]),
            ]
        )
        return Rect.around(self._undist.distort_canvas_points(border), self.width, self.height, 3)
