"""``sync`` of many sessions into one dataset: one sequence per session.

Each session (onboard frames, the poses ``aruco-track`` wrote for its overhead video, its
times file and clock offset: a ``--manifest`` row) is one job of
:func:`labeltools.batch.run_batch`: it labels the frames exactly as
:func:`labeltools.onboard.sync_frames` does and writes them as the part
``frames/part-<sequence>.parquet`` with images under ``images/<sequence>/`` and frame ids
``<sequence>/<stem>`` (sequences never share an image name or an id). The dataset
appears atomically when every session is done.

- INVARIANT: every session's poses are in the same units; the card says which.
- INVARIANT: the card's ``sync`` step keeps each session's parameters, input
  fingerprints and summary, in the sessions' order.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from labeltools._typing import PathLike
from labeltools.batch import (
    BatchOptions,
    Callbacks,
    Job,
    SessionsReport,
    part_paths,
    run_into,
)
from labeltools.camera import OnboardCamera, resolve_camera
from labeltools.errors import ConfigError, InputError
from labeltools.manifest import Recording
from labeltools.onboard import SyncOptions, default_sequence
from labeltools.tracking.poses import same_arena

if TYPE_CHECKING:
    from labeltools.dataset import Card
    from labeltools.parts import PartInfo

__all__ = ["SyncManyReport", "SyncSession", "sessions_of", "sync_many"]


@dataclass(frozen=True)
class SyncSession:
    """One session's onboard frames and what labelling them needs."""

    frames: Path
    poses: Path
    sequence: str
    times: Path | None = None
    offset_ms: float = SyncOptions.offset_ms


@dataclass(frozen=True)
class SyncManyReport(SessionsReport):
    """What :func:`sync_many` wrote."""

    @property
    def frames(self) -> int:
        return sum(int(s["report"]["n_labelled"]) for s in self.sessions)

    def headline(self) -> str:
        return (
            f"Labelled {self.frames:,} frames of {len(self.sessions)} session(s) into "
            f"{self.output}."
        )

    def to_json(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "sessions": [
                {"sequence": s["sequence"], **s["parameters"], **s["report"]} for s in self.sessions
            ],
            "failed": [f.to_json() for f in self.failed],
        }


def sessions_of(items: Sequence[Recording], *, offset_ms: float) -> list[SyncSession]:
    """Sessions from manifest rows (columns ``frames``, else ``path``; ``poses``,
    ``onboard_times``, ``offset_ms``, ``sequence``); ``offset_ms`` for rows that give none."""
    out = []
    for row in items:
        frames = row.frames or row.path
        if row.poses is None:
            raise ConfigError(
                f"{row.where}: no poses; give the poses table aruco-track wrote for this "
                "session in the poses column"
            )
        out.append(
            SyncSession(
                frames=frames,
                poses=row.poses,
                sequence=row.sequence or default_sequence(frames),
                times=row.onboard_times,
                offset_ms=row.offset_ms if row.offset_ms is not None else offset_ms,
            )
        )
    return out


def sync_many(
    sessions: Sequence[SyncSession],
    out: PathLike,
    *,
    options: SyncOptions | None = None,
    onboard_camera: OnboardCamera | PathLike | None = None,
    batch: BatchOptions | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    recording_done: Callable[[str], None] | None = None,
) -> SyncManyReport:
    """Label every session's onboard frames and write them as one dataset.

    Args:
        sessions: one per sequence (see :func:`sessions_of`).
        out: the dataset directory to create.
        options: ``max_gap_ms``, ``units``, ``skip_bad_images``, ``robot`` for every
            session (their ``offset_ms`` and ``sequence`` come from the sessions).
        onboard_camera: the onboard camera for the card (the same for every session).
        batch: where the sessions run, ``keep_going``, ``resume``, the layout.
        overwrite: replace an ``out`` that an earlier run wrote.
        progress: called with frames written (per session when they run elsewhere).
        recording_done: called with each session's sequence as it ends.

    Raises:
        InputError: no session, every session failed, poses in different units; the
            first failure without ``keep_going``.
    """
    if not sessions:
        raise InputError("no session given: give a --manifest with frames and poses columns")
    options = options if options is not None else SyncOptions()
    batch = batch if batch is not None else BatchOptions()
    in_process = batch.in_process
    inputs = [p for s in sessions for p in (s.frames, s.poses, s.times) if p is not None]
    if onboard_camera is not None and not isinstance(onboard_camera, OnboardCamera):
        inputs.append(Path(onboard_camera))
    jobs = []
    for s in sessions:
        opts = dataclasses.replace(options, offset_ms=s.offset_ms, sequence=s.sequence)
        jobs.append(
            Job(
                sequence=s.sequence,
                label=str(s.frames),
                fn=_sync_part,
                args=(s, opts, progress if in_process else None),
                inputs=tuple(p for p in (s.frames, s.poses, s.times) if p is not None),
                parameters=_job_parameters(opts) | {"session": repr(s)},
                owns=part_paths(s.sequence),
            )
        )
    callbacks = Callbacks(
        progress, lambda summary: int(summary["report"]["n_labelled"]), recording_done
    )
    with run_into(
        out, jobs, options=batch, inputs=inputs, kind="dataset", overwrite=overwrite,
        callbacks=callbacks,
    ) as (root, result):  # fmt: skip
        report = SyncManyReport.of(out, result)
        fingerprints = {p: fp for r in result.done for p, fp in r.fingerprints.items()}
        card = _card(report, options, fingerprints, batch, onboard_camera)
        parts = [r.part for r in result.done if r.part is not None]
        from labeltools.dataset import DatasetWriter

        DatasetWriter(root).finish_parts(card, parts, layout=batch.layout)
    return report


def _job_parameters(opts: SyncOptions) -> dict[str, Any]:
    """The options as a job's key; ``robot`` only when given (keys of old runs hold)."""
    d = dataclasses.asdict(opts)
    if d["robot"] is None:
        del d["robot"]
    return d


def _sync_part(
    root: Path,
    sequence: str,
    session: SyncSession,
    opts: SyncOptions,
    progress: Callable[[int], None] | None,
) -> tuple[PartInfo, dict[str, Any]]:
    """One session into the work folder ``root``: its part and its summary (JSON)."""
    from labeltools.dataset import DatasetWriter
    from labeltools.onboard import prepare_sync, write_frames
    from labeltools.onboard import with_image_counts as counted
    from labeltools.parts import write_part

    job = prepare_sync(session.frames, session.poses, times=session.times, opts=opts)
    w = DatasetWriter(root)
    df = write_frames(w, job, prefix=f"{sequence}/", progress=progress)
    report = counted(job.report, w.linked, w.copied)
    part = write_part(root, sequence, df, units=job.src.units)
    card = job.card(report)
    return part, {
        "sequence": sequence,
        "units": job.src.units,
        "parameters": dict(card.provenance[0].parameters),
        "report": report.to_json(),
        "summary": report.summary(),
        "warnings": list(report.warnings),
        "columns": dict(job.columns),
        "extra": dict(card.extra),
    }


def _card(
    report: SyncManyReport,
    options: SyncOptions,
    fingerprints: dict[str, str],
    batch: BatchOptions,
    onboard_camera: OnboardCamera | PathLike | None,
) -> Card:
    """One ``sync`` step for all sessions; the arena when every session shares it."""
    from labeltools.dataset import Card, Step

    sessions = report.sessions
    units = {s["units"] for s in sessions}
    if len(units) > 1:
        a = next(s for s in sessions if s["units"] == sessions[0]["units"])
        b = next(s for s in sessions if s["units"] != sessions[0]["units"])
        raise InputError(
            f"sessions {a['sequence']} ({a['units']}) and {b['sequence']} ({b['units']}) have "
            "poses in different units; track every session with arenas in the same units"
        )
    columns: dict[str, str] = {}
    for s in sessions:
        columns.update(s["columns"])
    arenas = [s["extra"].get("arena") for s in sessions]
    extra: dict[str, Any] = {"sessions": {s["sequence"]: s["extra"] for s in sessions}}
    first = arenas[0] if arenas else None
    if first is not None and all(a is not None and same_arena(a, first) for a in arenas):
        extra["arena"] = first
    camera = resolve_camera(onboard_camera, fingerprints, [])
    step = Step(
        step="sync",
        parameters={
            "max_gap_ms": options.max_gap_ms,
            "skip_bad_images": options.skip_bad_images,
            **({} if options.robot is None else {"robot": options.robot}),
            **batch.parameters(),
        },
        inputs=fingerprints,
        summary=report.to_json(),
    )
    return Card(
        name=Path(report.output).name,
        units=units.pop(),
        provenance=(step,),
        columns=columns,
        extra=extra,
        camera=camera,
    )
