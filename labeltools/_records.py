"""Records: a record's named attributes as a JSON dict, and an options record with fields
replaced.

Reports and specs list their JSON keys once, as a string of names, instead of one
``"name": self.name`` line per key. A step's options record is its defaults, or the record
given, with the single fields a caller names put over it (:func:`overridden`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

__all__ = ["attrs", "overridden"]

_R = TypeVar("_R")


def attrs(obj: object, names: str) -> dict[str, Any]:
    """``{name: obj.name}`` for each of the space-separated ``names``, in that order."""
    return {name: getattr(obj, name) for name in names.split()}


def overridden(kind: type[_R], options: _R | None, fields: Mapping[str, Any]) -> _R:
    """``options`` (default: ``kind()``) with ``fields`` replaced, validated by the record.

    ``kind`` is a dataclass; an unknown field is a TypeError, a bad value whatever the
    record's ``__post_init__`` raises.
    """
    if options is None:
        return kind(**fields)
    if not fields:
        return options
    return dataclasses.replace(options, **fields)  # type: ignore[type-var]
