"""Lazy re-exports for packages: names resolve to their home module on first use.

A package's ``__init__`` lists where each public name lives and hands the lookups to a
:class:`LazyExports`, so importing the package loads none of its modules (``import
labeltools`` and ``labeltools --help`` stay fast; OpenCV, scikit-learn and rosbags load
only when a function needing them runs).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Mapping
from typing import Any

__all__ = ["LazyExports"]


class LazyExports:
    """``get(name)`` and ``dir()`` for the module-level ``__getattr__`` / ``__dir__`` (see
    :meth:`hooks`).

    Args:
        package: the package's ``__name__``.
        homes: public name -> the module defining it, relative to ``package`` (``"info"``)
            or absolute (``"labeltools.sync.options"``).
        modules: submodules reachable as attributes (``labeltools.bags.raw``).
        names: what ``dir()`` lists besides the submodules (usually ``__all__``).
    """

    def __init__(
        self,
        package: str,
        homes: Mapping[str, str],
        *,
        modules: Iterable[str] = (),
        names: Iterable[str] = (),
    ) -> None:
        self.package = package
        self.homes = dict(homes)
        self.modules = frozenset(modules)
        self.names = frozenset(names)

    def _module(self, where: str) -> str:
        return where if where.startswith("labeltools.") else f"{self.package}.{where}"

    def get(self, name: str) -> Any:
        """The attribute ``name`` of the package, importing its home module."""
        if name in self.homes:
            return getattr(importlib.import_module(self._module(self.homes[name])), name)
        if name in self.modules:
            return importlib.import_module(f"{self.package}.{name}")
        raise AttributeError(f"module {self.package!r} has no attribute {name!r}")

    def dir(self) -> list[str]:
        """Every public name and submodule, sorted."""
        return sorted(self.names | self.modules)

    def hooks(self) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
        """The package's ``__getattr__`` and ``__dir__``: ``__getattr__, __dir__ = ....hooks()``."""
        return self.get, self.dir
