"""``labeltools import cold|cambridge|7scenes``: turn public dataset trees into datasets."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import click

from labeltools.cli._batch import parallel_from, parallel_options
from labeltools.cli._common import (
    field_option,
    finite,
    image_root_option,
    output_options,
    progress,
    report_done,
)
from labeltools.importers import CambridgeOptions, ColdOptions, ImportReport

_SKIP_HELP = "Skip malformed lines and report them, instead of failing on the first."
_ROOT_HELP = (
    "Store the image paths under PATH relative to the named root NAME (@NAME/...), recorded "
    "in the card, so that the dataset reads on a machine that mounts the tree elsewhere "
    "(there: --image-root NAME=PATH or LABELTOOLS_IMAGE_ROOT_<NAME>); repeatable. Default: "
    "absolute paths."
)

# Input folders are checked by the importers, not by click: their messages say what a
# sequence or scene folder must hold, and a bad input is one `error:` line with exit 1.
_INPUT_DIR = click.Path(path_type=str)


def _run(importer: Callable[..., Path], *inputs: Any, output: str, **options: Any) -> None:
    """Run ``importer(*inputs, output, **options)``, then show its report."""
    reports: list[ImportReport] = []
    with progress(None, "importing"):
        importer(*inputs, output, on_report=reports.append, **options)
    report_done(reports[0], wrote=output)


@click.group(name="import")
def import_group() -> None:
    """Import a public dataset tree (COLD, Cambridge Landmarks, 7-Scenes) as a dataset.

    Poses and labels are read exactly as the dataset defines them and converted to the
    labeltools conventions (docs/datasets/). Images stay where they are: image_path holds
    absolute paths into the tree, or, with --image-root NAME=PATH, paths relative to that
    named root (@NAME/...), portable to a machine that mounts the tree elsewhere.

    \b
    Example:
      labeltools import cold COLD/freiburg/seq1_cloudy1 -o cold_seq1/
      labeltools import cambridge KingsCollege/ --check-images -o kings/
      labeltools import 7scenes chess/ -o chess/
    """


@import_group.command(name="cold")
@click.argument("seqdirs", nargs=-1, required=True, type=_INPUT_DIR)
@output_options()
@click.option(
    "--lab",
    help="Lab name (freiburg, ljubljana, saarbruecken, ...); default: from the path, where a "
    "folder that is no known lab is used as the lab with a warning.",
)
@click.option(
    "--part",
    help="Part A or B; default: from the path (.../partA/seq/), else null.",
)
@field_option(
    ColdOptions,
    "--camera",
    type=click.Choice(["std", "omni"]),
    help="Which camera's images the listing is matched against (std_cam/ or omni_cam/).",
)
@click.option(
    "--odometry", is_flag=True, help="Also read odom_scans/odom.tdf into odometry.parquet."
)
@click.option("--require-images", is_flag=True, help="Fail if a listed image is missing on disk.")
@click.option("--skip-bad-lines", is_flag=True, help=_SKIP_HELP)
@click.option("--name", help="Dataset name for the card (default: from the sequences).")
@image_root_option(_ROOT_HELP)
@parallel_options
def cold(
    seqdirs: tuple[str, ...],
    output: str,
    camera: str,
    **options: Any,
) -> None:
    """Import COLD sequences (poses from the image names, rooms from places.lst).

    Each SEQDIR is one extracted sequence such as seq1_cloudy1/ with
    localization/places.lst, laid out as COLD/<lab>/<seq>/ or COLD/<lab>/part<A|B>/<seq>/;
    several sequences make one dataset whose sequence column is <lab>/<part>/<seq>
    (<lab>/<seq> when the part is not known). Missing images are reported and flagged, not
    dropped; an image linked to a file outside the sequence is refused.

    \b
    Example:
      labeltools import cold COLD/freiburg/partA/seq1_cloudy1 COLD/freiburg/partA/seq2_cloudy1 \\
          --odometry -o cold_freiburg/
      labeltools import cold COLD/ljubljana/seq1_cloudy1 -o cold_ljubljana/
      labeltools import cold COLD/ljubljana/seq1_cloudy1 --part A -o cold_ljubljana_a/
      labeltools import cold COLD/*/part?/seq* --workers 4 -o cold_all/
    """
    from labeltools.importers import import_cold

    parallel = parallel_from(options)
    _run(
        import_cold,
        list(seqdirs),
        output=output,
        camera="omni" if camera == "omni" else "std",
        parallel=parallel,
        **options,
    )


@import_group.command(name="cambridge")
@click.argument("scenedir", type=_INPUT_DIR)
@output_options()
@click.option("--check-images", is_flag=True, help="Verify that every listed image exists.")
@click.option(
    "--keep-absurd",
    is_flag=True,
    help="Keep frames with absurd positions (flagged position_absurd) instead of excluding them.",
)
@field_option(
    CambridgeOptions,
    "--max-abs-position",
    type=finite(min=0, min_open=True),
    help="Metres (> 0); a camera centre with a larger |coordinate| is absurd.",
)
@click.option("--skip-bad-lines", is_flag=True, help=_SKIP_HELP)
@click.option("--name", help="Dataset name for the card (default: from the scene).")
@image_root_option(_ROOT_HELP)
def cambridge(scenedir: str, output: str, **options: Any) -> None:
    """Import a Cambridge Landmarks scene (dataset_train.txt / dataset_test.txt).

    Orientations are converted from the files' world-to-camera quaternions to
    camera-to-world; split comes from the file, sequence from the image folder.

    \b
    Example:
      labeltools import cambridge KingsCollege/ --check-images -o kings/
    """
    from labeltools.importers import import_cambridge

    _run(import_cambridge, scenedir, output=output, **options)


@import_group.command(name="7scenes")
@click.argument("scenedir", type=_INPUT_DIR)
@output_options()
@click.option("--require-images", is_flag=True, help="Fail if a pose has no .color.png next to it.")
@click.option("--skip-bad-lines", is_flag=True, help=_SKIP_HELP)
@click.option("--name", help="Dataset name for the card (default: from the scene).")
@image_root_option(_ROOT_HELP)
def sevenscenes(scenedir: str, output: str, **options: Any) -> None:
    """Import a 7-Scenes scene (seq-XX/frame-XXXXXX.pose.txt, TrainSplit/TestSplit.txt).

    \b
    Example:
      labeltools import 7scenes chess/ -o chess_ds/
    """
    from labeltools.importers import import_7scenes

    _run(import_7scenes, scenedir, output=output, **options)
