"""Integer codes of a column's values as strings, without a Python string per row.

``np.unique(series.astype(str).to_numpy(), return_inverse=True)`` sorts one Python string
per row (seconds on millions of frames); :func:`str_codes` gives the same names and codes
by factorizing the column (a categorical's codes, or one hash pass) and converting only
the distinct values to strings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, TypeAlias

import numpy as np
import numpy.typing as npt

from labeltools._typing import IntArray

ObjArray: TypeAlias = npt.NDArray[np.object_]

if TYPE_CHECKING:
    import pandas as pd
    import pyarrow as pa

__all__ = ["dictionary_strings", "str_codes", "used_codes"]


def str_codes(values: pd.Series, *, null: str | None = None) -> tuple[IntArray, ObjArray]:
    """``(codes, names)``: ``names`` the sorted distinct ``str`` forms of ``values``, and
    ``codes[i]`` the index of row ``i``'s in ``names``.

    The same as ``np.unique(values.astype(str).to_numpy(), return_inverse=True)`` (reversed),
    or, with ``null``, as that of ``values.astype(object).where(values.notna(), null)``:
    missing values then take the string ``null``. Without ``null`` a missing value is
    converted as ``astype(str)`` converts it.
    """
    import pandas as pd

    codes, uniques = pd.factorize(values, use_na_sentinel=null is not None)
    distinct = pd.Series(uniques, dtype=values.dtype if len(uniques) else object)
    forms = list(distinct.astype(str).to_numpy())
    if null is not None and (codes < 0).any():
        codes = np.where(codes < 0, len(forms), codes)
        forms.append(null)
    names, inverse = np.unique(np.asarray(forms, dtype=object), return_inverse=True)
    out: IntArray = inverse.reshape(-1).astype(np.int64)[codes]
    return out, names


def used_codes(codes: IntArray, names: ObjArray) -> tuple[IntArray, ObjArray]:
    """``codes`` renumbered over the ``names`` they use (in order), and those names: what
    :func:`str_codes` gives for the rows ``codes`` are of."""
    used = np.bincount(codes, minlength=len(names)) > 0
    remap = np.cumsum(used) - 1
    out: IntArray = remap[codes].astype(np.int64)
    return out, names[used]


def dictionary_strings(values: ObjArray) -> pa.DictionaryArray:
    """Python strings (no None) as the dictionary<int32, string> array the frames schema's
    cast of ``pa.array(values, pa.string())`` gives (values in order of first appearance),
    without building a string per row."""
    import pandas as pd
    import pyarrow as pa

    codes, uniques = pd.factorize(values)
    indices = pa.array(codes.astype(np.int32), type=pa.int32())
    return pa.DictionaryArray.from_arrays(indices, pa.array(uniques, type=pa.string()))
