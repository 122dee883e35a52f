"""Image–pose pairs out of recordings, written as one dataset: :func:`extract`.

Matching always uses ``header.stamp``. Log (receive/record) times are used only when a
topic's header stamps are all zero, and then for both topics, with a warning saying so.

Extraction makes two passes over each recording, so memory is bounded by the number of
messages (a few int64 per message), never by image bytes:

1. poses and the image topic's header stamps are read *without deserialising*, from the
   raw message bytes (see :mod:`labeltools.bags.raw`; the first message of each topic is
   checked against a full deserialisation, and TF is always deserialised);
2. the image topic alone is streamed again, and only the matched images are decoded and
   written. A CompressedImage is not deserialised either: its data is a view of the
   message bytes, written to its file without a copy. Encoding (raw images to PNG, say)
   runs on a few threads (:class:`~labeltools.bags.images.EncodePool`) while the next
   messages are read; files, names and the frame table are the same as one thread's.

CompressedImages kept as they are skip pass 2: their files are written as pass 1 reads
them, and those of the images that get no pose are deleted after matching.
"""

from __future__ import annotations

import contextlib
import dataclasses
import errno
import functools
import os
import re
from array import array
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Unpack

import numpy as np

from labeltools._typing import IntArray, PathLike
from labeltools.bags.extract_report import ExtractReport, SequenceReport
from labeltools.bags.formats import as_paths, format_of
from labeltools.bags.hints import seconds_text
from labeltools.bags.images import (
    DEFAULT_ENCODE_WORKERS,
    DEFAULT_IMAGE_FORMAT,
    IMAGE_FORMATS,
    JPEG_QUALITY,
    MAX_ENCODE_WORKERS,
    EncodePool,
    ImageFiles,
    ImageFormat,
    encode_compressed,
    encode_raw,
    kept_as_is,
)
from labeltools.bags.matching import Match, clean_poses, match_arrays, nearest_stamp_index
from labeltools.bags.opening import Bag, Topic, check_decodable, open_bag
from labeltools.bags.poses import (
    PoseCollector,
    PoseTrack,
    chain_dropped,
    check_pose_topic,
    parse_tf_frames,
    static_tf_topics,
)
from labeltools.bags.raw import Buffer, CompressedData, Stamps
from labeltools.bags.typedefs import COMPRESSED, IMAGE_TYPES
from labeltools.batch import (
    BatchOptions,
    Callbacks,
    Job,
    failure_warnings,
    part_paths,
    run_into,
)
from labeltools.card import RECORDING_FULL_LIMIT
from labeltools.errors import BagError, ParameterError
from labeltools.manifest import Recording
from labeltools.sync.options import MatchFields, MatchOptions, check_int_range, match_options

if TYPE_CHECKING:
    from labeltools.camera import OnboardCamera
    from labeltools.dataset import Card, DatasetWriter
    from labeltools.parts import PartInfo

__all__ = [
    "FINGERPRINT_FULL_LIMIT",
    "FRAME_COLUMNS",
    "ExtractReport",
    "SequenceReport",
    "extract",
]

#: Input files up to this size are fingerprinted by a sha256 of their content; larger ones
#: by size plus the first and last 16 MiB (``partial-sha256:``, see dataset.fingerprint).
FINGERPRINT_FULL_LIMIT = RECORDING_FULL_LIMIT

FRAME_COLUMNS: dict[str, str] = {
    "image_index": "index of the image message on the image topic, in recording order",
    "image_encoding": "encoding of the source image (sensor_msgs/Image encoding, or "
    "'compressed:<format>' for CompressedImage)",
    "pose_stamp_ns": "stamp of the matched pose (approx) or of the nearest pose (interpolate)",
    "log_time_ns": "log (record) time of the image message",
}


# ----------------------------------------------------------------------------- extract


def extract(
    bags: Sequence[PathLike | Sequence[PathLike] | Recording],
    out: PathLike,
    *,
    image_topic: str,
    pose_topic: str,
    match: MatchOptions | None = None,
    tf_frames: str | tuple[str, str] | None = None,
    image_format: ImageFormat = DEFAULT_IMAGE_FORMAT,
    jpeg_quality: int = JPEG_QUALITY,
    typedefs: Mapping[str, Any] | None = None,
    camera: OnboardCamera | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    encode_workers: int = DEFAULT_ENCODE_WORKERS,
    batch: BatchOptions | None = None,
    recording_done: Callable[[str], None] | None = None,
    **match_fields: Unpack[MatchFields],
) -> ExtractReport:
    """Match images with poses in each recording and write one dataset (atomically).

    Each item of ``bags`` is one recording (a path, a list of ROS1 parts of one recording,
    or a :class:`~labeltools.manifest.Recording` whose sequence name and topics replace the
    call's) and becomes one ``sequence`` named after it. Frames get
    ``frame_id = "<sequence>/<image index:06d>"``, images ``images/<sequence>/<index>.<ext>``,
    ``pose_source = "bag:<pose topic>"`` and ``pose_dt_ns``.

    Args:
        bags: recordings (see :func:`open_bag`).
        out: the dataset directory to create.
        image_topic: a sensor_msgs Image or CompressedImage topic.
        pose_topic: a pose topic (see :data:`POSE_TYPES`); TF needs ``tf_frames``.
        match: how images are matched with poses (default ``MatchOptions()``: ApproximateTime
            pairs at most 100 ms apart; see :class:`~labeltools.sync.MatchOptions`).
        tf_frames: ``"parent:child"`` transform to use from a TF topic.
        image_format: ``keep`` (CompressedImage bytes unchanged, raw images as PNG),
            ``jpg`` or ``png`` (re-encoded only when the source is not already that).
        jpeg_quality: JPEG quality when encoding.
        typedefs: extra message definitions (see :func:`load_typedefs`).
        camera: the onboard camera for the card (see :func:`labeltools.bags.camera.bag_camera`).
        overwrite: replace an existing ``out``.
        progress: called with the number of image messages handled, as they are.
        encode_workers: threads that encode and write the images (1: the calling thread
            alone). The output is the same for any number.
        recording_done: called with each recording's sequence as it ends (done, reused or
            failed).
        batch: how the recordings run (default: one after another in this process, one
            ``frames.parquet``): worker processes or a Dask cluster, ``keep_going``,
            ``resume``, the parts layout (see :class:`~labeltools.batch.BatchOptions`).
        **match_fields: single matching options by name, replacing those of ``match``:
            ``mode`` (``approx`` or ``interpolate``), ``age_penalty``, ``max_interval_ns``
            (None pairs however far apart), ``queue_size``, ``flush``, ``max_gap_ns``.

    Raises:
        ParameterError: an option is out of range (before anything is read).
        BagError: missing topics, types that are not decoded, damaged files, no pairs.
            Nothing is written then.
    """
    from labeltools.dataset import DatasetWriter

    if isinstance(bags, str | os.PathLike):
        bags = [bags]  # one recording given bare
    if not bags:
        raise BagError("no bag given")
    if image_format not in IMAGE_FORMATS:
        raise ParameterError(f"image format {image_format!r} is not one of keep, jpg, png")
    check_int_range("jpeg_quality", jpeg_quality, 1, 100)
    check_int_range("encode_workers", encode_workers, 1, MAX_ENCODE_WORKERS)
    options = match_options(match, **match_fields)
    opts = _Options(
        image_topic=image_topic,
        pose_topic=pose_topic,
        tf=parse_tf_frames(tf_frames),
        match=options,
        image_format=image_format,
        jpeg_quality=jpeg_quality,
        typedefs=typedefs,
        progress=progress,
        encode_workers=int(encode_workers),
    )
    items, inputs, names = _recordings(bags)
    batch = batch if batch is not None else BatchOptions()
    in_process = batch.in_process
    jobs = []
    for item, paths, name in zip(bags, items, names, strict=True):
        own = _own_options(item, opts)
        # A callback does not travel to other processes: there, progress comes per recording.
        job_opts = own if in_process else dataclasses.replace(own, progress=None)
        jobs.append(
            Job(
                sequence=name,
                label=", ".join(str(p) for p in paths),
                fn=_extract_part,
                args=(tuple(paths), job_opts),
                inputs=tuple(paths),
                parameters={**own.parameters(), "paths": [str(p) for p in paths]},
                owns=part_paths(name),
            )
        )
    # Every bag file and folder is an input the output must not replace or lie in.
    callbacks = Callbacks(progress, lambda summary: int(summary["images"]), recording_done)
    with run_into(
        out, jobs, options=batch, inputs=inputs, kind="dataset", overwrite=overwrite,
        callbacks=callbacks,
    ) as (root, result):  # fmt: skip
        reports = [SequenceReport.from_json(r.summary) for r in result.done]
        report = ExtractReport(
            output=Path(out),
            frames=sum(r.frames for r in reports),
            sequences=tuple(reports),
            warnings=tuple(w for r in reports for w in r.warnings)
            + failure_warnings(result.failed),
            failed=result.failed,
            reused=result.reused,
        )
        fingerprints = {p: fp for r in result.done for p, fp in r.fingerprints.items()}
        card = dataclasses.replace(_card(report, opts, fingerprints, batch), camera=camera)
        parts = [r.part for r in result.done if r.part is not None]
        DatasetWriter(root).finish_parts(card, parts, layout=batch.layout)
    return report


def _extract_part(
    root: Path, sequence: str, paths: tuple[Path, ...], opts: _Options
) -> tuple[PartInfo, dict[str, Any]]:
    """One recording into the work folder ``root``: its part and its report (as JSON)."""
    from labeltools.dataset import DatasetWriter
    from labeltools.parts import write_part

    rep, rows = _extract_one(paths, sequence, DatasetWriter(root), opts)
    part = write_part(root, sequence, _frames_table([rows]), units="m")
    return part, {**rep.to_json(), "warnings": list(rep.warnings)}


@dataclass(frozen=True)
class _Options:
    """Everything :func:`extract` does the same way for every recording."""

    image_topic: str
    pose_topic: str
    tf: tuple[str, str] | None
    match: MatchOptions
    image_format: ImageFormat
    jpeg_quality: int
    typedefs: Mapping[str, Any] | None
    progress: Callable[[int], None] | None
    encode_workers: int
    """Not a parameter of the card: the output is the same for any number."""

    def parameters(self) -> dict[str, Any]:
        """The card's step parameters."""
        return {
            "image_topic": self.image_topic,
            "pose_topic": self.pose_topic,
            **dataclasses.asdict(self.match),
            "tf_frames": ":".join(self.tf) if self.tf else None,
            "image_format": self.image_format,
            "jpeg_quality": self.jpeg_quality,
        }


def _own_options(item: object, opts: _Options) -> _Options:
    """``opts`` with the topics a manifest row gives for its recording."""
    if not isinstance(item, Recording):
        return opts
    for name in ("camera_frame", "body_frame", "camera_info_topic", "onboard_camera"):
        if getattr(item, name) is not None:
            raise BagError(
                f"{item.where}: bag-extract takes one onboard camera for the whole dataset, "
                f"not a {name} per recording; leave the column empty and give "
                f"--{name.replace('_', '-')} on the command line"
            )
    return dataclasses.replace(
        opts,
        image_topic=item.image_topic or opts.image_topic,
        pose_topic=item.pose_topic or opts.pose_topic,
        tf=parse_tf_frames(item.tf_frames) if item.tf_frames else opts.tf,
    )


def _recordings(
    bags: Sequence[PathLike | Sequence[PathLike] | Recording],
) -> tuple[list[list[Path]], list[Path], list[str]]:
    """(each recording's paths, every path once, the sequence names), all checked."""
    items = [list(b.paths) if isinstance(b, Recording) else as_paths(b) for b in bags]
    seen: dict[Path, Path] = {}
    for p in (p for paths in items for p in paths):
        key = p.resolve()
        if key in seen:
            also = "" if str(seen[key]) == str(p) else f" (also as {seen[key]})"
            raise BagError(f"{p} is given twice{also}; give each recording once")
        seen[key] = p
    for p in seen.values():
        # Before anything reads them: the fingerprint thread would block on a named pipe.
        format_of(p)
    names = [
        b.sequence if isinstance(b, Recording) and b.sequence else _sequence_name(paths)
        for b, paths in zip(bags, items, strict=True)
    ]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise BagError(
            f"two recordings are both named {dup!r}; sequences must be unique, so rename one"
        )
    return items, list(seen.values()), names


def _sequence_name(paths: Sequence[Path]) -> str:
    p = paths[0]
    name = p.name if p.is_dir() else p.stem
    return re.sub(r"[^A-Za-z0-9._+-]", "_", name) or "bag"


def _card(
    report: ExtractReport, opts: _Options, inputs: Mapping[str, str], batch: BatchOptions
) -> Card:
    from labeltools.dataset import Card, Step

    params = {**opts.parameters(), **batch.parameters()}
    step = Step("bag-extract", params, inputs=inputs, summary=report.to_json())
    bags = {
        r.sequence: {
            "path": r.path,
            "image_topic": r.image_topic or opts.image_topic,
            "pose_topic": r.pose_topic or opts.pose_topic,
            "pose_frame": r.pose_frame,
            "pose_child_frame": r.pose_child_frame,
            "time_base": r.time_base,
        }
        for r in report.sequences
    }
    card = Card(name=report.output.name, units="m", columns=FRAME_COLUMNS, extra={"bags": bags})
    return card.with_step(step)


def _frames_table(parts: Sequence[dict[str, Any]]) -> Any:
    import pyarrow as pa

    cols = list(parts[0])
    data: dict[str, Any] = {}
    for c in cols:
        vals = [p[c] for p in parts]
        if isinstance(vals[0], list):
            data[c] = [v for part in vals for v in part]
        else:
            data[c] = np.concatenate(vals)
    return pa.table(data)


# ----------------------------------------------------------------------------- one recording


def _extract_one(
    paths: Sequence[Path], name: str, writer: DatasetWriter, opts: _Options
) -> tuple[SequenceReport, dict[str, Any]]:
    """Scan, choose the time base, pair, write the images; the report and the frame rows."""
    warnings: list[str] = []
    with open_bag(paths, typedefs=opts.typedefs) as bag:
        images = ImageFiles(writer, name)
        scan = _scan(bag, opts, images)
        base = _time_base(bag, scan, warnings)
        pairs = _pair(bag, scan, base, opts.match, warnings)
        files, encodings = _write_images(bag, scan, pairs.rows, images, opts)
    report = SequenceReport(
        sequence=name,
        path=", ".join(str(p) for p in paths),
        image_topic=opts.image_topic,
        pose_topic=opts.pose_topic,
        images=int(scan.image_stamps.size),
        poses=pairs.poses,
        frames=int(pairs.rows.size),
        time_base=base.name,
        dropped_images=pairs.dropped_images,
        dropped_poses=pairs.dropped_poses,
        image_stamp_issues=pairs.image_issues,
        pose_stamp_issues=pairs.pose_issues,
        pose_dt_ns_median=int(np.median(pairs.match.dt_ns)),
        pose_dt_ns_max=int(pairs.match.dt_ns.max()),
        pose_frame=scan.track.frame_id,
        pose_child_frame=scan.track.child_frame_id,
        warnings=tuple(warnings),
    )
    return report, _rows(name, scan, base, pairs, files, encodings)


@dataclass(frozen=True)
class _Scan:
    """Pass 1 over a recording: the image topic's header stamps and log times, the poses."""

    image_topic: Topic
    pose_topic: Topic
    image_stamps: IntArray
    image_log: IntArray
    track: PoseTrack
    kept: _KeptImages | None = None
    """The CompressedImage files written as they were read, if any."""


def _scan(bag: Bag, opts: _Options, files: ImageFiles | None = None) -> _Scan:
    """Check the topics, then read poses and image stamps (from the raw bytes where the
    layout allows), and write the CompressedImages kept as they are into ``files``."""
    if bag.message_count == 0:
        raise BagError(f"{bag.label} contains no messages")
    it = bag.topic(opts.image_topic, role="image topic")
    pt = bag.topic(opts.pose_topic, role="pose topic")
    check_decodable(bag, it, IMAGE_TYPES, "image")
    check_pose_topic(bag, pt, opts.tf)
    if it.name == pt.name:
        raise BagError(f"image and pose topic are the same ({it.name})")
    stamps = Stamps(bag, it)
    kept = None
    if files is not None and it.msgtype == COMPRESSED:
        kept = _KeptImages(bag, it, files, opts)
    img_stamp = array("q")  # packed: 8 bytes an image message
    img_log = array("q")
    poses = PoseCollector(bag, pt, opts.tf)
    static = {s.name: s for s in static_tf_topics(bag, pt)}
    for topic, t_log, raw in bag.scan([it.name, pt.name, *static]):
        if topic == it.name:
            img_stamp.append(stamps(raw))
            img_log.append(t_log)
            if kept is not None:
                kept.add(raw)
        elif topic in static:
            poses.add_static(static[topic], raw)
        else:
            poses.add(t_log, raw)
    return _Scan(
        image_topic=it,
        pose_topic=pt,
        image_stamps=np.array(img_stamp, dtype=np.int64),
        image_log=np.array(img_log, dtype=np.int64),
        track=poses.track(opts.match),
        kept=kept,
    )


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


class _KeptImages:
    """CompressedImages kept as they are (JPEG or PNG data, no conversion asked), written
    as pass 1 reads them: pass 2 need not read the image topic again.

    Off when the topic's first image needs a conversion (pass 2 does those, for the matched
    images only), and given up, its files deleted, if the disk fills up. Messages the raw
    reader cannot parse are left to pass 2 too, so they fail only if they are matched, as
    before. Holds two references per image message. The files are written in the calling
    thread: handing each one to a thread costs more than the write.
    """

    def __init__(self, bag: Bag, topic: Topic, files: ImageFiles, opts: _Options) -> None:
        self.fields = CompressedData(bag, topic)
        self.files = files
        self.image_format = opts.image_format
        self.progress = opts.progress
        self.reported = 0
        """Image messages reported to ``progress`` so far."""
        self.active = True
        self.decided = False
        self.ext: list[str] = []
        """Per image message: the extension of the file written, or ``""``."""
        self.formats: list[str] = []
        self._strings: dict[str, str] = {}

    def add(self, raw: bytes) -> None:
        """The next message of the image topic."""
        idx = len(self.ext)
        self.ext.append("")
        self.formats.append("")
        if not self.active:
            return
        try:
            cformat, cdata = self.fields(raw)
        except BagError:
            kept = None  # undeserialisable: an error only if it is matched (in pass 2)
        else:
            kept = kept_as_is(cdata, cformat, self.image_format)
            if kept is None and not self.decided:
                self.active = False
                return
        if kept is not None:
            self.decided = True
            data, ext = kept
            try:
                self.files.write(f"{idx:06d}.{ext}", data)
            except OSError as exc:
                if exc.errno not in _DISK_FULL:
                    raise
                self._give_up()
                return
            self.ext[idx] = self._strings.setdefault(ext, ext)
            self.formats[idx] = self._strings.setdefault(cformat, cformat)
        if self.progress is not None:
            self.progress(1)
            self.reported += 1

    def _give_up(self) -> None:
        """Delete the files written (the unmatched images may be what filled the disk): pass 2
        writes the matched ones."""
        for idx, ext in enumerate(self.ext):
            if ext:
                with contextlib.suppress(FileNotFoundError):  # the one that failed, say
                    self.files.remove(f"{idx:06d}.{ext}")
        self.active = False
        self.ext = [""] * len(self.ext)

    def collect(self, wanted: dict[int, int], paths: list[str], encodings: list[str]) -> None:
        """Fill ``paths`` and ``encodings`` of the matched images written, taking them out of
        ``wanted`` (image index -> slot); delete the files of the unmatched ones."""
        for idx, ext in enumerate(self.ext):
            if not ext:
                continue
            name = f"{idx:06d}.{ext}"
            slot = wanted.pop(idx, None)
            if slot is None:
                self.files.remove(name)
            else:
                paths[slot] = self.files.relative(name)
                encodings[slot] = f"compressed:{self.formats[idx]}"


@dataclass(frozen=True)
class _TimeBase:
    """The times images and poses are matched on."""

    name: Literal["header", "log"]
    image_t: IntArray
    pose_t: IntArray


def _time_base(bag: Bag, scan: _Scan, warnings: list[str]) -> _TimeBase:
    """Header stamps, unless a topic has no stamps at all."""
    track = scan.track
    all_zero = [
        t.name
        for t, s in ((scan.image_topic, scan.image_stamps), (scan.pose_topic, track.stamp_ns))
        if not s.any()
    ]
    if not all_zero:
        return _TimeBase("header", scan.image_stamps, track.stamp_ns)
    warnings.append(
        f"{bag.label}: every header stamp of {' and '.join(all_zero)} is zero, so images "
        "and poses are matched on LOG (record) time; log times include transport and "
        "recording delays, so check pose_dt_ns"
    )
    return _TimeBase("log", scan.image_log, track.log_ns)


@dataclass(frozen=True)
class _Pairs:
    """The images that got a pose, and what was dropped on the way."""

    rows: IntArray
    """Indices of the matched images among the image topic's messages, ascending."""
    match: Match
    poses: int
    """Poses used (after dropping invalid and duplicate ones)."""
    dropped_images: dict[str, int]
    dropped_poses: dict[str, int]
    image_issues: dict[str, int]
    pose_issues: dict[str, int]


def _pair(
    bag: Bag, scan: _Scan, base: _TimeBase, match: MatchOptions, warnings: list[str]
) -> _Pairs:
    """Drop zero stamps and unusable poses, then match (raises when nothing pairs)."""
    it, pt, track = scan.image_topic, scan.pose_topic, scan.track
    img_t, pose_t = base.image_t, base.pose_t
    img_issues = _stamp_issues(scan.image_stamps)
    pose_issues = _stamp_issues(track.stamp_ns)
    dropped_img: dict[str, int] = {}
    valid_img = img_t != 0
    if (nz := int((~valid_img).sum())) > 0:
        dropped_img["zero header stamp"] = nz
        warnings.append(f"{bag.label}: {nz} image(s) on {it.name} have a zero stamp: dropped")
    pose_valid = pose_t != 0
    dropped_pose: dict[str, int] = dict(track.dropped)
    if (nzp := int((~pose_valid).sum())) > 0:
        dropped_pose["zero header stamp"] = nzp
        warnings.append(f"{bag.label}: {nzp} pose(s) on {pt.name} have a zero stamp: dropped")
    p_t, p_xyz, p_q, more = clean_poses(pose_t, track.xyz, track.q, valid=pose_valid)
    dropped_pose |= more
    chained = track.tree is not None and match.mode == "interpolate"
    if p_t.size == 0 and not chained:
        raise BagError(f"{bag.label}: no usable pose on {pt.name} ({dropped_pose})")
    for what, issues in ((it.name, img_issues), (pt.name, pose_issues)):
        for kind in ("duplicate", "inversions"):
            if issues.get(kind) and base.name == "header":
                label = "duplicate stamps" if kind == "duplicate" else "stamp inversions"
                warnings.append(f"{bag.label}: {what} has {issues[kind]} {label}")

    cand = np.flatnonzero(valid_img)
    if chained:
        m = _lookup_match(track, img_t[cand], p_t, match)
    else:
        m = match_arrays(img_t[cand], p_t, p_xyz, p_q, match)
    for k, v in m.dropped.items():
        dropped_img[k] = dropped_img.get(k, 0) + v
    if m.image_rows.size == 0:
        raise BagError(
            _no_pairs_message(bag, it, pt, img_t=img_t[cand], pose_t=p_t, dropped=dropped_img)
        )
    return _Pairs(
        rows=cand[m.image_rows],
        match=m,
        poses=int(p_t.size),
        dropped_images=dropped_img,
        dropped_poses=dropped_pose,
        image_issues=img_issues,
        pose_issues=pose_issues,
    )


def _lookup_match(
    track: PoseTrack, img_t: IntArray, pose_t: IntArray, match: MatchOptions
) -> Match:
    """Interpolate mode through a TF chain: ``tree.lookup`` at each image stamp (every dynamic
    edge interpolated, static edges constant, the max_gap_ns rule per edge)."""
    assert track.tree is not None
    r = track.tree.lookup(
        track.frame_id,
        track.child_frame_id,
        img_t,
        max_gap_ns=match.max_gap_ns,
        missing="nan",
    )
    ok = np.asarray(r.valid, dtype=bool)
    rows = np.flatnonzero(ok)
    if pose_t.size:
        near = pose_t[nearest_stamp_index(pose_t, img_t[rows])]
    else:  # a static chain: no pose stamps
        near = np.zeros(rows.size, dtype=np.int64)
    return Match(
        rows,
        np.asarray(r.translation, dtype=np.float64)[rows],
        np.asarray(r.quaternion, dtype=np.float64)[rows],
        near,
        np.asarray(r.dt_ns, dtype=np.int64)[rows],
        chain_dropped(r.chain, r.failed_step, r.reason),
    )


def _stamp_issues(stamps: IntArray) -> dict[str, int]:
    nz = stamps[stamps != 0]
    issues = {
        "zero": int(stamps.size - nz.size),
        "duplicate": int(nz.size - np.unique(nz).size),
        "inversions": int(np.sum(np.diff(nz) < 0)) if nz.size > 1 else 0,
    }
    return {k: v for k, v in issues.items() if v}


def _no_pairs_message(
    bag: Bag, it: Topic, pt: Topic, *, img_t: IntArray, pose_t: IntArray, dropped: dict[str, int]
) -> str:
    why = "; ".join(f"{n} {k}" for k, n in dropped.items()) or "no images"
    msg = f"{bag.label}: no image on {it.name} was matched to a pose on {pt.name} ({why})"
    if img_t.size and pose_t.size:
        msg += (
            f"; image stamps span {seconds_text(float(img_t.min()))} .. "
            f"{seconds_text(float(img_t.max()))}, pose stamps "
            f"{seconds_text(float(pose_t.min()))} .. {seconds_text(float(pose_t.max()))}"
        )
        if img_t.max() < pose_t.min() or pose_t.max() < img_t.min():
            msg += " (they do not overlap: are the topics stamped with the same clock?)"
        else:
            msg += " (raise max_interval_ns=... / max_gap_ns=..., or try mode='interpolate')"
    return msg


def _write_images(
    bag: Bag, scan: _Scan, rows_idx: IntArray, files: ImageFiles, opts: _Options
) -> tuple[list[str], list[str]]:
    """Pass 2: stream the images, decode and write only the matched ones (those pass 1
    has not written).

    Returns the dataset-relative path and the source encoding of each matched image.
    """
    it, n_img, progress = scan.image_topic, int(scan.image_stamps.size), opts.progress
    wanted = {int(i): k for k, i in enumerate(rows_idx)}
    paths_out: list[str] = [""] * rows_idx.size
    encodings: list[str] = [""] * rows_idx.size
    reported = 0
    if scan.kept is not None:
        scan.kept.collect(wanted, paths_out, encodings)
        reported = scan.kept.reported
    step = progress if reported == 0 else None  # pass 1 reported: the rest comes at the end
    fields = CompressedData(bag, it) if it.msgtype == COMPRESSED and wanted else None
    fmt, quality, label = opts.image_format, opts.jpeg_quality, bag.label
    last = max(wanted, default=-1)
    idx = -1
    messages = bag.messages([it.name]) if wanted else iter(())  # pass 1 may have written all
    with EncodePool[tuple[int, str]](opts.encode_workers) as pool:
        for _, _, raw in messages:
            idx += 1
            if idx > last:
                break  # nothing more to write: do not read the rest of the recording
            slot = wanted.get(idx)
            if slot is not None:
                where = f"{label}: image message {idx + 1} on {it.name} (image_index {idx})"
                encode: Callable[[], tuple[Buffer, str]]
                if fields is not None:
                    cformat, cdata = fields(raw)
                    encode = functools.partial(
                        encode_compressed, cdata, cformat, fmt, quality=quality, where=where
                    )
                    encodings[slot] = f"compressed:{cformat}"
                else:
                    msg = bag.deserialize(raw, it)
                    encode = functools.partial(encode_raw, msg, fmt, quality=quality, where=where)
                    encodings[slot] = str(msg.encoding)
                for k, path in pool.submit(_image_job(files, slot, f"{idx:06d}", encode)):
                    paths_out[k] = path
            if step is not None:
                step(1)
                reported += 1
        for k, path in pool.finish():
            paths_out[k] = path
    if idx < last:
        raise BagError(
            f"{bag.label}: the image topic gave {idx + 1} messages on the second pass but "
            f"{n_img} on the first; the file changed while being read"
        )
    if progress is not None and n_img > reported:
        progress(n_img - reported)
    return paths_out, encodings


def _image_job(
    files: ImageFiles, slot: int, stem: str, encode: Callable[[], tuple[Buffer, str]]
) -> Callable[[], tuple[int, str]]:
    """Encode one image and write it as ``<stem>.<ext>``: ``(slot, dataset-relative path)``."""

    def job() -> tuple[int, str]:
        data, ext = encode()
        return slot, files.write(f"{stem}.{ext}", data)

    return job


def _rows(
    name: str,
    scan: _Scan,
    base: _TimeBase,
    pairs: _Pairs,
    image_paths: list[str],
    encodings: list[str],
) -> dict[str, Any]:
    """The frame table columns of one recording."""
    from labeltools.geometry import quat_to_yaw

    m, rows_idx = pairs.match, pairs.rows
    q = m.q
    return {
        "frame_id": [f"{name}/{i:06d}" for i in rows_idx],
        "sequence": [name] * rows_idx.size,
        "timestamp_ns": base.image_t[rows_idx],
        "image_path": image_paths,
        "x": m.xyz[:, 0],
        "y": m.xyz[:, 1],
        "yaw": quat_to_yaw(q),
        "z": m.xyz[:, 2],
        "qw": q[:, 0],
        "qx": q[:, 1],
        "qy": q[:, 2],
        "qz": q[:, 3],
        "pose_source": [f"bag:{scan.pose_topic.name}"] * rows_idx.size,
        "pose_dt_ns": m.dt_ns,
        "image_index": rows_idx.astype(np.int64),
        "image_encoding": encodings,
        "pose_stamp_ns": m.pose_stamp_ns,
        "log_time_ns": scan.image_log[rows_idx],
    }
