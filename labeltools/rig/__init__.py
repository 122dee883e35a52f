"""The physical rig: marker sheets (``markers``), the arena template (``template``), boards
(``board``), calibration (``calibrate``, ``options``) and the planner (``plan``, ``plan_report``).

Importing this package loads none of its modules (OpenCV only when a function runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.rig.board import BoardSpec, board_sheet, parse_board, write_board_sheet
    from labeltools.rig.calibrate import (
        BoardDetector,
        Calibration,
        CalibrationReport,
        calibrate,
        calibrate_views,
        select_views,
    )
    from labeltools.rig.markers import (
        MarkerSheetsReport,
        layout_sheets,
        sheet_markers,
        write_marker_sheets,
    )
    from labeltools.rig.options import CalibrateOptions
    from labeltools.rig.plan import PlanOptions, plan_rig
    from labeltools.rig.plan_report import PlanReport, PlanView, write_plan
    from labeltools.rig.template import (
        ArenaTemplateReport,
        arena_template,
        write_arena_template,
    )

#: Public name -> the module that defines it.
_HOMES = {
    "BoardDetector": "calibrate",
    "BoardSpec": "board",
    "CalibrateOptions": "options",
    "Calibration": "calibrate",
    "CalibrationReport": "calibrate",
    "board_sheet": "board",
    "calibrate": "calibrate",
    "calibrate_views": "calibrate",
    "parse_board": "board",
    "select_views": "calibrate",
    "write_board_sheet": "board",
    "ArenaTemplateReport": "template",
    "MarkerSheetsReport": "markers",
    "arena_template": "template",
    "layout_sheets": "markers",
    "sheet_markers": "markers",
    "write_arena_template": "template",
    "write_marker_sheets": "markers",
    "PlanOptions": "plan",
    "PlanReport": "plan_report",
    "PlanView": "plan_report",
    "plan_rig": "plan",
    "write_plan": "plan_report",
}

__all__ = [
    "ArenaTemplateReport",
    "BoardDetector",
    "BoardSpec",
    "CalibrateOptions",
    "Calibration",
    "CalibrationReport",
    "MarkerSheetsReport",
    "PlanOptions",
    "PlanReport",
    "PlanView",
    "arena_template",
    "board_sheet",
    "calibrate",
    "calibrate_views",
    "layout_sheets",
    "parse_board",
    "plan_rig",
    "select_views",
    "sheet_markers",
    "write_arena_template",
    "write_board_sheet",
    "write_marker_sheets",
    "write_plan",
]

__getattr__, __dir__ = LazyExports(
    __name__,
    _HOMES,
    modules=("board", "calibrate", "markers", "plan", "plan_report", "template"),
    names=__all__,
).hooks()
