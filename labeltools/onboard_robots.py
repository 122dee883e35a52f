"""``sync`` of one robot's poses from a poses table of several robots (``robot`` column).

:func:`one_robot` is what :class:`~labeltools.onboard.SyncOptions` ``robot`` does: the rows
of that robot from a table of several, the table itself when it is that robot's alone,
and an error naming the robots present otherwise.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

import numpy as np

from labeltools.errors import InputError

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["one_robot", "robot_names"]


def robot_names(pdf: pd.DataFrame) -> dict[int, str]:
    """Robot id -> ``robot 7 (scout)``, from the arena stored with the poses."""
    arena = pdf.attrs.get("arena")
    out: dict[int, str] = {}
    robots: list[Any] = []
    if isinstance(arena, Mapping):
        robots = list(arena.get("robots") or [arena.get("robot")])
    for r in robots:
        if isinstance(r, Mapping) and isinstance(r.get("id"), int):
            name = r.get("name")
            out[int(r["id"])] = f"robot {r['id']}" + (f" ({name})" if name else "")
    return out


def one_robot(pdf: pd.DataFrame, name: str, robot: int | None) -> pd.DataFrame:
    """The poses of ``robot`` (all of them for a table of one robot).

    Raises:
        InputError: a table of several robots without ``robot`` or without its poses; a
            table of one robot that is not ``robot``.
    """
    names = robot_names(pdf)
    if "robot" not in pdf.columns:
        if robot is None:
            return pdf
        if not names:
            raise InputError(
                f"{name} has no robot column and no arena saying whose poses they are, so "
                f"robot={robot} cannot be checked; leave it out (it picks one robot of a poses "
                "table that aruco-track wrote for several)"
            )
        only = next(iter(names))
        if only != robot:
            raise InputError(
                f"{name} holds the poses of {names[only]} only, not of robot {robot}; pass "
                f"robot={only}, or the poses of robot {robot}"
            )
        return pdf
    col = pdf["robot"]
    if col.isna().any():
        raise InputError(f"{name}: the robot column has null values; every pose needs its robot")
    ids = col.to_numpy(dtype=np.int64)
    present = sorted({int(i) for i in np.unique(ids)})
    listed = ", ".join(names.get(i, f"robot {i}") for i in present)
    if robot is None:
        raise InputError(
            f"{name} holds the poses of {len(present)} robot(s) ({listed}); pick the one the "
            f"onboard camera rode on with robot=ID (e.g. robot={present[0]})"
        )
    if robot not in present:
        raise InputError(
            f"{name} has no poses of robot {robot}; its robots are {listed}: pass one of "
            f"them as robot=ID (e.g. robot={present[0]})"
        )
    out: pd.DataFrame = pdf[ids == robot].reset_index(drop=True)
    out.attrs = dict(pdf.attrs)
    return out
