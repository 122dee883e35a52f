"""Small user text files (arena, times and frame-list files): reading them, quoting them.

Errors name the file (``where``) and what it must be; a value quoted from the user's
bytes is cut to :func:`brief` length so one bad line cannot flood the message.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from labeltools.errors import InputError

__all__ = ["brief", "counted", "read_text"]


def brief(v: object) -> str:
    """``repr(v)`` cut to about 40 characters (a user's value, quoted in a message)."""
    r = repr(v)
    return r if len(r) <= 40 else r[:37] + "..."


def counted(counts: Iterable[tuple[int, str]], sep: str = ", ") -> str:
    """``"3 zero, 2 dup"`` from ``(3, "zero"), (2, "dup"), (0, "inversions")``: non-zero ones."""
    return sep.join(f"{n} {what}" for n, what in counts if n)


def read_text(
    path: Path,
    where: str,
    *,
    fix: str,
    error: type[InputError] = InputError,
    encoding: str = "utf-8",
) -> str:
    """The text of the file ``path`` (named ``where`` in messages).

    Args:
        fix: what the file must be, said after a decoding error ("it must be a CSV ...").
        error: the error raised (:class:`~labeltools.errors.ConfigError` for config files).
        encoding: ``utf-8``, or ``utf-8-sig`` to accept a byte-order mark.

    Raises:
        InputError: (or ``error``) the file does not exist, cannot be read or is not UTF-8.
    """
    if not path.is_file():
        raise error(f"{where} does not exist")
    try:
        return path.read_bytes().decode(encoding)
    except OSError as exc:
        raise error(f"{where} cannot be read: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        bad = exc.object[exc.start : exc.start + 1]
        raise error(f"{where} is not UTF-8 text (byte {exc.start + 1} is {bad!r}); {fix}") from None
