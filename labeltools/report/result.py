"""What a report is asked for and what it returns (light: no numpy, pandas or matplotlib)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from labeltools.errors import ParameterError

__all__ = ["INDEX_NAME", "N_SECTIONS", "ReportOptions", "ReportResult"]

INDEX_NAME = "index.html"
#: Sections of the report; ``write_report(progress=...)`` is called once after each.
N_SECTIONS = 8


@dataclass(frozen=True)
class ReportOptions:
    """How :func:`~labeltools.report.write_report` draws; the CLI's defaults come from here."""

    max_points: int = 20000
    """Most points in any scatter plot (a seeded random subsample beyond)."""
    seed: int = 0
    """Seed of the subsampling."""

    def __post_init__(self) -> None:
        if self.max_points < 1:
            raise ParameterError(f"max_points must be positive, got {self.max_points}")


@dataclass(frozen=True)
class ReportResult:
    """What :func:`~labeltools.report.write_report` wrote."""

    path: Path
    """The report directory (``index.html`` and the PNGs)."""
    figures: tuple[str, ...]
    """File names of the PNGs written, relative to ``path``, in report order."""
    notes: tuple[str, ...] = ()
    """Things a reader should know (subsampling, unmatched predictions, ...)."""
    skipped: Mapping[str, str] = field(default_factory=dict)
    """Figure or section -> why it was not drawn."""
    dataset: str | None = None
    """The name in the dataset's card."""
    frames: int = 0
    """Frames in the dataset."""
    options: ReportOptions = ReportOptions()
    """How the report was drawn."""
    warnings: tuple[str, ...] = ()
    """Always empty: what the report skipped and its notes describe the page, and are
    part of :meth:`summary` (kept for the step-report protocol)."""

    @property
    def index(self) -> Path:
        return self.path / INDEX_NAME

    def summary(self) -> str:
        """One paragraph: what was written, what was skipped and why, the notes."""
        lines = [
            f"Wrote {self.index}: {len(self.figures)} figures from {self.frames:,} frames "
            f"of {self.dataset!r}."
        ]
        if self.skipped:
            lines.append(
                "Skipped: "
                + "; ".join(f"{what}: {why}" for what, why in self.skipped.items())
                + "."
            )
        if self.notes:
            lines.append("Notes: " + "; ".join(self.notes) + ".")
        lines.append("Open it in any browser; every image is embedded.")
        return " ".join(lines)

    def to_json(self) -> dict[str, Any]:
        return {
            "path": str(self.path),
            "index": str(self.index),
            "dataset": self.dataset,
            "frames": self.frames,
            "figures": list(self.figures),
            "notes": list(self.notes),
            "skipped": dict(self.skipped),
            "warnings": list(self.warnings),
            "options": dataclasses.asdict(self.options),
        }
