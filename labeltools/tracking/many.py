"""``aruco-track`` of many overhead videos: one poses table per session, in one folder.

Each session is one job of :func:`labeltools.batch.run_batch` (in-process, worker
processes or a Dask cluster, with ``keep_going`` and ``resume``); the folder appears
atomically when every session is done (see :func:`labeltools._io.work_dir`), holding
``<session>.parquet`` per session, each the file ``aruco-track VIDEO -o FILE`` writes.

Sessions are named by the manifest's ``sequence``, else by the video's stem, else (when
stems repeat, as ``s1/overhead.mp4``, ``s2/overhead.mp4`` do) by its folder.
"""

from __future__ import annotations

import dataclasses
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from labeltools._typing import PathLike
from labeltools.batch import (
    BatchOptions,
    Callbacks,
    Job,
    SessionsReport,
    run_into,
)
from labeltools.errors import ConfigError, InputError
from labeltools.manifest import Recording
from labeltools.tracking.config import TrackConfig

__all__ = ["Session", "TrackManyReport", "session_names", "track_many"]

_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


@dataclass(frozen=True)
class Session:
    """One overhead video and what tracking it needs."""

    video: Path
    arena: Path
    camera: Path | None = None
    times: Path | None = None
    name: str | None = None


@dataclass(frozen=True)
class TrackManyReport(SessionsReport):
    """What :func:`track_many` wrote: per session its poses file and one-line summary."""

    name_key: ClassVar[str] = "name"

    def headline(self) -> str:
        frames = sum(int(s["n_frames"]) for s in self.sessions)
        tracked = sum(int(s["n_tracked"]) for s in self.sessions)
        return (
            f"Tracked {len(self.sessions)} session(s) into {self.output}: {tracked:,} of "
            f"{frames:,} frames tracked."
        )

    def session_sentence(self, session: dict[str, Any]) -> str:
        return f"{session['name']}.parquet: {session['summary']}"

    def to_json(self) -> dict[str, Any]:
        return {
            "output": str(self.output),
            "sessions": list(self.sessions),
            "failed": [f.to_json() for f in self.failed],
            "reused": self.reused,
        }


def session_names(videos: Sequence[Path]) -> list[str]:
    """Names for the sessions' poses files: the stems, or the folders when stems repeat."""
    picks: tuple[Callable[[Path], str], ...] = (
        lambda p: p.stem if p.is_file() else p.name,
        lambda p: p.parent.name,
    )
    for pick in picks:
        names = [_SAFE.sub("_", pick(v)) or "session" for v in videos]
        if len(set(names)) == len(names):
            return names
    raise ConfigError(
        "the videos' names and folders repeat ("
        + ", ".join(str(v) for v in videos[:4])
        + "): list them in a --manifest with a sequence column naming each session"
    )


def sessions_of(
    items: Sequence[PathLike | Recording],
    *,
    arena: PathLike | None,
    camera: PathLike | None = None,
) -> list[Session]:
    """Sessions from videos and manifest rows; a row's arena, camera and times replace
    the shared ones."""
    videos = [it.path if isinstance(it, Recording) else Path(it) for it in items]
    fallback = session_names(videos)
    out = []
    for item, video, name in zip(items, videos, fallback, strict=True):
        row = item if isinstance(item, Recording) else None
        own_arena = row.arena if row is not None and row.arena is not None else arena
        if own_arena is None:
            where = row.where if row is not None else str(video)
            raise ConfigError(
                f"{where}: no arena; give --arena, or an arena column in the manifest"
            )
        out.append(
            Session(
                video=video,
                arena=Path(own_arena),
                camera=(row.camera if row is not None and row.camera else None)
                or (Path(camera) if camera is not None else None),
                times=row.times if row is not None else None,
                name=(row.sequence if row is not None and row.sequence else None) or name,
            )
        )
    return out


def track_many(
    sessions: Sequence[Session],
    out: PathLike,
    *,
    config: TrackConfig | None = None,
    batch: BatchOptions | None = None,
    overwrite: bool = False,
    progress: Callable[[int], None] | None = None,
    recording_done: Callable[[str], None] | None = None,
) -> TrackManyReport:
    """Track every session's video into ``out/<name>.parquet`` (the folder atomically).

    Args:
        sessions: the videos with their arena, camera and times files (see
            :func:`sessions_of`).
        out: the folder to create.
        config: tracking options, the same for every session.
        batch: where the sessions run, ``keep_going``, ``resume``.
        overwrite: replace an ``out`` that an earlier run wrote.
        progress: called with the frames of each session as it is done (per frame, when
            the sessions run in this process).
        recording_done: called with each session's name as it ends (done, reused, failed).

    Raises:
        InputError: no session, or every session failed; the first failure without
            ``keep_going``.
    """
    if not sessions:
        raise InputError("no video given: give the overhead videos or a --manifest")
    config = config if config is not None else TrackConfig()
    batch = batch if batch is not None else BatchOptions()
    inputs = [p for s in sessions for p in (s.video, s.arena, s.camera, s.times) if p is not None]
    in_process = batch.in_process
    jobs = [
        Job(
            sequence=str(s.name),
            label=str(s.video),
            fn=_track_one,
            args=(s, config, progress if in_process else None),
            inputs=tuple(p for p in (s.video, s.arena, s.camera, s.times) if p is not None),
            parameters={"config": dataclasses.asdict(config), "session": repr(s)},
            owns=(f"{s.name}.parquet",),
        )
        for s in sessions
    ]
    callbacks = Callbacks(progress, lambda summary: int(summary["n_frames"]), recording_done)
    with run_into(
        out, jobs, options=batch, inputs=inputs, kind="tracks", overwrite=overwrite,
        callbacks=callbacks,
    ) as (_, result):  # fmt: skip
        pass
    return TrackManyReport.of(out, result)


def _track_one(
    root: Path,
    name: str,
    session: Session,
    config: TrackConfig,
    progress: Callable[[int], None] | None,
) -> tuple[None, dict[str, Any]]:
    """One session's poses file in the work folder ``root``."""
    from labeltools.tracking.poses import write_poses
    from labeltools.tracking.track import track_video

    poses, report = track_video(
        session.video,
        session.arena,
        camera=session.camera,
        times=session.times,
        config=config,
        progress=progress,
    )
    inputs = [p for p in (session.video, session.arena, session.camera, session.times) if p]
    write_poses(poses, root / f"{name}.parquet", report=report, inputs=inputs)
    doc = {k: v for k, v in report.to_json().items() if k != "elapsed_s"}
    return None, {
        "name": name,
        "video": str(session.video),
        "n_frames": report.n_frames,
        "n_tracked": report.n_tracked,
        "summary": report.summary(),
        "warnings": list(report.warnings),
        "report": doc,
    }
