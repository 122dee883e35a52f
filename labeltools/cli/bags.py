"""``labeltools bag-info`` and ``bag-extract``: inspect bags, extract image–pose pairs."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from datetime import UTC, datetime
from functools import partial
from typing import TYPE_CHECKING, Any

import click

from labeltools._text import counted
from labeltools.bags.images import (
    DEFAULT_ENCODE_WORKERS,
    DEFAULT_IMAGE_FORMAT,
    IMAGE_FORMATS,
    JPEG_QUALITY,
    MAX_ENCODE_WORKERS,
)
from labeltools.cli._batch import (
    batch_from,
    batch_options,
    manifest_option,
    recordings_of,
    run_batch,
    select_shard,
    shard_of,
)
from labeltools.cli._common import (
    MS_LIMIT,
    F,
    Finite,
    choice_option,
    field_option,
    finite,
    milliseconds,
    onboard_camera_option,
    options_of,
    output_options,
    show_progress,
)
from labeltools.sync.options import MATCH_MODES, MatchOptions

if TYPE_CHECKING:
    from labeltools.bags import BagInfo, TopicStats
    from labeltools.camera import OnboardCamera

#: The library's defaults, which the options show and use.
_MATCH = MatchOptions()
#: An option whose default is the MatchOptions field it sets.
_match_option = partial(field_option, _MATCH)


def _tf_source(tf_frames: str | None) -> str:
    """The SOURCE (child) frame of ``--tf-frames TARGET,SOURCE`` / ``PARENT:CHILD``."""
    if not tf_frames:
        return "base_link"
    return tf_frames.replace(":", ",").split(",")[-1].strip() or "base_link"


def _camera(
    first: Any,
    image_topic: str,
    typedefs: dict[str, Any] | None,
    *,
    camera_frame: str | None,
    body_frame: str,
    info_topic: str | None,
    camera_file: str | None,
) -> OnboardCamera | None:
    """The card's onboard camera: from the first recording (TF mount, CameraInfo), with a
    camera file's parts taking precedence."""
    from labeltools.bags import open_bag
    from labeltools.bags.camera import bag_camera
    from labeltools.camera import read_onboard_camera

    with open_bag(first, typedefs=typedefs) as bag:
        camera = bag_camera(
            bag,
            image_topic,
            camera_frame=camera_frame,
            body_frame=body_frame,
            info_topic=info_topic,
        )
    if camera_file is None:
        return camera
    given = read_onboard_camera(camera_file)
    return given if camera is None else camera.merged(given)


def _typedefs(paths: Sequence[str]) -> dict[str, Any] | None:
    if not paths:
        return None
    from labeltools.bags import load_typedefs

    return load_typedefs(paths)


_msg_option = click.option(
    "--msg",
    "typedefs",  # the library parameter the definitions go to (so messages name --msg)
    multiple=True,
    type=click.Path(),
    help="Message definitions (.msg/.idl file, or a folder containing <package>/msg/*.msg) for "
    "types the bag does not embed. Repeatable.",
)


# ----------------------------------------------------------------------------- bag-info


@click.command("bag-info")
@click.argument("bags", nargs=-1, required=True, type=click.Path())
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON.")
@click.option(
    "--no-scan",
    is_flag=True,
    help="Read only the bag index (counts, log times); skip reading header stamps.",
)
@_msg_option
def bag_info(
    bags: tuple[str, ...], as_json: bool, no_scan: bool, typedefs: tuple[str, ...]
) -> None:
    """Show topics, types, counts, time ranges (log and header stamps) and rates of BAGS.

    Each BAG is a ROS1 .bag, a ROS2 bag directory (sqlite3 or mcap), a .db3 or an .mcap
    file. Warns about zero stamps, stamps that are not monotonic, duplicate stamps,
    simulation-time stamps recorded with wall-clock log times, and late topics.

    \b
    Example:
      labeltools bag-info run1.bag
      labeltools bag-info rosbag2_2024_05_01/ --json
    """
    from labeltools.bags import bag_info as info_of

    defs = _typedefs(typedefs)
    infos = [info_of(b, scan=not no_scan, typedefs=defs) for b in bags]
    if as_json:
        out: Any = [i.to_json() for i in infos]
        click.echo(json.dumps(out[0] if len(out) == 1 else out, indent=2))
        return
    from labeltools.cli._flags import option_flags

    flags = option_flags([click.get_current_context().command])
    click.echo("\n\n".join(format_info(i, flags=flags) for i in infos))


def _when(ns: int | None, *, date: bool = True) -> str:
    from labeltools.bags.info import WALL_CLOCK_MIN_NS

    if ns is None:
        return "-"
    if ns >= WALL_CLOCK_MIN_NS:
        dt = datetime.fromtimestamp(ns // 1_000_000_000, tz=UTC)
        ms = (ns % 1_000_000_000) // 1_000_000
        return dt.strftime("%Y-%m-%d %H:%M:%S" if date else "%H:%M:%S") + f".{ms:03d}"
    return f"{ns / 1e9:.3f} s"


def _range(a: int | None, b: int | None) -> str:
    """``a .. b``; wall-clock ends on the same day show the date once, and 'UTC'."""
    from labeltools.bags.info import WALL_CLOCK_MIN_NS

    if a is None or b is None:
        return "-"
    if a >= WALL_CLOCK_MIN_NS and b >= WALL_CLOCK_MIN_NS:
        same_day = _when(a)[:10] == _when(b)[:10]
        return f"{_when(a)} .. {_when(b, date=not same_day)} UTC"
    return f"{_when(a)} .. {_when(b)}"


def _span(a: int | None, b: int | None) -> str:
    if a is None or b is None:
        return "-"
    return f"{_range(a, b)} ({(b - a) / 1e9:.3f} s)"


def _hz(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f}"


def _seconds(ns: int) -> str:
    s = ns / 1e9
    if abs(s) >= 1e4:
        return f"{s:+.4g} s"
    if abs(s) >= 1:
        return f"{s:+.3f} s"
    return f"{s * 1e3:+.1f} ms"


def _offset(t: TopicStats) -> str:
    if t.log_minus_stamp_median_ns is None:
        return "-"
    lo, hi = t.log_minus_stamp_min_ns or 0, t.log_minus_stamp_max_ns or 0
    return f"{_seconds(t.log_minus_stamp_median_ns)} (spread {_seconds(hi - lo).lstrip('+')})"


def _stamps(t: TopicStats) -> str:
    if t.has_header is None:
        return "?" if not t.defined else "-"
    if not t.has_header:
        return "(no header)"
    if t.stamp_start_ns is None:
        return "all zero" if t.count else "-"
    text = _range(t.stamp_start_ns, t.stamp_end_ns)
    if t.stamp_clock == "sim":
        text += " (sim time)"
    flags = counted(
        ((t.zero_stamps, "zero"), (t.duplicate_stamps, "dup"), (t.inversions, "inversions"))
    )
    return text + (f" [{flags}]" if flags else "")


_FORMATS = {
    "ros1": "ROS1 bag",
    "ros2-sqlite3": "ROS2 bag (sqlite3)",
    "ros2-mcap": "ROS2 bag (mcap)",
    "sqlite3": "ROS2 sqlite3 file",
    "mcap": "MCAP",
}


def format_info(info: BagInfo, *, flags: dict[str, tuple[str, bool]] | None = None) -> str:
    """The readable bag-info report of one recording.

    ``flags`` (see :func:`~labeltools.cli._flags.option_flags`) rewrites the parameters the
    warnings name (``typedefs=PATH``) as the command's flags (``--msg PATH``).
    """
    kind = _FORMATS.get(info.format, info.format)
    if info.profile is not None:
        kind += f" ({info.profile or 'no'} profile)"
    lines = [
        f"{info.path}",
        f"  format    {kind}",
        f"  messages  {info.message_count} on {len(info.topics)} topics",
        f"  log time  {_span(info.log_start_ns, info.log_end_ns)}",
        "",
    ]
    header = ("topic", "type", "msgs", "log Hz", "header stamps", "stamp Hz", "log - stamp")
    rows = [
        (
            t.topic,
            t.msgtype + ("" if t.defined else " (no definition)"),
            str(t.count),
            _hz(t.log_rate_hz),
            _stamps(t) if info.scanned else "(not scanned)",
            _hz(t.stamp_rate_hz),
            _offset(t),
        )
        for t in info.topics
    ]
    widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
    right = {2, 3, 5}
    for r in [header, *rows]:
        cells = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(r, widths, strict=True))
        ]
        lines.append("  " + "  ".join(cells).rstrip())
    for t in info.topics:
        if t.tf_edges:
            shown = t.tf_edges if len(t.tf_edges) <= 8 else t.tf_edges[:6]
            edges = ", ".join(f"{e.parent} -> {e.child} ({e.count})" for e in shown)
            if len(shown) < len(t.tf_edges):
                edges += f", ... ({len(t.tf_edges)} in all; --json lists them)"
            lines.append(f"  {t.topic} frames: {edges}")
    if info.tf_tree:
        lines += ["", *(f"  {line}" for line in info.tf_tree.splitlines()), ""]
    usable = [
        f"{t.topic} ({t.role})"
        for t in info.topics
        if t.role and t.count and not (t.role == "tf" and "static" in t.topic)
    ]
    if usable:
        lines.append(f"  bag-extract can use: {', '.join(usable)}")
    from labeltools.cli._flags import to_flags

    lines += [f"  warning: {to_flags(w, flags or {})}" for w in info.warnings]
    return "\n".join(lines)


# ----------------------------------------------------------------------------- bag-extract


# The millisecond options are converted to the library's nanosecond parameters as they are
# parsed, and named after them, so a library message naming ``max_interval_ns=...`` shows
# the flag (see labeltools.cli._flags).


def _ns_to_ms(ns: int | None) -> float:
    return math.inf if ns is None else ns / 1e6


def _interval_ns(ctx: click.Context, param: click.Parameter, ms: float | None) -> int | None:
    """``--max-interval-ms`` as ``max_interval_ns`` (``inf``: None, no limit)."""
    if ms is None or math.isinf(ms):
        return None
    return round(ms * 1e6)


def _gap_ns(ctx: click.Context, param: click.Parameter, ms: float) -> int:
    """``--max-gap-ms`` as ``max_gap_ns`` (at least 1 ns)."""
    return max(1, round(ms * 1e6))


class _MillisecondsOrInf(Finite):
    """:func:`milliseconds` that also takes the word ``inf`` (no limit, as documented).

    Only the word: a number too large for a float (``1e400``) is still refused.
    """

    name = "milliseconds or inf"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, str) and value.strip().lower() in ("inf", "infinity", "+inf"):
            return math.inf
        if isinstance(value, float) and math.isinf(value) and value > 0:
            return value  # the default, or a value already converted
        return super().convert(value, param, ctx)


def _ms_option(
    flag: str, *, type: Finite, to_ns: Callable[..., int | None], help: str
) -> Callable[[F], F]:
    """``--max-X-ms``: MatchOptions' ``max_X_ns`` in milliseconds, converted by ``to_ns``."""
    field = flag.removeprefix("--").removesuffix("-ms").replace("-", "_") + "_ns"
    return _match_option(flag, field, type=type, convert=_ns_to_ms, callback=to_ns, help=help)


#: Largest --age-penalty: ROS uses 0.1; far beyond 1e6 the pairing no longer changes, and
#: near 1e300 its arithmetic overflows.
MAX_AGE_PENALTY = 1e6


@click.command("bag-extract")
@click.argument("bags", nargs=-1, type=click.Path())
@click.option(
    "--image-topic",
    help="sensor_msgs Image or CompressedImage topic (required unless every --manifest row "
    "gives image_topic).",
)
@click.option(
    "--pose-topic",
    help="Odometry, PoseStamped, PoseWithCovarianceStamped, TransformStamped or /tf topic "
    "(required unless every --manifest row gives pose_topic).",
)
@manifest_option
@_match_option(
    "--mode",
    type=click.Choice(MATCH_MODES),
    help="approx: ApproximateTime pairs; interpolate: the pose at each image stamp.",
)
@_match_option(
    "--age-penalty",
    type=finite(min=0, max=MAX_AGE_PENALTY),
    help="ApproximateTime age penalty.",
)
@_ms_option(
    "--max-interval-ms",
    type=_MillisecondsOrInf(min=0, max=MS_LIMIT),
    to_ns=_interval_ns,
    help="approx: largest image-pose stamp difference of a pair ('inf' for no limit).",
)
@_match_option(
    "--queue-size",
    type=click.IntRange(min=1),
    show_default=False,
    help="ApproximateTime queue size.",
)
@_match_option(
    "--flush",
    is_flag=True,
    help="approx: also emit the sets a final flush gives.",
)
@_ms_option(
    "--max-gap-ms",
    type=milliseconds(min=0, min_open=True),
    to_ns=_gap_ns,
    help="interpolate: only between poses closer than this.",
)
@click.option(
    "--tf-frames",
    metavar="TARGET,SOURCE",
    default=None,
    help="Pose of frame SOURCE in frame TARGET (e.g. map,base_link), composed through the "
    "/tf and /tf_static tree (PARENT:CHILD, one edge, also works).",
)
@choice_option(
    "--image-format",
    choices=IMAGE_FORMATS,
    default=DEFAULT_IMAGE_FORMAT,
    help="keep: CompressedImage bytes as they are, raw images as PNG; jpg/png: re-encode "
    "when the source is not already that format.",
)
@click.option(
    "--jpeg-quality",
    type=click.IntRange(1, 100),
    default=JPEG_QUALITY,
    show_default=True,
    help="Quality when encoding JPEG.",
)
@click.option(
    "--encode-workers",
    type=click.IntRange(1, MAX_ENCODE_WORKERS),
    default=DEFAULT_ENCODE_WORKERS,
    show_default="2, or 1 on a single CPU",  # not the number: the reference stays the same
    help="Threads that encode and write images while the recording is read (PNG encoding is "
    "the slow part of raw images). The output is the same for any number.",
)
@click.option(
    "--merge",
    is_flag=True,
    help="Read all BAGS as parts of one ROS1 recording (one sequence) instead of one each.",
)
@click.option(
    "--camera-frame",
    metavar="FRAME",
    help="TF frame of the onboard camera: its mount on the robot (from --body-frame, through "
    "/tf_static and /tf) goes into the card. A frame named *optical* is taken as z forward, "
    "any other as a REP 103 frame (x forward).",
)
@click.option(
    "--body-frame",
    metavar="FRAME",
    help="The robot frame the mount is measured from [default: SOURCE of --tf-frames, else "
    "base_link].",
)
@click.option(
    "--camera-info-topic",
    metavar="TOPIC",
    help="CameraInfo topic giving the intrinsics [default: camera_info beside the image "
    "topic, when recorded].",
)
@onboard_camera_option
@_msg_option
@batch_options
@output_options("Dataset directory to create (must not exist unless --overwrite).")
def bag_extract(
    *,
    bags: tuple[str, ...],
    image_topic: str | None,
    pose_topic: str | None,
    manifest: str | None,
    merge: bool,
    typedefs: tuple[str, ...],
    camera_frame: str | None,
    body_frame: str | None,
    camera_info_topic: str | None,
    onboard_camera: str | None,
    output: str,
    overwrite: bool,
    **params: Any,
) -> None:
    """Match images with poses in BAGS and write them as a dataset.

    Each BAG (ROS1 .bag, ROS2 bag directory, .db3 or .mcap; quoted globs such as
    'runs/*.mcap' are expanded by labeltools) becomes one sequence named after it, or as
    its --manifest row says. Pairs are matched on header stamps (log times only if a
    topic's stamps are all zero, with a warning). Nothing is written if anything goes
    wrong, unless --keep-going.

    \b
    Examples:
      labeltools bag-extract run1.bag --image-topic /camera/image_raw --pose-topic /odom -o ds/
      labeltools bag-extract sim_run/ --image-topic /cam/compressed --pose-topic /tf \\
          --tf-frames map,base_link --mode interpolate --max-gap-ms 100 -o ds/
      labeltools bag-extract 'fleet/*.mcap' --image-topic /cam --pose-topic /odom \\
          --workers 2 --keep-going --resume -o fleet_ds/
    """
    from labeltools.bags import extract, open_bag

    defs = _typedefs(typedefs)
    match = options_of(MatchOptions, params)
    batch = batch_from(params)
    shard = shard_of(params)
    items: list[Any] = recordings_of(bags, manifest, merge=merge)
    _need_topics(items, image_topic=image_topic, pose_topic=pose_topic)
    if shard is not None:
        items = select_shard(shard, items)
    first = items[0]
    camera = _camera(
        getattr(first, "paths", first),
        getattr(first, "image_topic", None) or image_topic or "",
        defs,
        camera_frame=camera_frame,
        body_frame=body_frame or _tf_source(params.get("tf_frames")),
        info_topic=camera_info_topic,
        camera_file=onboard_camera,
    )
    total: int | None = None
    if show_progress() and not batch.resume:
        total = 0
        for item in items:
            topic = str(getattr(item, "image_topic", None) or image_topic)
            with open_bag(getattr(item, "paths", item), typedefs=defs) as bag:
                total += bag.topic(topic, role="image topic").count
    step = partial(
        extract,
        items,
        output,
        image_topic=image_topic or "",
        pose_topic=pose_topic or "",
        match=match,
        typedefs=defs,
        camera=camera,
        overwrite=overwrite,
        batch=batch,
        **params,
    )
    run_batch(step, "extracting images", len(items), length=total)


def _need_topics(items: Sequence[Any], *, image_topic: str | None, pose_topic: str | None) -> None:
    """--image-topic and --pose-topic, unless every manifest row gives its own."""
    for flag, given, field in (
        ("--image-topic", image_topic, "image_topic"),
        ("--pose-topic", pose_topic, "pose_topic"),
    ):
        if given:
            continue
        missing = next((it for it in items if not getattr(it, field, None)), None)
        if missing is not None:
            where = getattr(missing, "where", None) or str(missing)
            raise click.UsageError(
                f"{flag} is needed: {where} names no {field}; give {flag} (or the manifest "
                f"column {field} on every row)"
            )
