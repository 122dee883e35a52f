"""Shared pieces of the click layer: common options, progress bars, summaries."""

from __future__ import annotations

import dataclasses
import logging
import math
import os
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

import click

from labeltools._typing import StepReport
from labeltools.cli._progress import Mode, Progress, resolve_mode

F = TypeVar("F", bound=Callable[..., Any])
T = TypeVar("T")


def options_of(cls: type[T], params: dict[str, Any], **fixed: Any) -> T:
    """The options object ``cls`` (a dataclass) from the command's parameters.

    Flags are named as the fields they set, so every parameter named as a field of ``cls``
    is taken out of ``params`` (what is left goes to the library call); ``fixed`` gives the
    fields a flag does not map one to one.
    """
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    taken = {k: params.pop(k) for k in list(params) if k in names}
    return cls(**taken, **fixed)


class Finite(click.FloatRange):
    """A float option that must be a finite number (``nan``, ``inf`` and overflow refused).

    click's own ``FloatRange`` lets ``nan`` through (every comparison with it is false),
    so every float option of labeltools uses this type instead.
    """

    name = "number"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, float) and math.isfinite(value):
            return super().convert(value, param, ctx)
        try:
            number = float(value)
        except (TypeError, ValueError):
            self.fail(f"{value!r} is not a number", param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        return super().convert(number, param, ctx)


#: Time offsets and gaps in milliseconds: finite and small enough for int64 nanoseconds.
MS_LIMIT = 1e9  # about 11.6 days


def finite(
    min: float | None = None,
    max: float | None = None,
    *,
    min_open: bool = False,
    max_open: bool = False,
) -> Finite:
    """The finite-float option type with optional bounds (as ``click.FloatRange``)."""
    return Finite(min=min, max=max, min_open=min_open, max_open=max_open)


def milliseconds(min: float | None = -MS_LIMIT, *, min_open: bool = False) -> Finite:
    """A finite time in milliseconds, at most :data:`MS_LIMIT` in size."""
    return Finite(min=min, max=MS_LIMIT, min_open=min_open)


def stack_options(*options: Callable[[F], F]) -> Callable[[F], F]:
    """One decorator applying ``options`` as if they were written one above the other, in
    this order (the order ``--help`` lists them in)."""

    def apply(f: F) -> F:
        for option in reversed(options):
            f = option(f)
        return f

    return apply


def field_option(
    defaults: object,
    *decls: str,
    field: str | None = None,
    convert: Callable[[Any], Any] | None = None,
    show_default: bool = True,
    **attrs: Any,
) -> Callable[[F], F]:
    """``click.option(*decls, **attrs)`` whose default is a field of a library options object.

    The CLI takes its defaults from the library (one place to change them): the default is
    the attribute of ``defaults`` (an options object, or its dataclass for the fields'
    plain defaults) named as the option's parameter, or ``field`` where the two differ.
    ``convert`` turns that value into what the option takes (nanoseconds into
    milliseconds, a pair into ``WxH``). The default is shown in the help unless
    ``show_default`` is false (the help then says it in its own words, or not at all).
    """
    name = field or click.Option(list(decls)).name
    assert name is not None
    value = getattr(defaults, name)
    return click.option(
        *decls,
        default=value if convert is None else convert(value),
        show_default=show_default,
        **attrs,
    )


def choice_option(*decls: str, choices: Sequence[str], default: str, help: str) -> Callable[[F], F]:
    """An option taking one of ``choices``, ``default`` when not given (shown in the help)."""
    return click.option(
        *decls, type=click.Choice(choices), default=default, show_default=True, help=help
    )


def input_file_option(*decls: str, help: str) -> Callable[[F], F]:
    """An option naming a file the command reads: it must exist and be no folder."""
    return click.option(*decls, type=click.Path(exists=True, dir_okay=False), help=help)


#: The help of ``-o/--output`` unless a command says more.
OUTPUT_HELP = "Output path (must not exist unless --overwrite)."


def output_option(help: str = OUTPUT_HELP) -> Callable[[F], F]:
    """``-o/--output``, required, with ``help``."""
    return click.option(
        "-o", "--output", "output", required=True, type=click.Path(dir_okay=True), help=help
    )


def overwrite_option(f: F) -> F:
    """``--overwrite``: replace an output that exists."""
    return click.option(
        "--overwrite", is_flag=True, help="Replace the output if it exists (atomically)."
    )(f)


def output_options(help: str = OUTPUT_HELP) -> Callable[[F], F]:
    """``-o/--output`` (with ``help``) and ``--overwrite``, in this order."""
    return stack_options(output_option(help), overwrite_option)


onboard_camera_option = input_file_option(
    "--onboard-camera",
    help="OpenCV camera file of the onboard camera (camera_matrix, distortion_coefficients, "
    "image_width, image_height; optional mount_translation_m, mount_rotation): goes into the "
    "card, for the exports (docs/formats.md).",
)


def _image_roots(
    ctx: click.Context, param: click.Parameter, value: tuple[str, ...]
) -> dict[str, str]:
    from labeltools.errors import ParameterError
    from labeltools.image_roots import parse_image_root_options

    try:
        return parse_image_root_options(value)
    except ParameterError as exc:
        raise click.BadParameter(str(exc)) from None


def image_root_option(help: str) -> Callable[[F], F]:
    """``--image-root NAME=PATH`` (repeatable), given to the command as ``image_roots``."""
    return click.option(
        "--image-root",
        "image_roots",
        multiple=True,
        metavar="NAME=PATH",
        callback=_image_roots,
        help=help,
    )


#: The help of ``--image-root`` on the commands that read a dataset's images.
READ_ROOT_HELP = (
    "Where the named image root NAME of the dataset's card (@NAME/... image paths) is on "
    "this machine, e.g. cold=/mnt/COLD; repeatable; also LABELTOOLS_IMAGE_ROOT_<NAME>=PATH."
)

materialize_option = click.option(
    "--materialize",
    is_flag=True,
    help="Hard-link (copy across filesystems) the input's images into the output, so it "
    "holds its own; default: reference them where they are (the card's image_root).",
)


#: The help of ``-o/--output`` on the commands that write a dataset.
DATASET_OUTPUT_HELP = "Output dataset directory (must not exist unless --overwrite)."

#: ``-o/--output``, ``--overwrite``, ``--materialize``, ``--image-root``, in this order: the
#: output options of a step that writes a new dataset from one it reads (``thin``,
#: ``split``, ``split-rooms``).
derived_dataset_options = stack_options(
    output_options(DATASET_OUTPUT_HELP),
    materialize_option,
    image_root_option(READ_ROOT_HELP),
)


def verbosity() -> int:
    ctx = click.get_current_context(silent=True)
    if ctx is None:
        return 0
    return int(ctx.find_root().obj.get("verbosity", 0)) if ctx.find_root().obj else 0


def progress_mode() -> Mode:
    """``bar``, ``plain`` or ``none``: ``--progress`` (or ``LABELTOOLS_PROGRESS``), -q, and
    whether stderr is a terminal (see :mod:`labeltools.cli._progress`)."""
    ctx = click.get_current_context(silent=True)
    obj = ctx.find_root().obj if ctx is not None else None
    chosen = obj.get("progress") if obj else None
    return resolve_mode(chosen, quiet=verbosity() < 0, stream=sys.stderr)


def show_progress() -> bool:
    """Whether progress is shown at all (worth counting the work up front)."""
    return progress_mode() != "none"


@contextmanager
def progress(length: int | None, label: str) -> Iterator[Callable[[int], None]]:
    """Yield ``update(n)`` that advances the progress shown on stderr (a no-op when off).

    A bar on a terminal; periodic plain lines when stderr is not one (logs, CI); the last
    line says how long it took. Rate and ETA appear only once they mean something.
    """
    bar = Progress(length, label, progress_mode())
    try:
        yield bar.update
    except BaseException:
        bar.abort()
        raise
    bar.close()


def summary(text: str) -> None:
    """Print the closing summary paragraph of a command (to stdout)."""
    click.echo(text.rstrip())


def as_flags(text: str) -> str:
    """``text`` with the library's ``name=value`` written as the running command's flags."""
    from labeltools.cli._flags import option_flags, to_flags

    ctx = click.get_current_context(silent=True)
    return to_flags(text, option_flags([ctx.command])) if ctx is not None else text


def report_done(report: StepReport, *, wrote: object | None = None) -> None:
    """The one way a command ends: the report's warnings as notes, then its summary.

    ``wrote`` (the output path) is appended as ``Wrote OUT.``. Parameter names in the
    text are shown as the command's flags (see :mod:`labeltools.cli._flags`).
    """
    for w in report.warnings:
        note(w)
    text = as_flags(report.summary().rstrip())
    summary(f"{text}\nWrote {wrote}." if wrote is not None else text)


def note(text: str) -> None:
    """A warning-level note on stderr (shown unless -q)."""
    if verbosity() >= 0:
        click.echo(f"warning: {as_flags(text)}", err=True)


class _WarningsToNotes(logging.Handler):
    """Show the library's warnings as ``warning: ...`` notes (they do not stop the run)."""

    def emit(self, record: logging.LogRecord) -> None:
        note(record.getMessage())


@contextmanager
def warnings_as_notes(*loggers: str) -> Iterator[None]:
    """Route WARNING records of ``loggers`` to :func:`note` (and not to the root handler)."""
    handler = _WarningsToNotes(level=logging.WARNING)
    saved = []
    for name in loggers:
        lg = logging.getLogger(name)
        saved.append((lg, lg.propagate))
        lg.addHandler(handler)
        lg.propagate = False
    try:
        yield
    finally:
        for lg, prop in saved:
            lg.removeHandler(handler)
            lg.propagate = prop


def quiet_ffmpeg() -> None:
    """Keep FFmpeg's own log lines (``moov atom not found``) off stderr, unless -v.

    A video FFmpeg cannot read is reported as one ``error:`` line; FFmpeg's lines before
    it only repeat it in its own words. OpenCV reads OPENCV_FFMPEG_LOGLEVEL when it first
    opens a video through FFmpeg, so this runs before any VideoCapture (cv2's own
    ``setLogLevel`` does not reach FFmpeg); a value the user set is kept.
    """
    if verbosity() <= 0:
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")  # AV_LOG_QUIET
