"""Importers of public datasets: COLD, Cambridge Landmarks, 7-Scenes.

Each importer has a pure parse function (reads the tree, writes nothing) returning a
frames DataFrame and an :class:`ImportReport`, and an ``import_*`` step that writes a new
dataset directory and returns its path. Their options are one frozen record each
(:class:`ColdOptions`, ...), given as an object, as keywords, or both, and recorded in the
card; each ``import_*`` also takes the keywords of :class:`WriteOptions` (the card's name,
``overwrite``, ``on_report``, ``image_roots``):

=============  =========================  ============================  ================
dataset        parse                      import                        ``pose_source``
=============  =========================  ============================  ================
COLD           :func:`parse_cold`         :func:`import_cold`           ``cold-filename``
Cambridge      :func:`parse_cambridge`    :func:`import_cambridge`      ``cambridge-txt``
7-Scenes       :func:`parse_7scenes`      :func:`import_7scenes`        ``7scenes-pose``
=============  =========================  ============================  ================

The parsers (NumPy, Arrow) are imported when first used, so the options and the report
type are cheap to import. Formats, conventions and citations: ``docs/datasets/``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports
from labeltools.importers._options import (
    CambridgeOptions,
    ColdOptions,
    SevenScenesOptions,
    WriteOptions,
)
from labeltools.importers._report import BadLine, ImportReport

if TYPE_CHECKING:
    from labeltools.importers.cambridge import import_cambridge, parse_cambridge
    from labeltools.importers.cold import import_cold, parse_cold, parse_odometry_tdf
    from labeltools.importers.sevenscenes import import_7scenes, parse_7scenes

__all__ = [
    "BadLine",
    "CambridgeOptions",
    "ColdOptions",
    "ImportReport",
    "SevenScenesOptions",
    "WriteOptions",
    "import_7scenes",
    "import_cambridge",
    "import_cold",
    "parse_7scenes",
    "parse_cambridge",
    "parse_cold",
    "parse_odometry_tdf",
]

_LAZY = {
    "import_cambridge": "cambridge",
    "parse_cambridge": "cambridge",
    "import_cold": "cold",
    "parse_cold": "cold",
    "parse_odometry_tdf": "cold",
    "import_7scenes": "sevenscenes",
    "parse_7scenes": "sevenscenes",
}
_SUBMODULES = {"cambridge", "cold", "sevenscenes"}


__getattr__, __dir__ = LazyExports(__name__, _LAZY, modules=_SUBMODULES, names=__all__).hooks()
