"""The physical rig: print-ready marker sheets (``markers``), the arena file template
(``template``) and camera calibration from ChArUco or chessboard views (``calibrate``).

Importing this package loads none of its modules (OpenCV only when a function runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
    from labeltools.rig.calibrate import (
        BoardDetector,
        BoardSpec,
        Calibration,
        CalibrationReport,
        board_sheet,
        calibrate,
        calibrate_views,
        parse_board,
        select_views,
        write_board_sheet,
    )
    from labeltools.rig.markers import (
        MarkerSheetsReport,
        layout_sheets,
        sheet_markers,
        write_marker_sheets,
    )
    from labeltools.rig.template import (
        ArenaTemplateReport,
        arena_template,
        write_arena_template,
    )

#: Public name -> the module that defines it.
_HOMES = {
    "BoardDetector": "calibrate",
    "BoardSpec": "calibrate",
    "Calibration": "calibrate",
    "CalibrationReport": "calibrate",
    "board_sheet": "calibrate",
    "calibrate": "calibrate",
    "calibrate_views": "calibrate",
    "parse_board": "calibrate",
    "select_views": "calibrate",
    "write_board_sheet": "calibrate",
    "ArenaTemplateReport": "template",
    "MarkerSheetsReport": "markers",
    "arena_template": "template",
    "layout_sheets": "markers",
    "sheet_markers": "markers",
    "write_arena_template": "template",
    "write_marker_sheets": "markers",
}

__all__ = [
    "ArenaTemplateReport",
    "BoardDetector",
    "BoardSpec",
    "Calibration",
    "CalibrationReport",
    "MarkerSheetsReport",
    "arena_template",
    "board_sheet",
    "calibrate",
    "calibrate_views",
    "layout_sheets",
    "parse_board",
    "select_views",
    "sheet_markers",
    "write_arena_template",
    "write_board_sheet",
    "write_marker_sheets",
]

__getattr__, __dir__ = LazyExports(
    __name__, _HOMES, modules=("calibrate", "markers", "template"), names=__all__
).hooks()
