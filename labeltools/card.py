"""The dataset card (``dataset.json``) and provenance: what a dataset is and how it was made.

:class:`Card` and :class:`Step` are the card's records; :func:`read_card` parses and
checks a card file, :func:`check_sidecar` a ``zones.json``; :func:`fingerprint` gives the
input fingerprints each step records.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labeltools._typing import PathLike, Units
from labeltools._version import __version__
from labeltools.errors import SchemaError
from labeltools.schema import SCHEMA_VERSION

if TYPE_CHECKING:
    import pandas as pd

    from labeltools.camera import OnboardCamera

__all__ = ["CONVENTIONS", "Card", "Step", "check_sidecar", "fingerprint", "read_card"]

#: The frames table of a dataset (fingerprints of a dataset folder hash this file).
FRAMES_NAME = "frames.parquet"
#: Recordings are big: files over this size are fingerprinted by size, head and tail (where
#: the ROS1 index and the MCAP summary live) instead of hashed whole.
RECORDING_FULL_LIMIT = 32 << 20
#: The folder of a parts-layout dataset's ``part-<sequence>.parquet`` files
#: (see :mod:`labeltools.parts`).
PARTS_DIR = "frames"

CONVENTIONS: dict[str, str] = {
    "time": "int64 nanoseconds (Unix epoch where the source has one)",
    "angles": "radians; yaw in (-pi, pi], counter-clockwise from world +x",
    "world_frame": "right-handed, z up",
    "quaternion": "w-first (qw, qx, qy, qz), unit norm, qw >= 0; rotates body into world",
}


@dataclass(frozen=True)
class Step:
    """One processing step in a dataset's provenance."""

    step: str
    parameters: Mapping[str, Any]
    inputs: Mapping[str, str] = field(default_factory=dict)
    """Input name -> fingerprint (see :func:`fingerprint`)."""
    version: str = __version__
    summary: Mapping[str, Any] = field(default_factory=dict)
    """Counts and what was dropped and why."""

    def to_json(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "parameters": dict(self.parameters),
            "inputs": dict(self.inputs),
            "version": self.version,
            "summary": dict(self.summary),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Step:
        return cls(
            step=str(d["step"]),
            parameters=dict(d.get("parameters", {})),
            inputs=dict(d.get("inputs", {})),
            version=str(d.get("version", "?")),
            summary=dict(d.get("summary", {})),
        )


@dataclass(frozen=True)
class Card:
    """The dataset card (``dataset.json``): what a dataset is and how it was made."""

    name: str
    units: Units = "m"
    provenance: tuple[Step, ...] = ()
    columns: Mapping[str, str] = field(default_factory=dict)
    """Docs of extra (non-schema) columns: name -> meaning."""
    extra: Mapping[str, Any] = field(default_factory=dict)
    """Free-form, JSON-serialisable facts (arena, overhead camera, ...)."""
    camera: OnboardCamera | None = None
    """The onboard camera (intrinsics, mount on the robot), when known; see
    :mod:`labeltools.camera`."""
    image_root: str | None = None
    """Where relative image paths resolve, when not in this dataset's folder: the folder of
    the dataset holding the images (relative to this one, or absolute); see
    :mod:`labeltools.image_roots`."""
    image_roots: Mapping[str, str] = field(default_factory=dict)
    """Named roots of ``@NAME/...`` image paths: name -> absolute folder."""

    def with_step(self, step: Step, **changes: Any) -> Card:
        """A copy with ``step`` appended to the provenance (and other fields changed)."""
        return dataclasses.replace(self, provenance=(*self.provenance, step), **changes)

    def to_json(self, frames: pd.DataFrame | None = None) -> dict[str, Any]:
        d: dict[str, Any] = {
            "name": self.name,
            "labeltools_version": __version__,
            "schema_version": SCHEMA_VERSION,
            "units": self.units,
            "conventions": CONVENTIONS,
            "columns": dict(self.columns),
            "provenance": [s.to_json() for s in self.provenance],
            **({"extra": dict(self.extra)} if self.extra else {}),
            **({"onboard_camera": self.camera.to_json()} if self.camera is not None else {}),
            **({"image_root": self.image_root} if self.image_root is not None else {}),
            **({"image_roots": dict(self.image_roots)} if self.image_roots else {}),
        }
        if frames is not None:
            d["counts"] = _counts(frames)
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> Card:
        units = d.get("units", "m")
        if units not in ("m", "mm"):
            raise SchemaError(f"card units {units!r} is not 'm' or 'mm'")
        cam = d.get("onboard_camera")
        camera = None
        if isinstance(cam, Mapping) and cam:  # imported only then: most cards have none
            from labeltools.camera import OnboardCamera

            camera = OnboardCamera.from_json(cam)
        return cls(
            camera=camera,
            name=str(d.get("name", "")),
            units=units,
            provenance=tuple(Step.from_json(s) for s in d.get("provenance", [])),
            columns=dict(d.get("columns", {})),
            extra=dict(d.get("extra", {})),
            **_image_fields(d),
        )


def _image_fields(d: Mapping[str, Any]) -> dict[str, Any]:
    """The card's ``image_root`` and ``image_roots``, checked (see labeltools.image_roots)."""
    from labeltools.errors import ParameterError
    from labeltools.image_roots import check_root_name

    out: dict[str, Any] = {}
    ref = d.get("image_root")
    if ref is not None:
        if not isinstance(ref, str) or not ref:
            raise SchemaError(f"image_root {ref!r} is not a folder path")
        out["image_root"] = ref
    roots = d.get("image_roots")
    if roots is not None:
        if not isinstance(roots, Mapping) or not all(
            isinstance(v, str) and v for v in roots.values()
        ):
            raise SchemaError(f"image_roots {roots!r} is not an object of name -> folder")
        try:
            out["image_roots"] = {
                check_root_name(k, where="image_roots"): v for k, v in roots.items()
            }
        except ParameterError as exc:
            raise SchemaError(str(exc)) from None
    return out


def _counts(frames: pd.DataFrame) -> dict[str, Any]:
    counts: dict[str, Any] = {"frames": len(frames)}
    for col in ("sequence", "split", "room", "zone", "fold"):
        if col in frames.columns and frames[col].notna().any():
            vc = frames[col].dropna().astype(str).value_counts().sort_index()
            counts[f"per_{col}"] = {str(k): int(v) for k, v in vc.items()}
    return counts


def fingerprint(path: PathLike, *, full_limit: int = 256 << 20) -> str:
    """A content fingerprint of a file or dataset directory, for provenance.

    Files up to ``full_limit`` bytes are hashed whole (sha256); larger ones by their size
    plus the first and last 16 MiB (prefix ``partial-sha256:``). A dataset directory is
    fingerprinted by its ``frames.parquet``, a parts-layout dataset (``frames/`` beside
    ``dataset.json``) by the names and fingerprints of its sorted part files (prefix
    ``parts-sha256:``); other directories by their sorted listing (names and sizes), or by
    the fingerprints of their files when there are at most 64.
    """
    p = Path(path)
    if p.is_dir():
        if (p / FRAMES_NAME).is_file():
            return fingerprint(p / FRAMES_NAME)
        if (p / PARTS_DIR).is_dir() and (p / "dataset.json").is_file():
            h = hashlib.sha256()
            for f in sorted(c for c in (p / PARTS_DIR).iterdir() if c.is_file()):
                h.update(f"{f.name}\0{fingerprint(f, full_limit=full_limit)}\n".encode())
            return "parts-sha256:" + h.hexdigest()
        files = sorted(c for c in p.rglob("*") if c.is_file())
        h = hashlib.sha256()
        if len(files) <= 64:  # e.g. a ROS2 bag folder: hash what is inside
            for child in files:
                part = fingerprint(child, full_limit=full_limit)
                h.update(f"{child.relative_to(p)}\0{part}\n".encode())
            return "dir-sha256:" + h.hexdigest()
        for child in files:  # e.g. a folder of images: names and sizes only
            h.update(f"{child.relative_to(p)}\0{child.stat().st_size}\n".encode())
        return "listing-sha256:" + h.hexdigest()
    size = p.stat().st_size
    h = hashlib.sha256()
    chunk = _PARTIAL_CHUNK
    with p.open("rb", buffering=0) as fh:
        if size <= max(full_limit, 2 * chunk):
            _hash_blocks(fh, h, None)
            return "sha256:" + h.hexdigest()
        h.update(str(size).encode())
        _hash_blocks(fh, h, chunk)
        fh.seek(size - chunk)
        _hash_blocks(fh, h, chunk)
    return "partial-sha256:" + h.hexdigest()


_PARTIAL_CHUNK = 16 << 20
"""Bytes hashed from each end of a file over the full-hash limit."""


def fingerprint_bytes(data: memoryview, *, full_limit: int = 256 << 20) -> str:
    """:func:`fingerprint` of a file whose whole content is ``data`` (e.g. a memory map of it).

    The same string as ``fingerprint(path)`` gives for that file. Hashing a large buffer
    releases the GIL, so it can run in a thread beside other work.
    """
    size = len(data)
    h = hashlib.sha256()
    if size <= max(full_limit, 2 * _PARTIAL_CHUNK):
        h.update(data)
        return "sha256:" + h.hexdigest()
    h.update(str(size).encode())
    h.update(data[:_PARTIAL_CHUNK])
    h.update(data[size - _PARTIAL_CHUNK :])
    return "partial-sha256:" + h.hexdigest()


_BLOCK = 1 << 18
"""Bytes read at a time (256 KiB): hashing costs the same from 64 KiB up, and memory stays
at one block whichever part of the file is hashed."""


def _hash_blocks(fh: io.FileIO, h: hashlib._Hash, limit: int | None) -> None:
    """Feed ``limit`` bytes (None: the rest) of ``fh`` to ``h``, one block at a time into a
    reused buffer."""
    buf = bytearray(_BLOCK)
    view = memoryview(buf)
    left = limit
    while left is None or left > 0:
        n = fh.readinto(view if left is None or left >= _BLOCK else view[:left])
        if not n:
            break
        h.update(view[:n])
        if left is not None:
            left -= n


def _load_json(path: Path, what: str, fix: str) -> object:
    """The JSON in ``path``; a SchemaError "``path`` is not ``what`` (why); ``fix``"."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SchemaError(f"{path} is not {what} ({exc}); {fix}") from exc


def read_card(card_path: PathLike) -> Card:
    """Parse and check a ``dataset.json`` (an object, with a readable schema version)."""
    card_path = Path(card_path)
    doc = _load_json(
        card_path,
        "a valid dataset card",
        "restore it from the step that wrote the dataset, or re-run that step",
    )
    if not isinstance(doc, dict):
        raise SchemaError(
            f"{card_path} holds JSON {type(doc).__name__}, not an object; a dataset card is a "
            "JSON object {...}: restore it or re-run the step that wrote the dataset"
        )
    version = doc.get("schema_version")
    if not isinstance(version, str) or not version.split(".")[0].isdigit():
        raise SchemaError(
            f"{card_path}: schema_version is {version!r}, not a version like "
            f"{SCHEMA_VERSION!r}; restore the card or re-run the step that wrote the dataset"
        )
    if version.split(".")[0] != SCHEMA_VERSION.split(".")[0]:
        raise SchemaError(
            f"{card_path}: schema version {version} is not readable by this labeltools "
            f"(reads {SCHEMA_VERSION.split('.')[0]}.x); upgrade labeltools or re-create the "
            "dataset"
        )
    try:
        return Card.from_json(doc)
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise SchemaError(f"{card_path} is not a valid dataset card: {exc}") from exc
    except SchemaError as exc:
        raise SchemaError(f"{card_path}: {exc}") from exc


def check_sidecar(path: PathLike) -> None:
    """Refuse a ``zones.json`` that is not a JSON object (later steps carry it forward)."""
    path = Path(path)
    doc = _load_json(path, "valid JSON", "re-run `labeltools split-rooms` or delete it")
    if not isinstance(doc, dict) or not isinstance(doc.get("rooms", {}), dict):
        raise SchemaError(
            f"{path} is not a zones file (split-rooms writes a JSON object whose 'rooms' is an "
            "object); re-run `labeltools split-rooms` or delete it"
        )
