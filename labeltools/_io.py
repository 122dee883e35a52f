"""Output safety: where an output may go, what it may replace, and how it lands.

Every labeltools output (dataset, report, poses table, simulated session, demo) is made
by :func:`atomic_dir` or :func:`atomic_file`, which keep these invariants:

- INVARIANT: an output never is, contains, or lies inside an input folder (paths are
  compared resolved: symlinks, ``..`` and ``./`` do not get around it).
- INVARIANT: ``overwrite`` replaces only an output of the same kind that labeltools
  recognises as its own (a folder must hold nothing labeltools did not write there), or
  an empty folder.
- INVARIANT: a file output never removes a folder.
- INVARIANT: one writer per output at a time: a lock file ``.NAME.lock`` beside the output
  is held (``flock``) from the first check to the final rename.
- INVARIANT: the final rename never replaces anything that appeared during the run
  (``renameat2`` with ``RENAME_NOREPLACE``, or ``RENAME_EXCHANGE`` to swap in a
  replacement); what appeared is kept and this run's output is removed.
- INVARIANT: a killed writer leaves at most ``.NAME.XXXXXXXX.tmp`` and ``.NAME.lock``;
  the next writer to the same output removes them (it holds the lock, so their writer
  is gone) and says so.
- INVARIANT: a run done in parts (:func:`work_dir`) that fails or is killed leaves its work
  folder ``.NAME.partial_.tmp``: a run with ``resume`` takes it over, any other run to the
  same output sweeps it like any temporary sibling.
- INVARIANT: a write that fails (disk full included) leaves nothing at the output.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import re
import secrets
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, TypeAlias

from labeltools import _rename
from labeltools._typing import PathLike
from labeltools.errors import OutputError, OutputExistsError

__all__ = [
    "MARKER_NAME",
    "OutputKind",
    "atomic_dir",
    "atomic_file",
    "check_inputs",
    "check_output",
    "claim_output",
    "recognise",
    "work_dir",
    "work_path",
    "write_marker",
]

log = logging.getLogger(__name__)

OutputKind: TypeAlias = Literal[
    "dataset",
    "report",
    "session",
    "demo",
    "export",
    "poses",
    "predictions",
    "schema",
    "camera",
    "tracks",
]

#: The file in every folder output that says labeltools wrote it and what it holds.
MARKER_NAME = ".labeltools"
_KIND_NAMES: dict[str, str] = {
    "dataset": "dataset",
    "report": "report",
    "session": "simulated session",
    "demo": "demo folder",
    "export": "export folder",
    "poses": "poses table",
    "predictions": "predictions table",
    "schema": "schema file",
    "camera": "camera file (labeltools calibrate)",
    "tracks": "folder of poses tables (aruco-track of several videos)",
}
_FILE_KINDS = frozenset({"poses", "predictions", "schema", "camera"})
#: A camera file labeltools calibrate wrote says so in its ``generator`` key.
_CAMERA_GENERATOR = re.compile(rb"generator\W{1,6}labeltools calibrate")
_CAMERA_SUFFIXES = (".yaml", ".yml", ".xml", ".json")


# ----------------------------------------------------------------------------- paths


def _resolve(path: PathLike) -> Path:
    """``path`` made absolute with every symlink and ``..`` resolved except its last name.

    The last name is kept as given, so a symlink at the output path is seen as what it
    is (an existing entry), not followed.
    """
    p = Path(path)
    if p.name in ("", ".", ".."):
        return p.resolve()
    return p.parent.resolve() / p.name


def _describe(p: Path) -> str:
    """A path for an error line; undecodable bytes shown escaped, never raising."""
    return os.fsencode(p).decode("utf-8", "backslashreplace")


def _check_name(final: Path) -> None:
    try:
        os.fsencode(final).decode("utf-8")
    except UnicodeDecodeError:
        raise OutputError(
            f"output {_describe(final)} is not a valid UTF-8 name (the card records paths as "
            "text); choose a name in UTF-8"
        ) from None


def check_inputs(output: PathLike, inputs: Sequence[PathLike]) -> None:
    """Refuse an ``output`` that is an input, contains one, or lies inside an input folder.

    Raises:
        OutputError: naming the output, the input and what to do instead.
    """
    out = _resolve(output)
    out_real = out.resolve()
    for given in inputs:
        inp = Path(given).resolve()
        if out_real == inp or (out.exists() and inp.exists() and _samefile(out, inp)):
            raise OutputError(
                f"output {_describe(out)} is the input {_describe(Path(given))}; "
                "labeltools never writes over an input: choose a new output path"
            )
        if inp.is_relative_to(out_real):
            raise OutputError(
                f"output {_describe(out)} contains the input {_describe(Path(given))}; "
                "writing there would destroy it: choose an output outside it"
            )
        if inp.is_dir() and out_real.is_relative_to(inp):
            raise OutputError(
                f"output {_describe(out)} lies inside the input folder "
                f"{_describe(Path(given))}; write outside the input"
            )


def _samefile(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


# ----------------------------------------------------------------------------- recognising


def _read_json(p: Path) -> object:
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _legacy_kind(p: Path) -> tuple[str, frozenset[str]] | None:
    """The kind and expected top-level names of a folder written before markers existed."""
    card = _read_json(p / "dataset.json")
    # The single-file layout, or the parts layout (frames/part-*.parquet, labeltools.parts).
    if (
        isinstance(card, dict)
        and "labeltools_version" in card
        and (
            (p / "frames.parquet").is_file()
            or (card.get("layout") == "parts" and (p / "frames").is_dir())
        )
    ):
        names = {"frames.parquet", "frames", "dataset.json", "images", "zones.json"}
        return "dataset", frozenset(names)
    session = _read_json(p / "session.json")
    if isinstance(session, dict) and session.get("generator") == "labeltools.synth":
        return "session", frozenset(
            {
                "arena.toml",
                "camera.yaml",
                "overhead.mp4",
                "overhead_times.csv",
                "truth.parquet",
                "onboard",
                "onboard_truth.parquet",
                "session.json",
            }
        )
    index = p / "index.html"
    if index.is_file():
        with index.open("rb") as fh:
            head = fh.read(4096)
        if b"labeltools" in head:
            names = {c.name for c in p.iterdir() if c.suffix in (".png", ".svg")}
            return "report", frozenset({"index.html", *names})
    demo_session = _read_json(p / "session" / "session.json")
    if isinstance(demo_session, dict) and (p / "final").is_dir():
        return "demo", frozenset(
            {"session", "poses.parquet", "raw", "thinned", "zoned", "final", "report"}
        )
    return None


def _folder_kind(p: Path) -> tuple[str, frozenset[str]] | None:
    marker = _read_json(p / MARKER_NAME)
    if isinstance(marker, dict) and isinstance(marker.get("kind"), str):
        entries = marker.get("entries")
        names = frozenset(map(str, entries)) if isinstance(entries, list) else frozenset()
        return str(marker["kind"]), names | {MARKER_NAME}
    return _legacy_kind(p)


def _file_kind(p: Path) -> str | None:
    if p.suffix == ".parquet":
        try:
            import pyarrow.parquet as pq

            meta = pq.read_schema(p).metadata or {}
        except Exception:  # not Parquet, or unreadable: then not ours
            return None
        table = meta.get(b"labeltools.table")
        return {b"poses": "poses", b"predictions": "predictions"}.get(table or b"")
    doc = _read_json(p) if p.suffix == ".json" else None
    if isinstance(doc, dict) and {"table", "schema_version", "fields"} <= doc.keys():
        return "schema"
    if p.suffix.lower() in _CAMERA_SUFFIXES and p.is_file():
        try:
            with p.open("rb") as fh:
                head = fh.read(1 << 20)
        except OSError:
            return None
        if _CAMERA_GENERATOR.search(head):
            return "camera"
    return None


def recognise(path: PathLike) -> str | None:
    """The kind of labeltools output at ``path`` (``dataset``, ``report``, ...), or None."""
    p = Path(path)
    if p.is_symlink() or not p.exists():
        return None
    if p.is_dir():
        found = _folder_kind(p)
        return found[0] if found else None
    return _file_kind(p)


def _check_replaceable(final: Path, kind: OutputKind) -> None:
    """Raise unless ``overwrite`` may replace what is at ``final`` with a ``kind`` output."""
    what = _KIND_NAMES[kind]
    shown = _describe(final)
    if final.is_symlink():
        raise OutputError(
            f"{shown} is a symbolic link; --overwrite does not replace links: remove it or "
            "choose another output"
        )
    if final.is_dir():
        if kind in _FILE_KINDS:
            raise OutputError(
                f"{shown} is a folder; a {what} is a file and never replaces a folder: "
                "choose another output"
            )
        if not any(final.iterdir()):
            return  # an empty folder (made by hand for the output) holds nothing to lose
        found = _folder_kind(final)
        if found is None:
            raise OutputError(
                f"{shown} exists and was not written by labeltools; --overwrite replaces only "
                "labeltools outputs: choose another output or move it away"
            )
        got, names = found
        if got != kind:
            raise OutputError(
                f"{shown} is a labeltools {_KIND_NAMES.get(got, got)}, not a {what}; "
                f"--overwrite replaces only a {what}: choose another output"
            )
        foreign = sorted(c.name for c in final.iterdir() if c.name not in names)
        if foreign:
            listed = ", ".join(foreign[:5]) + (
                f" and {len(foreign) - 5} more" if len(foreign) > 5 else ""
            )
            raise OutputError(
                f"{shown} holds files labeltools did not write ({listed}); --overwrite would "
                "delete them: move them out or choose another output"
            )
        return
    got_file = _file_kind(final)
    if got_file != kind:
        raise OutputError(
            f"{shown} exists and is not a labeltools {what}; --overwrite replaces only "
            f"labeltools outputs: choose another output"
        )


def _check_existing(final: Path, *, overwrite: bool, kind: OutputKind) -> None:
    if not (final.exists() or final.is_symlink()):
        return
    if not overwrite:
        raise OutputExistsError(
            f"{_describe(final)} already exists; choose another output or pass --overwrite"
        )
    _check_replaceable(final, kind)


# ----------------------------------------------------------------------------- the lock


@dataclass
class _Claim:
    fd: int
    lock_path: Path
    depth: int = 1


_claims: dict[Path, _Claim] = {}
_claims_guard = threading.Lock()
_TMP_RE = r"\.{name}\.[a-z0-9_]{{8}}\.tmp"


def _lock_path(final: Path) -> Path:
    return final.with_name(f".{final.name}.lock")


def _holder(lock_path: Path) -> str:
    try:
        info = json.loads(lock_path.read_text(encoding="utf-8"))
        started = time.strftime("%H:%M:%S", time.localtime(float(info["started"])))
        return f"pid {info['pid']}, `{info['command']}`, since {started}"
    except (OSError, ValueError, KeyError, TypeError):
        return "unknown process"


def _acquire(final: Path) -> _Claim:
    lock_path = _lock_path(final)
    while True:
        try:
            fd = os.open(lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise _os_error(exc, final) from exc
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise OutputError(
                f"{_describe(final)} is being written by another labeltools run "
                f"({_holder(lock_path)}); wait for it to finish or choose another output"
            ) from None
        # The previous holder may have unlinked the file between our open and flock:
        # then we hold a lock nobody else sees; start again on the new file.
        try:
            same = os.stat(lock_path).st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    info = {
        "pid": os.getpid(),
        "command": " ".join(["labeltools", *sys.argv[1:]])[:200],
        "started": time.time(),
    }
    os.ftruncate(fd, 0)
    os.write(fd, json.dumps(info).encode("utf-8", "backslashreplace"))
    return _Claim(fd, lock_path)


def _release(claim: _Claim) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(claim.lock_path)  # while still holding the lock: see _acquire
    os.close(claim.fd)


def _sweep(final: Path, *, keep: Path | None = None, quiet: bool = False) -> None:
    """Remove temporary siblings of ``final`` left by killed writers (we hold the lock);
    ``keep``: the work folder a resumed run takes over; ``quiet``: say nothing (the run's
    own, interrupted while being made)."""
    pattern = re.compile(_TMP_RE.format(name=re.escape(final.name)))
    stale = [c for c in final.parent.iterdir() if pattern.fullmatch(c.name) and c != keep]
    if not stale:
        return
    size = sum(_size(c) for c in stale)
    for c in stale:
        _remove(c)
    if quiet:
        return
    log.warning(
        "removed %d temporary output%s (%s) left beside %s by a run that was killed",
        len(stale),
        "" if len(stale) == 1 else "s",
        _human(size),
        _describe(final),
    )


def _size(p: Path) -> int:
    if p.is_dir() and not p.is_symlink():
        return sum(f.stat().st_size for f in p.rglob("*") if f.is_file() and not f.is_symlink())
    return p.lstat().st_size


def _human(n: int) -> str:
    if n < 1000:
        return f"{n} B"
    value = float(n)
    for unit in ("kB", "MB", "GB"):
        value /= 1000
        if value < 1000 or unit == "GB":
            break
    return f"{value:.1f} {unit}"


def _make_parents(parent: Path) -> list[Path]:
    """Create the missing folders up to ``parent``; return those created, deepest last."""
    missing = []
    p = parent
    while not p.exists():
        if p.is_symlink():
            raise OutputError(f"cannot create {_describe(p)}: it is a broken symbolic link")
        missing.append(p)
        p = p.parent
    if not p.is_dir():
        raise OutputError(
            f"cannot create the output's folder {_describe(parent)}: {_describe(p)} is a file, "
            "not a folder; choose another output"
        )
    created = []
    try:
        for d in reversed(missing):
            d.mkdir()
            created.append(d)
    except OSError as exc:
        _remove_empty(created)
        raise _os_error(exc, parent) from exc
    return created


def _remove_empty(dirs: list[Path]) -> None:
    for d in reversed(dirs):
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def claim_output(
    path: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
    kind: OutputKind = "dataset",
    resume: bool = False,
) -> Iterator[Path]:
    """Check ``path`` as an output and hold its lock for the block; yield the resolved path.

    Call it around a whole step, so a second writer to the same output is refused at its
    start (naming this one), not at its end. Nested claims of the same path in one process
    share the lock. Stale temporary outputs of killed runs are removed here, but for the
    work folder of :func:`work_dir` when ``resume``.

    Raises:
        OutputError: the output would be, contain or lie inside an input; another run is
            writing it; it exists and ``overwrite`` is False (:class:`OutputExistsError`),
            or it is not a labeltools ``kind`` output that ``overwrite`` may replace.
    """
    final = _resolve(path)
    _check_name(final)
    check_inputs(final, inputs)
    with _claims_guard:
        held = _claims.get(final)
        if held is not None:
            held.depth += 1
    if held is not None:
        try:
            yield final
        finally:
            with _claims_guard:
                held.depth -= 1
        return
    created = _make_parents(final.parent)
    ok = False
    try:
        claim = _acquire(final)
    except BaseException:
        _remove_empty(created)
        raise
    with _claims_guard:
        _claims[final] = claim
    try:
        _sweep(final, keep=work_path(final) if resume else None)
        _check_existing(final, overwrite=overwrite, kind=kind)
        yield final
        ok = True
    finally:
        with _claims_guard:
            claim.depth -= 1
            if claim.depth == 0:
                del _claims[final]
        if claim.depth == 0:
            _release(claim)
        if not ok:
            _remove_empty(created)


def check_output(
    path: PathLike,
    *,
    overwrite: bool,
    inputs: Sequence[PathLike] = (),
    kind: OutputKind = "dataset",
) -> Path:
    """Check ``path`` as an output now (no lock kept); return it as given, as a Path.

    For a quick early refusal; the writer checks again under its lock.
    """
    final = _resolve(path)
    _check_name(final)
    check_inputs(final, inputs)
    _check_existing(final, overwrite=overwrite, kind=kind)
    return Path(path)


# ----------------------------------------------------------------------------- commit


def _temp_name(final: Path) -> Path:
    alphabet = "abcdefghijklmnopqrstuvwxyz0123456789_"
    rand = "".join(secrets.choice(alphabet) for _ in range(8))
    return final.with_name(f".{final.name}.{rand}.tmp")


def _commit(tmp: Path, final: Path, *, overwrite: bool, kind: OutputKind) -> None:
    """Move the finished ``tmp`` to ``final``; never replace what labeltools may not."""
    try:
        _rename.move_noreplace(tmp, final)
        return
    except FileExistsError:
        pass
    shown = _describe(final)
    if not overwrite:
        raise OutputExistsError(
            f"{shown} appeared while this run was writing it; it was left as it is and this "
            "run's output was removed: choose another output or pass --overwrite"
        )
    try:
        _check_replaceable(final, kind)
    except OutputError as exc:
        raise OutputError(
            f"{exc} (it changed during this run; this run's output was removed)"
        ) from None
    if _rename.renameat2(tmp, final, _rename.RENAME_EXCHANGE):
        _remove(tmp)  # tmp now holds the old output
        return
    aside = _temp_name(final)  # named like a temp sibling, so a crash here is swept too
    os.rename(final, aside)
    try:
        _rename.move_noreplace(tmp, final)
    except BaseException:
        with contextlib.suppress(OSError):
            _rename.move_noreplace(aside, final)
        raise
    _remove(aside)


# ----------------------------------------------------------------------------- writers


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p, ignore_errors=True)
    elif p.exists() or p.is_symlink():
        with contextlib.suppress(FileNotFoundError):
            p.unlink()


_DISK_FULL = (errno.ENOSPC, errno.EDQUOT)


def _os_error(exc: OSError, final: Path) -> OutputError:
    shown = _describe(final)
    if exc.errno in _DISK_FULL:
        return OutputError(
            f"no space left on the device while writing {shown}; nothing was written (the "
            "partial output was removed): free some space or choose another output"
        )
    where = f" ({exc.filename})" if exc.filename else ""
    return OutputError(
        f"cannot write {shown}: {exc.strerror or exc}{where}; nothing was written: check the "
        "folder's permissions and free space, or choose another output"
    )


def _is_write_error(exc: BaseException, tmp: Path) -> bool:
    if not isinstance(exc, OSError):
        return False
    if exc.errno in _DISK_FULL:
        return True
    name = exc.filename
    return isinstance(name, str | os.PathLike) and str(name).startswith(str(tmp))


def write_marker(folder: Path, kind: OutputKind, *, entries: Sequence[str] | None = None) -> None:
    """Write the :data:`MARKER_NAME` file: ``folder`` is a labeltools ``kind`` output.

    ``entries`` are the top-level names labeltools writes there (default: what is there).
    """
    from labeltools._version import __version__

    names = sorted(os.listdir(folder) if entries is None else entries)
    doc = {"kind": kind, "labeltools_version": __version__, "entries": names}
    (folder / MARKER_NAME).write_text(json.dumps(doc) + "\n", encoding="utf-8")


@contextlib.contextmanager
def _building(
    path: PathLike,
    *,
    overwrite: bool,
    inputs: Sequence[PathLike],
    kind: OutputKind,
    make_tmp: Callable[[Path], Path],
    finish: Callable[[Path], None],
    resume: bool = False,
    discard: Callable[[Path, Path], None] = lambda tmp, final: _remove(tmp),
) -> Iterator[Path]:
    """Claim ``path``, yield ``make_tmp(final)``; on success ``finish`` it and rename it.

    On any exception ``discard(tmp, final)`` (default: remove ``tmp``) and a write error
    becomes an :class:`OutputError` naming ``path``.
    """
    with claim_output(path, overwrite=overwrite, inputs=inputs, kind=kind, resume=resume) as final:
        tmp: Path | None = None
        try:
            tmp = make_tmp(final)
            yield tmp
            finish(tmp)
            _commit(tmp, final, overwrite=overwrite, kind=kind)
        except BaseException as exc:
            if tmp is None:
                # Interrupted (Ctrl-C, SIGTERM) while making it: it may exist, unnamed
                # here. We hold the lock, so every temporary sibling is this run's or a
                # dead run's; a work folder is left for a resuming run, as a kill leaves it.
                _sweep(final, keep=work_path(final), quiet=True)
                raise
            discard(tmp, final)
            if _is_write_error(exc, tmp):
                assert isinstance(exc, OSError)
                raise _os_error(exc, final) from exc
            raise


@contextlib.contextmanager
def atomic_dir(
    path: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
    kind: OutputKind = "dataset",
) -> Iterator[Path]:
    """Yield a temporary sibling folder that becomes ``path`` when the block succeeds.

    On any exception (KeyboardInterrupt included) the temporary folder is removed and
    ``path`` is left as it was. The finished folder gets a :data:`MARKER_NAME` file naming
    its ``kind`` and entries, which is how ``overwrite`` later knows it may replace it.
    """

    def make_tmp(final: Path) -> Path:
        tmp = Path(tempfile.mkdtemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent))
        tmp.chmod(0o777 & ~_umask())  # mkdtemp makes 0700; outputs get the usual mode
        return tmp

    with _building(
        path,
        overwrite=overwrite,
        inputs=inputs,
        kind=kind,
        make_tmp=make_tmp,
        finish=lambda tmp: write_marker(tmp, kind),
    ) as tmp:
        yield tmp


WORK_TAG = "partial_"
"""The work folder's tag: eight characters, like a temporary sibling's random part, so the
sweep of :func:`claim_output` removes a work folder no run resumes."""


def work_path(final: Path) -> Path:
    """The work folder of the output ``final`` (resolved): ``.NAME.partial_.tmp``."""
    return final.with_name(f".{final.name}.{WORK_TAG}.tmp")


@contextlib.contextmanager
def work_dir(
    path: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
    kind: OutputKind = "dataset",
    resume: bool = False,
    worth_keeping: Callable[[Path], bool] = lambda folder: False,
) -> Iterator[tuple[Path, bool]]:
    """:func:`atomic_dir` for work done in parts that a later run may finish.

    Yields ``(folder, resumed)``. The folder has a fixed name (:func:`work_path`). When the
    block fails or is interrupted it is removed, unless ``worth_keeping(folder)`` (it holds
    finished parts): then it is kept so that the next run with ``resume`` takes it over
    (``resumed`` is then True); any other run to the same output sweeps it, as it sweeps
    every temporary sibling. A killed run leaves it whatever it holds.

    INVARIANT: a work folder is taken over only by a run given ``resume``, under the lock.
    """
    resumed = False

    def make_tmp(final: Path) -> Path:
        nonlocal resumed
        tmp = work_path(final)
        resumed = tmp.is_dir() and not tmp.is_symlink()
        if not resumed:
            if tmp.exists() or tmp.is_symlink():
                _remove(tmp)
            tmp.mkdir()
        elif any(tmp.iterdir()):
            log.warning("resuming the parts left in %s", tmp)
        return tmp

    def discard(tmp: Path, final: Path) -> None:
        if tmp.exists() and worth_keeping(tmp):
            log.warning(
                "kept the finished parts in %s: run again with --resume to reuse them "
                "(any other run to %s removes them)",
                tmp,
                final.name,
            )
        else:
            _remove(tmp)

    with _building(
        path,
        overwrite=overwrite,
        inputs=inputs,
        kind=kind,
        make_tmp=make_tmp,
        finish=lambda tmp: write_marker(tmp, kind),
        resume=resume,
        discard=discard,
    ) as tmp:
        yield tmp, resumed


@contextlib.contextmanager
def atomic_file(
    path: PathLike,
    *,
    overwrite: bool = False,
    inputs: Sequence[PathLike] = (),
    kind: OutputKind = "poses",
) -> Iterator[Path]:
    """Yield a temporary sibling file path that is renamed to ``path`` on success."""

    def make_tmp(final: Path) -> Path:
        fd, name = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".tmp", dir=final.parent)
        os.close(fd)
        tmp = Path(name)
        tmp.chmod(0o666 & ~_umask())
        return tmp

    with _building(
        path,
        overwrite=overwrite,
        inputs=inputs,
        kind=kind,
        make_tmp=make_tmp,
        finish=lambda tmp: None,
    ) as tmp:
        yield tmp
