"""COLMAP export: a text model per split with known poses, plus hloc query lists.

The folder written by :func:`export_colmap`::

    images/run1/000000.png                  every image (links, or copies)
    sparse/train/cameras.txt                the onboard camera (CAMERA_ID 1)
    sparse/train/images.txt                 one posed image per train frame
    sparse/train/points3D.txt               empty: poses only, no points yet
    sparse/val/...  sparse/test/...         the same for every other split (ground truth)
    queries/val_with_intrinsics.txt         hloc query lists: every split but train
    queries/test_with_intrinsics.txt
    README.md, export.json

``pycolmap.Reconstruction("OUT/sparse/train")`` (or ``colmap model_converter``) reads a
model; image names are relative to ``OUT/images``. The train model is the map for
hloc's ``triangulation`` from known poses; the query lists are what hloc's localisation
reads, and the other models are their ground truth.

* ``images.txt``: ``IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME`` then an empty line
  (no 2D points). ``QW..QZ`` is the **world-to-camera** rotation R_cw (w-first, unit,
  QW >= 0) and ``T = -R_cw C`` the world-to-camera translation, **metres** (a
  millimetre dataset is scaled by 1e-3): a world point X is ``R_cw X + T`` in camera
  coordinates (x right, y down, z forward). ``IMAGE_ID`` is the frame's position in the
  dataset plus one, unique across the split models.
* ``cameras.txt``: ``1 MODEL WIDTH HEIGHT PARAMS``: ``PINHOLE`` (fx fy cx cy) without
  distortion, ``OPENCV`` (+ k1 k2 p1 p2) or ``FULL_OPENCV`` (+ k1 k2 p1 p2 k3 k4 k5 k6).
  The principal point is COLMAP's: OpenCV's ``cx + 0.5, cy + 0.5`` (COLMAP's pixel
  origin is the corner of the top-left pixel, OpenCV's its centre).
* ``queries/<split>_with_intrinsics.txt``: ``NAME MODEL WIDTH HEIGHT PARAMS`` per frame,
  the same camera as ``cameras.txt``.

Needs the onboard camera's intrinsics and mount.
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
    colmap_camera_fields,
    export_poses,
    fmt,
    image_names,
    world_poses,
    write_lines,
)

if TYPE_CHECKING:
    from typing import Unpack

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions, PoseParams

__all__ = ["CONVENTIONS", "export_colmap"]

#: What each value means.
CONVENTIONS: dict[str, str] = {
    "QW QX QY QZ": "world-to-camera rotation R_cw, w-first unit quaternion (QW >= 0)",
    "TX TY TZ": "world-to-camera translation T = -R_cw C, metres (C = camera centre)",
    "camera frame": "x right, y down, z forward; COLMAP pixel origin at the top-left corner",
    "cx cy": "OpenCV principal point + 0.5 (COLMAP's pixel convention)",
    "NAME": "image path relative to images/",
}

_CAMERA_ID = 1


def export_colmap(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[PoseParams],
) -> tuple[Path, PoseExportReport]:
    """Write ``dataset`` as COLMAP text models, one per split, and hloc query lists.

    See the module doc for the layout and the conventions.

    Options, return value and the other errors are those of
    :func:`~labeltools.exports.cambridge.export_cambridge`; the camera must have
    intrinsics as well as a mount.

    Raises:
        ConfigError: no onboard camera intrinsics or mount, or a distortion model COLMAP
            does not have.
    """
    return export_poses(_FORMAT, dataset, output, options, overrides)


def _plan(job: Job) -> Layout:
    camera_line = " ".join(colmap_camera_fields(job.intrinsics))
    poses = world_poses(job.ds, job.camera, pose="camera")
    q_cw, t_cw = poses.q_cw, poses.t_cw
    rels, renamed = image_names(job)

    def write(tmp: Path) -> dict[str, PoseSplit]:
        splits: dict[str, PoseSplit] = {}
        for split, rows in job.groups.items():
            model_dir = f"sparse/{split}"
            cams = [
                "# Camera list with one line of data per camera:",
                "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]",
                f"{_CAMERA_ID} {camera_line}",
            ]
            lines = [
                "# Image list with two lines of data per image:",
                "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME",
                "#   POINTS2D[] as (X, Y, POINT3D_ID): none, poses only",
            ]
            for i in rows.tolist():
                values = (*q_cw[i], *t_cw[i])
                lines.append(
                    " ".join([str(i + 1), *(fmt(v) for v in values), str(_CAMERA_ID), rels[i]])
                )
                lines.append("")
            write_lines(tmp / model_dir / "cameras.txt", cams)
            write_lines(tmp / model_dir / "images.txt", lines)
            write_lines(
                tmp / model_dir / "points3D.txt",
                ["# 3D point list: none (poses only)"],
            )
            files = [
                f"{model_dir}/cameras.txt",
                f"{model_dir}/images.txt",
                f"{model_dir}/points3D.txt",
            ]
            if split != "train":
                query = f"queries/{split}_with_intrinsics.txt"
                write_lines(tmp / query, [f"{rels[i]} {camera_line}" for i in rows.tolist()])
                files.append(query)
            splits[split] = PoseSplit(frames=len(rows), files=tuple(files))
        return splits

    return Layout(
        images={i: f"images/{rel}" for i, rel in rels.items()},
        write=write,
        readme=_readme,
        extra={"colmap_camera": camera_line},
        warnings=renamed,
    )


def _readme(splits: dict[str, PoseSplit]) -> tuple[str, str]:
    first = next(iter(splits), "train")
    layout = "\n".join(
        [
            "images/<sequence>/<frame>.png       every image",
            *(f"sparse/{s}/  cameras.txt images.txt points3D.txt" for s in splits),
            *(f"queries/{s}_with_intrinsics.txt  hloc query list" for s in splits if s != "train"),
            "export.json                         units, conventions, camera",
        ]
    )
    loading = f"""
```python
import pycolmap

model = pycolmap.Reconstruction("path/to/this/folder/sparse/{first}")
for image in model.images.values():
    image.name, image.cam_from_world(), image.projection_center()
```

With hloc: triangulate the train model from known poses
(`hloc.triangulation.main(sfm_dir, Path("sparse/train"), Path("images"), pairs, features,
matches)`), then localise `queries/test_with_intrinsics.txt` against it and compare with
`sparse/test`.
"""
    return layout, loading


_FORMAT = SplitFormat(
    name="colmap", title="COLMAP export", conventions=CONVENTIONS, intrinsics=True, plan=_plan
)
