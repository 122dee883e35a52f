"""ROS1 bags, ROS2 bags and MCAP files: what is in them, and image–pose pairs out of them.

Modules: opening, raw (fields read from message bytes; public), info, poses, images, matching,
extraction. The only package importing rosbags and mcap, inside functions: importing it is light.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.bags import raw
    from labeltools.bags.extraction import (
        FINGERPRINT_FULL_LIMIT,
        FRAME_COLUMNS,
        ExtractReport,
        SequenceReport,
        extract,
    )
    from labeltools.bags.hints import QUOTE_LIMIT
    from labeltools.bags.images import RAW_ENCODINGS, ImageFormat, decode_image
    from labeltools.bags.info import WALL_CLOCK_MIN_NS, BagInfo, TfEdge, TopicStats, bag_info
    from labeltools.bags.matching import MAX_POSITION_M, match_pairs
    from labeltools.bags.opening import TOPIC_LIST_LIMIT, Bag, Topic, open_bag
    from labeltools.bags.poses import PoseTrack, read_poses
    from labeltools.bags.typedefs import (
        COMPRESSED,
        IMAGE,
        IMAGE_TYPES,
        ODOMETRY,
        POSE_COV,
        POSE_STAMPED,
        POSE_TYPES,
        TF,
        TRANSFORM,
        load_typedefs,
    )
    from labeltools.sync.options import MatchMode, MatchOptions

#: Public name -> the module of this package that defines it, imported when the name is
#: first used (so the command line can read one module's defaults without the rest).
_HOMES = {
    "FINGERPRINT_FULL_LIMIT": "extraction",
    "FRAME_COLUMNS": "extraction",
    "ExtractReport": "extraction",
    "SequenceReport": "extraction",
    "extract": "extraction",
    "QUOTE_LIMIT": "hints",
    "RAW_ENCODINGS": "images",
    "ImageFormat": "images",
    "decode_image": "images",
    "WALL_CLOCK_MIN_NS": "info",
    "BagInfo": "info",
    "TfEdge": "info",
    "TopicStats": "info",
    "bag_info": "info",
    "MAX_POSITION_M": "matching",
    "match_pairs": "matching",
    "TOPIC_LIST_LIMIT": "opening",
    "Bag": "opening",
    "Topic": "opening",
    "open_bag": "opening",
    "PoseTrack": "poses",
    "read_poses": "poses",
    "COMPRESSED": "typedefs",
    "IMAGE": "typedefs",
    "IMAGE_TYPES": "typedefs",
    "ODOMETRY": "typedefs",
    "POSE_COV": "typedefs",
    "POSE_STAMPED": "typedefs",
    "POSE_TYPES": "typedefs",
    "TF": "typedefs",
    "TRANSFORM": "typedefs",
    "load_typedefs": "typedefs",
}

__all__ = [
    "COMPRESSED",
    "FINGERPRINT_FULL_LIMIT",
    "FRAME_COLUMNS",
    "IMAGE",
    "IMAGE_TYPES",
    "MAX_POSITION_M",
    "ODOMETRY",
    "POSE_COV",
    "POSE_STAMPED",
    "POSE_TYPES",
    "QUOTE_LIMIT",
    "RAW_ENCODINGS",
    "TF",
    "TOPIC_LIST_LIMIT",
    "TRANSFORM",
    "WALL_CLOCK_MIN_NS",
    "Bag",
    "BagInfo",
    "ExtractReport",
    "ImageFormat",
    "MatchMode",
    "MatchOptions",
    "PoseTrack",
    "SequenceReport",
    "TfEdge",
    "Topic",
    "TopicStats",
    "bag_info",
    "decode_image",
    "extract",
    "load_typedefs",
    "match_pairs",
    "open_bag",
    "raw",
    "read_poses",
]


__getattr__, __dir__ = LazyExports(
    __name__,
    {
        **_HOMES,
        # defined beside ApproximateTime
        "MatchMode": "labeltools.sync.options",
        "MatchOptions": "labeltools.sync.options",
    },
    modules=("raw",),
    names=__all__,
).hooks()
