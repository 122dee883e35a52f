"""labeltools: clean, trustworthy ground truth for CNN visual localization.

Training code reads a dataset directory with :func:`read_dataset`; every pipeline step is
a library function (kernels in :mod:`labeltools.sync`, :mod:`labeltools.thinning`, ...)
with a thin CLI command over it. Submodules are imported lazily, so ``import labeltools``
stays cheap (no OpenCV, scikit-learn or rosbags until they are used).
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from labeltools._lazy import LazyExports
from labeltools._version import __version__

logging.getLogger(__name__).addHandler(logging.NullHandler())

if TYPE_CHECKING:
    from labeltools import geometry, schema
    from labeltools.dataset import Card, Dataset, Step, read_dataset, write_dataset
    from labeltools.errors import (
        InputError,
        LabeltoolsError,
        OutputExistsError,
        SchemaError,
    )

_LAZY_ATTRS = {
    "Card": "labeltools.dataset",
    "Dataset": "labeltools.dataset",
    "Step": "labeltools.dataset",
    "read_dataset": "labeltools.dataset",
    "write_dataset": "labeltools.dataset",
    "LabeltoolsError": "labeltools.errors",
    "InputError": "labeltools.errors",
    "SchemaError": "labeltools.errors",
    "OutputExistsError": "labeltools.errors",
    "to_hf": "labeltools.exports",
}
_SUBMODULES = {
    "arena",
    "bags",
    "card",
    "dataset",
    "demo",
    "errors",
    "exports",
    "geometry",
    "importers",
    "info",
    "onboard",
    "report",
    "schema",
    "splits",
    "synth",
    "sync",
    "targets",
    "tf",
    "thinning",
    "torch",
    "tracking",
    "validate",
    "zones",
}

__all__ = [
    "Card",
    "Dataset",
    "InputError",
    "LabeltoolsError",
    "OutputExistsError",
    "SchemaError",
    "Step",
    "__version__",
    "geometry",
    "read_dataset",
    "schema",
    "write_dataset",
]


__getattr__, __dir__ = LazyExports(
    __name__, _LAZY_ATTRS, modules=_SUBMODULES, names=__all__
).hooks()
