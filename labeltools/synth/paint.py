"""Painting primitives of the overhead renderer: marker bitmaps, homographies, rectangles,
the straightforward painter and its faster twin (:class:`FastPaint`), scratch buffers and
the inverse lens model. :mod:`labeltools.synth.renderer` composes them into frames; the
tests hold the fast pieces to the plain ones.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from labeltools._typing import FloatArray, UInt8Array
from labeltools.errors import ParameterError
from labeltools.synth.scene import QUIET_CELLS, SynthCamera

if TYPE_CHECKING:
    from concurrent.futures import Executor, Future

__all__ = ["BLUR_SIGMA", "FLICKER", "INK_LEVEL", "NOISE_SIGMA", "PAPER_LEVEL", "anchor_supersample"]

#: Colours (BGR) of the robot's base (its shadowed sides), top plate and heading nose.
BASE_COLOR = (46, 48, 54)
PLATE_COLOR = (150, 92, 38)
NOSE_COLOR = (40, 200, 235)
#: Grey levels of printed ink and paper before lighting gain and noise.
INK_LEVEL = 28
PAPER_LEVEL = 232
#: Sensor effects of :class:`OverheadRenderer` by default: noise (grey levels), blur (px),
#: and the relative amplitude of the lighting flicker.
NOISE_SIGMA = 2.0
BLUR_SIGMA = 0.6
FLICKER = 0.03


def anchor_supersample(supersample: int) -> int:
    """Supersampling of the static anchors: ``supersample``, at least 8 (rendered once)."""
    return max(supersample, 8)


class MarkerSource:
    """A marker's cells (one pixel per cell, white quiet zone) and upsampled copies."""

    def __init__(self, dictionary: str, marker_id: int) -> None:
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
        self.cells = float(int(d.markerSize) + 2)
        """Cells across the black square (marker bits + border)."""
        bits = cv2.aruco.generateImageMarker(d, marker_id, int(self.cells), borderBits=1)
        grey = np.where(bits > 127, PAPER_LEVEL, INK_LEVEL).astype(np.uint8)
        grey = np.pad(grey, QUIET_CELLS, constant_values=PAPER_LEVEL)
        self.n = int(grey.shape[0])
        """Source pixels (cells) across, quiet zone included."""
        ring = np.concatenate([grey[0], grey[-1], grey[:, 0], grey[:, -1]])
        self.border = int(ring[0]) if np.all(ring == ring[0]) else None
        """Grey level of the outer ring of cells if it is uniform (the quiet zone)."""
        self._grey = grey
        self._cache: dict[int, UInt8Array] = {}
        n = self.n
        self.quad = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
        """Outline of the source (pixel edges), corner order of ``marker_corners``."""

    def upsampled(self, k: int) -> UInt8Array:
        """The marker (BGR) with ``k`` x ``k`` pixels per cell."""
        if k not in self._cache:
            up = self.upsampled_grey(k)
            self._cache[k] = np.ascontiguousarray(np.repeat(up[..., None], 3, axis=2))
        return self._cache[k]

    def upsampled_grey(self, k: int) -> UInt8Array:
        """One channel of :meth:`upsampled` (all three are the same grey)."""
        if -k not in self._cache:
            up = np.repeat(np.repeat(self._grey, k, axis=0), k, axis=1)
            self._cache[-k] = np.ascontiguousarray(up)
        return self._cache[-k]


def src_to_plane(
    x: float, y: float, yaw: float, *, size: float, cells: float, n_px: int
) -> FloatArray:
    """Affine map from marker-source pixel coordinates to world plane (x, y, 1).

    Source pixel centres are integers; the black square spans source coordinates
    [QUIET_CELLS - 0.5, QUIET_CELLS + cells - 0.5]; source rows run toward marker -y.
    """
    c = size / cells
    mid = (n_px - 1) / 2.0
    local = np.array([[c, 0.0, -c * mid], [0.0, -c, c * mid], [0.0, 0.0, 1.0]])
    cs, sn = math.cos(yaw), math.sin(yaw)
    world = np.array([[cs, -sn, x], [sn, cs, y], [0.0, 0.0, 1.0]])
    return np.asarray(world @ local, dtype=np.float64)


def _to_hi(x0: int, y0: int, s: int) -> FloatArray:
    """Map low-resolution pixel coordinates to those of an ``s`` x supersampled ROI at (x0, y0)."""
    return np.array([[s, 0.0, s * (0.5 - x0) - 0.5], [0.0, s, s * (0.5 - y0) - 0.5], [0, 0, 1.0]])


def apply_h(h: FloatArray, pts: FloatArray) -> FloatArray:
    p = np.column_stack([pts, np.ones(len(pts))]) @ h.T
    return np.asarray(p[:, :2] / p[:, 2:3], dtype=np.float64)


def homogeneous(pts: FloatArray, *extra: float) -> FloatArray:
    """``np.column_stack([pts, np.full(n, e) for e in extra, np.ones(n)])``, built directly."""
    n, d = pts.shape
    out = np.empty((n, d + len(extra) + 1))
    out[:, :d] = pts
    for i, e in enumerate(extra):
        out[:, d + i] = e
    out[:, -1] = 1.0
    return out


def _apply_h_fast(h: FloatArray, pts: FloatArray) -> FloatArray:
    """:func:`apply_h` with less overhead (the same product, so the same numbers)."""
    p = homogeneous(pts) @ h.T
    return np.asarray(p[:, :2] / p[:, 2:3], dtype=np.float64)


@dataclass(frozen=True)
class Rect:
    x0: int
    y0: int
    x1: int
    y1: int

    def grow(self, m: int, w: int, h: int) -> Rect:
        return Rect(
            max(0, self.x0 - m), max(0, self.y0 - m), min(w, self.x1 + m), min(h, self.y1 + m)
        )

    @property
    def empty(self) -> bool:
        return self.x1 <= self.x0 or self.y1 <= self.y0

    @classmethod
    def around(cls, pts: FloatArray, w: int, h: int, margin: int = 2) -> Rect:
        return cls(
            max(0, math.floor(float(pts[:, 0].min())) - margin),
            max(0, math.floor(float(pts[:, 1].min())) - margin),
            min(w, math.ceil(float(pts[:, 0].max())) + margin + 1),
            min(h, math.ceil(float(pts[:, 1].max())) + margin + 1),
        )

    @classmethod
    def around_fast(cls, pts: FloatArray, w: int, h: int, margin: int = 2) -> Rect:
        """:meth:`around` by two reductions instead of four."""
        (x0, y0), (x1, y1) = pts.min(axis=0).tolist(), pts.max(axis=0).tolist()
        return cls(
            max(0, math.floor(x0) - margin),
            max(0, math.floor(y0) - margin),
            min(w, math.ceil(x1) + margin + 1),
            min(h, math.ceil(y1) + margin + 1),
        )


def _fill(cv2: Any, img: UInt8Array, pts: FloatArray, color: tuple[int, int, int]) -> None:
    cv2.fillPoly(img, [np.round(pts * 16).astype(np.int32)], color, lineType=cv2.LINE_8, shift=4)


class Paint:
    """Paint into ``rect`` of ``img`` at ``s`` x resolution, then box-filter it down.

    Drawing calls take image coordinates; ``img[0, 0]`` is pixel ``origin`` of the image
    (for painting into a crop).
    """

    def __init__(
        self, img: UInt8Array, rect: Rect, s: int, *, origin: tuple[int, int] = (0, 0)
    ) -> None:
        import cv2

        self.img, self.rect, self.s = img, rect, s
        roi = img[rect.y0 : rect.y1, rect.x0 : rect.x1]
        # Exact pixel replication, so an untouched block averages back to itself.
        self.hi: UInt8Array = np.asarray(
            cv2.resize(roi, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST_EXACT),
            dtype=np.uint8,
        )
        self.to_hi = _to_hi(rect.x0 + origin[0], rect.y0 + origin[1], s)

    def polygon(
        self, pts_px: FloatArray, color: tuple[int, int, int], *, hull: bool = False
    ) -> None:
        import cv2

        p = apply_h(self.to_hi, pts_px)
        if hull:
            p = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        _fill(cv2, self.hi, p, color)

    def marker(self, src: MarkerSource, cell_to_px: FloatArray) -> None:
        """Draw ``src`` mapped by ``cell_to_px`` (cell coordinates -> image pixels, 3x3).

        The cells are upsampled so one source pixel is about one ROI pixel and warped
        bilinearly: each cell edge becomes a one-pixel ramp centred exactly on the true
        edge, and the ramps of neighbouring ROI pixels tile, so the box filter in
        :meth:`done` gives each pixel its area coverage (no staircase bias along nearly
        axis-aligned edges). The outer edge of the (uniformly white) quiet zone is a
        supersampled polygon.
        """
        import cv2

        n = src.n
        m = self.to_hi @ cell_to_px
        quad = np.array([[-0.5, -0.5], [n - 0.5, -0.5], [n - 0.5, n - 0.5], [-0.5, n - 0.5]])
        corners = apply_h(m, quad)
        box = Rect.around(corners, self.hi.shape[1], self.hi.shape[0], margin=2)
        if box.empty:
            return
        side = float(np.mean(np.linalg.norm(corners - np.roll(corners, 1, axis=0), axis=1)))
        k = max(1, round(side / n))
        # source pixel (u, v) of the k-upsampled marker -> cell coordinates
        up = np.array([[1 / k, 0.0, 0.5 / k - 0.5], [0.0, 1 / k, 0.5 / k - 0.5], [0, 0, 1.0]])
        shift = np.array([[1.0, 0.0, -box.x0], [0.0, 1.0, -box.y0], [0.0, 0.0, 1.0]])
        size = (box.x1 - box.x0, box.y1 - box.y0)
        warped = cv2.warpPerspective(
            src.upsampled(k),
            shift @ m @ up,
            size,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )
        mask = np.zeros((size[1], size[0]), dtype=np.uint8)
        _fill(cv2, mask, corners - (box.x0, box.y0), (255, 255, 255))
        sub = np.ascontiguousarray(self.hi[box.y0 : box.y1, box.x0 : box.x1])
        cv2.copyTo(warped, mask, sub)
        self.hi[box.y0 : box.y1, box.x0 : box.x1] = sub

    def done(self) -> None:
        import cv2

        r = self.rect
        self.img[r.y0 : r.y1, r.x0 : r.x1] = cv2.resize(
            self.hi, (r.x1 - r.x0, r.y1 - r.y0), interpolation=cv2.INTER_AREA
        )


class Scratch:
    """Named scratch arrays reused frame after frame.

    Big short-lived temporaries are mapped fresh by malloc and page-faulted in every frame;
    views of one growing buffer per name are not.
    """

    def __init__(self) -> None:
        self._bufs: dict[str, UInt8Array] = {}

    def get(self, name: str, shape: tuple[int, ...]) -> UInt8Array:
        """A C-contiguous uint8 array of ``shape`` (contents undefined)."""
        n = math.prod(shape)
        buf = self._bufs.get(name)
        if buf is None or buf.size < n:
            buf = self._bufs[name] = np.empty(n, dtype=np.uint8)
        return buf[:n].reshape(shape)


def _warp_grey(
    src: UInt8Array,
    h: FloatArray,
    size: tuple[int, int],
    border: int | None,
    out: UInt8Array | None = None,
) -> UInt8Array:
    """Bilinear ``cv2.warpPerspective`` of a one-channel marker, edge replicated.

    ``border``, when the source's outer ring is uniformly that level, is used as a constant
    border instead: it feeds the interpolation the same samples as replicating the edge,
    and OpenCV's constant-border warp is several times faster.
    """
    import cv2

    if border is None:
        res = cv2.warpPerspective(
            src, h, size, dst=out, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
        )
    else:
        res = cv2.warpPerspective(
            src,
            h,
            size,
            dst=out,
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=border,
        )
    return np.asarray(res, dtype=np.uint8)


def _upsample(roi: UInt8Array, s: int, scratch: Scratch | None = None) -> UInt8Array:
    """``cv2.resize(roi, None, fx=s, fy=s, interpolation=cv2.INTER_NEAREST_EXACT)``, faster.

    At an integer scale both axes replicate pixels, so the rows are resized alone
    (a quarter of the work at ``s = 4``) and repeated by a plain copy.
    """
    import cv2

    h, w = roi.shape[:2]
    if s == 1:
        return roi.copy()
    scratch = scratch or Scratch()
    rows = scratch.get("rows", (h, w * s, 3))
    cv2.resize(roi, (w * s, h), dst=rows, interpolation=cv2.INTER_NEAREST_EXACT)
    hi = scratch.get("hi", (h, s, w * s, 3))
    hi[:] = rows[:, None]
    return hi.reshape(h * s, w * s, 3)


class FastPaint:
    """:class:`Paint` (same calls, same bytes) by cheaper steps.

    Drawing calls are recorded and run by :meth:`done`, in order, so the marker warp
    (submitted to ``pool`` as soon as :meth:`marker` is called) runs while the main
    thread upsamples and fills the polygons. The upsampling resizes rows only
    (:func:`_upsample`); the marker, the same grey in all three channels, is warped as one
    channel and copied through its mask straight into the supersampled image; the box
    filter writes into ``img`` in place. ``tests/test_synth_render_speed.py`` checks the
    bytes against :class:`Paint`.
    """

    def __init__(
        self,
        img: UInt8Array,
        rect: Rect,
        s: int,
        *,
        origin: tuple[int, int] = (0, 0),
        pool: Executor | None = None,
        scratch: Scratch | None = None,
    ) -> None:
        self.img, self.rect, self.s = img, rect, s
        self.to_hi = _to_hi(rect.x0 + origin[0], rect.y0 + origin[1], s)
        self._hi_size = ((rect.x1 - rect.x0) * s, (rect.y1 - rect.y0) * s)
        self._pool = pool
        self._scratch = scratch or Scratch()
        self._steps: list[_Fill | _Stamp] = []

    def polygon(
        self, pts_px: FloatArray, color: tuple[int, int, int], *, hull: bool = False
    ) -> None:
        import cv2

        p = _apply_h_fast(self.to_hi, pts_px)
        if hull:
            p = cv2.convexHull(p.astype(np.float32)).reshape(-1, 2).astype(np.float64)
        self._steps.append(_Fill(np.round(p * 16).astype(np.int32), color))

    def marker(self, src: MarkerSource, cell_to_px: FloatArray) -> None:
        import cv2

        n = src.n
        m = self.to_hi @ cell_to_px
        corners = _apply_h_fast(m, src.quad)
        box = Rect.around_fast(corners, *self._hi_size, margin=2)
        if box.empty:
            return
        side = float(np.mean(np.linalg.norm(corners - corners[[3, 0, 1, 2]], axis=1)))
        k = max(1, round(side / n))
        up = np.array([[1 / k, 0.0, 0.5 / k - 0.5], [0.0, 1 / k, 0.5 / k - 0.5], [0, 0, 1.0]])
        shift = np.array([[1.0, 0.0, -box.x0], [0.0, 1.0, -box.y0], [0.0, 0.0, 1.0]])
        size = (box.x1 - box.x0, box.y1 - box.y0)
        # Scratch per step: a second marker must not overwrite the first one's buffers.
        tag = str(len(self._steps))
        out = self._scratch.get("warp" + tag, (size[1], size[0]))
        args = (src.upsampled_grey(k), shift @ m @ up, size, src.border, out)
        grey: Future[UInt8Array] | UInt8Array = (
            _warp_grey(*args) if self._pool is None else self._pool.submit(_warp_grey, *args)
        )
        mask = self._scratch.get("mask" + tag, (size[1], size[0]))
        mask.fill(0)
        _fill(cv2, mask, corners - (box.x0, box.y0), (255, 255, 255))
        self._steps.append(_Stamp(box, grey, mask))

    def done(self) -> None:
        from concurrent.futures import Future

        import cv2

        r, s = self.rect, self.s
        # Only the blocks the drawing can reach are supersampled: the others come back
        # from the box filter as they were. Shifting fixed-point vertices and the marker
        # box by whole blocks moves what fillPoly and copyTo write by exactly as much.
        win = self._window()
        if win.empty:
            return
        dx, dy = win.x0 * s, win.y0 * s
        low = self.img[r.y0 + win.y0 : r.y0 + win.y1, r.x0 + win.x0 : r.x0 + win.x1]
        hi = _upsample(low, s, self._scratch)
        for step in self._steps:
            if isinstance(step, _Fill):
                pts = step.pts - np.array([dx * 16, dy * 16], dtype=np.int32)
                cv2.fillPoly(hi, [pts], step.color, lineType=cv2.LINE_8, shift=4)
            else:
                b = step.box
                grey = step.grey.result() if isinstance(step.grey, Future) else step.grey
                bgr = self._scratch.get("bgr", (*grey.shape, 3))
                cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR, dst=bgr)
                # A view of hi: OpenCV writes through it.
                cv2.copyTo(bgr, step.mask, hi[b.y0 - dy : b.y1 - dy, b.x0 - dx : b.x1 - dx])
        cv2.resize(hi, (win.x1 - win.x0, win.y1 - win.y0), dst=low, interpolation=cv2.INTER_AREA)

    def _window(self) -> Rect:
        """Blocks (low-resolution pixels of ``rect``) that hold every recorded step.

        The box of the vertices a pixel wider (fillPoly fills pixel centres inside the
        edges) and of the marker boxes, in whole blocks, plus one.
        """
        w, h, s = self.rect.x1 - self.rect.x0, self.rect.y1 - self.rect.y0, self.s
        corners = [
            st.pts // 16 if isinstance(st, _Fill) else np.array([[st.box.x0, st.box.y0]])
            for st in self._steps
        ] + [np.array([[st.box.x1, st.box.y1]]) for st in self._steps if isinstance(st, _Stamp)]
        if not corners:
            return Rect(0, 0, 0, 0)
        allc = np.concatenate(corners)
        (x0, y0), (x1, y1) = allc.min(axis=0) - 1, allc.max(axis=0) + 2
        return Rect(
            max(0, int(x0) // s - 1),
            max(0, int(y0) // s - 1),
            min(w, -(-int(x1) // s) + 1),
            min(h, -(-int(y1) // s) + 1),
        )


@dataclass(frozen=True, eq=False)
class _Fill:
    """A recorded polygon fill of :class:`FastPaint` (fixed point, 4 fractional bits)."""

    pts: npt.NDArray[np.int32]
    color: tuple[int, int, int]


@dataclass(frozen=True, eq=False)
class _Stamp:
    """A recorded marker of :class:`FastPaint`: its warp (or the job computing it)."""

    box: Rect
    grey: Future[UInt8Array] | UInt8Array
    mask: UInt8Array


class Undistort:
    """Exact inverse of the radial model: output pixel -> undistorted canvas coordinates."""

    def __init__(self, camera: SynthCamera) -> None:
        k = camera.spec.camera_matrix
        k1, k2 = camera.distortion
        w, h = int(camera.spec.image_width or 0), int(camera.spec.image_height or 0)
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        xd, yd = (u - cx) / fx, (v - cy) / fy
        rd = np.hypot(xd, yd)
        ru = rd.copy()
        for _ in range(30):
            r2 = ru * ru
            g = ru * (1 + k1 * r2 + k2 * r2 * r2) - rd
            ru -= g / (1 + 3 * k1 * r2 + 5 * k2 * r2 * r2)
        r2 = ru * ru
        slope = 1 + 3 * k1 * r2 + 5 * k2 * r2 * r2
        resid = np.abs(ru * (1 + k1 * r2 + k2 * r2 * r2) - rd)
        if np.any(slope <= 0.05) or float(resid.max()) > 1e-12:
            raise ParameterError(f"distortion (k1={k1}, k2={k2}) is not invertible over the image")
        scale = np.where(rd > 0, ru / np.where(rd > 0, rd, 1.0), 1.0)
        ux, uy = fx * xd * scale + cx, fy * yd * scale + cy
        ox = max(0, math.ceil(-float(ux.min()))) + 4
        oy = max(0, math.ceil(-float(uy.min()))) + 4
        self.size = (math.ceil(float(ux.max())) + ox + 5, math.ceil(float(uy.max())) + oy + 5)
        self.camera_matrix = k.copy()
        self.camera_matrix[0, 2] += ox
        self.camera_matrix[1, 2] += oy
        self.map_x = (ux + ox).astype(np.float32)
        self.map_y = (uy + oy).astype(np.float32)
        self._k, self._kc, self._d = k, self.camera_matrix, (k1, k2)

    def distort_canvas_points(self, pts: FloatArray) -> FloatArray:
        """Canvas (undistorted) pixel coordinates -> output (distorted) pixel coordinates."""
        kc, k = self._kc, self._k
        k1, k2 = self._d
        xn, yn = (pts[:, 0] - kc[0, 2]) / kc[0, 0], (pts[:, 1] - kc[1, 2]) / kc[1, 1]
        r2 = xn * xn + yn * yn
        f = 1 + k1 * r2 + k2 * r2 * r2
        return np.column_stack([k[0, 0] * xn * f + k[0, 2], k[1, 1] * yn * f + k[1, 2]])
