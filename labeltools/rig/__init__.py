"""The physical rig: print-ready marker sheets (``markers``) and the arena file template
(``template``).

Importing this package loads none of its modules (OpenCV only when a function runs).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports

if TYPE_CHECKING:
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
    "MarkerSheetsReport",
    "arena_template",
    "layout_sheets",
    "sheet_markers",
    "write_arena_template",
    "write_marker_sheets",
]

__getattr__, __dir__ = LazyExports(
    __name__, _HOMES, modules=("markers", "template"), names=__all__
).hooks()
