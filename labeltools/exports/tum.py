"""TUM trajectory export: one ``timestamp tx ty tz qx qy qz qw`` file per sequence.

The folder written by :func:`export_tum`::

    run1.txt                   one line per frame of sequence run1, in time order
    run2.txt
    README.md, export.json     what this is; file -> sequence; units, pose kind

Each line is ``timestamp tx ty tz qx qy qz qw`` separated by single spaces (what evo's
``read_tum_trajectory_file`` and the TUM RGB-D tools read), after a ``#`` header line:

* ``timestamp``: the frame's ``timestamp_ns`` as decimal seconds (exact: 9 decimals).
* ``tx ty tz``: position in the world frame, **metres** (a millimetre dataset is scaled
  by 1e-3).
* ``qx qy qz qw``: unit quaternion, **x-first** (TUM order), rotating the body (or
  camera) frame into the world: the pose is body/camera-to-world, as labeltools stores it.

``pose="body"`` (the default) writes the robot's poses as they are in the frames table
(planar datasets: z = 0 and a rotation about z by ``yaw``); ``pose="camera"`` writes the
onboard camera's poses (the mount applied; OpenCV optical frame), which needs the mount.

TUM files are trajectories, not splits: every frame of a sequence is in its file, in
time order, whatever its split (evo associates an estimate with the ground truth by
time, so a test-only estimate is compared with the test frames' part). Frames without a
timestamp are refused. File names are the sequence names made safe (``_`` for other
characters; see ``export.json`` for the mapping).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from labeltools._typing import IntArray, PathLike
from labeltools.errors import InputError
from labeltools.exports._common import ImageFiles, load
from labeltools.exports._poses import (
    Job,
    Layout,
    PoseExportReport,
    PoseFormat,
    PoseSplit,
    describe_where,
    fmt,
    require_camera,
    resolve_camera,
    safe_name,
    seconds,
    world_poses,
    write_export,
    write_lines,
)
from labeltools.exports.options import TumOptions, TumParams, resolve_options

if TYPE_CHECKING:
    from typing import Unpack

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions

__all__ = ["CONVENTIONS", "export_tum"]

#: What each value of a line means.
CONVENTIONS: dict[str, str] = {
    "timestamp": "capture time, seconds (timestamp_ns / 1e9, exact decimals)",
    "tx ty tz": "position in the world frame, metres",
    "qx qy qz qw": "unit quaternion, x-first, rotating body (or camera) into world",
}

_HEADER = "# timestamp tx ty tz qx qy qz qw"
_RESERVED = {"readme", "export"}


def _file_names(seqs: list[str]) -> dict[str, str]:
    out: dict[str, str] = {}
    seen: set[str] = set()
    for seq in seqs:
        base = safe_name(seq)
        name = base + "_" if base.casefold() in _RESERVED else base
        k = 2
        while name.casefold() in seen:
            name = f"{base}-{k}"
            k += 1
        seen.add(name.casefold())
        out[seq] = f"{name}.txt"
    return out


def export_tum(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[TumParams],
) -> tuple[Path, PoseExportReport]:
    """Write every sequence of ``dataset`` as a TUM trajectory file (see the module doc).

    Takes ``pose`` (``"body"``, robot poses, or ``"camera"``, onboard camera poses: needs
    the mount), ``onboard_camera`` (only used with ``pose="camera"``), ``overwrite`` and
    ``progress``, in ``options`` or as keywords: see
    :class:`~labeltools.exports.TumOptions`. It writes whole sequences, so it has no
    ``unsplit_as``, and no images, so no ``copy_images``.

    Returns:
        The output path and a :class:`~labeltools.exports.PoseExportReport` with one
        entry per sequence in ``splits``.

    Raises:
        TypeError: a keyword it does not take (the message names those it does).
        ParameterError: ``pose`` is not ``"body"`` or ``"camera"``.
        ConfigError: ``pose="camera"`` and no onboard camera mount.
        InputError: frames without a timestamp or without a usable pose.
        OutputError: ``output`` exists, is an input, or cannot be written.
    """
    opts = resolve_options(
        TumOptions, options, overrides, exporter="export_tum", takes=TumParams.__optional_keys__
    )
    pose = opts.pose
    ds = load(dataset, output, overwrite=opts.overwrite)
    camera = resolve_camera(ds, opts.onboard_camera) if pose == "camera" else None
    if pose == "camera":
        require_camera(
            camera,
            ds,
            format="tum pose='camera'",
            intrinsics=False,
            mount=True,
            alternative=", or export robot poses with pose='body'",
        )
    frames = ds.frames
    where = describe_where(ds)
    stamps = frames["timestamp_ns"] if "timestamp_ns" in frames.columns else None
    if stamps is None or stamps.isna().any():
        n_missing = len(frames) if stamps is None else int(stamps.isna().sum())
        raise InputError(
            f"{n_missing:,} of {len(frames):,} frames of {where} have no timestamp_ns, and "
            "every TUM line starts with one; nothing was written: export a format without "
            "times (cambridge, 7scenes, colmap, kapture), or keep only timed frames"
        )
    poses = world_poses(ds, camera, pose=pose)
    q_wc = poses.q_wc
    t_ns = stamps.to_numpy(np.int64)
    seqs = frames["sequence"].astype(str).to_numpy()
    files = _file_names(list(dict.fromkeys(seqs.tolist())))
    # Each sequence's rows in time order (stable: equal times keep their frame order).
    rows_of: dict[str, IntArray] = {}
    for seq in files:
        rows = np.flatnonzero(seqs == seq)
        rows_of[seq] = rows[np.argsort(t_ns[rows], kind="stable")]
    repeated = [
        s for s, rows in rows_of.items() if len(rows) > 1 and (np.diff(t_ns[rows]) == 0).any()
    ]

    def write(tmp: Path) -> dict[str, PoseSplit]:
        splits: dict[str, PoseSplit] = {}
        for seq, rows in rows_of.items():
            lines = [_HEADER]
            for i in rows.tolist():
                x, y, z = poses.centre[i]
                w, qx, qy, qz = q_wc[i]
                values = (x, y, z, qx, qy, qz, w)
                lines.append(" ".join([seconds(int(t_ns[i])), *(fmt(v) for v in values)]))
            write_lines(tmp / files[seq], lines)
            splits[seq] = PoseSplit(frames=len(rows), files=(files[seq],))
            if opts.progress is not None:
                opts.progress(len(rows))
        return splits

    warnings = []
    if repeated:
        warnings.append(
            f"sequence(s) {', '.join(repeated[:3])} have frames with the same timestamp; "
            "TUM readers expect increasing times"
        )
    layout = Layout(
        images={},
        write=write,
        readme=_readme,
        extra={"files": {name: s for s, name in files.items()}},
        json_conventions={
            "pose": "robot body to world"
            if pose == "body"
            else "onboard camera (OpenCV optical frame: x right, y down, z forward) to world"
        },
        warnings=warnings,
    )
    no_images = ImageFiles(paths=[], sizes=np.zeros(0, dtype=np.int64))
    job = Job(ds, {}, no_images, None, 0, camera=camera)
    return write_export(job, output, layout, spec=_FORMAT, options=opts, pose=pose, images="none")


def _readme(splits: dict[str, PoseSplit]) -> tuple[str, str]:
    listed = [f"{s.files[0]:<20} sequence {name}" for name, s in list(splits.items())[:6]]
    layout = "\n".join([*listed, "export.json          file -> sequence, units, pose kind"])
    loading = """
```python
from evo.tools import file_interface

traj = file_interface.read_tum_trajectory_file("path/to/this/folder/run1.txt")
traj.positions_xyz, traj.orientations_quat_wxyz, traj.timestamps
```

or `evo_ape tum run1.txt estimate.txt -a` on the command line.
"""
    return layout, loading


_FORMAT = PoseFormat(name="tum", title="TUM trajectories", conventions=CONVENTIONS)
