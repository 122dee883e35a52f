"""The parameters the ApproximateTime array walks share: one frozen record.

:func:`labeltools.sync.approximate.approximate_time` validates the options once (through
the event reference :class:`labeltools.sync.approximate.ApproximateTime`), turns them
into exact integers and passes this record to every path (the closed form, the sweep,
the window walks); each walk reads the fields into locals before its loop.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["WalkParams"]


@dataclass(frozen=True)
class WalkParams:
    """One policy's options as exact integers, and whether the input ends in a flush."""

    queue_size: int | None
    """Messages kept per topic; None: unbounded (the paths for unbounded queues ignore it;
    the window walks need one, :meth:`bound`)."""
    k: tuple[int, int]
    """``1 + age_penalty`` as an exact ratio ``(num, den)`` of the double."""
    max_interval: int | None
    """The widest set formed (ns); None: no limit."""
    lower: tuple[int, ...]
    """Per topic, the lower bound of the spacing of its messages (ns)."""
    flush: bool
    """Feed one infinitely late message per topic after the input and keep the sets
    :meth:`ApproximateTime.flush` returns."""

    def bound(self) -> int:
        """The queue size, for the window walks over bounded queues.

        Raises:
            ValueError: the queues are unbounded.
        """
        if self.queue_size is None:
            raise ValueError("the window walks need a queue_size; got None (unbounded)")
        return self.queue_size
