"""Cambridge Landmarks export: PoseNet's ``dataset_train.txt`` / ``dataset_test.txt`` layout.

The folder written by :func:`export_cambridge` is a scene directory as PoseNet-style
loaders (and :func:`labeltools.importers.import_cambridge`) read it::

    dataset_train.txt          3 header lines, then "<image> X Y Z W P Q R" per frame
    dataset_val.txt            the same, for every other split (see below)
    dataset_test.txt
    run1/000000.png            the images (links, or copies with copy_images=True)
    README.md, export.json     what this is; units, conventions, camera (machine-readable)

* ``X Y Z``: the camera centre in the dataset's world frame, in **metres** (a millimetre
  dataset is scaled by 1e-3).
* ``W P Q R``: w-first unit quaternion of the **world-to-camera** rotation R_cw (the
  VisualSFM convention of the original files): a world point X is ``R_cw (X - C)`` in
  camera coordinates, the camera looking along its +z (OpenCV optical frame).
* Camera poses come from the robot poses and the onboard camera's mount
  (:func:`labeltools.camera.camera_poses`), so a mount is required; a dataset whose rows
  already are camera poses has the identity mount.
* One listing per split, ``dataset_<split>.txt``. Loaders of the original read only
  train and test: ``dataset_val.txt`` is there for you to use (or ignore); it is never
  merged into train.
* Images are named ``<sequence>/<frame id>.<ext>`` (see :func:`frame_names`), so the
  first folder is the sequence, as in the original's ``seqN/`` folders.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from labeltools._typing import PathLike
from labeltools.exports._poses import (
    Job,
    Layout,
    PoseExportReport,
    PoseSplit,
    SplitFormat,
    export_poses,
    extra_split_notes,
    fmt,
    image_names,
    world_poses,
    write_lines,
)

if TYPE_CHECKING:
    from typing import Unpack

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions, PoseParams

__all__ = ["CONVENTIONS", "export_cambridge"]

#: What each value of a listing line means.
CONVENTIONS: dict[str, str] = {
    "image": "image path relative to the scene folder; its first folder is the sequence",
    "X Y Z": "camera centre in the world frame, metres",
    "W P Q R": "world-to-camera rotation R_cw as a w-first unit quaternion (W >= 0); "
    "camera frame: x right, y down, z forward (OpenCV)",
}

_HEADER = (
    "labeltools export (Cambridge Landmarks layout)",
    "ImageFile, Camera Position [X Y Z W P Q R]: camera centre (m), world-to-camera quaternion",
    "",
)
_RESERVED = ("README.md", "export.json")


def _listing(split: str) -> str:
    """The listing file of ``split``: ``dataset_<split>.txt``."""
    return f"dataset_{split}.txt"


def export_cambridge(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[PoseParams],
) -> tuple[Path, PoseExportReport]:
    """Write ``dataset`` as a Cambridge Landmarks scene folder (see the module doc).

    Takes ``onboard_camera`` (its mount places the camera on the robot), ``unsplit_as``,
    ``copy_images``, ``overwrite`` and ``progress``, in ``options`` or as keywords:
    :class:`~labeltools.exports.ExportOptions` says what each does.

    Returns:
        The output path and a :class:`~labeltools.exports.PoseExportReport`.

    Raises:
        TypeError: a keyword it does not take (the message names those it does).
        ConfigError: no onboard camera mount (in the card or ``onboard_camera``).
        InputError: frames without a split (and no ``unsplit_as``), missing images, a
            frame without a usable pose.
        OutputError: ``output`` exists, is an input, or cannot be written.
    """
    return export_poses(_FORMAT, dataset, output, options, overrides)


def _plan(job: Job) -> Layout:
    poses = world_poses(job.ds, job.camera, pose="camera")
    q_cw = poses.q_cw
    rels, renamed = image_names(job, reserved=_RESERVED)

    def write(tmp: Path) -> dict[str, PoseSplit]:
        splits: dict[str, PoseSplit] = {}
        for split, rows in job.groups.items():
            lines = list(_HEADER)
            for i in rows.tolist():
                c, q = poses.centre[i], q_cw[i]
                lines.append(" ".join([rels[i], *(fmt(v) for v in (*c, *q))]))
            name = _listing(split)
            write_lines(tmp / name, lines)
            splits[split] = PoseSplit(frames=len(rows), files=(name,))
        return splits

    notes = extra_split_notes(job.groups, _listing, read="train and test")
    return Layout(images=rels, write=write, readme=_readme, notes=notes, warnings=renamed)


def _readme(splits: dict[str, PoseSplit]) -> tuple[str, str]:
    layout = "\n".join(
        [f"{s.files[0]:<22} 3 header lines, then <image> X Y Z W P Q R" for s in splits.values()]
        + ["<sequence>/<frame>.png  the images"]
        + ["export.json            units, conventions, camera"]
    )
    loading = """
```python
from labeltools.importers import parse_cambridge

frames, report = parse_cambridge("path/to/this/folder")   # back into labeltools' convention
```

PoseNet-style loaders read `dataset_train.txt` and `dataset_test.txt` as they read an
original Cambridge Landmarks scene.
"""
    return layout, loading


_FORMAT = SplitFormat(
    name="cambridge",
    title="Cambridge Landmarks export",
    conventions=CONVENTIONS,
    intrinsics=False,
    plan=_plan,
)
