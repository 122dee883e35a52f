"""The rig planner's report: what :func:`~labeltools.rig.plan.plan_rig` predicts, the
advice drawn from it, and ``plan.json`` with its heat map.

:class:`PlanReport` holds the prediction in the arena's units (overall and per grid cell)
and :class:`PlanView` what the planned camera sees from the geometry alone. The advice
rules and their thresholds (``MARKER_PX_MIN`` and the rest) are docs/rig.md's ("Planning
the rig"). :func:`write_plan` writes ``plan.json`` and, with matplotlib, ``heatmap.png``.
The simulation lives in :mod:`labeltools.rig.plan`, which imports this module (never the
other way round) and re-exports its public names.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import Field, asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np

from labeltools._typing import FloatArray, PathLike

__all__ = [
    "ANCHOR_SPREAD_MIN",
    "HEATMAP_PNG",
    "MARKER_PX_GAIN",
    "MARKER_PX_MIN",
    "PLAN_JSON",
    "TILT_MAX_DEG",
    "TRACKED_MIN",
    "PlanReport",
    "PlanView",
    "heatmap_note",
    "write_plan",
]

#: Marker side (px), robot or anchor, below which detection and corners degrade.
MARKER_PX_MIN = 20.0
#: Marker side (px) up to which more pixels lowered the simulated error.
MARKER_PX_GAIN = 40.0
#: Fraction of the image the anchors' convex hull should cover, at least.
ANCHOR_SPREAD_MIN = 0.1
#: Tilt (degrees) above which the far side is seen too obliquely.
TILT_MAX_DEG = 45.0
#: Fraction of the frames that should be tracked.
TRACKED_MIN = 0.95
PLAN_JSON = "plan.json"
HEATMAP_PNG = "heatmap.png"


class _Options(Protocol):
    """:class:`~labeltools.rig.plan.PlanOptions` as the report sees it: a protocol, so that
    this module need not import the planner. ``plan_rig`` handing its options to
    :class:`PlanReport` is where mypy checks that the two agree."""

    __dataclass_fields__: ClassVar[dict[str, Field[Any]]]  # a dataclass, for asdict()

    @property
    def camera_height(self) -> float: ...
    @property
    def tilt_deg(self) -> float: ...
    @property
    def resolution(self) -> tuple[int, int]: ...
    @property
    def focal_px(self) -> float | None: ...
    @property
    def fov_deg(self) -> float | None: ...
    @property
    def azimuth_deg(self) -> float: ...
    @property
    def fps(self) -> float: ...
    @property
    def seconds(self) -> float: ...
    @property
    def seed(self) -> int: ...
    @property
    def grid(self) -> tuple[int, int]: ...
    @property
    def target_mm(self) -> float: ...
    @property
    def n_frames(self) -> int: ...


# ----------------------------------------------------------------------------- the view


@dataclass(frozen=True)
class PlanView:
    """What the planned camera sees of the arena, from the geometry alone."""

    robot_px_min: float
    """Smallest robot-marker side (px; mean side, as ``marker_px``) over the arena in view."""
    anchor_px_min: float
    """Smallest side (px) of an anchor in view."""
    anchor_spread: float
    """Fraction of the image covered by the convex hull of the anchors in view."""
    in_view: float
    """Fraction of the arena where the whole robot marker is in the image."""
    out_of_view: str
    """Which part of the arena is out of view ('' when none)."""
    anchors_out: tuple[int, ...]
    """Anchors not (wholly) in the image."""


# ----------------------------------------------------------------------------- the report


@dataclass(frozen=True, eq=False)
class PlanReport:
    """What :func:`~labeltools.rig.plan.plan_rig` predicts (a
    :class:`~labeltools._typing.StepReport`).

    Positions and errors are in the arena's units; NaN where nothing was tracked.
    """

    source: str
    units: str
    options: _Options
    focal_px: float
    fov_deg: float
    extent: tuple[float, float, float, float]
    """x0, y0, x1, y1: the arena's ``[extent]``, or the anchors' box grown by a side."""
    n_frames: int
    n_tracked: int
    pos_err_median: float
    pos_err_p95: float
    cell_median: FloatArray
    """(rows, cols) median error per grid cell, row 0 at the lowest y; NaN: too few frames."""
    cell_count: FloatArray
    """(rows, cols) tracked frames per cell."""
    robot_px_seen: float
    """Smallest robot-marker side (px) among the tracked frames."""
    view: PlanView
    anchors: tuple[tuple[int, float, float], ...]
    """Every anchor's id, x and y (for the heat map)."""
    target: float
    """``options.target_mm`` in the arena's units."""
    advice: tuple[str, ...] = ()
    elapsed_s: float = 0.0
    warnings: tuple[str, ...] = field(default=())

    @property
    def tracked_fraction(self) -> float:
        return self.n_tracked / self.n_frames if self.n_frames else 0.0

    def worst_cell(self) -> tuple[tuple[float, float, float, float], float] | None:
        """The cell with the highest median error: its bounds (x0, y0, x1, y1) and median."""
        if not np.isfinite(self.cell_median).any():
            return None
        r, c = np.unravel_index(int(np.nanargmax(self.cell_median)), self.cell_median.shape)
        return self.cell_bounds(int(r), int(c)), float(self.cell_median[r, c])

    def cell_bounds(self, row: int, col: int) -> tuple[float, float, float, float]:
        x0, y0, x1, y1 = self.extent
        rows, cols = self.cell_median.shape
        cw, ch = (x1 - x0) / cols, (y1 - y0) / rows
        return x0 + col * cw, y0 + row * ch, x0 + (col + 1) * cw, y0 + (row + 1) * ch

    def error_map(self) -> str:
        """The cell medians as text, highest y at the top (as in the heat map)."""
        cell = "{:8.3g}".format
        return "\n".join(
            "  " + " ".join(cell(v) if math.isfinite(v) else "       -" for v in row)
            for row in self.cell_median[::-1]
        )

    def summary(self) -> str:
        o, v, u = self.options, self.view, self.units

        def length(x: float) -> str:
            return f"{x:.3g} {u}" if math.isfinite(x) else "n/a"

        lines = [
            f"Plan for {self.source}: camera {o.camera_height:g} {u} up, tilt {o.tilt_deg:g} deg,"
            f" {o.resolution[0]}x{o.resolution[1]}, focal {self.focal_px:.0f} px "
            f"({self.fov_deg:.0f} deg wide); {self.n_frames} frames simulated and tracked in "
            f"{self.elapsed_s:.1f} s.",
            f"Expected position error: median {length(self.pos_err_median)}, 95th percentile "
            f"{length(self.pos_err_p95)} (target {length(self.target)}); "
            f"{self.tracked_fraction:.0%} of frames tracked.",
        ]
        worst = self.worst_cell()
        if worst is not None:
            (x0, y0, x1, y1), med = worst
            lines.append(
                f"Worst cell x {x0:.4g}..{x1:.4g}, y {y0:.4g}..{y1:.4g}: median {length(med)}. "
                f"Median error per cell ({o.grid[0]}x{o.grid[1]}, +y up):\n{self.error_map()}"
            )
        lines.append(
            f"Robot marker {v.robot_px_min:.1f} px at its smallest in view (smallest tracked "
            f"{self.robot_px_seen:.1f} px); anchors {v.anchor_px_min:.1f} px at the smallest, "
            f"their hull covers {v.anchor_spread:.0%} of the image; {v.in_view:.0%} of the "
            "arena in view."
        )
        if self.advice:
            lines.append("Advice:\n" + "\n".join(f"  - {a}" for a in self.advice))
        else:
            lines.append("Advice: none; this placement meets the target.")
        return "\n".join(lines)

    def to_json(self) -> dict[str, Any]:
        def num(x: Any) -> Any:
            return None if isinstance(x, float) and not math.isfinite(x) else x

        worst = self.worst_cell()
        scalars = ("source", "units", "focal_px", "fov_deg", "n_frames", "n_tracked")
        errors = ("pos_err_median", "pos_err_p95", "target", "robot_px_seen", "elapsed_s")
        return {
            "step": "plan",
            **{k: num(getattr(self, k)) for k in scalars + errors},
            "tracked_fraction": self.tracked_fraction,
            "options": asdict(self.options),
            "extent": list(self.extent),
            "worst_cell": None if worst is None else {"bounds": worst[0], "median": worst[1]},
            "cell_pos_err_median": [[num(float(x)) for x in row] for row in self.cell_median],
            "cell_tracked_frames": self.cell_count.astype(int).tolist(),
            "view": {k: num(x) for k, x in asdict(self.view).items()},
            "advice": list(self.advice),
            "warnings": list(self.warnings),
        }


# ----------------------------------------------------------------------------- advice


def plan_advice(
    report: PlanReport, framing_focal: float | None, robot_size: float
) -> tuple[str, ...]:
    """The advice rules of docs/rig.md, most important first; the last one says what to
    change first when the error is above the target."""
    o, v, u, p95 = report.options, report.view, report.units, report.pos_err_p95
    lens = "raise the camera"
    if framing_focal is not None and framing_focal < report.focal_px:
        lens = f"a focal length of at most {framing_focal:.0f} px frames it all"
    fa, fr = MARKER_PX_MIN / v.anchor_px_min, MARKER_PX_MIN / v.robot_px_min

    def small(what: str, px: float, f: float, fix: str) -> str:
        if not math.isfinite(f):
            return ""  # nothing in view: the rule does not fire
        w, h = (2 * math.ceil(n * f / 2) for n in o.resolution)  # even, as video is encoded
        return (
            f"{what} only {px:.1f} px (under {MARKER_PX_MIN:g} px markers are missed and their "
            f"corners are off): {fix} or use {f:.1f}x the resolution ({w}x{h})"
        )

    # (fires, advice, what to change first); NaN sizes (nothing in view) fire no size rule.
    rules = [
        (text, first)
        for fires, text, first in (
            (
                v.in_view < 0.99,
                f"part of the arena is out of view: {v.out_of_view}; widen the lens ({lens}) or "
                "lower the tilt",
                "bring the whole arena into view",
            ),
            (
                bool(v.anchors_out),
                f"anchor(s) {list(v.anchors_out)} are out of view; the tracker fits the camera to "
                "the anchors it sees (at least 2, 4 recommended): move them inward",
                "move the anchors into view",
            ),
            (
                v.anchor_px_min < MARKER_PX_MIN,
                small(
                    "the smallest anchor is", v.anchor_px_min, fa, f"print them {fa:.1f}x larger"
                ),
                "bigger anchors or a higher resolution",
            ),
            (
                v.robot_px_min < MARKER_PX_MIN,
                small(
                    "the robot marker is at its smallest",
                    v.robot_px_min,
                    fr,
                    f"print it {fr:.1f}x larger ({robot_size * fr:.3g} {u})",
                ),
                "a bigger robot marker or a higher resolution",
            ),
            (
                v.anchor_spread < ANCHOR_SPREAD_MIN,
                f"the anchors cover only {v.anchor_spread:.0%} of the image (their convex hull; "
                f"{ANCHOR_SPREAD_MIN:.0%} or more fixes the camera well): spread them out toward "
                "the arena's corners",
                "spread the anchors",
            ),
            (
                o.tilt_deg > TILT_MAX_DEG,
                f"the camera is tilted {o.tilt_deg:g} deg (over {TILT_MAX_DEG:g} deg the far side "
                "is foreshortened and its markers shrink): raise the camera and tilt it less",
                "raise the camera and tilt it less",
            ),
        )
        if fires
    ]
    out = [text for text, _ in rules]
    if report.tracked_fraction < TRACKED_MIN:
        out.append(
            f"only {report.tracked_fraction:.0%} of the frames were tracked (aim for "
            f"{TRACKED_MIN:.0%})" + (f"; first: {rules[0][1]}" if rules else "")
        )
    if not p95 <= report.target:
        if rules:
            first = rules[0][1]
        elif min(v.robot_px_min, v.anchor_px_min) < MARKER_PX_GAIN:
            first = (
                f"more pixels on the markers, about {p95 / report.target:.1f}x (a higher "
                "resolution, larger markers or a closer camera; the simulated error fell about "
                f"in proportion up to {MARKER_PX_GAIN:g} px markers)"
            )
        else:
            first = (
                f"nothing simple: with markers of {MARKER_PX_GAIN:g} px and more, more pixels no "
                "longer lowered the simulated error; the target is below what the tracker "
                "achieves with this rig"
            )
        seen = f"{p95:.3g} {u}" if math.isfinite(p95) else "unknown (nothing tracked)"
        out.append(
            f"the 95th percentile error {seen} is above the target {report.target:.3g} {u}; "
            f"change first: {first}"
        )
    return tuple(out)


# ----------------------------------------------------------------------------- writing


def heatmap_note() -> str | None:
    """Why :func:`write_plan` will not draw the heat map (matplotlib missing), or None."""
    import importlib.util

    if importlib.util.find_spec("matplotlib") is None:
        return f"no {HEATMAP_PNG}: matplotlib is not installed (pip install 'labeltools[report]')"
    return None


def _draw_heatmap(report: PlanReport, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x0, y0, x1, y1 = report.extent
    cells, u, o = report.cell_median, report.units, report.options
    fig = Figure(figsize=(7.0, 5.0 * (y1 - y0) / (x1 - x0) + 1.0), dpi=120)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    img = ax.imshow(cells, origin="lower", extent=(x0, x1, y0, y1), interpolation="nearest")
    fig.colorbar(img, ax=ax, label=f"median position error ({u})", shrink=0.8)
    finite = cells[np.isfinite(cells)]
    mid = float(finite.min() + finite.max()) / 2 if finite.size else 0.0
    for (r, c), v in np.ndenumerate(cells):
        bx0, by0, bx1, by1 = report.cell_bounds(r, c)
        text, ink = (
            (f"{v:.3g}", "white" if v < mid else "black") if np.isfinite(v) else ("-", "grey")
        )
        ax.text(
            (bx0 + bx1) / 2, (by0 + by1) / 2, text, ha="center", va="center", color=ink, fontsize=8
        )
    for aid, ax_x, ax_y in report.anchors:
        ax.plot(ax_x, ax_y, "s", color="red", markersize=6)
        ax.annotate(str(aid), (ax_x, ax_y), textcoords="offset points", xytext=(4, 4), color="red")
    ax.set_title(
        f"{o.resolution[0]}x{o.resolution[1]}, {o.camera_height:g} {u} up, tilt {o.tilt_deg:g} "
        f"deg: median {report.pos_err_median:.3g}, p95 {report.pos_err_p95:.3g} {u}",
        fontsize=9,
    )
    ax.set_xlabel(f"x ({u})")
    ax.set_ylabel(f"y ({u})")
    fig.savefig(str(path), bbox_inches="tight")


def write_plan(
    report: PlanReport,
    out_dir: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
) -> Path:
    """Write ``plan.json`` and, with matplotlib, ``heatmap.png`` into ``out_dir``.

    The folder is a ``report`` output: written atomically, refused if it exists unless
    ``overwrite``, and never over or inside ``inputs`` (the arena file).
    :func:`heatmap_note` says when the figure is left out.

    Raises:
        OutputExistsError: ``out_dir`` exists and ``overwrite`` is False.
        OutputError: ``out_dir`` is or holds an input.
    """
    import json

    from labeltools._io import atomic_dir

    draw = heatmap_note() is None
    with atomic_dir(out_dir, overwrite=overwrite, inputs=inputs, kind="report") as tmp:
        text = json.dumps(report.to_json(), indent=2, allow_nan=False)
        (tmp / PLAN_JSON).write_text(text + "\n", encoding="utf-8")
        if draw:
            _draw_heatmap(report, tmp / HEATMAP_PNG)
    return Path(out_dir)
