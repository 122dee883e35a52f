"""kapture export: a ``mapping`` kapture (train) and a ``query`` kapture (test).

The folder written by :func:`export_kapture` holds one kapture per split, as kapture's
own dataset conversions lay them out::

    mapping/sensors/sensors.txt             the onboard camera (device "onboard")
    mapping/sensors/records_camera.txt      timestamp, device, image per train frame
    mapping/sensors/trajectories.txt        timestamp, device, world-to-camera pose
    mapping/sensors/records_data/run1/000000.png   the images (links, or copies)
    query/sensors/...                       the same for the test split (ground truth)
    val/sensors/...                         every other split: a kapture named after it
    README.md, export.json

``kapture.io.csv.kapture_from_dir("OUT/mapping")`` loads one. Every text file starts
with ``# kapture format: 1.1``; values are comma separated.

* ``trajectories.txt``: ``timestamp, device_id, qw, qx, qy, qz, tx, ty, tz``: the
  **world-to-device** transform (as COLMAP's): ``q`` is R_cw (w-first, unit, qw >= 0)
  and ``t = -R_cw C``, **metres** (a millimetre dataset is scaled by 1e-3); the camera
  frame is x right, y down, z forward.
* ``timestamp``: the frame's position in its kapture (0, 1, ...), which the format allows
  ("a sequence number"); records are keyed by (timestamp, device), and real capture
  times repeat across sequences. The image name carries the frame id.
* ``sensors.txt``: ``onboard, onboard camera, camera, MODEL, w, h, params``: the COLMAP
  models ``PINHOLE``, ``OPENCV`` or ``FULL_OPENCV`` with COLMAP's principal point (OpenCV
  ``cx + 0.5``), as kapture hands its cameras to COLMAP unchanged.
* The query kapture keeps its trajectories (the ground truth): remove
  ``query/sensors/trajectories.txt`` before giving it to a localisation method under test.

Needs the onboard camera's intrinsics and mount.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from labeltools._typing import PathLike
from labeltools.errors import InputError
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

__all__ = ["CONVENTIONS", "DEVICE_ID", "FOLDERS", "export_kapture"]

#: The device id of the onboard camera in every file.
DEVICE_ID = "onboard"
#: Split -> kapture folder; any other split's folder is its name.
FOLDERS: dict[str, str] = {"train": "mapping", "test": "query"}
#: What each value means.
CONVENTIONS: dict[str, str] = {
    "qw, qx, qy, qz": "world-to-camera rotation R_cw, w-first unit quaternion (qw >= 0)",
    "tx, ty, tz": "world-to-camera translation t = -R_cw C, metres (C = camera centre)",
    "camera frame": "x right, y down, z forward (OpenCV optical frame)",
    "timestamp": "position of the frame in its kapture (0, 1, ...)",
    "model params": "COLMAP camera model; principal point = OpenCV's + 0.5",
}

_VERSION = "# kapture format: 1.1"


def folder_of(split: str) -> str:
    """The kapture folder of ``split``: ``mapping`` (train), ``query`` (test), else its name."""
    return FOLDERS.get(split, split)


def export_kapture(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[PoseParams],
) -> tuple[Path, PoseExportReport]:
    """Write ``dataset`` as one kapture per split (``mapping``, ``query``, ...).

    See the module doc for the layout and the conventions.

    Options, return value and the other errors are those of
    :func:`~labeltools.exports.cambridge.export_cambridge`; the camera must have
    intrinsics as well as a mount.

    Raises:
        ConfigError: no onboard camera intrinsics or mount, or a distortion model kapture
            does not have.
    """
    return export_poses(_FORMAT, dataset, output, options, overrides)


def _plan(job: Job) -> Layout:
    folders: dict[str, str] = {}
    for split in job.groups:
        other = next((s for s, f in folders.items() if f == folder_of(split)), None)
        if other is not None:
            raise InputError(
                f"splits {other!r} and {split!r} would both be the kapture folder "
                f"{folder_of(split)!r} (train is 'mapping', test is 'query'); rename the "
                "split first"
            )
        folders[split] = folder_of(split)
    sensor = ", ".join(
        [DEVICE_ID, "onboard camera", "camera", *colmap_camera_fields(job.intrinsics)]
    )
    poses = world_poses(job.ds, job.camera, pose="camera")
    q_cw, t_cw = poses.q_cw, poses.t_cw
    rels, renamed = image_names(job)
    # Each kapture has its own records_data/ folder of images.
    images = {
        i: f"{folders[split]}/sensors/records_data/{rels[i]}"
        for split, rows in job.groups.items()
        for i in rows.tolist()
    }

    def write(tmp: Path) -> dict[str, PoseSplit]:
        splits: dict[str, PoseSplit] = {}
        for split, rows in job.groups.items():
            base = tmp / folders[split] / "sensors"
            records = [_VERSION, "# timestamp, device_id, image_path"]
            traj = [_VERSION, "# timestamp, device_id, qw, qx, qy, qz, tx, ty, tz"]
            for ts, i in enumerate(rows.tolist()):
                records.append(f"{ts}, {DEVICE_ID}, {rels[i]}")
                values = ", ".join(fmt(v) for v in (*q_cw[i], *t_cw[i]))
                traj.append(f"{ts}, {DEVICE_ID}, {values}")
            write_lines(
                base / "sensors.txt",
                [_VERSION, "# sensor_device_id, name, sensor_type, [sensor_params]+", sensor],
            )
            write_lines(base / "records_camera.txt", records)
            write_lines(base / "trajectories.txt", traj)
            written = ("sensors.txt", "records_camera.txt", "trajectories.txt")
            prefix = f"{folders[split]}/sensors"
            splits[split] = PoseSplit(
                frames=len(rows), files=tuple(f"{prefix}/{f}" for f in written)
            )
        return splits

    return Layout(
        images=images,
        write=write,
        readme=lambda splits: _readme(splits, folders),
        extra={"kaptures": folders, "sensor": sensor},
        warnings=renamed,
    )


def _readme(splits: dict[str, PoseSplit], folders: dict[str, str]) -> tuple[str, str]:
    layout = "\n".join(
        [
            *(
                f"{folders[s]}/sensors/  sensors.txt records_camera.txt trajectories.txt "
                f"records_data/  ({s})"
                for s in splits
            ),
            "export.json  units, conventions, camera, split -> kapture",
        ]
    )
    loading = """
```python
import kapture.io.csv

mapping = kapture.io.csv.kapture_from_dir("path/to/this/folder/mapping")
query = kapture.io.csv.kapture_from_dir("path/to/this/folder/query")
mapping.sensors["onboard"], mapping.trajectories[0, "onboard"]   # world-to-camera
```

kapture-localization pipelines take `mapping/` as the map and `query/` as the queries.
"""
    return layout, loading


_FORMAT = SplitFormat(
    name="kapture", title="kapture export", conventions=CONVENTIONS, intrinsics=True, plan=_plan
)
