"""``labeltools export``: write a dataset as Hugging Face Parquet shards or WebDataset tars, or
in a visual-localisation layout (Cambridge, 7-Scenes, TUM, COLMAP, kapture)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import click

from labeltools.cli._common import (
    READ_ROOT_HELP,
    F,
    finite,
    image_root_option,
    output_option,
    overwrite_option,
    progress,
    report_done,
)
from labeltools.exports import ExportOptions, ShardOptions, TumOptions

if TYPE_CHECKING:
    from pathlib import Path

    from labeltools.dataset import Dataset

_SHARD_MB_LIMIT = 1e6  # 1 TB: far above any sensible shard, small enough for an int


shard_mb_option = click.option(
    "--max-shard-mb",
    type=finite(min=0, max=_SHARD_MB_LIMIT, min_open=True),
    default=ShardOptions.max_shard_bytes / 1e6,
    show_default=True,
    help="Upper bound of one shard file in MB (10^6 bytes); an image larger than this "
    "gets a shard of its own.",
)
unsplit_option = click.option(
    "--unsplit-as",
    metavar="SPLIT",
    help="Export frames that have no split as split SPLIT (e.g. train, unsplit). "
    "Default: refuse them.",
)


@click.group("export")
def export_group() -> None:
    """Write DATASET in a format training or localisation code reads.

    `hf` (Parquet) and `webdataset` (tar) stream to training code; `cambridge`, `7scenes`,
    `tum`, `colmap` and `kapture` are the visual-localisation layouts, with camera poses in
    metres in each one's own convention (they need the onboard camera: the card's, or
    --onboard-camera FILE). All but `tum` write each split apart and refuse frames without
    a split unless --unsplit-as says where they go. docs/exports.md shows how to load them.

    \b
    Example:
      labeltools export hf final/ -o final-hf/
      labeltools export webdataset final/ -o final-wds/ --max-shard-mb 200
      labeltools export colmap final/ -o final-colmap/ --onboard-camera onboard.yaml
    """


def _read(
    dataset: str, output: str, overwrite: bool, image_roots: dict[str, str] | None = None
) -> Dataset:
    from labeltools._io import check_output
    from labeltools.dataset import read_dataset

    # Refuse a bad output before reading (and stat-ing) a big dataset.
    check_output(output, overwrite=overwrite, inputs=[dataset], kind="export")
    return read_dataset(dataset, image_roots=image_roots)


def _export(
    exporter: Callable[..., tuple[Path, Any]],
    kind: type[ExportOptions],
    label: str = "Writing poses and images",
    *,
    dataset: str,
    output: str,
    image_roots: dict[str, str] | None = None,
    max_shard_mb: float | None = None,
    **flags: Any,
) -> None:
    """Run ``exporter`` on DATASET with a progress bar, then show its report.

    The options are a ``kind`` made of ``flags`` (its fields) and ``max_shard_mb`` (in MB).
    """
    if max_shard_mb is not None:
        flags["max_shard_bytes"] = max(1, round(max_shard_mb * 1e6))
    options = kind(**flags)
    ds = _read(dataset, output, options.overwrite, image_roots)
    with progress(len(ds), label) as update:
        _, report = exporter(ds, output, dataclasses.replace(options, progress=update))
    report_done(report, wrote=output)


@export_group.command("hf")
@click.argument("dataset", type=click.Path())
@output_option("Output folder (must not exist unless --overwrite).")
@shard_mb_option
@unsplit_option
@overwrite_option
@image_root_option(READ_ROOT_HELP)
def hf(**flags: Any) -> None:
    """Hugging Face layout: data/<split>-00000-of-000NN.parquet + README.md.

    Images are embedded (the folder is self-contained); the README's YAML maps each split
    to its files, so `datasets.load_dataset(DIR)` gives a DatasetDict with the dataset's
    train/val/test splits and an Image column. Upload the folder as it is to the Hub.

    \b
    Example:
      labeltools export hf final/ -o final-hf/
      python -c "import datasets; print(datasets.load_dataset('final-hf'))"
    """
    from labeltools.exports.hf import export_hf

    _export(export_hf, ShardOptions, "Writing Parquet shards", **flags)


@export_group.command("webdataset")
@click.argument("dataset", type=click.Path())
@output_option("Output folder (must not exist unless --overwrite).")
@shard_mb_option
@click.option(
    "--max-shard-frames",
    type=click.IntRange(min=1),
    help="At most this many samples per shard (default: size bound only).",
)
@unsplit_option
@overwrite_option
@image_root_option(READ_ROOT_HELP)
def webdataset(**flags: Any) -> None:
    """WebDataset tar shards: <split>-000000.tar, each sample <key>.png + <key>.json.

    The JSON holds frame_id, sequence, timestamp_ns, split, units, pose (x, y, yaw, ...),
    room and zone; export.json lists each split's shards as a brace URL.

    \b
    Example:
      labeltools export webdataset final/ -o final-wds/ --max-shard-mb 200
    """
    from labeltools.exports.webdataset import export_webdataset

    _export(export_webdataset, ShardOptions, "Writing tar shards", **flags)


# ----------------------------------------------------------------------------- localisation

camera_option = click.option(
    "--onboard-camera",
    "onboard_camera",
    type=click.Path(dir_okay=False),
    metavar="FILE",
    help="Onboard camera file (OpenCV YAML: camera_matrix, distortion_coefficients, "
    "image_width, image_height; mount_translation_m and mount_rotation for the mount), put "
    "over the card's camera. Default: the card's.",
)
copy_option = click.option(
    "--copy-images",
    is_flag=True,
    help="Copy the images (default: symbolic links to the dataset's image files).",
)


def _split_export(f: F) -> F:
    """The options every split-wise localisation export takes (TUM has its own)."""
    for option in reversed(
        (
            click.argument("dataset", type=click.Path()),
            output_option("Output folder (must not exist unless --overwrite)."),
            camera_option,
            unsplit_option,
            copy_option,
            overwrite_option,
            image_root_option(READ_ROOT_HELP),
        )
    ):
        f = option(f)
    return f


@export_group.command("cambridge")
@_split_export
def cambridge(**flags: Any) -> None:
    """Cambridge Landmarks layout: dataset_train.txt / dataset_test.txt + images.

    Each line is `image X Y Z W P Q R`: the camera centre in metres and the world-to-camera
    quaternion (w first), after 3 header lines. Other splits go to dataset_<split>.txt
    (dataset_val.txt), which PoseNet-style loaders ignore. Needs the onboard camera's mount.

    \b
    Example:
      labeltools export cambridge final/ -o final-cambridge/
    """
    from labeltools.exports.cambridge import export_cambridge

    _export(export_cambridge, ExportOptions, **flags)


@export_group.command("7scenes")
@_split_export
def sevenscenes(**flags: Any) -> None:
    """7-Scenes layout: seq-XX/frame-XXXXXX.color.png + .pose.txt, TrainSplit/TestSplit.txt.

    Pose files are 4x4 camera-to-world matrices in metres. Each (sequence, split) pair
    becomes one seq-XX folder (export.json maps them back); other splits are listed in
    <Split>Split.txt (ValSplit.txt). Needs the onboard camera's mount.

    \b
    Example:
      labeltools export 7scenes final/ -o final-7scenes/
    """
    from labeltools.exports.sevenscenes import export_7scenes

    _export(export_7scenes, ExportOptions, **flags)


@export_group.command("tum")
@click.argument("dataset", type=click.Path())
@output_option("Output folder (must not exist unless --overwrite).")
@click.option(
    "--pose",
    type=click.Choice(["body", "camera"]),
    default=TumOptions.pose,
    show_default=True,
    help="Robot (body) poses, or onboard camera poses (needs the camera's mount).",
)
@camera_option
@overwrite_option
@image_root_option(READ_ROOT_HELP)
def tum(**flags: Any) -> None:
    """TUM trajectories: <sequence>.txt with `timestamp tx ty tz qx qy qz qw` lines.

    One file per sequence, every frame in time order whatever its split; seconds, metres,
    body- (or camera-) to-world quaternions x-first, as evo reads them. Frames without a
    timestamp are refused.

    \b
    Example:
      labeltools export tum final/ -o final-tum/
      evo_traj tum final-tum/run1.txt --plot
    """
    from labeltools.exports.tum import export_tum

    _export(export_tum, TumOptions, **flags)


@export_group.command("colmap")
@_split_export
def colmap(**flags: Any) -> None:
    """COLMAP text models sparse/<split>/ with known poses, images/, hloc query lists.

    images.txt holds world-to-camera poses (QW QX QY QZ, T = -R_cw C in metres);
    cameras.txt the onboard camera (PINHOLE, OPENCV or FULL_OPENCV, COLMAP's principal
    point). queries/<split>_with_intrinsics.txt lists every split but train for hloc.
    Needs the onboard camera's intrinsics and mount.

    \b
    Example:
      labeltools export colmap final/ -o final-colmap/
      python -c "import pycolmap; print(pycolmap.Reconstruction('final-colmap/sparse/train'))"
    """
    from labeltools.exports.colmap import export_colmap

    _export(export_colmap, ExportOptions, **flags)


@export_group.command("kapture")
@_split_export
def kapture(**flags: Any) -> None:
    """kapture: mapping/ (train) and query/ (test) kaptures, other splits by name.

    Each has sensors/sensors.txt (the onboard camera), records_camera.txt,
    trajectories.txt (world-to-camera, metres) and records_data/ (the images). Needs the
    onboard camera's intrinsics and mount.

    \b
    Example:
      labeltools export kapture final/ -o final-kapture/
    """
    from labeltools.exports.kapture import export_kapture

    _export(export_kapture, ExportOptions, **flags)
