"""The flags of a step over many recordings: where they run, what to do about a failure,
resuming, the layout, shards and manifests (see docs/scale.md).

A run with recordings that failed and were left out (``--keep-going``) ends with exit
status :data:`EXIT_SOME_FAILED` after writing the others, so scripts and job arrays notice.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

import click

from labeltools.batch import LAYOUTS, BatchOptions
from labeltools.cli._common import (
    field_option,
    input_file_option,
    progress_mode,
    report_done,
    stack_options,
)
from labeltools.cli._progress import Progress

__all__ = [
    "EXIT_SOME_FAILED",
    "batch_from",
    "batch_options",
    "batch_progress",
    "exit_if_some_failed",
    "manifest_option",
    "parallel_from",
    "parallel_options",
    "recordings_of",
    "refuse_batch_flags",
    "run_batch",
    "select_shard",
    "session_options",
    "shard_of",
]

F = TypeVar("F", bound=Callable[..., Any])

#: Exit status of a run that wrote its output but left out failed recordings.
EXIT_SOME_FAILED = 3

_MAX_WORKERS = 256  # the same bound as labeltools._parallel.MAX_WORKERS (kept import-free)


def batch_options(f: F) -> F:
    """``--workers``, ``--cluster``, ``--keep-going``, ``--resume``, ``--layout``, ``--shard``."""
    return _batch_options(f, layout=True)


def session_options(f: F) -> F:
    """:func:`batch_options` without ``--layout`` (outputs that are not datasets)."""
    return _batch_options(f, layout=False)


_WORKERS = click.option(
    "--workers",
    type=click.IntRange(1, _MAX_WORKERS),
    default=1,
    show_default=True,
    help="Recordings handled at once, each in its own process (1: one after another "
    "in this process). The output is the same for any number.",
)
_CLUSTER = click.option(
    "--cluster",
    metavar="ADDRESS",
    help="Run the recordings on a Dask cluster (scheduler address, e.g. "
    "tcp://10.0.0.5:8786) [default: $LABELTOOLS_CLUSTER, $DASK_SCHEDULER_ADDRESS]; "
    "needs the cluster extra and storage every worker sees at the same paths.",
)


def parallel_options(f: F) -> F:
    """``--workers`` and ``--cluster`` alone (steps that write one output of many inputs)."""
    return _WORKERS(_CLUSTER(f))


def _batch_options(f: F, *, layout: bool) -> F:
    options = [
        _WORKERS,
        _CLUSTER,
        click.option(
            "--keep-going",
            is_flag=True,
            help="Write the recordings that worked and list those that failed (in the card "
            f"and the summary; exit status {EXIT_SOME_FAILED}) instead of stopping at the "
            "first failure.",
        ),
        click.option(
            "--resume",
            is_flag=True,
            help="Reuse the recordings an interrupted or failed run to the same output "
            "finished (checked by hash against their inputs and parameters); redo the rest.",
        ),
        field_option(
            BatchOptions,
            "--layout",
            type=click.Choice(LAYOUTS),
            help="single: one frames.parquet; parts: frames/part-<sequence>.parquet, one "
            "file per recording.",
        ),
        click.option(
            "--shard",
            metavar="I/N",
            help="Only the I-th of N equal shares of the recordings (1-based, chosen by "
            "path): one job of a job array"
            + ("; `labeltools merge` joins the outputs." if layout else "."),
        ),
    ]
    if not layout:
        del options[4]  # --layout
    return stack_options(*options)(f)


def refuse_batch_flags(params: dict[str, Any], reason: str) -> None:
    """Take the flags of :func:`batch_options` out of ``params`` for a run of one recording.

    Each one given (not its default) is refused as ``--FLAG reason``; ``--layout`` is
    taken out unchecked.
    """
    for flag in ("workers", "cluster", "keep_going", "resume", "shard"):
        if params.pop(flag, None) not in (None, False, 1):
            raise click.UsageError(f"--{flag.replace('_', '-')} {reason}")
    params.pop("layout", None)


def parallel_from(params: dict[str, Any]) -> Any:
    """The :class:`~labeltools._parallel.ParallelOptions` of ``--workers`` and ``--cluster``,
    taken out of ``params``."""
    from labeltools._parallel import ParallelOptions, cluster_address

    workers = params.pop("workers", 1)
    explicit = params.pop("cluster", None)
    # --workers N on a machine whose environment names a cluster: the flag wins.
    cluster = explicit if explicit or workers > 1 else cluster_address(None)
    return ParallelOptions(workers=workers, cluster=cluster)


def batch_from(params: dict[str, Any]) -> Any:
    """The :class:`~labeltools.batch.BatchOptions` of the flags, taken out of ``params``."""
    return BatchOptions(
        parallel=parallel_from(params),
        keep_going=params.pop("keep_going", False),
        resume=params.pop("resume", False),
        layout=params.pop("layout", None) or "single",
    )


def shard_of(params: dict[str, Any]) -> Any:
    """The ``--shard`` (None when not given), taken out of ``params``."""
    from labeltools.manifest import parse_shard

    text = params.pop("shard", None)
    return parse_shard(text) if text else None


manifest_option = input_file_option(
    "--manifest",
    help="CSV or TOML file listing the recordings, one row each (path, sequence and the "
    "per-recording settings: see docs/scale.md), instead of or beside the arguments.",
)


def recordings_of(
    args: Sequence[str],
    manifest: str | None,
    *,
    merge: bool = False,
    written_later: Sequence[str] = (),
) -> list[Any]:
    """The recordings of a command: its arguments (globs expanded by labeltools), then the
    manifest's rows; ``merge``: all arguments are the parts of one recording;
    ``written_later``: manifest columns naming files a later step writes (not checked)."""
    from labeltools.manifest import MANIFEST_COLUMNS, Recording, expand_inputs, read_manifest

    # An empty argument stays as it is: the command's own error names it (Path("") is ".").
    # Each argument on its own: a recording named twice reaches the library's own check.
    paths: list[Any] = [p for a in args for p in ([a] if a == "" else expand_inputs([a]))]
    items: list[Any] = [paths] if merge and paths else paths
    if manifest is not None:
        if merge:
            raise click.UsageError(
                "--merge and --manifest do not go together: list a split ROS1 recording's "
                "parts in one manifest row instead (path cells take a glob)"
            )
        checked = [c.name for c in MANIFEST_COLUMNS if c.name not in written_later]
        rows: tuple[Recording, ...] = read_manifest(manifest, check_exists=checked)
        items += rows
    if not items:
        raise click.UsageError("no recording given: give the recordings or --manifest FILE")
    return items


def _key(item: Any) -> str:
    from pathlib import Path

    first = item.paths[0] if hasattr(item, "paths") else item[0] if isinstance(item, list) else item
    return Path(first).as_posix()


def select_shard(shard: Any, items: list[Any]) -> list[Any]:
    """The recordings of ``shard`` (chosen by path: the same share whatever the order)."""
    chosen = list(shard.select(items, key=_key))
    if not chosen:
        raise click.UsageError(
            f"shard {shard} holds no recording: there are {len(items)}, so use at most "
            f"{len(items)} shards"
        )
    return chosen


@contextmanager
def batch_progress(
    length: int | None, label: str, recordings: int, *, word: str = "recordings"
) -> Iterator[tuple[Callable[[int], None], Callable[[str], None]]]:
    """One progress line across recordings: ``(update(n), recording_done(name))``.

    Units (images, frames) with rate and ETA, and ``3/8 recordings`` done; the same
    rules and modes as every labeltools progress line.
    """
    bar = Progress(length, label, progress_mode(), items=recordings, item_word=word)
    try:
        yield bar.update, lambda name: bar.item_done()
    except BaseException:
        bar.abort()
        raise
    bar.close()


def run_batch(
    step: Callable[..., Any],
    label: str,
    recordings: int,
    *,
    length: int | None = None,
    word: str = "recordings",
    wrote: object | None = None,
) -> None:
    """Run a library step over ``recordings`` and end the command as every batch run does.

    ``step`` is the step with its arguments bound but ``progress`` and ``recording_done``,
    which drive one progress line (see :func:`batch_progress`). Then its report is shown
    (see :func:`~labeltools.cli._common.report_done`; ``wrote`` the output path), and the
    command exits with :data:`EXIT_SOME_FAILED` when failed recordings were left out.
    """
    with batch_progress(length, label, recordings, word=word) as (update, done):
        report = step(progress=update, recording_done=done)
    report_done(report, wrote=wrote)
    exit_if_some_failed(report.failed)


def exit_if_some_failed(failed: Sequence[Any]) -> None:
    """End with :data:`EXIT_SOME_FAILED` when recordings were left out."""
    if failed:
        raise SystemExit(EXIT_SOME_FAILED)
