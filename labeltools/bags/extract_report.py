"""What ``bag-extract`` reports: per recording (:class:`SequenceReport`) and for the run
(:class:`ExtractReport`): the card's step summary and the closing paragraph."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from labeltools.batch import Failure, outcome_sentences

__all__ = ["ExtractReport", "SequenceReport"]


@dataclass(frozen=True)
class SequenceReport:
    """What :func:`extract` did with one recording."""

    sequence: str
    path: str
    images: int
    """Image messages on the image topic."""
    poses: int
    """Poses used (after dropping invalid and duplicate ones)."""
    frames: int
    """Images written with a pose."""
    time_base: Literal["header", "log"]
    dropped_images: Mapping[str, int] = field(default_factory=dict)
    dropped_poses: Mapping[str, int] = field(default_factory=dict)
    image_stamp_issues: Mapping[str, int] = field(default_factory=dict)
    pose_stamp_issues: Mapping[str, int] = field(default_factory=dict)
    pose_dt_ns_median: int | None = None
    pose_dt_ns_max: int | None = None
    pose_frame: str = ""
    pose_child_frame: str = ""
    image_topic: str = ""
    pose_topic: str = ""
    warnings: tuple[str, ...] = ()

    def summary(self) -> str:
        """One sentence: images paired, the time base, ``pose_dt`` and what was dropped."""
        dropped = "; ".join(f"{n} {why}" for why, n in self.dropped_images.items())
        text = (
            f"{self.sequence}: {self.frames} of {self.images} images paired with "
            f"{self.poses} poses (matched on "
            f"{'header stamps' if self.time_base == 'header' else 'LOG TIMES'})"
        )
        if self.pose_dt_ns_median is not None and self.pose_dt_ns_max is not None:
            text += (
                f", pose_dt median {self.pose_dt_ns_median / 1e6:.1f} ms, "
                f"max {self.pose_dt_ns_max / 1e6:.1f} ms"
            )
        if dropped:
            text += f"; dropped {dropped}"
        if self.dropped_poses:
            text += "; poses dropped: " + "; ".join(
                f"{n} {why}" for why, n in self.dropped_poses.items()
            )
        return text + "."

    def to_json(self) -> dict[str, Any]:
        """Every field but the warnings (the step records those once, for all recordings)."""
        d = dataclasses.asdict(self)
        d.pop("warnings", None)
        return d

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> SequenceReport:
        """The report :meth:`to_json` gave (``warnings`` too, when present)."""
        fields = {f.name for f in dataclasses.fields(cls)}
        doc = {k: v for k, v in d.items() if k in fields}
        doc["warnings"] = tuple(d.get("warnings", ()))
        return cls(**doc)


@dataclass(frozen=True)
class ExtractReport:
    """What :func:`extract` wrote."""

    output: Path
    frames: int
    sequences: tuple[SequenceReport, ...]
    warnings: tuple[str, ...]
    failed: tuple[Failure, ...] = ()
    """Recordings left out (``keep_going``), with the reason."""
    reused: int = 0
    """Recordings taken from an earlier run's work folder (``resume``)."""

    def summary(self) -> str:
        """The closing paragraph: the frames written, then one sentence per recording."""
        parts = [
            f"Wrote {self.frames} frames from {len(self.sequences)} recording(s) to {self.output}."
        ]
        parts += outcome_sentences(self.reused, self.failed, "recording")
        parts += [s.summary() for s in self.sequences]
        return " ".join(parts)

    def to_json(self) -> dict[str, Any]:
        """What the card's ``bag-extract`` step records as its summary."""
        return {
            "frames": self.frames,
            "sequences": [s.to_json() for s in self.sequences],
            "failed": [f.to_json() for f in self.failed],
            "warnings": list(self.warnings),
        }
