"""Overhead ArUco tracking of one video (``track``, its options and report in ``config``) or of
many (``many``): frames and times, markers, camera fits, refinement, self-checks, poses.

Each concern is one module: ``frames`` (videos, images, times), ``aruco`` (detection),
``homography`` (camera and plane fits), ``segments`` and ``refine`` (the camera per segment
between moves), ``selfcheck`` (noise, marker height, camera moves), ``kernels`` and ``robots``
(gating, gaps, per-robot poses), ``poses`` (files) and ``evaluation`` (error against a truth).

Anchors fix the camera; the robot's marker is mapped through the homography of its own
plane (not the floor's). OpenCV is imported only when a function is used, so importing
this package is cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.tracking.config import RobotTrack, TrackConfig, TrackReport
    from labeltools.tracking.evaluation import evaluate
    from labeltools.tracking.frames import read_times_csv
    from labeltools.tracking.poses import write_poses
    from labeltools.tracking.track import track_video

#: Public name -> the module that defines it.
_HOMES = {
    "RobotTrack": "config",
    "TrackConfig": "config",
    "TrackReport": "config",
    "evaluate": "evaluation",
    "read_times_csv": "frames",
    "track_video": "track",
    "write_poses": "poses",
}

__all__ = [
    "RobotTrack",
    "TrackConfig",
    "TrackReport",
    "evaluate",
    "read_times_csv",
    "track_video",
    "write_poses",
]


__getattr__, __dir__ = LazyExports(__name__, _HOMES, names=__all__).hooks()
