"""Records as JSON: a record's named attributes as a dict, in the order named.

Reports and specs list their JSON keys once, as a string of names, instead of one
``"name": self.name`` line per key.
"""

from __future__ import annotations

from typing import Any

__all__ = ["attrs"]


def attrs(obj: object, names: str) -> dict[str, Any]:
    """``{name: obj.name}`` for each of the space-separated ``names``, in that order."""
    return {name: getattr(obj, name) for name in names.split()}
