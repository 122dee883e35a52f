"""ArUco marker detection (``cv2.aruco`` is also used by the arena file check, for its
dictionaries, and by the synthetic renderer, for the marker images).

Detection uses OpenCV's ``ArucoDetector`` with sub-pixel corner refinement
(``CORNER_REFINE_SUBPIX``). Two options are deliberately left off:

* ``useAruco3Detection`` downsamples the image before the contour search and silently
  drops small markers (an anchor 25 px wide in a 720p frame disappears).
* ``CORNER_REFINE_APRILTAG`` is 25-50x slower than sub-pixel refinement for no gain in
  corner accuracy on sharp frames.

Only ids the arena declares are returned: anything else is a false positive (printed
pictograms, texture) and is dropped here, before it can reach the geometry.

Searching a small region of interest (ROI) around where a marker is expected is much
cheaper than a full-frame search; :meth:`ArucoDetector.detect` takes an optional ROI and
returns corners in full-frame pixel coordinates either way.

**Edge refinement.** Sub-pixel refinement looks for a corner in a window around it; on a
marker 25-40 px wide that window also sees the edges of the bits next to the border,
which pulls a corner by up to a pixel (measured: 1.0-1.3 px on rendered 26-34 px
markers; the bias does not average out over frames, so a static anchor keeps it).
:func:`refine_edges` therefore re-fits each side as a straight line through sub-pixel
edge points (the 50 % crossing of the dark-to-bright profile across the side, which is
unbiased for any symmetric blur) and intersects the lines; corner errors drop to about
0.1 px. It falls back to the sub-pixel corners when a side has too little contrast.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from labeltools._typing import FloatArray, IntArray, UInt8Array
from labeltools.errors import ConfigError

__all__ = ["ROI", "ArucoDetector", "Detection", "marker_side_px", "refine_edges", "roi_around"]

#: Corner k's neighbours in a (4, 2) quadrilateral: the one before and the one after.
_PREV = np.array([3, 0, 1, 2])
_NEXT = np.array([1, 2, 3, 0])

ROI = tuple[int, int, int, int]
"""Region of interest ``(x0, y0, x1, y1)`` in pixels, half-open, clipped to the image."""


@dataclass(frozen=True)
class Detection:
    """One detected marker."""

    id: int
    corners: FloatArray
    """(4, 2) pixel corners (x right, y down) in OpenCV order: TL, TR, BR, BL as printed."""

    @property
    def centre(self) -> FloatArray:
        return np.asarray(self.corners.mean(axis=0), dtype=np.float64)

    @property
    def side_px(self) -> float:
        return marker_side_px(self.corners)


def marker_side_px(corners: FloatArray) -> float:
    """Mean side length (px) of a (4, 2) marker quadrilateral."""
    d = corners[_NEXT] - corners
    return float(np.mean(np.hypot(d[:, 0], d[:, 1])))


def roi_around(
    centre: FloatArray, half_size: float, shape: tuple[int, ...], *, min_half: int = 12
) -> ROI:
    """A square ROI of half side ``half_size`` px around ``centre``, clipped to ``shape``."""
    h, w = int(shape[0]), int(shape[1])
    r = max(float(min_half), half_size)
    cx, cy = float(centre[0]), float(centre[1])
    x0 = max(0, math.floor(cx - r))
    y0 = max(0, math.floor(cy - r))
    x1 = min(w, math.ceil(cx + r) + 1)
    y1 = min(h, math.ceil(cy + r) + 1)
    return (x0, y0, max(x0, x1), max(y0, y1))


class ArucoDetector:
    """Detects the arena's markers in frames (BGR or grey), optionally inside an ROI.

    Args:
        dictionary: a cv2.aruco predefined dictionary name, e.g. ``"DICT_4X4_50"``.
        ids: the marker ids to accept; every other id is discarded (a false positive).
        corner_win: half size (px) of the sub-pixel corner refinement window.
        edge_refine: refine the corners by fitting the marker's sides
            (:func:`refine_edges`) after OpenCV's sub-pixel refinement.
        threshold_window: use this single adaptive-threshold window (px, odd) instead
            of OpenCV's 3-23 px sweep; about half a marker side suits markers of a
            known size.
    """

    def __init__(
        self,
        dictionary: str,
        ids: Iterable[int],
        *,
        corner_win: int = 5,
        edge_refine: bool = True,
        threshold_window: int | None = None,
    ) -> None:
        import cv2

        code = getattr(cv2.aruco, dictionary, None) if dictionary.startswith("DICT_") else None
        if not isinstance(code, int):
            raise ConfigError(f"unknown ArUco dictionary {dictionary!r}")
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        params.cornerRefinementWinSize = int(corner_win)
        params.useAruco3Detection = False
        if threshold_window is not None:
            # One adaptive-threshold scale instead of three: for checking markers of a
            # known size (the static anchors), about twice as fast.
            win = max(3, int(threshold_window) | 1)
            params.adaptiveThreshWinSizeMin = win
            params.adaptiveThreshWinSizeMax = win
        self.dictionary = dictionary
        self.ids = frozenset(int(i) for i in ids)
        self.edge_refine = edge_refine
        self._bits = int(cv2.aruco.getPredefinedDictionary(code).markerSize)
        self._cv2: Any = cv2
        self._detector: Any = cv2.aruco.ArucoDetector(
            cv2.aruco.getPredefinedDictionary(code), params
        )
        self.other_ids: dict[int, int] = {}
        """Full-frame searches in which each id not in ``ids`` was seen (and discarded)."""
        self.undecoded = 0
        """Square candidates that did not decode as a marker, over the full-frame searches."""
        self.full_searches = 0

    def grey(self, image: UInt8Array) -> UInt8Array:
        """``image`` as a single-channel uint8 array (no copy if it already is)."""
        if image.ndim == 2:
            return image
        if image.shape[2] == 4:
            out: UInt8Array = self._cv2.cvtColor(image, self._cv2.COLOR_BGRA2GRAY)
            return out
        out = self._cv2.cvtColor(image, self._cv2.COLOR_BGR2GRAY)
        return out

    def detect(
        self, image: UInt8Array, roi: ROI | None = None, *, refine: bool | None = None
    ) -> list[Detection]:
        """Markers with accepted ids in ``image`` (BGR or grey), optionally only inside ``roi``.

        Only the ROI is converted to grey, so a small ROI costs a fraction of a full frame.
        Corners are returned in full-frame pixel coordinates. ``refine`` overrides
        ``edge_refine`` for this call (e.g. off when only presence matters).
        """
        if roi is None:
            x0 = y0 = 0
            crop = image
        else:
            x0, y0, x1, y1 = roi
            if x1 - x0 < 8 or y1 - y0 < 8:
                return []
            crop = image[y0:y1, x0:x1]
        # OpenCV takes a strided 2-D view as it is; only colour crops are converted.
        grey = crop if crop.ndim == 2 else self.grey(np.ascontiguousarray(crop))
        grey = stretch_contrast(self._cv2, grey)
        corners, ids, rejected = self._detector.detectMarkers(grey)
        if roi is None:
            self.full_searches += 1
            self.undecoded += len(rejected)
            for i in set() if ids is None else {int(v) for v in np.asarray(ids).ravel()}:
                if i not in self.ids:
                    self.other_ids[i] = self.other_ids.get(i, 0) + 1
        if ids is None or len(ids) == 0:
            return []
        out: list[Detection] = []
        offset = np.array([x0, y0], dtype=np.float64)
        for c, i in zip(corners, np.asarray(ids).ravel(), strict=True):
            mid = int(i)
            if mid in self.ids:
                pts = np.asarray(c, dtype=np.float64).reshape(4, 2)
                if self.edge_refine if refine is None else refine:
                    pts = refine_edges(grey, pts, bits=self._bits)
                out.append(Detection(mid, pts + offset))
        return out


#: Grey images whose levels span fewer than this many (darkest to brightest) are stretched
#: to the full range before detection (see :func:`stretch_contrast`).
STRETCH_BELOW_LEVELS = 128


def stretch_contrast(cv2: Any, grey: UInt8Array) -> UInt8Array:
    """``grey`` with its levels stretched to 0-255, when its darkest and brightest pixel are
    fewer than :data:`STRETCH_BELOW_LEVELS` levels apart (a dim or washed-out image).

    The marker detector thresholds each pixel against its neighbourhood's mean minus a
    fixed 7 levels: on an image of 25 levels that constant eats most of the contrast, so
    markers fall apart. The stretch is affine, so it moves no edge; images of normal
    contrast are returned unchanged (the same object).
    """
    # The extremes, not percentiles: markers may cover a tiny part of a uniform floor, and
    # only their black and white tell the image's contrast.
    lo_f, hi_f, _, _ = cv2.minMaxLoc(grey)
    lo, hi = int(lo_f), int(hi_f)
    if hi - lo >= STRETCH_BELOW_LEVELS or hi <= lo:
        return grey
    alpha = 255.0 / (hi - lo)
    out: UInt8Array = cv2.convertScaleAbs(grey, alpha=alpha, beta=-lo * alpha)
    return out


@functools.lru_cache(maxsize=8)
def _grids(samples: int, step: float) -> tuple[FloatArray, FloatArray]:
    """Unit profile offsets in [-1, 1] and sample positions along a side (constant)."""
    n_off = int(np.ceil(3.0 / step)) * 2 + 1
    return np.linspace(-1.0, 1.0, n_off), np.linspace(0.2, 0.8, samples)


_TURN = np.array([1.0, -1.0])  # (dx, dy) -> (dy, -dx) after reversing: a side's normal


@functools.lru_cache(maxsize=8)
def _row_starts(samples: int, n_off: int) -> IntArray:
    """Flat index of each profile row's first offset in a (4, n_off) table (constant)."""
    return np.repeat(np.arange(4, dtype=np.intp) * n_off, samples)


def _side_lines(
    grey: Any, c: FloatArray, *, bits: int, samples: int, step: float, min_contrast: float
) -> FloatArray | None:
    """Homogeneous lines (4, 3) fitted to sub-pixel edge points of each side, or None.

    Runs a few times a frame on 4 x ``samples`` points, so it is written for few numpy
    calls: one remap samples every profile, and the edge search and the line fits work on
    all sides at once.
    """
    import cv2

    sides = c[_NEXT] - c
    length = np.hypot(sides[:, 0], sides[:, 1])
    if length.min() < 4.0:
        return None
    n = sides[:, ::-1] * (_TURN / length[:, None])  # unit normals (dy, -dx)
    # Outward: on the side of the line away from the centre.
    out = np.einsum("ij,ij->i", n, c + 0.5 * sides - c.mean(axis=0))
    n[out < 0] *= -1.0
    # Profile half-length: a bit more than half a cell across the side, so the profile
    # spans the black border and the quiet zone but not the bits inside.
    across = 0.5 * (length[_PREV] + length[_NEXT])
    half = np.clip(0.6 * across / (bits + 2), 1.2, 3.0)
    unit, frac = _grids(samples, step)
    n_off = len(unit)
    offs = half[:, None] * unit[None, :]  # (4, O)
    base = c[:, None, :] + frac[None, :, None] * sides[:, None, :]  # (4, S, 2)
    pts = base[:, :, None, :] + offs[:, None, :, None] * n[:, None, None, :]  # (4, S, O, 2)
    maps = pts.reshape(4 * samples, n_off, 2).astype(np.float32)
    prof = cv2.remap(grey, maps, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.astype(np.float64)
    m = max(2, n_off // 5)
    lo = prof[:, :m].sum(axis=1) / m
    hi = prof[:, -m:].sum(axis=1) / m
    level = 0.5 * (lo + hi)
    above = prof >= level[:, None]
    rise = above[:, 1:] > above[:, :-1]  # below, then at or above the level
    ok = (np.count_nonzero(rise, axis=1) == 1) & (hi - lo >= min_contrast)
    w = ok.reshape(4, samples).astype(np.float64)
    if w.sum(axis=1).min() < 4:
        return None
    i = rise.argmax(axis=1)
    flat = np.arange(len(prof)) * n_off + i
    p0 = prof.ravel()[flat]
    p1 = prof.ravel()[flat + 1]
    frac_t = np.where(ok, (level - p0) / np.where(p1 > p0, p1 - p0, 1.0), 0.0)
    at = _row_starts(samples, n_off) + i
    o0 = offs.ravel()[at]
    edge = (o0 + frac_t * (offs.ravel()[at + 1] - o0)).reshape(4, samples)
    p = base + edge[..., None] * n[:, None, :]  # (4, S, 2) edge points
    for _ in range(2):
        # Total least squares per side, all four at once (weighted moments).
        sw = w.sum(axis=1)
        mu = np.einsum("ks,ksj->kj", w, p) / sw[:, None]
        q = p - mu[:, None, :]
        mom = np.einsum("ks,ksi,ksj->kij", w, q, q)  # (4, 2, 2) second moments
        theta = 0.5 * np.arctan2(2.0 * mom[:, 0, 1], mom[:, 0, 0] - mom[:, 1, 1])
        normal = np.stack([-np.sin(theta), np.cos(theta)], axis=1)  # normal of the line
        res = np.einsum("ksj,kj->ks", q, normal)
        sd = np.sqrt(np.einsum("ks,ks->k", w, res * res) / sw)
        bad = (w > 0) & (np.abs(res) > np.maximum(0.3, 3.0 * sd)[:, None])
        if not bad.any():
            break
        w[bad] = 0.0
        if w.sum(axis=1).min() < 4:
            return None
    return np.column_stack([normal, -np.einsum("kj,kj->k", normal, mu)])


def _meet(l1: FloatArray, l2: FloatArray) -> FloatArray:
    """Row-wise cross products of homogeneous lines (k, 3): their intersections."""
    a1, b1, c1 = l1.T
    a2, b2, c2 = l2.T
    return np.stack([b1 * c2 - c1 * b2, c1 * a2 - a1 * c2, a1 * b2 - b1 * a2], axis=1)


def refine_edges(
    grey: Any,
    corners: FloatArray,
    *,
    bits: int = 4,
    samples: int = 12,
    step: float = 0.25,
    min_contrast: float = 20.0,
    iterations: int = 2,
) -> FloatArray:
    """Corners (4, 2) re-estimated as intersections of lines fitted to the marker's sides.

    Each side is sampled at ``samples`` points between 20 % and 80 % of its length; at
    each, the grey profile across the side is searched for its 50 % crossing between the
    dark border and the bright surround. A line is fitted through those points (total
    least squares, outliers dropped) and adjacent lines are intersected. Repeated while
    the corners move (the profiles are centred on the previous estimate).

    Args:
        grey: single-channel image the corners are in.
        corners: (4, 2) initial corners (e.g. OpenCV's sub-pixel ones), OpenCV order.
        bits: marker size in bits (4 for DICT_4X4_*), to size the profiles.

    Returns:
        Refined corners, or ``corners`` unchanged when a side lacks contrast or the fit
        moves a corner implausibly far (more than 1.5 px + 5 % of the side).
    """
    c0 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    c = c0
    limit = 1.5 + 0.05 * marker_side_px(c0)
    for _ in range(iterations):
        lines = _side_lines(
            grey, c, bits=bits, samples=samples, step=step, min_contrast=min_contrast
        )
        if lines is None:
            return c0
        h = _meet(lines[_PREV], lines)  # corner k = side k-1 x side k
        if np.any(np.abs(h[:, 2]) < 1e-12):
            return c0
        new = h[:, :2] / h[:, 2:3]
        if not np.all(np.isfinite(new)) or np.abs(new - c0).max() > limit:
            return c0
        moved = float(np.abs(new - c).max())
        c = new
        if moved < 0.02:
            break
    return np.asarray(c, dtype=np.float64)
