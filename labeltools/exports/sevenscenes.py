"""7-Scenes export: ``seq-XX/frame-XXXXXX.color.png`` + ``.pose.txt``, split by sequence.

The folder written by :func:`export_7scenes` is a scene directory as 7-Scenes loaders
(and :func:`labeltools.importers.import_7scenes`) read it::

    TrainSplit.txt             "sequence1" lines: the seq-XX folders of each split
    ValSplit.txt               the same for every other split (see below)
    TestSplit.txt
    seq-01/frame-000000.color.png    the image (a link, or a copy with copy_images=True)
    seq-01/frame-000000.pose.txt     4x4 camera-to-world matrix, metres
    README.md, export.json     what this is; seq-XX -> sequence and split; units, camera

* ``frame-XXXXXX.pose.txt``: the 4x4 homogeneous **camera-to-world** matrix
  ``[R_wc | C; 0 0 0 1]``, four lines of four numbers: ``R_wc`` rotates camera coordinates
  (OpenCV optical frame: x right, y down, z forward) into the world, ``C`` is the camera
  centre in **metres** (a millimetre dataset is scaled by 1e-3).
* 7-Scenes splits whole sequences, labeltools may split inside one (block splits), so
  every (sequence, split) pair becomes its own ``seq-XX`` folder, numbered in split order
  (train, val, test, others) then in order of first appearance; ``export.json`` and the
  README map each back. Frames are numbered from 0 in frame order within their folder.
* ``TrainSplit.txt`` and ``TestSplit.txt`` are what loaders of the original read; other
  splits get ``<Split>Split.txt`` (``ValSplit.txt``), which they ignore (never merged).
* A non-PNG image keeps its type (``frame-000000.color.jpg``), with a warning: readers
  of the original look for ``.color.png``. No depth maps are written.
* Camera poses need the onboard camera's mount (identity for camera-pose datasets).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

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
    suffix,
    world_poses,
    write_lines,
)

if TYPE_CHECKING:
    from typing import Unpack

    from labeltools.dataset import Dataset
    from labeltools.exports.options import ExportOptions, PoseParams

__all__ = ["CONVENTIONS", "export_7scenes", "split_file"]

#: What each file holds.
CONVENTIONS: dict[str, str] = {
    "frame-XXXXXX.pose.txt": "4x4 camera-to-world matrix [R_wc | C; 0 0 0 1], C in metres",
    "camera frame": "x right, y down, z forward (OpenCV optical frame)",
    "<Split>Split.txt": "one 'sequenceN' line per seq-XX folder of the split (N = XX)",
    "seq-XX": "one (sequence, split) pair of the dataset (export.json: sequences)",
}


def split_file(split: str) -> str:
    """``TrainSplit.txt`` for ``train``, ``ValSplit.txt`` for ``val``, ..."""
    return f"{split[:1].upper()}{split[1:]}Split.txt"


def export_7scenes(
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None = None,
    **overrides: Unpack[PoseParams],
) -> tuple[Path, PoseExportReport]:
    """Write ``dataset`` as a 7-Scenes scene folder (see the module doc).

    Options, return value and errors are those of
    :func:`~labeltools.exports.cambridge.export_cambridge`.
    """
    return export_poses(_FORMAT, dataset, output, options, overrides)


def _plan(job: Job) -> Layout:
    poses = world_poses(job.ds, job.camera, pose="camera")
    seqs = job.ds.frames["sequence"].astype(str).to_numpy()
    # (seq-XX number, sequence, split, rows) in split order, then first appearance.
    folders: list[tuple[int, str, str, list[int]]] = []
    for split, rows in job.groups.items():
        by_seq: dict[str, list[int]] = {}
        for i in rows.tolist():
            by_seq.setdefault(str(seqs[i]), []).append(i)
        for seq, members in by_seq.items():
            folders.append((len(folders) + 1, seq, split, members))
    rels: dict[int, str] = {}
    for num, _, _, members in folders:
        for k, i in enumerate(members):
            rels[i] = f"seq-{num:02d}/frame-{k:06d}.color{suffix(job.images, i)}"
    mapping: dict[str, Any] = {
        f"seq-{num:02d}": {"sequence": seq, "split": split, "frames": len(members)}
        for num, seq, split, members in folders
    }

    def write(tmp: Path) -> dict[str, PoseSplit]:
        for i, rel in rels.items():
            m = np.eye(4)
            m[:3, :3] = poses.r_wc[i]
            m[:3, 3] = poses.centre[i]
            pose_rel = rel.rsplit(".color", 1)[0] + ".pose.txt"
            write_lines(tmp / pose_rel, [" ".join(fmt(v) for v in row) for row in m])
        splits: dict[str, PoseSplit] = {}
        for split in job.groups:
            mine = [(num, seq) for num, seq, s, _ in folders if s == split]
            name = split_file(split)
            write_lines(tmp / name, [f"sequence{num}" for num, _ in mine])
            splits[split] = PoseSplit(
                frames=len(job.groups[split]),
                files=(name, *(f"seq-{num:02d}" for num, _ in mine)),
            )
        return splits

    warnings = []
    exts = {suffix(job.images, i) for i in rels}
    if exts - {".png"}:
        n = sum(1 for i in rels if suffix(job.images, i) != ".png")
        warnings.append(
            f"{n:,} image(s) are not PNG and keep their type "
            f"({', '.join(sorted(e or 'none' for e in exts - {'.png'}))}); readers of the "
            "original 7-Scenes look for frame-XXXXXX.color.png"
        )
    return Layout(
        images=dict(sorted(rels.items())),
        write=write,
        readme=lambda splits: _readme(splits, mapping),
        extra={"sequences": mapping},
        notes=extra_split_notes(job.groups, split_file, read="TrainSplit/TestSplit"),
        warnings=warnings,
    )


def _readme(splits: dict[str, PoseSplit], mapping: dict[str, Any]) -> tuple[str, str]:
    layout = "\n".join(
        [f"{split_file(s):<16} sequenceN lines (seq-NN folders)" for s in splits]
        + [
            "seq-01/frame-000000.color.png   image",
            "seq-01/frame-000000.pose.txt    4x4 camera-to-world, metres",
            "export.json                     seq-XX -> sequence and split, units, camera",
        ]
    )
    rows = [
        f"| `{k}` | {v['sequence']} | {v['split']} | {v['frames']:,} |" for k, v in mapping.items()
    ]
    loading = (
        """
```python
from labeltools.importers import parse_7scenes

frames, report = parse_7scenes("path/to/this/folder")   # back into labeltools' convention
```

| folder | sequence | split | frames |
|---|---|---|---:|
"""
        + "\n".join(rows)
        + "\n"
    )
    return layout, loading


_FORMAT = SplitFormat(
    name="7scenes", title="7-Scenes export", conventions=CONVENTIONS, intrinsics=False, plan=_plan
)
