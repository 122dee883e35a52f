"""The report's overhead frames: a few frames of the tracking video with what was detected.

On a dataset made by ``aruco-track`` + ``sync``, the card keeps the overhead video's path,
the fitted overhead camera and the arena (``extra.tracking``, ``extra.arena``). Three frames
(at 1/6, 1/2 and 5/6 of the video) are drawn with the markers OpenCV detects in them
(green, with ids) and the anchors projected through the fitted camera (red): where they
disagree, the camera fit or the arena file is wrong. Nothing here changes the dataset; a
video that is not there any more is said, not an error; on other datasets the section
does not apply and is left out of the page.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from labeltools._typing import FloatArray, UInt8Array
from labeltools.arena import marker_corners
from labeltools.dataset import Dataset
from labeltools.report._figures import Context, Fig, Section, new_figure

__all__ = ["N_OVERHEAD", "overhead_samples", "section_overhead"]

#: Overhead frames drawn.
N_OVERHEAD = 3
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def overhead_samples(n_frames: int, k: int = N_OVERHEAD) -> list[int]:
    """Frame indices at (2i + 1) / 2k of the video: 1/6, 1/2, 5/6 for three."""
    if n_frames <= 0:
        return []
    return sorted({min(n_frames - 1, int(n_frames * (2 * i + 1) / (2 * k))) for i in range(k)})


def _read_frames(source: Path, wanted: int) -> tuple[list[tuple[int, UInt8Array]], int]:
    """The sampled frames (index, BGR) of a video file or a folder of images, and the count."""
    import cv2

    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in _IMAGE_SUFFIXES)
        out = []
        for i in overhead_samples(len(files), wanted):
            img = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
            if img is not None:
                out.append((i, np.asarray(img, dtype=np.uint8)))
        return out, len(files)
    cap = cv2.VideoCapture(str(source))
    try:
        n = int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) if cap.isOpened() else 0
        out = []
        for i in overhead_samples(n, wanted):
            cap.set(cv2.CAP_PROP_POS_FRAMES, i)
            ok, img = cap.read()
            if ok and img is not None:
                out.append((i, np.asarray(img, dtype=np.uint8)))
        return out, n
    finally:
        cap.release()


def _projected_anchors(
    arena: Mapping[str, Any], camera: Mapping[str, Any]
) -> list[tuple[int, FloatArray]]:
    """Each anchor's corners projected through the fitted overhead camera (pixels)."""
    import cv2

    k = np.asarray(camera["camera_matrix"], np.float64).reshape(3, 3)
    dist = np.asarray(camera.get("dist_coeffs", [0.0] * 5), np.float64)
    rvec = np.asarray(camera["rvec"], np.float64).reshape(3, 1)
    tvec = np.asarray(camera["tvec"], np.float64).reshape(3, 1)
    out = []
    for a in arena.get("anchors", []):
        corners = marker_corners(
            float(a["x"]), float(a["y"]), float(a["size"]), math.radians(float(a["yaw_deg"]))
        )
        px, _ = cv2.projectPoints(corners, rvec, tvec, k, dist)
        out.append((int(a["id"]), np.asarray(px, dtype=np.float64).reshape(4, 2)))
    return out


def _drawn(
    img: UInt8Array, dictionary: str, projected: list[tuple[int, FloatArray]]
) -> tuple[UInt8Array, int]:
    """``img`` (RGB) with the detected markers (green) and projected anchors (red)."""
    import cv2

    detector = cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    )
    corners, ids, _ = detector.detectMarkers(cv2.cvtColor(img, cv2.COLOR_BGR2GRAY))
    out = img.copy()
    thick = max(2, round(img.shape[1] / 400))
    # Detected markers (green, with ids) over the projected anchors (red).
    for _, px in projected:
        cv2.polylines(out, [np.round(px).astype(np.int32)], True, (0, 0, 255), thick)
    if ids is not None:
        cv2.aruco.drawDetectedMarkers(out, corners, ids, (0, 200, 0))
    rgb: UInt8Array = np.ascontiguousarray(cv2.cvtColor(out, cv2.COLOR_BGR2RGB))
    return rgb, 0 if ids is None else len(ids)


def section_overhead(ds: Dataset, ctx: Context) -> Section:
    """Overhead frames with detected and projected markers (tracking datasets only)."""
    sec = Section("overhead", "Overhead frames")
    tracking = ds.card.extra.get("tracking")
    arena = ds.card.extra.get("arena")
    what = "overhead frames"
    if not isinstance(tracking, Mapping) or not tracking.get("source"):
        return sec  # not a tracking dataset: the section does not apply (and is not shown)
    source = Path(str(tracking["source"]))
    if not source.exists():
        sec.skipped.append((what, f"the overhead video {source} is not there any more"))
        return sec
    frames, n = _read_frames(source, N_OVERHEAD)
    if not frames:
        sec.skipped.append((what, f"no frame of {source} could be read"))
        return sec
    camera = tracking.get("camera")
    dictionary = str(arena.get("dictionary", "")) if isinstance(arena, Mapping) else ""
    import cv2

    if not hasattr(cv2.aruco, dictionary):
        sec.skipped.append((what, f"the card's arena names no known dictionary ({dictionary!r})"))
        return sec
    projected = (
        _projected_anchors(arena, camera)
        if isinstance(arena, Mapping) and isinstance(camera, Mapping) and "rvec" in camera
        else []
    )
    fig = new_figure(4.6 * len(frames), 3.2)
    axes = fig.subplots(1, len(frames), squeeze=False)[0]
    counts = []
    for ax, (i, img) in zip(axes, frames, strict=True):
        rgb, found = _drawn(img, dictionary, projected)
        counts.append(found)
        ax.imshow(rgb, interpolation="antialiased")
        ax.set_title(f"frame {i:,} of {n:,}: {found} markers detected", fontsize=8)
        ax.set_xticks([])
        ax.set_yticks([])
    red = " red: the anchors projected through the fitted camera;" if projected else ""
    sec.figures.append(
        Fig(
            ctx.save(fig, "overhead_frames.png"),
            "Overhead frames",
            f"Frames of `{source.name}` at 1/6, 1/2 and 5/6 of the video. Green: markers "
            f"OpenCV detects ({dictionary});{red} where red and green disagree, the camera fit "
            "or the arena file is off.",
        )
    )
    return sec
