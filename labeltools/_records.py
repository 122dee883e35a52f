"""Records: a record's named attributes as a JSON dict, and an options record with fields
replaced.

Reports and specs list their JSON keys once, as a string of names, instead of one
``"name": self.name`` line per key. A step's options record is its defaults, or the record
given, with the single fields a caller names put over it (:func:`overridden`), once the
names are known to be ones the step takes (:func:`check_keywords`); :func:`resolved` does
both, as every step taking ``options=`` plus single keywords does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Collection, Mapping
from typing import Any, TypeVar

__all__ = ["attrs", "check_keywords", "field_names", "overridden", "resolved"]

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


def check_keywords(step: str, given: Collection[str], takes: Collection[str]) -> None:
    """Refuse a keyword in ``given`` that ``step`` does not take, as Python would.

    Raises:
        TypeError: naming the first such keyword and every one that ``step`` takes.
    """
    unknown = sorted(set(given) - set(takes))
    if unknown:
        raise TypeError(
            f"{step}() got an unexpected keyword argument {unknown[0]!r}; it takes "
            f"{', '.join(sorted(takes))}"
        )


def field_names(kind: type[Any]) -> tuple[str, ...]:
    """The field names of the dataclass ``kind``, in order."""
    return tuple(f.name for f in dataclasses.fields(kind))


def resolved(
    step: str,
    kind: type[_R],
    options: _R | None,
    overrides: Mapping[str, Any],
    *,
    takes: Collection[str] | None = None,
) -> _R:
    """The options ``step`` runs with: ``options`` (default: ``kind()``) with ``overrides``.

    ``takes`` are the keywords ``step`` accepts (default: every field of ``kind``).

    Raises:
        TypeError: a keyword ``step`` does not take (the message names those it does), or
            ``options`` is not a ``kind``.
        ParameterError: (or the record's own error) a value the options refuse.
    """
    check_keywords(step, overrides, field_names(kind) if takes is None else takes)
    if options is not None and not isinstance(options, kind):
        raise TypeError(
            f"{step}() takes options as a {kind.__name__}, not a {type(options).__name__}"
        )
    return overridden(kind, options, overrides)
