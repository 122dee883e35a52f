"""TF trees from recorded transforms: lookups between any two frames, interpolated per edge.

A :class:`TfTree` holds every ``parent -> child`` edge of a recording's ``/tf`` and
``/tf_static`` topics. :meth:`TfTree.lookup` composes the chain between two frames through
their common ancestor at any stamps: dynamic edges are interpolated (translation linearly,
rotation by slerp) between their two bracketing transforms, never extrapolated, and only
across gaps shorter than ``max_gap_ns``; static edges hold at every time.

Conventions (docs/conventions.md, docs/tf.md): stamps are int64 ns; quaternions are w-first,
unit, ``qw >= 0``. An edge's transform is ROS's: its translation is the child's origin in
the parent frame and its rotation takes child coordinates into the parent frame, i.e. it is
``T_parent<-child``. ``lookup(target, source, t)`` returns ``T_target<-source``: the pose of
``source`` in ``target``.

``kernels`` holds the array kernels, ``records`` the edge/step/result types and the error,
``tree`` the tree itself.
"""

from __future__ import annotations

from labeltools.tf import records
from labeltools.tf.kernels import planar_columns
from labeltools.tf.records import *  # noqa: F403  (the names of records.__all__)
from labeltools.tf.tree import TfTree

__all__ = ["TfTree", "planar_columns"]
__all__ += records.__all__
