"""Exporters of a dataset into the formats training and localisation code reads.

=============  ================================  =======================================
format         function                          layout
=============  ================================  =======================================
Hugging Face   :func:`export_hf`, :func:`to_hf`  ``data/<split>-00000-of-000NN.parquet``
                                                 + README.md (YAML ``configs``)
WebDataset     :func:`export_webdataset`         ``<split>-000000.tar`` (+ export.json)
Cambridge      :func:`export_cambridge`          ``dataset_<split>.txt`` + images
7-Scenes       :func:`export_7scenes`            ``seq-XX/frame-XXXXXX.{color.png,pose.txt}``
TUM            :func:`export_tum`                ``<sequence>.txt`` trajectories
COLMAP         :func:`export_colmap`             ``sparse/<split>/*.txt`` + hloc query lists
kapture        :func:`export_kapture`            ``mapping/`` (train), ``query/`` (test)
=============  ================================  =======================================

Every exporter writes one shard set, file or folder per split and refuses frames without
a split unless told where they go (``unsplit_as``); TUM writes one trajectory per sequence
instead. The visual-localisation exporters (Cambridge to kapture) write camera poses in
metres in their target's convention, from the robot poses and the onboard camera
(:mod:`labeltools.camera`), and return a :class:`PoseExportReport`. See
``docs/exports.md``. Importing this package does not import ``datasets``, ``webdataset``,
``evo``, ``kapture`` or ``pycolmap``: only :func:`to_hf` needs ``datasets``.

Every exporter takes an :class:`ExportOptions` (:class:`ShardOptions` for the shard
formats, :class:`TumOptions` for TUM), its fields as keywords, or both. The writers (NumPy,
Arrow) are imported when first used, so the options are cheap to import.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports
from labeltools.exports.options import (
    ExportOptions,
    ExportParams,
    PoseParams,
    ShardOptions,
    ShardParams,
    TumOptions,
    TumParams,
    WebDatasetParams,
)

if TYPE_CHECKING:
    from labeltools.exports._common import ExportReport, SplitExport, plan_shards
    from labeltools.exports._poses import PoseExportReport, PoseSplit
    from labeltools.exports.cambridge import export_cambridge
    from labeltools.exports.colmap import export_colmap
    from labeltools.exports.hf import export_hf, to_hf
    from labeltools.exports.kapture import export_kapture
    from labeltools.exports.sevenscenes import export_7scenes
    from labeltools.exports.tum import export_tum
    from labeltools.exports.webdataset import export_webdataset

__all__ = [
    "ExportOptions",
    "ExportParams",
    "ExportReport",
    "PoseExportReport",
    "PoseParams",
    "PoseSplit",
    "ShardOptions",
    "ShardParams",
    "SplitExport",
    "TumOptions",
    "TumParams",
    "WebDatasetParams",
    "export_7scenes",
    "export_cambridge",
    "export_colmap",
    "export_hf",
    "export_kapture",
    "export_tum",
    "export_webdataset",
    "plan_shards",
    "to_hf",
]

_LAZY = {
    "ExportReport": "_common",
    "SplitExport": "_common",
    "plan_shards": "_common",
    "PoseExportReport": "_poses",
    "PoseSplit": "_poses",
    "export_cambridge": "cambridge",
    "export_colmap": "colmap",
    "export_hf": "hf",
    "to_hf": "hf",
    "export_kapture": "kapture",
    "export_7scenes": "sevenscenes",
    "export_tum": "tum",
    "export_webdataset": "webdataset",
}
_SUBMODULES = {
    "cambridge",
    "colmap",
    "hf",
    "kapture",
    "options",
    "sevenscenes",
    "tum",
    "webdataset",
}


__getattr__, __dir__ = LazyExports(__name__, _LAZY, modules=_SUBMODULES, names=__all__).hooks()
