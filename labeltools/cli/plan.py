"""``labeltools plan``: predict how well ``aruco-track`` will do with a camera placement
(labeltools.rig.plan; the report and its files in labeltools.rig.plan_report)."""

from __future__ import annotations

from functools import partial
from typing import Any

import click

from labeltools.cli._common import field_option, finite, overwrite_option, progress, report_done
from labeltools.rig.plan import PlanOptions

#: An option whose default is the PlanOptions field it sets (the dataclass's own default).
_plan_option = partial(field_option, PlanOptions)


class _Pair(click.ParamType[tuple[int, int], Any]):
    """``AxB``: two positive integers (an image size or a grid)."""

    name = "WxH"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        if isinstance(value, tuple):
            return value
        a, sep, b = str(value).lower().partition("x")
        if not (sep and a.strip().isdigit() and b.strip().isdigit()):
            self.fail(f"{value!r} is not two integers AxB (e.g. 1920x1080)", param, ctx)
        return int(a), int(b)


def _pair_text(v: tuple[int, int]) -> str:
    return f"{v[0]}x{v[1]}"


@click.command("plan")
@click.argument("arena", type=click.Path(dir_okay=False))
@click.option(
    "--camera-height",
    "camera_height",
    type=finite(0, min_open=True),
    required=True,
    help="Camera height above the floor, in the arena file's units (at least 300 mm above "
    "the robot marker).",
)
@click.option(
    "--tilt",
    "tilt_deg",
    type=finite(0, 60, max_open=True),
    required=True,
    help="Tilt from vertical, degrees in [0, 60); the camera aims at the arena's centre.",
)
@click.option(
    "--resolution",
    type=_Pair(),
    required=True,
    help="Image size in pixels (even numbers, as video is encoded), e.g. 1920x1080.",
)
@click.option(
    "--focal",
    "focal_px",
    type=finite(0, min_open=True),
    default=None,
    help="Focal length, px [default: the largest that keeps the whole arena in view].",
)
@click.option(
    "--fov",
    "fov_deg",
    type=finite(1, 120),
    default=None,
    help="Horizontal field of view, degrees (instead of --focal).",
)
@_plan_option(
    "--azimuth",
    "azimuth_deg",
    type=finite(-360, 360),
    help="Direction the camera looks in, degrees from world +x (90: from the y = min side).",
)
@_plan_option("--fps", type=finite(0, 240, min_open=True))
@_plan_option(
    "--seconds",
    type=finite(0, 600, min_open=True),
    help="Length of the simulated video (the robot sweeps the arena once).",
)
@_plan_option("--seed", type=click.IntRange(min=0))
@_plan_option(
    "--grid",
    type=_Pair(),
    convert=_pair_text,
    help="Cells across x and y of the error map.",
)
@_plan_option(
    "--target-mm",
    type=finite(0, min_open=True),
    help="Position error (95th percentile) to achieve, mm, whatever the arena's units.",
)
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(),
    default=None,
    help="Folder for plan.json and heatmap.png (must not exist unless --overwrite).",
)
@overwrite_option
def plan(*, arena: str, output: str | None, overwrite: bool, **params: Any) -> None:
    """Predict how well aruco-track will do with a camera placement over ARENA.

    Renders a short session of the arena file's markers seen by the planned camera (the
    robot sweeps the arena lane by lane while turning), tracks it with the real tracker
    and compares with the simulator's truth. Prints the expected position error (median
    and 95th percentile, in the arena's units; the median per grid cell and the worst
    cell), the smallest robot and anchor markers in pixels, how much of the image the
    anchors span, the fraction of frames tracked and advice (docs/rig.md, "Planning the
    rig"). The prediction assumes a calibrated camera, sharp flat markers and an exact
    arena file: a lower bound for the real rig. With -o, writes plan.json and (with the
    [report] extra) heatmap.png. The default 6 s at 30 fps takes about 10 s at 1280x720
    and 25 s at 1920x1080.

    \b
    Example:
      labeltools arena init -o arena.toml
      labeltools plan arena.toml --camera-height 1600 --tilt 28 --resolution 1280x720
      labeltools plan arena.toml --camera-height 2000 --tilt 40 --resolution 1920x1080 \\
          --fov 70 --target-mm 2 -o plan/
    """
    from labeltools._io import check_output
    from labeltools.rig.plan import plan_rig
    from labeltools.rig.plan_report import heatmap_note, write_plan

    options = PlanOptions(**params)
    if output is not None:  # refuse before the simulation, not after it
        check_output(output, overwrite=overwrite, inputs=[arena], kind="report")
    with progress(2 * options.n_frames, "planning") as update:
        report = plan_rig(arena, options, progress=update)
    if output is None:
        report_done(report)
        return
    path = write_plan(report, output, overwrite=overwrite, inputs=[arena])
    skipped = heatmap_note()
    report_done(report, wrote=f"{path} (plan.json; {skipped})" if skipped else path)
