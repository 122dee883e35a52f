"""The camera fits of a tracking run, one per segment between camera moves.

A segment is ``(first frame, fit)``; the fit is None where the camera could not be fitted
again after it moved. These helpers measure the robot marker's height over a segment,
refine each segment's camera, and swap the refined camera or the measured height in.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from labeltools._typing import BoolArray, FloatArray
from labeltools.arena import ArenaSpec, RobotSpec
from labeltools.tracking.config import TrackConfig
from labeltools.tracking.homography import PlaneMap
from labeltools.tracking.refine import Refinement, refine_camera
from labeltools.tracking.selfcheck import FitNoise, HeightEstimate, estimate_height

__all__ = [
    "Segments",
    "at_height",
    "choose_cameras",
    "in_segment",
    "marker_height",
    "plane_height",
    "refine",
    "with_camera",
]

Segments = list[tuple[int, PlaneMap | None]]


def marker_height(
    corners: FloatArray,
    have: BoolArray,
    segments: Segments,
    robot: RobotSpec,
    noise: FitNoise,
    cfg: TrackConfig,
) -> tuple[Segments, HeightEstimate | None]:
    """The marker height its apparent size gives, in the longest segment with a camera.

    Returns:
        ``(segments, height)``: the segments moved to the measured height when
        ``cfg.estimate_height`` asks for it (else as given), and the measurement (None
        with ``naive_floor`` or where no segment allows one).
    """
    best: tuple[int, HeightEstimate] | None = None
    for k, (_, g) in enumerate(segments):
        if cfg.naive_floor or g is None or g.camera is None or g.img_to_plane is not None:
            continue
        sel = have & in_segment(len(corners), segments, k)
        if sel.sum() < 3 or (best is not None and sel.sum() <= best[0]):
            continue
        est = estimate_height(corners[sel], g.camera, size=robot.size, noise=noise)
        if est is not None:
            best = (int(sel.sum()), est)
    if best is None:
        return segments, None
    height = best[1]
    if cfg.estimate_height:
        segments = at_height(segments, height.height)
    return segments, height


def refine(
    corners: FloatArray,
    have: BoolArray,
    segments: Segments,
    arena: ArenaSpec,
    medians: Mapping[int, Mapping[int, FloatArray]],
) -> dict[int, Refinement]:
    """The joint refinement of each segment's camera (by its first frame), where it has one."""
    out = {}
    for k, (start, g) in enumerate(segments):
        if g is None or g.camera is None or g.img_to_plane is not None:
            continue
        sel = have & in_segment(len(corners), segments, k)
        used = {i: medians[start][i] for i in g.anchors_used}
        r = refine_camera(g.camera, used, arena, corners[sel], height=g.plane_h)
        if r is not None:
            out[start] = r
    return out


def with_camera(g: PlaneMap | None, r: Refinement | None) -> PlaneMap | None:
    """``g`` with the refined camera of ``r``."""
    if g is None or r is None:
        return g
    return dataclasses.replace(g, camera=r.camera, reproj_err_px=r.anchor_rms_after)


def at_height(segments: Segments, height: float) -> Segments:
    """``segments`` mapping through the plane z = ``height`` (the fits through a camera)."""
    return [(s, _through_plane(g, height)) for s, g in segments]


def _through_plane(g: PlaneMap | None, height: float) -> PlaneMap | None:
    if g is None or g.camera is None or g.img_to_plane is not None:
        return g
    return dataclasses.replace(g, plane_h=height)


def plane_height(segments: Segments) -> float:
    g = segments[0][1]
    return math.nan if g is None else g.plane_h


def in_segment(n: int, segments: Segments, k: int) -> BoolArray:
    """Frames (mask of ``n``) of segment ``k``."""
    idx = np.arange(n)
    stop = segments[k + 1][0] if k + 1 < len(segments) else n
    out: BoolArray = (idx >= segments[k][0]) & (idx < stop)
    return out


def choose_cameras(
    corners: FloatArray,
    have: BoolArray,
    segments: Segments,
    arena: ArenaSpec,
    medians: Mapping[int, Mapping[int, FloatArray]],
    noise: FitNoise,
    cfg: TrackConfig,
) -> tuple[Segments, HeightEstimate | None, dict[int, Refinement]]:
    """The self-checks' measurements, and the segments as the options want them mapped.

    Returns:
        ``(segments, height, refinements)``: the segments at the measured height with
        ``estimate_height``, with the refined cameras with ``refine_camera`` (those that
        still fit the anchors within ``noise.warn_px``); the marker height its apparent
        size gives (through the cameras used); each segment's refinement, by first frame.
    """
    segments, height = marker_height(corners, have, segments, arena.robot, noise, cfg)
    refined = refine(corners, have, segments, arena, medians)
    if cfg.refine_camera:
        # A refinement that no longer fits the anchors is not used (see SelfCheck).
        fits = {s: r for s, r in refined.items() if r.anchor_rms_after <= noise.warn_px}
        segments = [(s, with_camera(g, fits.get(s))) for s, g in segments]
        # The apparent size again, through the refined camera.
        segments, height = marker_height(corners, have, segments, arena.robot, noise, cfg)
    return segments, height, refined
