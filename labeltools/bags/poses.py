"""Poses out of a recording: :func:`read_poses` and the :class:`PoseCollector` behind it.

Odometry, PoseStamped, PoseWithCovarianceStamped and TransformStamped are read straight from
the raw bytes (stamp and the 7 doubles, see :mod:`labeltools.bags.raw`) after a first,
checked deserialisation; TF messages are deserialised and filtered to one frame pair.
"""

from __future__ import annotations

import logging
from array import array
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from labeltools._typing import FloatArray, IntArray
from labeltools.bags.opening import Bag, Topic, check_decodable
from labeltools.bags.raw import (
    POSE_STRINGS,
    RAW_ERRORS,
    RawPose,
    header_first,
    pose_cdr,
    pose_ros1,
    stamp_of,
)
from labeltools.bags.tftree import TransformRows, is_static_topic
from labeltools.bags.typedefs import (
    ODOMETRY,
    POSE_COV,
    POSE_STAMPED,
    POSE_TYPES,
    TF,
    TRANSFORM,
    norm_frame,
)
from labeltools.errors import BagError
from labeltools.sync.options import MatchOptions
from labeltools.tf import DEFAULT_MAX_GAP_NS, TfEdge, TfLookupError, TfTree

__all__ = [
    "PoseCollector",
    "PoseTrack",
    "chain_dropped",
    "check_pose_topic",
    "parse_tf_frames",
    "pose_parts",
    "read_poses",
    "static_tf_topics",
]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PoseTrack:
    """Poses of one topic, in recording order (not yet sorted or de-duplicated).

    ``xyz`` is (n, 3) in metres; ``q`` is (n, 4) w-first as published (not normalised).

    For ``tf_frames`` that are not one edge of the TF topic, ``tree`` is the recording's TF
    tree and the poses are ``tree.lookup(frame_id, child_frame_id)`` at the stamps of
    ``edge``, the fastest dynamic edge of the chain (``log_ns`` are those stamps too);
    ``dropped`` counts the stamps the lookup did not cover.
    """

    topic: str
    msgtype: str
    stamp_ns: IntArray
    log_ns: IntArray
    xyz: FloatArray
    q: FloatArray
    frame_id: str = ""
    child_frame_id: str = ""
    tree: TfTree | None = None
    edge: TfEdge | None = None
    dropped: Mapping[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.stamp_ns.size)


def pose_parts(msgtype: str, msg: Any) -> tuple[Any, Any, str]:
    """(position-like, orientation-like, child frame) of one pose message."""
    if msgtype == ODOMETRY:
        p = msg.pose.pose
        return p.position, p.orientation, str(msg.child_frame_id)
    if msgtype == POSE_STAMPED:
        return msg.pose.position, msg.pose.orientation, ""
    if msgtype == POSE_COV:
        return msg.pose.pose.position, msg.pose.pose.orientation, ""
    if msgtype == TRANSFORM:
        return msg.transform.translation, msg.transform.rotation, str(msg.child_frame_id)
    raise AssertionError(msgtype)


def parse_tf_frames(tf_frames: str | tuple[str, str] | None) -> tuple[str, str] | None:
    """``"frame:child"`` or ``"frame,child"`` (or a pair) as normalised frame names; None
    stays None. The pose is that of ``child`` in ``frame``: one edge of the TF topic, or any
    two frames connected in the recording's TF tree.

    Raises:
        BagError: it is not two non-empty frame names.
    """
    if tf_frames is None:
        return None
    if isinstance(tf_frames, tuple):
        parent, child = tf_frames
    else:
        sep_char = "," if "," in tf_frames else ":"
        parent, sep, child = tf_frames.partition(sep_char)
        if not sep:
            raise BagError(_not_parent_child(tf_frames))
    parent, child = norm_frame(parent), norm_frame(child)
    if not parent or not child:
        raise BagError(_not_parent_child(tf_frames))
    return parent, child


def _not_parent_child(tf_frames: object) -> str:
    return (
        f"tf_frames={tf_frames!r} is not PARENT:CHILD or PARENT,CHILD "
        "(e.g. tf_frames='map,base_link')"
    )


class PoseCollector:
    """Poses of one topic. Header-first pose types are read straight from the raw bytes
    (stamp and the 7 doubles), checked once against a full deserialisation."""

    def __init__(self, bag: Bag, topic: Topic, tf_frames: tuple[str, str] | None) -> None:
        self.bag = bag
        self.topic = topic
        self.tf = tf_frames
        # Packed arrays, not lists: 8 bytes a number instead of a Python object each.
        self.stamps = array("q")
        self.logs = array("q")
        self.vals = array("d")
        """x, y, z, qw, qx, qy, qz of each pose, one after another."""
        self.frame_id = ""
        self.child = ""
        self.edges: Counter[tuple[str, str]] = Counter()
        self.rows = TransformRows()
        self.n_strings = POSE_STRINGS.get(topic.msgtype)
        self.fast: Callable[[bytes, int], RawPose] | None = None
        if self.n_strings is not None and header_first(bag, topic):
            self.fast = pose_ros1 if topic.encoding == "ros1" else pose_cdr

    def add(self, t_log: int, raw: bytes) -> None:
        if self.fast is not None and self.stamps:
            assert self.n_strings is not None
            try:
                stamp, (px, py, pz, ox, oy, oz, ow) = self.fast(raw, self.n_strings)
            except RAW_ERRORS:
                pass
            else:
                self.stamps.append(stamp)
                self.logs.append(t_log)
                self.vals.extend((px, py, pz, ow, ox, oy, oz))
                return
        msg = self.bag.deserialize(raw, self.topic)
        if self.topic.msgtype == TF:
            assert self.tf is not None
            self.rows.add(msg, static=False)
            for tr in msg.transforms:
                key = (norm_frame(tr.header.frame_id), norm_frame(tr.child_frame_id))
                self.edges[key] += 1
                if key == self.tf:
                    self._append(
                        stamp_of(tr), t_log, tr.transform.translation, tr.transform.rotation
                    )
            return
        pos, ori, child = pose_parts(self.topic.msgtype, msg)
        if not self.stamps:
            self.frame_id = norm_frame(msg.header.frame_id)
            self.child = norm_frame(child)
            self._check_fast(raw, msg, pos, ori)
        self._append(stamp_of(msg), t_log, pos, ori)

    def add_static(self, topic: Topic, raw: bytes) -> None:
        """A message of a static TF topic (``/tf_static``): part of the tree only."""
        self.rows.add(self.bag.deserialize(raw, topic), static=True)

    def _check_fast(self, raw: bytes, msg: Any, pos: Any, ori: Any) -> None:
        if self.fast is None or self.n_strings is None:
            return
        want = (stamp_of(msg), (pos.x, pos.y, pos.z, ori.x, ori.y, ori.z, ori.w))
        try:
            ok = self.fast(raw, self.n_strings) == want
        except RAW_ERRORS:
            ok = False
        if not ok:
            log.info("%s: raw pose layout unusable, deserialising", self.topic.name)
            self.fast = None

    def _append(self, stamp: int, t_log: int, pos: Any, ori: Any) -> None:
        self.stamps.append(stamp)
        self.logs.append(t_log)
        self.vals.extend(
            (
                float(pos.x),
                float(pos.y),
                float(pos.z),
                float(ori.w),
                float(ori.x),
                float(ori.y),
                float(ori.z),
            )
        )

    def track(self, match: MatchOptions | None = None) -> PoseTrack:
        """The poses; ``match`` (its mode and ``max_gap_ns``) is used for a chain of TF
        edges only."""
        if self.topic.msgtype == TF:
            assert self.tf is not None
            if not self.stamps and self.rows:
                return self._chain_track(match)
            if not self.stamps:
                raise BagError(
                    f"{self.bag.label}: no transform {self.tf[0]} -> {self.tf[1]} on "
                    f"{self.topic.name}; --tf-frames takes one of: {self._have()}"
                )
            self.frame_id, self.child = self.tf
        v = np.frombuffer(self.vals, dtype=np.float64).reshape(-1, 7)
        return PoseTrack(
            topic=self.topic.name,
            msgtype=self.topic.msgtype,
            stamp_ns=np.array(self.stamps, dtype=np.int64),
            log_ns=np.array(self.logs, dtype=np.int64),
            xyz=v[:, :3].copy(),
            q=v[:, 3:].copy(),
            frame_id=self.frame_id,
            child_frame_id=self.child,
        )

    def _have(self) -> str:
        have = ", ".join(f"{p}:{c} ({n})" for (p, c), n in sorted(self.edges.items()))
        return have or "(no transforms)"

    def _chain_track(self, match: MatchOptions | None) -> PoseTrack:
        """``tf_frames`` that are not one edge: poses by lookup through the TF tree at the
        stamps of the chain's fastest dynamic edge."""
        assert self.tf is not None
        target, source = self.tf
        label, pair = self.bag.label, f"tf_frames={target + ',' + source!r}"
        tree = self.rows.tree(label)
        try:
            chain = tree.chain(target, source)
        except TfLookupError as e:
            raise BagError(
                f"{label}: no transform {target} -> {source} on {self.topic.name}; "
                f"--tf-frames takes one of: {self._have()}, or any two frames connected in "
                f"the TF tree, and these are not: {e} (run `labeltools bag-info` for the tree)"
            ) from e
        dynamic = [st.edge for st in chain if not st.edge.static]
        mode = match.mode if match is not None else "approx"
        gap = match.max_gap_ns if match is not None else DEFAULT_MAX_GAP_NS
        if not dynamic:
            if mode != "interpolate":
                raise BagError(
                    f"{label}: {pair}: every edge of the chain {target} <- {source} is static, "
                    "so there are no pose stamps to pair images with; use mode='interpolate' "
                    "(a constant pose at every image)"
                )
            # A constant pose: one "stamp" per image is looked up later.
            stamps = np.zeros(0, dtype=np.int64)
            edge = None
        else:
            edge = max(dynamic, key=lambda e: (e.rate_hz or 0.0, e.count))
            stamps = np.asarray(edge.stamps_ns, dtype=np.int64)
        r = tree.lookup(target, source, stamps, max_gap_ns=gap, missing="nan")
        ok = np.asarray(r.valid, dtype=bool)
        dropped = chain_dropped(r.chain, r.failed_step, r.reason)
        log.info("%s: %s <- %s through %d TF edges", label, target, source, len(chain))
        return PoseTrack(
            topic=self.topic.name,
            msgtype=self.topic.msgtype,
            stamp_ns=stamps[ok],
            log_ns=stamps[ok],
            xyz=np.asarray(r.translation)[ok],
            q=np.asarray(r.quaternion)[ok],
            frame_id=target,
            child_frame_id=source,
            tree=tree,
            edge=edge,
            dropped=dropped,
        )


_TF_REASONS = {
    1: "before the first transform of {} (no extrapolation)",
    2: "after the last transform of {} (no extrapolation)",
    3: "transforms of {} around it max_gap_ns or more apart",
}


def chain_dropped(chain: Any, failed_step: Any, reason: Any) -> dict[str, int]:
    """Stamps a TF lookup did not cover, by reason and edge: reason -> count."""
    fs = np.asarray(failed_step).ravel()
    rs = np.asarray(reason).ravel()
    out: dict[str, int] = {}
    for k, step in enumerate(chain):
        for code, text in _TF_REASONS.items():
            n = int(np.count_nonzero((fs == k) & (rs == code)))
            if n:
                out[text.format(f"{step.edge.parent} -> {step.edge.child}")] = n
    return out


def static_tf_topics(bag: Bag, topic: Topic) -> list[Topic]:
    """The static TF topics of ``bag`` read with the TF pose topic ``topic``."""
    if topic.msgtype != TF:
        return []
    return [
        t
        for t in bag.topics.values()
        if t.msgtype == TF and t.name != topic.name and is_static_topic(t.name) and t.defined
    ]


def check_pose_topic(bag: Bag, topic: Topic, tf_frames: tuple[str, str] | None) -> None:
    """Refuse a pose topic that is not decoded, and ``tf_frames`` given for a topic that is
    not TF or missing for one that is."""
    check_decodable(bag, topic, POSE_TYPES, "pose")
    if topic.msgtype != TF and tf_frames is not None:
        # Silently ignoring it would hide a wrong pose topic.
        raise BagError(
            f"tf_frames={':'.join(tf_frames)!r} applies to a TF pose topic, but {topic.name} "
            f"in {bag.label} is {topic.msgtype}; drop it, or pass the TF topic as the pose "
            "topic"
        )
    if topic.msgtype == TF and tf_frames is None:
        raise BagError(
            f"{topic.name} in {bag.label} is a TF topic; say which transform is the pose with "
            "tf_frames='PARENT:CHILD' (run `labeltools bag-info` to list the frame pairs)"
        )


def read_poses(
    bag: Bag, topic: str, *, tf_frames: str | tuple[str, str] | None = None
) -> PoseTrack:
    """All poses of ``topic`` (Odometry, PoseStamped, PoseWithCovarianceStamped,
    TransformStamped, or TF with ``tf_frames="frame:child"``), in recording order.

    For TF frames that are not one edge, the poses are looked up through the TF tree (with
    ``/tf_static``) at the stamps of the chain's fastest dynamic edge (see :class:`PoseTrack`).
    """
    tf = parse_tf_frames(tf_frames)
    t = bag.topic(topic, role="pose topic")
    check_pose_topic(bag, t, tf)
    col = PoseCollector(bag, t, tf)
    static = {s.name: s for s in static_tf_topics(bag, t)}
    for name, t_log, raw in bag.messages([t.name, *static]):
        if name in static:
            col.add_static(static[name], raw)
        else:
            col.add(t_log, raw)
    return col.track()
