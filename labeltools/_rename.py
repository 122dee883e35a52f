"""Renames that never replace: ``renameat2`` where the system has it, else the closest.

:func:`move_noreplace` is the final step of every labeltools output
(:mod:`labeltools._io`): it raises ``FileExistsError`` rather than replace anything
that appeared at the destination. :func:`renameat2` with :data:`RENAME_EXCHANGE` swaps
a finished output with the one it replaces in one step.
"""

from __future__ import annotations

import ctypes
import errno
import os
from pathlib import Path

__all__ = ["RENAME_EXCHANGE", "RENAME_NOREPLACE", "move_noreplace", "renameat2"]

RENAME_NOREPLACE = 1
RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def renameat2(src: Path, dst: Path, flags: int) -> bool:
    """``renameat2(src, dst, flags)``; False where the system or filesystem lacks it."""
    libc = _libc()
    fn = getattr(libc, "renameat2", None) if libc is not None else None
    if fn is None:
        return False
    rc = fn(_AT_FDCWD, os.fsencode(src), _AT_FDCWD, os.fsencode(dst), ctypes.c_uint(flags))
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        return False
    raise OSError(err, os.strerror(err), str(dst))


_libc_cache: list[ctypes.CDLL | None] = []


def _libc() -> ctypes.CDLL | None:
    if not _libc_cache:
        try:
            _libc_cache.append(ctypes.CDLL(None, use_errno=True))
        except OSError:  # pragma: no cover - no C library to load
            _libc_cache.append(None)
    return _libc_cache[0]


def move_noreplace(src: Path, dst: Path) -> None:
    """Rename ``src`` to ``dst``, raising FileExistsError if anything is at ``dst``."""
    if renameat2(src, dst, RENAME_NOREPLACE):
        return
    if src.is_file():
        os.link(src, dst)  # atomic: fails with EEXIST
        os.unlink(src)
        return
    # No renameat2 here: a small window remains between this check and the rename.
    if dst.exists() or dst.is_symlink():
        raise FileExistsError(errno.EEXIST, "exists", str(dst))
    os.rename(src, dst)
