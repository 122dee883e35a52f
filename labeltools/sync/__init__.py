"""Time synchronisation: ApproximateTime matching (ROS ``message_filters`` semantics), pose
interpolation, clock offsets (``stamps``) and the image–pose matching options (``options``).

``approximate`` keeps the event reference and dispatches whole arrays to the paths that are
tested against it (``approximate_batch``: two topics; ``approximate_sweep``, with the
searches of ``approximate_memo``: more; ``approximate_bounded``: bounded queues where they
bind, with ``approximate_bounded3`` for three topics; the parameters they share, one
record: ``approximate_params``); ``interpolation`` holds the interpolators.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.sync.approximate import ApproximateTime, approximate_time
    from labeltools.sync.interpolation import (
        InterpResult,
        QuatInterpResult,
        Reason,
        interpolate_poses,
        interpolate_quat,
    )
    from labeltools.sync.options import MatchFields, MatchMode, MatchOptions
    from labeltools.sync.stamps import apply_offset

#: Public name -> the module that defines it (imported when the name is first used).
_HOMES = {
    "ApproximateTime": "approximate",
    "approximate_time": "approximate",
    "InterpResult": "interpolation",
    "QuatInterpResult": "interpolation",
    "Reason": "interpolation",
    "interpolate_poses": "interpolation",
    "interpolate_quat": "interpolation",
    "MatchFields": "options",
    "MatchMode": "options",
    "MatchOptions": "options",
    "apply_offset": "stamps",
}

__all__ = [
    "ApproximateTime",
    "InterpResult",
    "MatchFields",
    "MatchMode",
    "MatchOptions",
    "QuatInterpResult",
    "Reason",
    "apply_offset",
    "approximate_time",
    "interpolate_poses",
    "interpolate_quat",
]


__getattr__, __dir__ = LazyExports(__name__, _HOMES, names=__all__).hooks()
