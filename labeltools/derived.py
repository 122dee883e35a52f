"""Steps that derive a dataset from another one (thin, split): claim the output, read
the input (as Arrow when it is a folder), and write the rows the step keeps.

INVARIANT: an in-memory dataset and the same dataset read from its folder give the same
output bytes (through pandas and through Arrow respectively).
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
import pyarrow as pa

from labeltools._io import claim_output
from labeltools._typing import PathLike, StepReport
from labeltools.card import Step, fingerprint
from labeltools.dataset import (
    Dataset,
    DatasetSource,
    deriving,
    open_dataset,
    write_derived,
    write_derived_table,
)
from labeltools.image_roots import image_inputs

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["KeptRows", "deriving_source", "source_inputs", "write_kept"]


def source_inputs(src: Dataset | DatasetSource) -> dict[str, str]:
    """A derived step's provenance inputs: the fingerprint of the dataset it reads (none
    for an in-memory dataset without a folder)."""
    if isinstance(src, Dataset):
        return {"dataset": fingerprint(src.root)} if src.root is not None else {}
    return {"dataset": src.fingerprint()}


@contextlib.contextmanager
def deriving_source(
    dataset: PathLike | Dataset,
    output: PathLike,
    *,
    overwrite: bool = False,
    image_roots: Mapping[str, PathLike] | None = None,
) -> Iterator[Dataset | DatasetSource]:
    """:func:`deriving`, yielding a :class:`DatasetSource` when ``dataset`` is a folder."""
    if isinstance(dataset, Dataset):
        with deriving(dataset, output, overwrite=overwrite, image_roots=image_roots) as ds:
            yield ds
        return
    inputs = [Path(dataset), *image_inputs(dataset)]
    with claim_output(output, overwrite=overwrite, inputs=inputs, kind="dataset"):
        yield open_dataset(dataset, with_fingerprint=True, image_roots=image_roots)


class KeptRows(Protocol):
    """What a step that keeps some rows (thin, split) hands :func:`write_kept`."""

    @property
    def keep(self) -> npt.NDArray[np.bool_]:
        """Per input frame: True if kept."""
        ...

    def apply(self, frames: pd.DataFrame) -> pd.DataFrame:
        """The kept frames as a DataFrame, with the step's columns set."""
        ...

    def arrow_columns(self) -> Mapping[str, pa.Array]:
        """The step's columns for the kept rows, as Arrow arrays (none: ``{}``)."""
        ...


def write_kept(
    src: Dataset | DatasetSource,
    kept: KeptRows,
    path: PathLike,
    step: str,
    parameters: Mapping[str, Any],
    report: StepReport,
    *,
    overwrite: bool = False,
    materialize: bool = False,
) -> Path:
    """Write the rows a step keeps, its card recording the ``step`` with its ``parameters``
    and ``report``: an in-memory dataset through pandas (``kept.apply``), a folder from
    Arrow (``kept.keep``, ``kept.arrow_columns()``); the two give the same bytes."""
    record = Step(
        step=step, parameters=parameters, inputs=source_inputs(src), summary=report.to_json()
    )
    if isinstance(src, Dataset):
        frames = kept.apply(src.frames)
        return write_derived(
            src, frames, path, step=record, overwrite=overwrite, materialize=materialize
        )
    return write_derived_table(
        src,
        kept.keep,
        path,
        step=record,
        replace=kept.arrow_columns(),
        overwrite=overwrite,
        materialize=materialize,
    )
