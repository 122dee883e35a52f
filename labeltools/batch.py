"""Many recordings in one run: one task per recording, parts in a work folder, one commit.

A step over many recordings (``bag-extract``, ``import cold``, ``sync`` with a manifest)
hands :func:`run_batch` one :class:`Job` per recording. Each job runs a module-level
function that writes the recording's frames as ``frames/part-<sequence>.parquet`` and its
images under ``images/<sequence>/`` of the output's work folder (see
:func:`labeltools._io.work_dir`) and returns a small JSON summary; the jobs run on the
executor :class:`~labeltools._parallel.ParallelOptions` picks (in-process, a process
pool, a Dask cluster). The calling step then writes the card and commits the folder.

- INVARIANT: a recording's part counts as finished only once its done record
  (``.parts/<part file>.json``) exists; the record is written after the part and the
  images, and names the part's sha256 and the job's key.
- INVARIANT: ``resume`` reuses a finished part only when its record's key (the inputs'
  fingerprints, the parameters and the labeltools version) is the job's and the part's
  sha256 still matches; anything else of that sequence is removed and done again.
- INVARIANT: a job removes what an earlier, unfinished attempt left of its sequence
  before it writes anything.
- INVARIANT: results, parts and the card's order follow the jobs' order, whatever order
  the jobs finish in and whichever executor runs them.
- INVARIANT: without ``keep_going`` the first failure stops the run and nothing is
  committed; with it, the failed recordings are listed (sequence, input, reason) and the
  others are written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import shutil
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal, Self, TypeAlias

from labeltools._io import OutputKind, work_dir
from labeltools._parallel import ParallelOptions, Task, TaskOutcome, run_tasks
from labeltools._typing import PathLike
from labeltools._version import __version__
from labeltools.errors import InputError, ParameterError

if TYPE_CHECKING:
    from labeltools.parts import PartInfo

__all__ = [
    "LAYOUTS",
    "BatchOptions",
    "BatchResult",
    "Callbacks",
    "Failure",
    "Job",
    "JobResult",
    "Layout",
    "ParallelOptions",
    "SessionsReport",
    "failure_warnings",
    "finish_work",
    "has_finished_parts",
    "outcome_sentences",
    "run_batch",
    "run_into",
]

Layout: TypeAlias = Literal["single", "parts"]
LAYOUTS: tuple[Layout, ...] = ("single", "parts")
DONE_DIR = ".parts"
"""The work folder's done records (removed before the commit)."""

#: ``fn(root, sequence, *args) -> (part or None, summary)``: one recording into the work
#: folder, writing only what its job :attr:`~Job.owns`.
JobFunction: TypeAlias = Callable[..., "tuple[PartInfo | None, dict[str, Any]]"]


@dataclass(frozen=True)
class BatchOptions:
    """How a step runs its recordings (the same output whatever they are, but ``layout``).

    Args:
        parallel: where the jobs run (see :class:`~labeltools._parallel.ParallelOptions`).
        keep_going: write the recordings that worked and list those that failed, instead
            of stopping at the first failure.
        resume: take over the work folder a failed or killed run left, reusing its
            finished parts.
        layout: ``single`` (one ``frames.parquet``, as a dataset of one recording) or
            ``parts`` (``frames/part-<sequence>.parquet``, one per recording).
    """

    parallel: ParallelOptions = field(default_factory=ParallelOptions)
    keep_going: bool = False
    resume: bool = False
    layout: Layout = "single"

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ParameterError(f"layout {self.layout!r} is not one of {', '.join(LAYOUTS)}")

    @property
    def in_process(self) -> bool:
        """The jobs run one after another in this process (callbacks reach them)."""
        return self.parallel.workers == 1 and self.parallel.cluster is None

    def parameters(self) -> dict[str, Any]:
        """What the card records: the layout only (the output is the same on any executor)."""
        return {"layout": self.layout}


@dataclass(frozen=True)
class Job:
    """One recording's work.

    ``fn`` must be a module-level function (it may run in another process);
    ``parameters`` (JSON) and the fingerprints of ``inputs`` make the job's key.
    """

    sequence: str
    label: str
    """What the recording is, for messages (its path)."""
    fn: JobFunction
    args: tuple[Any, ...]
    inputs: tuple[Path, ...]
    parameters: Mapping[str, Any]
    owns: tuple[str, ...]
    """What the job writes, relative to the work folder (files are checked by hash on
    resume, folders removed before a new attempt): e.g. :func:`part_paths`."""


@dataclass(frozen=True)
class JobResult:
    """A finished recording."""

    sequence: str
    part: PartInfo | None
    summary: dict[str, Any]
    fingerprints: dict[str, str]
    """Input path -> fingerprint (see :func:`labeltools.card.fingerprint`)."""
    reused: bool = False
    """Taken from the work folder of an earlier run (``resume``)."""


@dataclass(frozen=True)
class Failure:
    """A recording that failed (with ``keep_going``)."""

    sequence: str
    label: str
    error: str

    def to_json(self) -> dict[str, str]:
        return {"sequence": self.sequence, "input": self.label, "error": self.error}


@dataclass(frozen=True)
class BatchResult:
    """The finished recordings in job order, and the failed ones."""

    done: tuple[JobResult, ...]
    failed: tuple[Failure, ...]

    @property
    def reused(self) -> int:
        return sum(r.reused for r in self.done)


def run_batch(
    jobs: Sequence[Job],
    root: Path,
    *,
    options: BatchOptions,
    resumed: bool = False,
    progress: Callable[[int], None] | None = None,
    weight: Callable[[dict[str, Any]], int] | None = None,
    recording_done: Callable[[str], None] | None = None,
) -> BatchResult:
    """Run ``jobs`` into the work folder ``root`` (see :func:`labeltools._io.work_dir`).

    Args:
        jobs: one per recording, sequences unique.
        root: the work folder.
        options: executor, ``keep_going``, ``resume``.
        resumed: ``root`` holds an earlier run's work to take over.
        progress: called as jobs finish with ``weight(summary)`` (e.g. the images a
            recording had): the progress of work that runs in other processes.
        weight: units of progress of a finished job (default 1).
        recording_done: called with the sequence of every job as it ends (finished,
            reused or failed), in the parent: for a ``3/8 recordings`` count.

    Raises:
        the first job's error, without ``keep_going``; InputError when every job failed.
    """
    names = [j.sequence for j in jobs]
    if len(set(names)) != len(names):
        dup = next(n for n in names if names.count(n) > 1)
        raise InputError(f"two recordings are both named {dup!r}; give each a unique sequence")
    (root / DONE_DIR).mkdir(exist_ok=True)
    reused = _finished_parts(jobs, root) if resumed and options.resume else {}
    _remove_strays(root, jobs)
    todo = [(i, j) for i, j in enumerate(jobs) if i not in reused]
    results: dict[int, JobResult] = dict(reused)
    failed: dict[int, Failure] = {}
    for r in reused.values():
        if progress is not None:
            progress(weight(r.summary) if weight is not None else 1)
        if recording_done is not None:
            recording_done(r.sequence)

    def done(outcome: TaskOutcome[JobResult]) -> None:
        if outcome.result is not None and progress is not None:
            progress(weight(outcome.result.summary) if weight is not None else 1)
        if recording_done is not None:
            recording_done(todo[outcome.index][1].sequence)

    tasks = [Task(label=j.label, args=(j, root)) for _, j in todo]
    outcomes = run_tasks(
        _run_job, tasks, options=options.parallel, keep_going=options.keep_going, on_done=done
    )
    for (i, j), out in zip(todo, outcomes, strict=True):
        if out.result is not None:
            results[i] = out.result
        else:
            failed[i] = Failure(j.sequence, j.label, out.error or "failed")
    if not results and failed:
        first = failed[min(failed)]
        raise InputError(
            f"every recording failed ({len(failed)}); the first, {first.label}: {first.error}"
        )
    return BatchResult(
        done=tuple(results[i] for i in sorted(results)),
        failed=tuple(failed[i] for i in sorted(failed)),
    )


@dataclass(frozen=True)
class Callbacks:
    """What the caller hears while a batch runs (see :func:`run_batch`)."""

    progress: Callable[[int], None] | None = None
    weight: Callable[[dict[str, Any]], int] | None = None
    recording_done: Callable[[str], None] | None = None


@contextlib.contextmanager
def run_into(
    out: PathLike,
    jobs: Sequence[Job],
    *,
    options: BatchOptions,
    inputs: Sequence[PathLike],
    kind: OutputKind,
    overwrite: bool,
    callbacks: Callbacks = Callbacks(),
) -> Iterator[tuple[Path, BatchResult]]:
    """Run ``jobs`` in the work folder of ``out``; yield ``(folder, result)`` for the caller
    to write the card; the folder becomes ``out`` when the block ends (see
    :func:`labeltools._io.work_dir`: ``inputs`` are what the output may not replace)."""
    with work_dir(
        out,
        overwrite=overwrite,
        inputs=inputs,
        kind=kind,
        resume=options.resume,
        worth_keeping=has_finished_parts,
    ) as (root, resumed):
        result = run_batch(
            jobs,
            root,
            options=options,
            resumed=resumed,
            # In-process jobs report their own progress; elsewhere it comes per job.
            progress=None if options.in_process else callbacks.progress,
            weight=callbacks.weight,
            recording_done=callbacks.recording_done,
        )
        yield root, result
        finish_work(root)


@dataclass(frozen=True)
class SessionsReport:
    """The base of a report over sessions (``aruco-track`` or ``sync`` of many): each
    session's JSON summary with its warnings, the failed ones, how many were reused."""

    output: Path
    sessions: tuple[dict[str, Any], ...]
    failed: tuple[Failure, ...] = ()
    reused: int = 0

    name_key: ClassVar[str] = "sequence"
    """The key of a session's name in its summary."""

    @classmethod
    def of(cls, out: PathLike, result: BatchResult) -> Self:
        """The report of the run ``result`` into ``out``."""
        return cls(
            output=Path(out),
            sessions=tuple(r.summary for r in result.done),
            failed=result.failed,
            reused=result.reused,
        )

    @property
    def warnings(self) -> tuple[str, ...]:
        said = [f"{s[self.name_key]}: {w}" for s in self.sessions for w in s["warnings"]]
        return (*said, *failure_warnings(self.failed))

    def outcome(self) -> list[str]:
        """The summary's sentences on reused and failed sessions."""
        return outcome_sentences(self.reused, self.failed, "session")

    def headline(self) -> str:
        """The summary's first sentence: what was written where."""
        raise NotImplementedError

    def session_sentence(self, session: dict[str, Any]) -> str:
        """The summary's sentence on one session: its name and its own summary."""
        return f"{session[self.name_key]}: {session['summary']}"

    def summary(self) -> str:
        """The headline, the reused and failed sessions, then a sentence per session."""
        sentences = [self.headline(), *self.outcome()]
        return " ".join(sentences + [self.session_sentence(s) for s in self.sessions])


def outcome_sentences(reused: int, failed: Sequence[Failure], word: str) -> list[str]:
    """The summary's sentences on reused and failed recordings (none when neither)."""
    out = []
    if reused:
        out.append(f"{reused} {word}{'' if reused == 1 else 's'} reused from the previous run.")
    if failed:
        n = len(failed)
        out.append(
            f"{n} {word}{'' if n == 1 else 's'} FAILED and left out (listed in the card): "
            + "; ".join(f"{f.label}: {f.error}" for f in failed)
        )
    return out


def failure_warnings(failed: Sequence[Failure]) -> tuple[str, ...]:
    """One warning a failed recording."""
    return tuple(f"{f.label} failed and was left out: {f.error}" for f in failed)


def finish_work(root: Path) -> None:
    """Remove the done records: the folder then holds the dataset only."""
    shutil.rmtree(root / DONE_DIR, ignore_errors=True)


def has_finished_parts(root: Path) -> bool:
    """Whether the work folder ``root`` holds a finished part (worth keeping for resume)."""
    done = root / DONE_DIR
    return done.is_dir() and any(p.suffix == ".json" for p in done.iterdir())


# ----------------------------------------------------------------------------- one job


def _key_base(job: Job) -> str:
    return json.dumps(
        {"sequence": job.sequence, "parameters": job.parameters, "version": __version__},
        sort_keys=True,
        default=str,
    )


def _key(base: str, fingerprints: Mapping[str, str]) -> str:
    doc = base + "\n" + json.dumps(dict(sorted(fingerprints.items())))
    return hashlib.sha256(doc.encode()).hexdigest()


def _fingerprints(inputs: Sequence[Path]) -> dict[str, str]:
    from labeltools.card import RECORDING_FULL_LIMIT, fingerprint

    return {str(p): fingerprint(p, full_limit=RECORDING_FULL_LIMIT) for p in inputs}


def part_paths(sequence: str) -> tuple[str, ...]:
    """What a dataset job owns: its part and its images folder."""
    from labeltools.dataset import IMAGES_DIR
    from labeltools.parts import PARTS_DIR, part_file_name

    return (f"{PARTS_DIR}/{part_file_name(sequence)}", f"{IMAGES_DIR}/{sequence}")


def _record_path(root: Path, sequence: str) -> Path:
    digest = hashlib.sha256(sequence.encode()).hexdigest()[:16]
    return root / DONE_DIR / f"{digest}.json"


def _clear(root: Path, job: Job) -> None:
    """What an unfinished attempt may have left of ``job``."""
    _record_path(root, job.sequence).unlink(missing_ok=True)
    for rel in job.owns:
        _remove_path(root / rel)


def _remove_path(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    elif p.exists() or p.is_symlink():
        p.unlink()


def _hashes(root: Path, job: Job) -> dict[str, str]:
    """sha256 of every file the job owns (folders: not hashed; their table is)."""
    return {rel: _sha256(root / rel) for rel in job.owns if (root / rel).is_file()}


def _run_job(job: Job, root: Path) -> JobResult:
    """One recording, wherever it runs: clear, write (fingerprints hashed beside), record."""
    _clear(root, job)
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="labeltools-fingerprint") as pool:
        hashes = pool.submit(_fingerprints, job.inputs)
        try:
            part, summary = job.fn(root, job.sequence, *job.args)
        except BaseException:
            hashes.cancel()
            raise
        fingerprints = hashes.result()
    record = {
        "sequence": job.sequence,
        "key": _key(_key_base(job), fingerprints),
        "part": dataclasses.asdict(part) if part is not None else None,
        "files": _hashes(root, job),
        "summary": summary,
        "fingerprints": fingerprints,
    }
    path = _record_path(root, job.sequence)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, default=str) + "\n", encoding="utf-8")
    os.replace(tmp, path)  # INVARIANT: the record appears whole, after what it records
    return JobResult(job.sequence, part, summary, fingerprints)


# ----------------------------------------------------------------------------- resume


def _finished_parts(jobs: Sequence[Job], root: Path) -> dict[int, JobResult]:
    """The jobs whose output an earlier run finished and that still hold (see the module)."""
    from labeltools.parts import PartInfo

    found: dict[int, JobResult] = {}
    for i, job in enumerate(jobs):
        path = _record_path(root, job.sequence)
        try:
            record = json.loads(path.read_text(encoding="utf-8"))
            part = PartInfo(**record["part"]) if record["part"] is not None else None
            files = dict(record["files"])
        except (OSError, ValueError, TypeError, KeyError):
            continue
        fingerprints = _fingerprints(job.inputs)
        if record.get("key") != _key(_key_base(job), fingerprints):
            continue  # other inputs or parameters: done again
        if not files or _hashes(root, job) != files:
            continue  # a file is missing or was changed
        found[i] = JobResult(job.sequence, part, record["summary"], fingerprints, reused=True)
    return found


def _sha256(path: Path) -> str:
    with path.open("rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _remove_strays(root: Path, jobs: Sequence[Job]) -> None:
    """Whatever is in the work folder that no job of this run owns (an earlier run's other
    recordings), and the records of other sequences."""
    owned = {rel for j in jobs for rel in j.owns}
    parents = {str(Path(rel).parent) for rel in owned} - {"."}
    records = {_record_path(root, j.sequence).name for j in jobs}
    for p in (root / DONE_DIR).iterdir():
        if p.name not in records:
            p.unlink()

    def sweep(folder: Path, prefix: str) -> None:
        for p in folder.iterdir():
            rel = prefix + p.name
            if rel in owned or rel == DONE_DIR:
                continue
            if rel in parents and p.is_dir() and not p.is_symlink():
                sweep(p, rel + "/")
            else:
                _remove_path(p)

    sweep(root, "")
