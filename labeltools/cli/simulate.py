"""``labeltools simulate``: render a synthetic overhead session (labeltools.synth)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, TypeVar

import click

from labeltools.cli._common import finite, milliseconds, overwrite_option, progress, report_done
from labeltools.synth.spec import SessionSpec

F = TypeVar("F", bound=Callable[..., Any])

_DEFAULTS: dict[str, Any] = {f.name: f.default for f in dataclasses.fields(SessionSpec)}

#: (flag, parameter, click type or None for a boolean flag, help), in --help order. The
#: parameters are SessionSpec fields (defaults from there), but for ``no_occlusion``.
_SPEC_OPTIONS: tuple[tuple[str, str, Any, str | None], ...] = (
    ("--seed", "seed", int, "Random seed."),
    ("--frames", "n_frames", click.IntRange(min=2), "Overhead frames to render."),
    ("--width", "width", click.IntRange(min=64), None),
    ("--height", "height", click.IntRange(min=48), None),
    ("--robot-height", "robot_height", finite(0, 800), "Robot marker height above the floor, mm."),
    ("--distort", "distort", None, "Render with radial lens distortion."),
    ("--fps", "fps", finite(0, 240, min_open=True), None),
    ("--no-occlusion", "no_occlusion", None, "Never hide an anchor."),
    ("--onboard-hz", "onboard_hz", finite(0, 240, min_open=True), "Onboard image rate."),
    (
        "--onboard-offset-ms",
        "onboard_offset_ms",
        milliseconds(min=-60_000),
        "Onboard clock minus overhead clock, ms.",
    ),
    (
        "--tilt",
        "camera_tilt_deg",
        finite(0, 60, max_open=True),
        "Overhead camera tilt from vertical, degrees.",
    ),
    (
        "--camera-height",
        "camera_height",
        finite(0, 100_000, min_open=True),
        "Overhead camera height above the floor, mm (at least 300 mm above the robot marker).",
    ),
    (
        "--azimuth",
        "camera_azimuth_deg",
        finite(-360, 360),
        "Direction the camera looks in, degrees from world +x (90: from the y = 0 side).",
    ),
)


def _spec_options(f: F) -> F:
    """The options of :data:`_SPEC_OPTIONS`, with SessionSpec's defaults."""
    for flag, name, kind, text in reversed(_SPEC_OPTIONS):
        if kind is None:
            f = click.option(
                flag, name, is_flag=True, default=_DEFAULTS.get(name, False), help=text
            )(f)
        else:
            f = click.option(
                flag, name, type=kind, default=_DEFAULTS[name], show_default=True, help=text
            )(f)
    return f


@click.command("simulate")
@click.option(
    "-o",
    "--out",
    "--output",
    "out",
    required=True,
    type=click.Path(file_okay=False, dir_okay=True),
    help="Session directory to write (must not exist unless --overwrite).",
)
@click.option(
    "--seconds",
    type=finite(0, 86_400, min_open=True),
    help="Length of the session in seconds (sets --frames to seconds x --fps).",
)
@_spec_options
@overwrite_option
@click.pass_context
def simulate(
    ctx: click.Context,
    /,
    *,
    out: str,
    seconds: float | None,
    no_occlusion: bool,
    overwrite: bool,
    **options: Any,
) -> None:
    """Render a synthetic session: overhead video, timestamps, arena, camera, ground truth.

    A robot carrying ArUco marker 7 drives a cleaning pattern on a 1200 x 900 mm table
    with four anchor markers, seen by an oblique camera. The directory gets overhead.mp4,
    overhead_times.csv, arena.toml, camera.yaml, truth.parquet (exact pose per frame),
    onboard/<stamp>.png with onboard_truth.parquet, and session.json (every parameter).
    Unless --no-occlusion, anchor 1 is covered for the middle fifth of the session.
    The camera aims at the table centre from --camera-height, tilted --tilt from vertical
    and looking along --azimuth; its focal length is chosen to frame the whole table
    (a placement that would need a lens wider than 120 degrees is refused).

    \b
    Example:
      labeltools simulate -o session/ --seed 3 --seconds 30 --distort
      labeltools simulate -o steep/ --seed 4 --tilt 38 --camera-height 1800
      labeltools aruco-track session/overhead.mp4 --arena session/arena.toml \\
          --camera session/camera.yaml --times session/overhead_times.csv -o poses.parquet
    """
    from labeltools.synth import render_session

    if seconds is not None:
        if ctx.get_parameter_source("n_frames") is not click.core.ParameterSource.DEFAULT:
            raise click.UsageError("give --seconds or --frames, not both")
        options["n_frames"] = max(2, round(seconds * options["fps"]))
    spec = SessionSpec(occlude=not no_occlusion, **options)
    try:  # a placement that loses the arena is a usage error: say so before rendering
        spec.camera()
    except ValueError as exc:
        raise click.UsageError(f"{exc} (--camera-height, --tilt, --azimuth)") from None
    with progress(spec.n_frames, "rendering") as update:
        info = render_session(out, spec, overwrite=overwrite, progress=update)
    report_done(info)
