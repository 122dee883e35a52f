"""The ``labeltools`` command line: a click group whose commands live one module each.

Commands are imported lazily (only the one being run), and command modules import heavy
libraries (OpenCV, scikit-learn, rosbags) inside their functions, so ``labeltools --help``
stays fast. Every :class:`~labeltools.errors.LabeltoolsError` is turned into one
``error: ...`` line and exit status 1 here, in one place.
"""

from __future__ import annotations

import importlib
import importlib.util
import logging
import sys
import traceback
from typing import Any

import click

from labeltools._version import __version__
from labeltools.errors import LabeltoolsError

# command name -> "module:attribute" (module relative to labeltools.cli)
COMMANDS: dict[str, str] = {
    "info": "info:info",
    "report": "report:report",
    "import": "importers:import_group",
    "bag-info": "bags:bag_info",
    "bag-extract": "bags:bag_extract",
    "schemas": "schemas:schemas",
    "split-rooms": "zones:split_rooms",
    "simulate": "simulate:simulate",
    "demo": "demo:demo",
    "thin": "thin:thin",
    "split": "split:split",
    "aruco-track": "track:aruco_track",
    "sync": "sync:sync_cmd",
    "export": "export:export_group",
    "validate": "validate:validate",
    "markers": "markers:markers",
    "arena": "markers:arena_group",
    "calibrate": "calibrate:calibrate",
    "merge": "merge:merge",
    "plan": "plan:plan",
}


_RESOLVED = "labeltools.resolved_commands"


def _log_level(verbosity: int) -> int:
    if verbosity < 0:
        return logging.ERROR
    return logging.WARNING if verbosity == 0 else logging.INFO if verbosity == 1 else logging.DEBUG


def _late_verbosity(ctx: click.Context, param: click.Parameter, value: Any) -> None:
    """``-v``/``-q`` given after the command: the same as before it."""
    if not value:
        return
    root = ctx.find_root()
    root.ensure_object(dict)
    level = int(root.obj.get("verbosity", 0))
    level = -1 if param.name == "late_quiet" else max(level, 0) + int(value)
    root.obj["verbosity"] = level
    logging.getLogger().setLevel(_log_level(level))


def _accept_verbosity(cmd: click.Command) -> None:
    """Give ``cmd`` (and a group's commands) hidden ``-v``/``-q`` that act like the global ones."""
    if isinstance(cmd, click.Group):
        for sub in cmd.commands.values():
            _accept_verbosity(sub)
    if any(p.name in ("late_verbose", "verbose") for p in cmd.params):
        return
    cmd.params.append(
        click.Option(["-v", "--verbose", "late_verbose"], count=True, hidden=True,
                     expose_value=False, callback=_late_verbosity)
    )  # fmt: skip
    cmd.params.append(
        click.Option(["-q", "--quiet", "late_quiet"], is_flag=True, hidden=True,
                     expose_value=False, callback=_late_verbosity)
    )  # fmt: skip


class LazyGroup(click.Group):
    """A click group that imports a command's module only when the command is needed."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if self._available(name))

    @staticmethod
    def _available(name: str) -> bool:
        module = COMMANDS[name].split(":")[0]
        return importlib.util.find_spec(f"labeltools.cli.{module}") is not None

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None or not self._available(cmd_name):
            return None
        module, attr = target.split(":")
        cmd = getattr(importlib.import_module(f"labeltools.cli.{module}"), attr)
        assert isinstance(cmd, click.Command)
        _accept_verbosity(cmd)
        ctx.meta.setdefault(_RESOLVED, []).append(cmd)  # for error messages: see _fail
        return cmd

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except LabeltoolsError as exc:
            _fail(ctx, str(exc))
        except KeyboardInterrupt:
            click.echo("error: interrupted; no output was written", err=True)
            sys.exit(130)
        except click.UsageError as exc:
            # A bad flag or option value: the same one-line form, exit 2 (a usage error).
            where = exc.ctx.command_path if exc.ctx is not None else "labeltools"
            line = f"error: {exc.format_message().rstrip('.')} (see `{where} --help`)"
            click.echo(line.encode("utf-8", "backslashreplace").decode("utf-8"), err=True)
            sys.exit(2)
        except OSError as exc:
            # Reading an input failed below the layer that knows the input's meaning.
            name = f" {exc.filename}" if exc.filename else ""
            _fail(ctx, f"cannot read or write{name}: {exc.strerror or exc}")
        except (click.ClickException, click.exceptions.Exit, click.Abort, SystemExit):
            raise
        except Exception as exc:
            # A bug: still one line, the traceback only with -v.
            _fail(
                ctx,
                f"internal error {type(exc).__name__}: {exc} (a labeltools bug; rerun with -v "
                "and report the traceback)",
            )


def _fail(ctx: click.Context, message: str) -> None:
    """Print ``error: message`` (and the traceback with -v) and exit with status 1."""
    verbose = (ctx.obj or {}).get("verbosity", 0) > 0
    if verbose:
        click.echo(traceback.format_exc().rstrip(), err=True)
    from labeltools.cli._flags import option_flags, to_flags

    # The library names Python parameters (block_s=5); the user typed flags (--block-s 5).
    message = to_flags(message, option_flags(ctx.meta.get(_RESOLVED, [])))
    # Paths with undecodable bytes must not turn the error into a UnicodeEncodeError.
    line = "; ".join(part.strip() for part in message.splitlines() if part.strip()) or "failed"
    click.echo(f"error: {line}".encode("utf-8", "backslashreplace").decode("utf-8"), err=True)
    sys.exit(1)


@click.group(
    cls=LazyGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.option("-v", "--verbose", count=True, help="More detail (and tracebacks on errors).")
@click.option("-q", "--quiet", is_flag=True, help="Only errors and the final summary.")
@click.option(
    "--progress",
    "progress_mode",
    type=click.Choice(["auto", "bar", "plain", "none"]),
    default=None,
    help="Progress on stderr: a bar, periodic plain lines (logs, CI), or none [default: "
    "LABELTOOLS_PROGRESS, else bar on a terminal and plain otherwise].",
)
@click.version_option(__version__, prog_name="labeltools")
@click.pass_context
def cli(ctx: click.Context, verbose: int, quiet: bool, progress_mode: str | None) -> None:
    """Turn raw robot recordings into clean ground-truth datasets for visual localization.

    \b
    Typical pipeline (on a simulated session; docs/cli.md has every command):
      labeltools simulate -o session/ --seconds 20
      labeltools aruco-track session/overhead.mp4 --arena session/arena.toml \\
          --camera session/camera.yaml --times session/overhead_times.csv -o poses.parquet
      labeltools sync session/onboard/ --poses poses.parquet \\
          --onboard-camera session/onboard_camera.yaml -o raw/
      labeltools thin raw/ --threshold 5 --cell 100 -o thinned/
      labeltools split thinned/ --by block --test 0.2 --val 0.16 -o final/
      labeltools info final/

    Run `labeltools COMMAND --help` for a command's options and an example.
    """
    ctx.ensure_object(dict)
    verbosity = -1 if quiet else verbose
    ctx.obj["verbosity"] = verbosity
    ctx.obj["progress"] = progress_mode
    logging.basicConfig(
        level=_log_level(verbosity), format="%(levelname)s: %(message)s", stream=sys.stderr
    )
    from labeltools.cli._common import quiet_ffmpeg, warnings_as_notes

    quiet_ffmpeg()
    # What the output rules did on the user's behalf (swept leftovers) is said plainly.
    ctx.with_resource(warnings_as_notes("labeltools._io"))


def _terminated(signum: int, frame: object) -> None:
    # SIGTERM (a scheduler, `kill`): unwind like Ctrl-C so temporary outputs are removed.
    raise KeyboardInterrupt


def main() -> None:
    """Console-script entry point."""
    import signal

    signal.signal(signal.SIGTERM, _terminated)
    cli(prog_name="labeltools")
