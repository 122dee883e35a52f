"""Exceptions raised by labeltools.

Every error a user can cause is a :class:`LabeltoolsError`. Messages name the file, the
record and what to do about it; the CLI prints them as one ``error: ...`` line and exits
with status 1 (tracebacks only with ``-v``). Nothing in this module imports click.
Every class is built from its message alone, so it survives pickling to and from worker
processes (:mod:`labeltools._parallel`); a class that needs more must keep that true.
"""

from __future__ import annotations

__all__ = [
    "BagError",
    "ClusterError",
    "ConfigError",
    "DependencyError",
    "InputError",
    "LabeltoolsError",
    "OutputError",
    "OutputExistsError",
    "ParameterError",
    "SchemaError",
    "TrackingError",
    "WorkerError",
]


class LabeltoolsError(Exception):
    """Base class of every error labeltools reports to a user."""


class InputError(LabeltoolsError):
    """An input file or directory is missing, unreadable or malformed."""


class ConfigError(InputError):
    """An arena, camera or other configuration file is invalid."""


class SchemaError(InputError):
    """A table does not match the labeltools schema (columns, types, nulls, version)."""


class ParameterError(LabeltoolsError, ValueError):
    """A parameter given to a library function is out of range or not finite.

    Also a :class:`ValueError`, so code that validates its own arguments keeps working.
    """


class OutputError(LabeltoolsError):
    """An output cannot be written where it was asked for (it would replace, contain or lie
    inside an input, is not labeltools' to replace, is being written by another run, or the
    disk is full)."""


class OutputExistsError(OutputError):
    """The output path exists and ``overwrite`` was not requested."""


class BagError(InputError):
    """A ROS bag or MCAP file cannot be read or lacks what was asked for."""


class TrackingError(LabeltoolsError):
    """Tracking cannot proceed (no anchors visible, robot never seen, degenerate view)."""


class DependencyError(LabeltoolsError):
    """An optional dependency is missing; the message names the extra to install."""


class WorkerError(LabeltoolsError):
    """A worker running a task died (killed, out of memory) or could not be reached."""


class ClusterError(WorkerError):
    """A Dask cluster cannot run tasks: its scheduler is unreachable or no worker joined."""
