"""What the visual-localisation exporters share: camera poses in metres, file names, images.

The exporters of :mod:`labeltools.exports.cambridge`, ``sevenscenes``, ``tum``, ``colmap``
and ``kapture`` all turn the frames' body-to-world poses into the target's convention
through :func:`labeltools.camera.camera_poses` (the onboard camera's mount), write
**metres** whatever the dataset's units, name every image after its frame id, and place
the images as symbolic links to the dataset's files (or copies). They differ in the text
files they write and in what a split becomes; each module's docstring says.

A split-wise exporter (Cambridge, 7-Scenes, COLMAP, kapture) is :func:`export_poses` run
on its :class:`SplitFormat`, whose ``plan`` turns the checked job into a :class:`Layout`:
where the images go, the format's own files, the README's parts. TUM, which writes whole
sequences, makes its job itself and shares :func:`write_export`.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from labeltools._io import atomic_dir
from labeltools._typing import FloatArray, PathLike
from labeltools.errors import ConfigError, InputError
from labeltools.exports._common import (
    Export,
    ImageFiles,
    image_files,
    load,
    prepare,
    report_json,
    summary_end,
)
from labeltools.exports.options import ExportOptions, PoseKind, PoseParams, resolve_options

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.camera import Intrinsics, OnboardCamera
    from labeltools.dataset import Dataset

__all__ = [
    "METRES_PER_UNIT",
    "ImagesMode",
    "Job",
    "Layout",
    "PoseExportReport",
    "PoseFormat",
    "PoseKind",
    "PoseSplit",
    "Poses",
    "SplitFormat",
    "colmap_camera",
    "colmap_camera_fields",
    "describe_where",
    "export_json",
    "export_poses",
    "extra_split_notes",
    "fmt",
    "frame_names",
    "image_names",
    "images_mode",
    "place_images",
    "readme",
    "renamed_warning",
    "report",
    "require_camera",
    "resolve_camera",
    "safe_name",
    "seconds",
    "suffix",
    "world_poses",
    "write_export",
    "write_lines",
]

#: Dataset units -> metres.
METRES_PER_UNIT: dict[str, float] = {"m": 1.0, "mm": 1e-3}

#: How the images are in the export.
ImagesMode = Literal["linked", "copied", "none"]

# A file or folder name that every target reads: ASCII word characters, '.', '+', '-'.
# No spaces (COLMAP, hloc and TUM split on them) and no commas (kapture's separator).
_UNSAFE = re.compile(r"[^\w.+-]", re.ASCII)


# ----------------------------------------------------------------------------- camera


def resolve_camera(
    ds: Dataset, onboard_camera: OnboardCamera | PathLike | None
) -> OnboardCamera | None:
    """The card's onboard camera with every part ``onboard_camera`` has put over it.

    ``onboard_camera`` is an :class:`~labeltools.camera.OnboardCamera` or the path of a
    camera file (:func:`~labeltools.camera.read_onboard_camera`).
    """
    from labeltools.camera import OnboardCamera, read_onboard_camera

    given = (
        onboard_camera
        if onboard_camera is None or isinstance(onboard_camera, OnboardCamera)
        else read_onboard_camera(onboard_camera)
    )
    card = ds.card.camera
    if given is None:
        return card
    return given if card is None else card.merged(given)


def describe_where(ds: Dataset) -> str:
    """``dataset /path/to/it`` (or ``dataset 'name'`` when it is not on disk)."""
    return f"dataset {ds.root}" if ds.root is not None else f"dataset {ds.card.name!r}"


def require_camera(
    camera: OnboardCamera | None,
    ds: Dataset,
    *,
    format: str,
    intrinsics: bool,
    mount: bool,
    alternative: str = "",
) -> None:
    """Refuse, in one line naming the fix, a camera that lacks what ``format`` needs.

    Raises:
        ConfigError: the intrinsics or the mount is needed and missing.
    """
    wanted = [w for w, on in (("intrinsics", intrinsics), ("mount", mount)) if on]
    lacks = [
        w
        for w in wanted
        if camera is None or (camera.intrinsics if w == "intrinsics" else camera.mount) is None
    ]
    if not lacks:
        return
    raise ConfigError(
        f"export {format} needs the onboard camera's {' and '.join(wanted)}, and the card "
        f"of {describe_where(ds)} has no {' and no '.join(lacks)}: give onboard_camera=FILE, "
        "a camera file with camera_matrix, distortion_coefficients, image_width, image_height, "
        f"mount_translation_m and mount_rotation (docs/exports.md){alternative}"
    )


# ----------------------------------------------------------------------------- poses


@dataclass(frozen=True)
class Poses:
    """Poses of every frame (frame order) in the world frame, in metres.

    ``r_wc`` rotates camera (or body) coordinates into world coordinates and ``centre``
    is the camera (or body) origin in the world; the world-to-camera transform of
    COLMAP and kapture is ``x_c = r_cw x_w + t_cw``.
    """

    r_wc: FloatArray
    """(n, 3, 3) camera-to-world rotations."""
    centre: FloatArray
    """(n, 3) camera centres, metres."""

    @property
    def q_wc(self) -> FloatArray:
        """(n, 4) camera-to-world quaternions, w-first, w >= 0."""
        from labeltools.geometry import quat_from_matrix

        return quat_from_matrix(self.r_wc) if len(self.r_wc) else np.zeros((0, 4))

    @property
    def q_cw(self) -> FloatArray:
        """(n, 4) world-to-camera quaternions, w-first, w >= 0 (the inverse rotation)."""
        from labeltools.geometry import quat_conjugate

        return quat_conjugate(self.q_wc)

    @property
    def t_cw(self) -> FloatArray:
        """(n, 3) world-to-camera translations ``-r_cw c``, metres."""
        out: FloatArray = -np.einsum("nji,nj->ni", self.r_wc, self.centre)
        return out


def _check_poses(frames: pd.DataFrame, where: str, *, max_listed: int = 3) -> None:
    """Refuse frames whose pose cannot be turned into a rotation and a position."""
    n = len(frames)
    xy = frames[["x", "y"]].to_numpy(np.float64)
    yaw = frames["yaw"].to_numpy(np.float64)
    quat = np.full((n, 4), np.nan)
    if all(c in frames.columns for c in ("qw", "qx", "qy", "qz")):
        quat = frames[["qw", "qx", "qy", "qz"]].to_numpy(np.float64)
    has_q = np.isfinite(quat).all(axis=1)
    norm = np.linalg.norm(np.where(has_q[:, None], quat, 1.0), axis=1)
    bad = ~np.isfinite(xy).all(axis=1) | (~has_q & ~np.isfinite(yaw)) | (has_q & (norm < 1e-12))
    if bad.any():
        ids = frames["frame_id"].astype(str).to_numpy()[bad]
        shown = ", ".join(ids[:max_listed]) + (", ..." if len(ids) > max_listed else "")
        raise InputError(
            f"{int(bad.sum()):,} of {n:,} frames of {where} have no usable pose (x, y not "
            f"finite, or neither a quaternion nor a finite yaw; e.g. {shown}); nothing was "
            "written: drop them first (`labeltools validate` finds them)"
        )


def world_poses(ds: Dataset, camera: OnboardCamera | None, *, pose: PoseKind) -> Poses:
    """Camera (``pose="camera"``, needs the mount) or body poses of every frame, in metres.

    Raises:
        InputError: a frame has no usable pose.
        ConfigError: camera poses and no mount.
    """
    from labeltools.camera import Mount, OnboardCamera, camera_poses

    _check_poses(ds.frames, describe_where(ds))
    cam = OnboardCamera(mount=Mount.identity()) if pose == "body" else camera
    r_wc, centre = camera_poses(ds.frames, cam, ds.card.units)
    return Poses(np.asarray(r_wc, np.float64), centre * METRES_PER_UNIT[ds.card.units])


# ----------------------------------------------------------------------------- names


def safe_name(part: str) -> str:
    """``part`` as one safe file or folder name (``_`` for every other character)."""
    s = _UNSAFE.sub("_", part)
    if s in ("", ".", ".."):
        return "_"
    return "_" + s[1:] if s.startswith(".") else s


def frame_names(
    ds: Dataset, *, reserved: Sequence[str] = ()
) -> tuple[list[str], list[tuple[str, str]]]:
    """A file name (without extension) for every frame: ``<sequence>/<frame id>``.

    The frame id's ``/``-separated parts become folders, under a first folder named after
    the frame's sequence (kept once when the id already starts with it), so a reader that
    takes the sequence from the first folder (Cambridge) finds it again. Characters other
    than ASCII letters, digits, ``_``, ``.``, ``+``, ``-`` become ``_``; a name that then
    repeats another (ignoring case) gets ``-<row>``; a first folder in ``reserved`` gets a
    trailing ``_``.

    Returns:
        The names, and ``(frame id, name)`` of up to 3 frames whose id had to change.
    """
    seqs = ds.frames["sequence"].astype(str).tolist()
    ids = ds.frames["frame_id"].astype(str).tolist()
    taken = {r.casefold() for r in reserved}
    names: list[str] = []
    seen: set[str] = set()
    changed: list[tuple[str, str]] = []
    for row, (seq, fid) in enumerate(zip(seqs, ids, strict=True)):
        folder = safe_name(seq)
        if folder.casefold() in taken:
            folder += "_"
        parts = [safe_name(p) for p in fid.split("/")]
        if len(parts) > 1 and parts[0] == safe_name(seq):
            parts = parts[1:]
        name = "/".join([folder, *parts])
        if name.casefold() in seen:
            name = f"{name}-{row}"
        seen.add(name.casefold())
        names.append(name)
        plain = fid if fid.startswith(f"{seq}/") else f"{seq}/{fid}"
        if name != plain and len(changed) < 3:
            changed.append((fid, name))
    return names, changed


def image_names(
    job: Job, *, reserved: Sequence[str] = ()
) -> tuple[dict[int, str], tuple[str, ...]]:
    """Every frame's image name in the export (:func:`frame_names` plus its extension).

    Returns:
        Row -> name, and the warning about frame ids that had to change (if any).
    """
    names, changed = frame_names(job.ds, reserved=reserved)
    rels = {i: names[i] + suffix(job.images, i) for i in range(len(names))}
    return rels, renamed_warning(changed)


def images_mode(copy: bool) -> ImagesMode:
    return "copied" if copy else "linked"


def suffix(images: ImageFiles, i: int) -> str:
    """``.png``, ``.jpg``, ... of image ``i`` (empty when the file has none)."""
    ext = images.suffix(i)
    return f".{ext}" if ext else ""


# ----------------------------------------------------------------------------- images


def place_images(
    tmp: Path,
    rels: Mapping[int, str],
    images: ImageFiles,
    *,
    copy: bool,
    progress: Callable[[int], None] | None,
) -> None:
    """Link (or copy) image ``i`` of the dataset to ``tmp / rels[i]`` for every ``i``.

    Links are absolute (the export can move; the dataset's images must stay). A copy
    checks the file is a whole image first (:meth:`ImageFiles.read`).
    """
    made: set[Path] = set()
    done = 0
    for i, rel in rels.items():
        dst = tmp / rel
        if dst.parent not in made:
            dst.parent.mkdir(parents=True, exist_ok=True)
            made.add(dst.parent)
        if copy:
            dst.write_bytes(images.read(i))
        else:
            os.symlink(os.path.abspath(images.paths[i]), dst)
        done += 1
        if progress is not None and done % 100 == 0:
            progress(100)
    if progress is not None and done % 100:
        progress(done % 100)


# ----------------------------------------------------------------------------- text


def fmt(v: float) -> str:
    """The shortest text that reads back as the same float (``0.1``, ``1e-05``)."""
    return repr(float(v))


def seconds(ns: int) -> str:
    """Nanoseconds as exact decimal seconds: ``1700000000.100000000``."""
    sign = "-" if ns < 0 else ""
    s, frac = divmod(abs(int(ns)), 1_000_000_000)
    return f"{sign}{s}.{frac:09d}"


def write_lines(path: Path, lines: Sequence[str]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{line}\n" for line in lines), encoding="utf-8")


def colmap_camera(k: Intrinsics) -> tuple[str, list[float]]:
    """COLMAP camera model name and parameters (after ``width height``) of ``k``.

    The smallest model that holds the distortion exactly: ``PINHOLE`` (none), ``OPENCV``
    (k1, k2, p1, p2), ``FULL_OPENCV`` (k1, k2, p1, p2, k3, k4, k5, k6). COLMAP puts the
    image origin at the corner of the top-left pixel and OpenCV at its centre, so the
    principal point moves by half a pixel: ``cx + 0.5``, ``cy + 0.5``.

    Raises:
        ConfigError: thin-prism or tilt coefficients (OpenCV's 12 and 14 coefficient
            models), which COLMAP has no model for.
    """
    d = list(k.distortion) + [0.0] * (8 - len(k.distortion))
    if any(d[8:]):
        raise ConfigError(
            f"onboard camera has {len(k.distortion)} distortion coefficients with non-zero "
            "thin-prism/tilt terms; COLMAP and kapture have no such model: calibrate with "
            "at most 8 coefficients (k1, k2, p1, p2, k3, k4, k5, k6)"
        )
    base = [k.fx, k.fy, k.cx + 0.5, k.cy + 0.5]
    if not any(d):
        return "PINHOLE", base
    if not any(d[4:8]):
        return "OPENCV", base + d[:4]
    return "FULL_OPENCV", base + d[:8]


def colmap_camera_fields(k: Intrinsics) -> list[str]:
    """``MODEL WIDTH HEIGHT PARAMS...`` of :func:`colmap_camera` as text, one field each.

    The camera as COLMAP's ``cameras.txt`` (and kapture's ``sensors.txt``) write it after
    the camera id; numbers are :func:`fmt`'s shortest text.

    Raises:
        ConfigError: see :func:`colmap_camera`.
    """
    model, params = colmap_camera(k)
    return [model, str(k.width), str(k.height), *(fmt(v) for v in params)]


# ----------------------------------------------------------------------------- jobs


@dataclass(frozen=True)
class Job(Export):
    """A dataset made ready for a pose export: splits, images checked, camera known."""

    camera: OnboardCamera | None

    @property
    def intrinsics(self) -> Intrinsics:
        """The camera's intrinsics (:func:`export_poses` checked them when the format needs them).

        Raises:
            ConfigError: the camera has none.
        """
        if self.camera is None or self.camera.intrinsics is None:
            raise ConfigError("the onboard camera has no intrinsics; give onboard_camera=FILE")
        return self.camera.intrinsics


# ----------------------------------------------------------------------------- reports


@dataclass(frozen=True)
class PoseSplit:
    """One split of a pose export: its frames and the pose files written for it."""

    frames: int
    files: tuple[str, ...]
    """Paths relative to the export folder."""


@dataclass(frozen=True)
class PoseExportReport:
    """What a pose exporter wrote (the step-report protocol of :mod:`labeltools._typing`)."""

    format: str
    path: Path
    splits: Mapping[str, PoseSplit]
    pose: PoseKind = "camera"
    source_units: str = "m"
    images: ImagesMode = "linked"
    camera: str = ""
    """One line describing the onboard camera used (empty when none was needed)."""
    unsplit_as: str | None = None
    unsplit: int = 0
    notes: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()

    @property
    def frames(self) -> int:
        return sum(s.frames for s in self.splits.values())

    def summary(self) -> str:
        """The closing paragraph: frames per split (or sequence), units, images."""
        parts = ", ".join(f"{name} {s.frames:,}" for name, s in self.splits.items())
        units = "metres" + (f" (from {self.source_units})" if self.source_units != "m" else "")
        text = f"export {self.format}: {self.frames:,} frames: {parts}; "
        text += f"{self.pose} poses in {units}"
        text += "." if self.images == "none" else f"; images {self.images}."
        return text + summary_end(self)

    def to_json(self) -> dict[str, Any]:
        splits = {
            name: {"frames": s.frames, "files": list(s.files)} for name, s in self.splits.items()
        }
        fields = {
            "pose": self.pose,
            "units": "m",
            "source_units": self.source_units,
            "images": self.images,
            "camera": self.camera,
        }
        return report_json(self, splits, fields)


def extra_split_notes(
    splits: Iterable[str], file_of: Callable[[str], str], *, read: str
) -> list[str]:
    """The note naming the listings of splits other than train and test, if there are any.

    For a format whose original loaders read only a train and a test listing (Cambridge,
    7-Scenes): ``file_of(split)`` is a split's listing file, ``read`` says what those
    loaders read (``"train and test"``).
    """
    extra = [file_of(s) for s in splits if s not in ("train", "test")]
    if not extra:
        return []
    return [f"Loaders of the original read only {read}; {', '.join(extra)} is extra."]


def renamed_warning(changed: Sequence[tuple[str, str]]) -> tuple[str, ...]:
    if not changed:
        return ()
    shown = ", ".join(f"{a!r} -> {b!r}" for a, b in changed)
    return (
        f"some frame ids are not safe file names and were changed in the export (e.g. {shown}); "
        "the frame id is no longer the image name there",
    )


def report(
    job: Job,
    output: PathLike,
    splits: Mapping[str, PoseSplit],
    *,
    format: str,
    pose: PoseKind = "camera",
    images: ImagesMode,
    notes: Sequence[str] = (),
    warnings: Sequence[str] = (),
) -> PoseExportReport:
    cam = job.camera.describe(job.ds.card.units) if job.camera is not None else ""
    return PoseExportReport(
        format=format,
        path=Path(output),
        splits=dict(splits),
        pose=pose,
        source_units=job.ds.card.units,
        images=images,
        camera=cam,
        unsplit_as=job.unsplit_as,
        unsplit=job.unsplit,
        notes=tuple(notes),
        warnings=tuple(warnings),
    )


def export_json(
    job: Job,
    splits: Mapping[str, PoseSplit],
    *,
    format: str,
    pose: PoseKind,
    conventions: Mapping[str, str],
    images: str,
    extra: Mapping[str, Any] | None = None,
) -> str:
    """``export.json``: what the folder holds, its units and conventions, machine-readable."""
    from labeltools._version import __version__

    doc: dict[str, Any] = {
        "format": format,
        "labeltools_version": __version__,
        "name": job.ds.card.name,
        "units": "m",
        "source_units": job.ds.card.units,
        "scale_to_metres": METRES_PER_UNIT[job.ds.card.units],
        "pose": pose,
        "conventions": dict(conventions),
        "onboard_camera": job.camera.to_json() if job.camera is not None else None,
        "images": images,
        "splits": {k: {"frames": s.frames, "files": list(s.files)} for k, s in splits.items()},
        "unsplit_as": job.unsplit_as,
        **dict(extra or {}),
        "provenance": [{"step": st.step, "version": st.version} for st in job.ds.card.provenance],
    }
    return json.dumps(doc, indent=2, allow_nan=False) + "\n"


@dataclass(frozen=True)
class Layout:
    """What one pose export writes, planned before anything is written (:func:`write_export`)."""

    images: Mapping[int, str]
    """Row -> its image's path in the export folder; placed before ``write`` runs."""
    write: Callable[[Path], dict[str, PoseSplit]]
    """Writes the format's own files into the (temporary) export folder; the splits."""
    readme: Callable[[dict[str, PoseSplit]], tuple[str, str]]
    """The README's layout block and loading section, given the splits written."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """More entries of ``export.json``."""
    json_conventions: Mapping[str, str] = field(default_factory=dict)
    """Conventions ``export.json`` lists besides the format's (the README's)."""
    notes: Sequence[str] = ()
    """Notes of the report (what loaders of the original format read, ...)."""
    warnings: Sequence[str] = ()
    """Warnings of the report (renamed frame ids, ...)."""


@dataclass(frozen=True)
class PoseFormat:
    """What :func:`write_export` needs of a pose format: its name, title and conventions."""

    name: str
    """The format in ``export.json`` and the report; its exporter is ``export_<name>``."""
    title: str
    """The README's title."""
    conventions: Mapping[str, str]
    """What each value of its files means (README and ``export.json``)."""


@dataclass(frozen=True)
class SplitFormat(PoseFormat):
    """A split-wise pose format: what :func:`export_poses` needs besides the above."""

    intrinsics: bool
    """Whether it needs the onboard camera's intrinsics (every one needs the mount)."""
    plan: Callable[[Job], Layout]
    """The layout of a job (its camera, splits and images checked)."""


def export_poses(
    spec: SplitFormat,
    dataset: Dataset | PathLike,
    output: PathLike,
    options: ExportOptions | None,
    overrides: Mapping[str, Any],
) -> tuple[Path, PoseExportReport]:
    """Write ``dataset`` in the split-wise pose format ``spec``.

    ``options`` and ``overrides`` are what ``export_<spec.name>`` was given (see
    :class:`~labeltools.exports.ExportOptions`).

    Raises:
        TypeError: a keyword the exporter does not take.
        ConfigError: no onboard camera mount (or intrinsics, when ``spec`` needs them).
        InputError: frames without a split (and no ``unsplit_as``), missing images, a
            frame without a usable pose.
        OutputError: ``output`` exists, is an input, or cannot be written.
    """
    opts = resolve_options(
        ExportOptions,
        options,
        overrides,
        exporter=f"export_{spec.name}",
        takes=PoseParams.__optional_keys__,
    )
    # Read the dataset (after a quick check of output), check its camera, splits, images.
    ds = load(dataset, output, overwrite=opts.overwrite)
    camera = resolve_camera(ds, opts.onboard_camera)
    require_camera(camera, ds, format=spec.name, intrinsics=spec.intrinsics, mount=True)
    ds, groups, unsplit = prepare(ds, unsplit_as=opts.unsplit_as)
    job = Job(ds, groups, image_files(ds), opts.unsplit_as, unsplit, camera=camera)
    layout = spec.plan(job)
    return write_export(job, output, layout, spec=spec, options=opts)


def write_export(
    job: Job,
    output: PathLike,
    layout: Layout,
    *,
    spec: PoseFormat,
    options: ExportOptions,
    pose: PoseKind = "camera",
    images: ImagesMode | None = None,
) -> tuple[Path, PoseExportReport]:
    """Write a pose export: the images, ``layout.write``, then ``export.json`` and the README.

    All in a temporary folder that becomes ``output`` when every file is written.
    ``images`` is how the images are in it (default: linked, or copied with
    ``options.copy_images``).

    Returns:
        The output path and the report.
    """
    mode = images or images_mode(options.copy_images)
    with atomic_dir(output, overwrite=options.overwrite, inputs=job.inputs, kind="export") as tmp:
        place_images(
            tmp, layout.images, job.images, copy=options.copy_images, progress=options.progress
        )
        splits = layout.write(tmp)
        (tmp / "export.json").write_text(
            export_json(
                job,
                splits,
                format=spec.name,
                pose=pose,
                conventions={**spec.conventions, **layout.json_conventions},
                images=mode,
                extra=layout.extra,
            ),
            encoding="utf-8",
        )
        text, loading = layout.readme(splits)
        (tmp / "README.md").write_text(
            readme(
                job,
                title=spec.title,
                layout=text,
                conventions=list(spec.conventions.items()),
                splits=splits,
                loading=loading,
                pose=pose,
            ),
            encoding="utf-8",
        )
    return Path(output), report(
        job,
        output,
        splits,
        format=spec.name,
        pose=pose,
        images=mode,
        notes=layout.notes,
        warnings=layout.warnings,
    )


def readme(
    job: Job,
    *,
    title: str,
    layout: str,
    conventions: Sequence[tuple[str, str]],
    splits: Mapping[str, PoseSplit],
    loading: str,
    pose: PoseKind = "camera",
) -> str:
    """The README of a pose export: layout, conventions table, splits, camera, provenance."""
    ds = job.ds
    units = ds.card.units
    lines = [
        f"# {ds.card.name or 'labeltools dataset'} ({title})",
        "",
        f"Written by labeltools from {len(ds.frames):,} frames. Positions are in **metres**"
        + (f" (the dataset's {units} scaled by {METRES_PER_UNIT[units]:g})" if units != "m" else "")
        + f"; poses are {pose} poses"
        + (
            f" (robot pose and the onboard camera's mount: {job.camera.describe(units)})."
            if pose == "camera" and job.camera is not None
            else "."
        ),
        "",
        "```",
        layout.strip("\n"),
        "```",
        "",
        "| what | meaning |",
        "|---|---|",
        *(f"| {k} | {v} |" for k, v in conventions),
        "",
        "| split | frames | files |",
        "|---|---:|---|",
        *(
            f"| {name} | {s.frames:,} | {', '.join(f'`{f}`' for f in s.files[:4])}"
            f"{', ...' if len(s.files) > 4 else ''} |"
            for name, s in splits.items()
        ),
    ]
    if job.unsplit:
        lines += ["", f"Frames that had no split were exported as split `{job.unsplit_as}`."]
    lines += ["", "## Loading", "", loading.strip(), "", "## Provenance", ""]
    if ds.card.provenance:
        lines += [f"1. `{st.step}` (labeltools {st.version})" for st in ds.card.provenance]
    else:
        lines.append("No provenance recorded.")
    return "\n".join(lines) + "\n"
