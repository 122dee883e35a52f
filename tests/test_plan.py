"""The rig planner (labeltools plan): predictions against an independently tracked session."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest

from labeltools.arena import ArenaSpec, save_arena
from labeltools.errors import OutputExistsError, ParameterError
from labeltools.rig import plan as plan_mod
from labeltools.rig import plan_report
from labeltools.rig.plan import (
    PlanOptions,
    PlanReport,
    PlanView,
    plan_rig,
    rig_camera,
    write_plan,
)
from labeltools.synth import CAMERA_AZIMUTH_DEG, SessionSpec, default_arena, render_session
from labeltools.tracking import evaluate, track_video
from tests.factories.cli import run_cli

#: The test geometry: the synthetic table at 800x450 (anchors 21 px at the smallest).
HEIGHT, TILT, SIZE = 1600.0, 28.0, (800, 450)


def _options(**kw: Any) -> PlanOptions:
    return PlanOptions(camera_height=HEIGHT, tilt_deg=TILT, resolution=SIZE, **kw)


def _metres(arena: ArenaSpec) -> ArenaSpec:
    """``arena`` (mm) written in metres."""
    k = 0.001
    return dataclasses.replace(
        arena,
        units="m",
        anchors=tuple(
            dataclasses.replace(a, x=a.x * k, y=a.y * k, size=a.size * k) for a in arena.anchors
        ),
        robot=dataclasses.replace(
            arena.robot, size=arena.robot.size * k, height=arena.robot.height * k
        ),
        width=(arena.width or 0) * k,
        height=(arena.height or 0) * k,
    )


@pytest.fixture
def arena_file(tmp_path: Path) -> Path:
    path = tmp_path / "arena.toml"
    save_arena(default_arena(), path)
    return path


def test_prediction_within_factor_1_5_of_a_tracked_session(
    arena_file: Path, tmp_path: Path
) -> None:
    options = _options(azimuth_deg=CAMERA_AZIMUTH_DEG, seconds=4.0, seed=0)
    report = plan_rig(arena_file, options)
    assert report.tracked_fraction == 1.0 and not report.advice, report.summary()

    # The same geometry through labeltools simulate's own path, another seed, a random drive.
    w, h = SIZE
    spec = SessionSpec(
        seed=11,
        n_frames=150,
        width=w,
        height=h,
        occlude=False,
        camera_height=HEIGHT,
        camera_tilt_deg=TILT,
    )
    planned = rig_camera(
        default_arena(),
        camera_height=HEIGHT,
        tilt_deg=TILT,
        resolution=SIZE,
        azimuth_deg=CAMERA_AZIMUTH_DEG,
    )
    np.testing.assert_allclose(planned.spec.camera_matrix, spec.camera().spec.camera_matrix)
    info = render_session(tmp_path / "session", spec)
    poses, _ = track_video(info.video, info.arena_file, camera=info.camera_file, times=info.times)
    tracked = evaluate(poses, pd.read_parquet(info.truth))
    ratio = report.pos_err_median / tracked["pos_err_median"]
    assert 1 / 1.5 <= ratio <= 1.5, (report.pos_err_median, tracked["pos_err_median"])


def test_a_given_focal_keeps_the_simulators_pose() -> None:
    arena = default_arena()
    framed = rig_camera(arena, camera_height=1800.0, tilt_deg=35.0, resolution=(800, 600))
    given = rig_camera(
        arena, camera_height=1800.0, tilt_deg=35.0, resolution=(800, 600), focal_px=500.0
    )
    np.testing.assert_allclose(given.rotation, framed.rotation, atol=1e-12)
    np.testing.assert_allclose(given.translation, framed.translation, atol=1e-9)
    assert given.spec.focal == 500.0
    with pytest.raises(ParameterError, match="300 mm above the robot"):
        rig_camera(arena, camera_height=400.0, tilt_deg=0.0, resolution=(800, 600), focal_px=1)


@pytest.fixture(scope="module")
def bad_plan() -> PlanReport:
    """A steep camera at a low resolution with a narrow lens: every rule should fire."""
    options = PlanOptions(
        camera_height=1600.0,
        tilt_deg=50.0,
        resolution=(400, 226),
        focal_px=700.0,
        seconds=2.0,
        target_mm=0.5,
    )
    return plan_rig(default_arena(), options)


def test_bad_geometry_gives_the_matching_advice(bad_plan: PlanReport) -> None:
    advice = "\n".join(bad_plan.advice)
    assert bad_plan.view.robot_px_min < plan_mod.MARKER_PX_MIN
    assert "the robot marker is at its smallest only" in advice and "resolution" in advice
    assert "tilted 50 deg" in advice
    assert bad_plan.view.in_view < 0.99
    assert "out of view" in advice and "edge" in advice
    # The error rule names the first thing to change: here, the lens (the arena is cut).
    last = bad_plan.advice[-1]
    assert "above the target" in last and "change first: bring the whole arena into view" in last


def test_good_geometry_needs_no_advice_but_a_tight_target_does(bad_plan: PlanReport) -> None:
    # The same numbers with nothing wrong but the target: the advice is the resolution.
    fine = dataclasses.replace(
        bad_plan,
        options=_options(),
        view=PlanView(30.0, 25.0, 0.4, 1.0, "", ()),
        n_tracked=bad_plan.n_frames,
        pos_err_p95=0.2,
        target=0.05,
    )
    advice = plan_report.plan_advice(fine, None, 90.0)
    assert len(advice) == 1 and "higher resolution" in advice[0] and "4.0x" in advice[0]
    assert plan_report.plan_advice(dataclasses.replace(fine, target=5.0), None, 90.0) == ()
    # Nothing in view at all: no size rule, but the arena and the error rules.
    blind = dataclasses.replace(
        fine, view=PlanView(math.nan, math.nan, 0.0, 0.0, "100% of the arena", (0, 1, 2, 3))
    )
    texts = plan_report.plan_advice(dataclasses.replace(blind, pos_err_p95=math.nan), None, 90.0)
    assert "out of view" in texts[0] and "anchor(s) [0, 1, 2, 3]" in texts[1]
    assert "unknown (nothing tracked)" in texts[-1] and not any(" px (under" in t for t in texts)


def test_write_plan_without_matplotlib(
    bad_plan: PlanReport, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(plan_report, "heatmap_note", lambda: "no matplotlib")
    out = write_plan(bad_plan, tmp_path / "plan")
    assert sorted(p.name for p in out.iterdir()) == [".labeltools", "plan.json"]
    doc = json.loads((out / "plan.json").read_text())
    assert doc["step"] == "plan" and doc["advice"] == list(bad_plan.advice)
    with pytest.raises(OutputExistsError):
        write_plan(bad_plan, out)
    write_plan(bad_plan, out, overwrite=True)


def test_invalid_options_are_one_clear_error(arena_file: Path) -> None:
    with pytest.raises(ParameterError) as exc:
        PlanOptions(camera_height=-1.0, tilt_deg=70.0, resolution=(641, 360), fps=float("nan"))
    msg = str(exc.value)
    for part in ("camera_height=-1", "tilt_deg=70", "resolution=641x360", "fps=nan"):
        assert part in msg
    with pytest.raises(ParameterError, match="not both"):
        _options(focal_px=500.0, fov_deg=60.0)
    with pytest.raises(ParameterError, match="at least 30"):
        _options(seconds=0.5)

    def plan(*args: str) -> tuple[int, str, str]:
        return run_cli("plan", str(arena_file), *args)

    # The library's checks, in the command's flags.
    code, out, err = plan(
        "--camera-height", "1600", "--tilt", "20", "--resolution", "641x360", "--grid", "0x4"
    )  # fmt: skip
    assert code == 1 and out == ""
    assert err.strip().splitlines() == [
        "error: invalid plan option(s): --resolution 641x360 (even numbers of px (as video is "
        "encoded), 64x48 to 8192x8192); --grid 0x4 (1..50 cells each way)"
    ]
    code, _, err = plan(
        "--camera-height", "1600", "--tilt", "20", "--resolution", "640x360",
        "--focal", "500", "--fov", "60",
    )  # fmt: skip
    assert code == 1 and "give --focal 500 or --fov 60, not both" in err
    code, _, err = plan("--camera-height", "300", "--tilt", "20", "--resolution", "640x360")
    assert code == 1 and "300 mm above the robot marker" in err
    taken = arena_file.parent / "taken"
    taken.mkdir()
    (taken / "notes.txt").write_text("mine")
    code, _, err = plan(
        "--camera-height", "1600", "--tilt", "20", "--resolution", "640x360", "-o", str(taken)
    )  # fmt: skip
    assert code == 1 and "exists" in err  # refused before anything is simulated
    # click's own checks of a flag: usage errors.
    code, _, err = plan("--camera-height", "1600", "--tilt", "70", "--resolution", "640x360")
    assert code == 2 and "--tilt" in err and "0<=x<60" in err
    code, _, err = plan("--camera-height", "1600", "--tilt", "20", "--resolution", "640by360")
    assert code == 2 and "1920x1080" in err


def test_cli_plans_a_metre_arena_and_writes_plan_json(tmp_path: Path) -> None:
    arena = tmp_path / "arena-m.toml"
    save_arena(_metres(default_arena()), arena)
    out = tmp_path / "plan"
    code, stdout, stderr = run_cli(
        "--progress", "none", "plan", str(arena), "--camera-height", "1.6", "--tilt", "28",
        "--resolution", "640x360", "--seconds", "2", "-o", str(out),
    )  # fmt: skip
    assert code == 0, stderr
    assert "Expected position error" in stdout and f"Wrote {out}" in stdout
    doc = json.loads((out / "plan.json").read_text())
    assert doc["units"] == "m" and doc["target"] == pytest.approx(0.005)
    assert doc["extent"] == pytest.approx([0.0, 0.0, 1.2, 0.9])
    assert 0 < doc["pos_err_median"] < 0.001 and doc["tracked_fraction"] > 0.95
    assert doc["options"]["resolution"] == [640, 360] and doc["view"]["in_view"] == 1.0
    assert len(doc["cell_pos_err_median"]) == 4 and len(doc["cell_pos_err_median"][0]) == 6
    assert (out / "heatmap.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_help_does_not_import_opencv() -> None:
    code = (
        "import sys\n"
        "from labeltools.cli import COMMANDS, cli\n"
        "COMMANDS['plan'] = 'plan:plan'\n"
        "try:\n    cli(['plan', '--help'], prog_name='labeltools')\n"
        "except SystemExit:\n    pass\n"
        "heavy = ('cv2', 'matplotlib', 'pandas', 'labeltools.tracking.track',"
        " 'labeltools.synth.renderer')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
    assert "Example" in out.stdout and "--camera-height" in out.stdout


def test_report_module_stands_alone_and_names_stay_importable() -> None:
    # plan imports plan_report, never the reverse; the package resolves both lazily.
    code = (
        "import sys\n"
        "import labeltools.rig as rig\n"
        "import labeltools.rig.plan_report\n"
        "print('labeltools.rig.plan' in sys.modules)\n"
        "print(rig.PlanReport is labeltools.rig.plan_report.PlanReport)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"], out.stdout
    for name in plan_report.__all__:
        assert getattr(plan_mod, name) is getattr(plan_report, name) and name in plan_mod.__all__
