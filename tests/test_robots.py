"""Several robots: [[robot]] arenas, one track per robot, sync --robot, per-robot report."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest

from labeltools.arena import (
    ArenaSpec,
    CameraSpec,
    RobotSpec,
    load_arena,
    marker_corners,
    save_arena,
    save_camera,
)
from labeltools.dataset import read_dataset
from labeltools.errors import ConfigError, InputError, ParameterError, TrackingError
from labeltools.onboard import SyncOptions, sync_frames
from labeltools.tracking import TrackConfig, evaluate, track_video, write_poses
from labeltools.tracking.poses import read_poses
from tests.factories.cli import run_cli as run
from tests.test_tracking_render import default_arena, look_at, render_frame

CFG = TrackConfig(calib_frames=15)
SIZE = (640, 480)
N_FRAMES = 36
FPS = 30.0
T0 = 1_700_000_000_000_000_000

ANCHORS = """dictionary = "DICT_4X4_50"
units = "mm"
[[anchor]]
id = 0
x = 60.0
y = 60.0
size = 80.0
[[anchor]]
id = 1
x = 1140.0
y = 60.0
size = 80.0
"""


def _arena_file(tmp_path: Path, robots: str, name: str = "arena.toml") -> Path:
    p = tmp_path / name
    p.write_text(ANCHORS + robots, encoding="utf-8")
    return p


# ----------------------------------------------------------------------------- arena


def test_robot_table_is_one_robot(tmp_path: Path) -> None:
    a = load_arena(_arena_file(tmp_path, "[robot]\nid = 7\nsize = 90.0\nheight = 150.0\n"))
    assert a.robots == (a.robot,) and not a.multi_robot
    assert a.robot == RobotSpec(7, 90.0, 150.0)


def test_robot_array_of_tables(tmp_path: Path) -> None:
    text = (
        '[[robot]]\nid = 7\nsize = 90.0\nheight = 150.0\nname = "scout"\n'
        "[[robot]]\nid = 8\nsize = 60.0\nheight = 100.0\nyaw_offset = 90.0\noffset_x = 5.0\n"
    )
    a = load_arena(_arena_file(tmp_path, text))
    assert a.multi_robot and [r.id for r in a.robots] == [7, 8]
    assert (
        a.robot is a.robots[0] and a.robot.name == "scout" and a.robot.label == ("robot 7 (scout)")
    )
    second = a.robots[1]
    assert second.size == 60.0 and second.height == 100.0 and second.name is None
    assert second.yaw_offset == pytest.approx(math.pi / 2) and second.offset_x == 5.0
    assert a.known_ids() == {0, 1, 7, 8}
    assert a.robot_by_id(8) is second and a.robot_by_id(0) is None
    # save_arena writes [[robot]] tables back, names included.
    save_arena(a, tmp_path / "again.toml")
    again = load_arena(tmp_path / "again.toml")
    assert again == a
    # One [[robot]] table is one robot, the same as [robot].
    one = load_arena(_arena_file(tmp_path, "[[robot]]\nid = 7\nsize = 90.0\n", "one.toml"))
    assert not one.multi_robot and one.robot == RobotSpec(7, 90.0)


@pytest.mark.parametrize(
    ("robots", "match"),
    [
        (
            "[robot]\nid = 7\nsize = 90.0\n[[robot]]\nid = 8\nsize = 90.0\n",
            r"arena\.toml has both a \[robot\] table and \[\[robot\]\] tables; write one robot "
            r"as \[robot\], or every robot",
        ),
        (
            "[[robot]]\nid = 8\nsize = 90.0\n[robot]\nid = 7\nsize = 90.0\n",
            r"both a \[robot\] table and \[\[robot\]\] tables",
        ),
        (
            "[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nid = 7\nsize = 60.0\n",
            r"duplicate marker id\(s\) \[7\]",
        ),
        ("[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nid = 1\nsize = 60.0\n", r"\[1\]"),
        ("[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nsize = 60.0\n", r"robot #2: missing 'id'"),
        ("[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nid = 8\nsize = -1\n", r"robot #2: size"),
        ("[[robot]]\nid = 7\nsize = 90.0\nname = 3\n", r"robot #1: 'name' must be"),
        ("[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nid = 60\nsize = 90.0\n", r"\[60\] do not"),
        ("robot = 3\n", r"'robot' must be a \[robot\] table or \[\[robot\]\] tables"),
        ("", r"missing \[robot\] table \(id, size, height\), or \[\[robot\]\] tables"),
    ],
)
def test_bad_robot_tables(tmp_path: Path, robots: str, match: str) -> None:
    path = _arena_file(tmp_path, robots)
    if robots.startswith("robot ="):  # a top-level key goes before the tables
        path.write_text(robots + ANCHORS, encoding="utf-8")
    with pytest.raises(ConfigError, match=match):
        load_arena(path)


def test_arena_spec_keeps_robot_first() -> None:
    a = default_arena()
    assert a.robots == (a.robot,)
    # Code that knows one robot replaces it, and the first of several.
    other = RobotSpec(9, 50.0)
    assert dataclasses.replace(a, robot=other).robots == (other,)
    two = ArenaSpec(a.dictionary, a.units, a.anchors, a.robot, robots=(a.robot, other))
    assert two.multi_robot and two.robots == (a.robot, other)
    third = RobotSpec(10, 40.0)
    assert dataclasses.replace(two, robot=third).robots == (third, other)
    assert two.with_robot(other).robots == (other,) and two.with_robot(other).robot == other


def test_markers_prints_every_robot(tmp_path: Path) -> None:
    from labeltools.rig.markers import sheet_markers

    text = "[[robot]]\nid = 7\nsize = 90.0\n[[robot]]\nid = 8\nsize = 60.0\n"
    a = load_arena(_arena_file(tmp_path, text))
    ms = sheet_markers(a)
    assert [(m.role, m.id, m.side_mm) for m in ms[-2:]] == [("robot", 7, 90.0), ("robot", 8, 60.0)]
    code, out, err = run("markers", str(tmp_path / "arena.toml"), "-o", str(tmp_path / "m"))
    assert code == 0, err
    assert out.startswith("Wrote 4 markers (2 anchors, 2 robots) on ")


def test_arena_init_template_shows_the_robot_array(tmp_path: Path) -> None:
    code, _, err = run("arena", "init", "-o", str(tmp_path / "arena.toml"))
    assert code == 0, err
    text = (tmp_path / "arena.toml").read_text()
    assert "# [[robot]]" in text and '# name = "scout"' in text
    # Uncommenting the example (in place of [robot]) gives a valid two-robot arena.
    head = text[: text.index("[robot]")]
    tail = text[text.index("# [[robot]]") :].splitlines()
    robots = [line.removeprefix("# ") for line in tail if "[[robot]]" in line or " = " in line]
    (tmp_path / "two.toml").write_text(head + "\n".join(robots) + "\n", encoding="utf-8")
    two = load_arena(tmp_path / "two.toml")
    assert [r.id for r in two.robots] == [7, 8] and two.robot.name == "scout"


# ----------------------------------------------------------------------------- tracking

Path2D = Callable[[float], tuple[float, float, float]]


def _left(s: float) -> tuple[float, float, float]:
    return 380 + 180 * math.sin(0.9 * s + 0.4), 450 + 200 * math.sin(1.3 * s + 1.1), 0.7 * s


def _right(s: float) -> tuple[float, float, float]:
    return 860 + 150 * math.sin(1.1 * s + 2.0), 430 + 220 * math.cos(0.8 * s), -0.5 * s + 1.0


#: Robot 7 on the left half of the table, robot 8 (lower, smaller) on the right half.
ROBOT_A = RobotSpec(7, 90.0, 150.0, yaw_offset=math.radians(90.0), name="scout")
ROBOT_B = RobotSpec(8, 70.0, 100.0)


@dataclass
class Rendered:
    frames: Path
    arena_path: Path
    camera_path: Path
    truth: dict[int, pd.DataFrame]
    times_ns: np.ndarray


def render_robots(
    root: Path,
    robots: list[tuple[RobotSpec, Path2D]],
    *,
    seed: int = 3,
    hide: dict[int, frozenset[int]] | None = None,
) -> Rendered:
    """A short 640x480 session of ``robots`` (each on its own path), with its truth."""
    rng = np.random.default_rng(seed)
    root.mkdir(parents=True, exist_ok=True)
    w, h = SIZE
    k = np.array([[560.0, 0, (w - 1) / 2], [0, 560.0, (h - 1) / 2], [0, 0, 1.0]])
    d = np.zeros(5)
    r, t = look_at(np.array([600.0, -650.0, 1500.0]), np.array([600.0, 450.0, 0.0]))
    base = default_arena()
    specs = tuple(spec for spec, _ in robots)
    arena = ArenaSpec(base.dictionary, "mm", base.anchors, specs[0], 1200, 900, robots=specs)
    save_arena(arena, root / "arena.toml")
    save_camera(CameraSpec(k, d, w, h), root / "camera.yaml")
    times = T0 + np.arange(N_FRAMES, dtype=np.int64) * round(1e9 / FPS)
    (root / "frames").mkdir(exist_ok=True)
    truth: dict[int, list[dict[str, float]]] = {spec.id: [] for spec in specs}
    for i in range(N_FRAMES):
        markers = [(a.id, a.corners()) for a in arena.anchors]
        for spec, path in robots:
            x, y, myaw = path(i / FPS)
            if i not in (hide or {}).get(spec.id, frozenset()):
                markers.append((spec.id, marker_corners(x, y, spec.size, myaw, spec.height)))
            yaw = math.atan2(math.sin(myaw + spec.yaw_offset), math.cos(myaw + spec.yaw_offset))
            truth[spec.id].append({"frame_index": i, "x": x, "y": y, "yaw": yaw})
        img = render_frame(k, d, r, t, markers, SIZE, rng=rng)
        cv2.imwrite(str(root / "frames" / f"{int(times[i])}.png"), img)
    return Rendered(
        root / "frames",
        root / "arena.toml",
        root / "camera.yaml",
        {rid: pd.DataFrame(rows) for rid, rows in truth.items()},
        times,
    )


@pytest.fixture(scope="module")
def sessions(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Rendered]:
    """The same two paths (and image noise) rendered with each robot alone and together."""
    root = tmp_path_factory.mktemp("robots")
    return {
        "a": render_robots(root / "a", [(ROBOT_A, _left)]),
        "b": render_robots(root / "b", [(ROBOT_B, _right)]),
        "ab": render_robots(root / "ab", [(ROBOT_A, _left), (ROBOT_B, _right)]),
    }


@pytest.fixture(scope="module")
def tracked(sessions: dict[str, Rendered]) -> dict[str, tuple[pd.DataFrame, object]]:
    return {
        k: track_video(s.frames, s.arena_path, camera=s.camera_path, config=CFG)
        for k, s in sessions.items()
    }


def test_two_robots_tracked_at_the_single_robot_accuracy(
    sessions: dict[str, Rendered], tracked: dict[str, tuple[pd.DataFrame, object]]
) -> None:
    df, rep = tracked["ab"]
    assert list(df.columns[:3]) == ["frame_index", "timestamp_ns", "robot"]
    assert len(df) == 2 * N_FRAMES
    assert df["robot"].tolist() == [7, 8] * N_FRAMES
    assert df["frame_index"].tolist() == np.repeat(np.arange(N_FRAMES), 2).tolist()
    assert df["timestamp_ns"].tolist() == np.repeat(sessions["ab"].times_ns, 2).tolist()
    errors = {}
    for rid, alone in ((7, "a"), (8, "b")):
        single = evaluate(tracked[alone][0], sessions[alone].truth[rid])
        both = evaluate(df[df["robot"] == rid], sessions["ab"].truth[rid])
        errors[rid] = (single["pos_err_median"], both["pos_err_median"])
        assert both["n_tracked"] == N_FRAMES == single["n_tracked"]
        assert single["pos_err_median"] < 0.6
        # Each robot as accurate beside the other as alone on the same path.
        assert both["pos_err_median"] <= 1.25 * single["pos_err_median"] + 0.05, errors
        assert both["yaw_err_median_deg"] <= 1.25 * single["yaw_err_median_deg"] + 0.05
    # Each robot's marker mapped through the plane of its own height.
    assert [r.marker_height for r in rep.robots] == [150.0, 100.0]
    assert [r.id for r in rep.robots] == [7, 8] and rep.robots[0].name == "scout"
    assert rep.n_tracked == 2 * N_FRAMES and rep.tracked_fraction == 1.0
    text = rep.summary()
    assert "Robot 7 (scout): 36 tracked (100.0 %)" in text and "Robot 8: 36 tracked" in text
    assert f"{N_FRAMES} frames from " in text and "2 robots" in text
    with pytest.raises(ParameterError, match=r"evaluate one robot's poses, e.g\. poses\["):
        evaluate(df, sessions["ab"].truth[7])
    print(f"median position error (mm), alone vs together: {errors}")


def test_single_robot_output_has_no_robot_column(
    tracked: dict[str, tuple[pd.DataFrame, object]],
) -> None:
    df, rep = tracked["a"]
    assert "robot" not in df.columns and len(df) == N_FRAMES
    assert rep.robots == () and "robots" not in rep.to_json()
    assert "robots" not in rep.arena


def test_multi_robot_poses_file_round_trip(
    tmp_path: Path, tracked: dict[str, tuple[pd.DataFrame, object]]
) -> None:
    df, rep = tracked["ab"]
    p = write_poses(df, tmp_path / "poses.parquet", report=rep)
    back = read_poses(p)
    assert back["robot"].dtype == np.int64 and back["robot"].tolist() == df["robot"].tolist()
    assert [r["id"] for r in back.attrs["arena"]["robots"]] == [7, 8]
    assert back.attrs["arena"]["robots"][0]["name"] == "scout"
    per = back.attrs["track"]["robots"]
    assert [(r["id"], r["n_tracked"]) for r in per] == [(7, N_FRAMES), (8, N_FRAMES)]


def test_one_robot_lost_another_tracked(tmp_path: Path) -> None:
    hidden = {8: frozenset(range(10, 14)) | frozenset(range(28, N_FRAMES))}
    s = render_robots(tmp_path, [(ROBOT_A, _left), (ROBOT_B, _right)], seed=5, hide=hidden)
    df, rep = track_video(s.frames, s.arena_path, camera=s.camera_path, config=CFG)
    a = df[df["robot"] == 7]["status"].astype(str).to_numpy()
    b = df[df["robot"] == 8]["status"].astype(str).to_numpy()
    # Each robot has its own gaps: 8's short gap is interpolated, its end lost; 7 all tracked.
    assert (a == "tracked").all()
    assert (b[10:14] == "interpolated").all() and (b[28:] == "lost").all()
    assert rep.robots[1].n_lost == N_FRAMES - 28 and rep.robots[0].n_lost == 0
    assert rep.n_lost == N_FRAMES - 28 and rep.n_interpolated == 4


def test_a_robot_never_seen_is_named(tmp_path: Path) -> None:
    hidden = {8: frozenset(range(N_FRAMES))}
    s = render_robots(tmp_path, [(ROBOT_A, _left), (ROBOT_B, _right)], hide=hidden)
    with pytest.raises(TrackingError, match=r"the robot marker \(id 8, DICT_4X4_50\) was not"):
        track_video(s.frames, s.arena_path, camera=s.camera_path, config=CFG)


# ----------------------------------------------------------------------------- sync


def _onboard(root: Path, times: np.ndarray, *, lag_ms: int = 1) -> Path:
    """Onboard frames (tiny images) at every third overhead frame, ``lag_ms`` after it."""
    d = root / f"onboard{lag_ms}"
    d.mkdir(parents=True)
    img = np.full((8, 8, 3), 128, np.uint8)
    for t in times[2:-2:3]:
        cv2.imwrite(str(d / f"{int(t) + lag_ms * 1_000_000}.png"), img)
    return d


@pytest.fixture(scope="module")
def multi_poses(
    tmp_path_factory: pytest.TempPathFactory,
    sessions: dict[str, Rendered],
    tracked: dict[str, tuple[pd.DataFrame, object]],
) -> tuple[Path, Path, Path]:
    root = tmp_path_factory.mktemp("sync")
    df, rep = tracked["ab"]
    poses = write_poses(df, root / "poses.parquet", report=rep)
    single = write_poses(*tracked["a"][:1], root / "single.parquet", report=tracked["a"][1])
    return poses, single, _onboard(root, sessions["ab"].times_ns)


def test_sync_needs_the_robot_of_a_multi_robot_table(
    tmp_path: Path, multi_poses: tuple[Path, Path, Path]
) -> None:
    poses, _, onboard = multi_poses
    which = r"2 robot\(s\) \(robot 7 \(scout\), robot 8\); pick .* robot=ID"
    with pytest.raises(InputError, match=which):
        sync_frames(onboard, poses, tmp_path / "ds")
    with pytest.raises(InputError, match=r"no poses of robot 9; its robots are robot 7"):
        sync_frames(onboard, poses, tmp_path / "ds", robot=9)
    code, _, err = run("sync", str(onboard), "--poses", str(poses), "-o", str(tmp_path / "ds"))
    assert code == 1 and err.startswith("error: ") and "--robot ID" in err and "robot 8" in err
    assert not (tmp_path / "ds").exists()
    with pytest.raises(ParameterError, match="robot must be"):
        SyncOptions(robot=-1)


def test_sync_robot_picks_its_poses(
    tmp_path: Path, sessions: dict[str, Rendered], multi_poses: tuple[Path, Path, Path]
) -> None:
    poses, _, onboard = multi_poses
    out = tmp_path / "ds8"
    code, _, err = run("sync", str(onboard), "--poses", str(poses), "--robot", "8", "-o", str(out))
    assert code == 0, err
    ds = read_dataset(out)
    f = ds.frames
    assert (f["robot"] == 8).all() and len(f) == len(list(onboard.iterdir()))
    # Labelled with robot 8's poses: within a millimetre of its truth (1 ms after a frame).
    truth = sessions["ab"].truth[8]
    idx = ((f["timestamp_ns"].to_numpy() - T0) // round(1e9 / FPS)).astype(int)
    err_mm = np.hypot(f["x"] - truth["x"].to_numpy()[idx], f["y"] - truth["y"].to_numpy()[idx])
    assert float(np.median(err_mm)) < 2.0
    card = json.loads((out / "dataset.json").read_text())
    step = card["provenance"][-1]
    assert step["step"] == "sync" and step["parameters"]["robot"] == 8
    assert card["extra"]["tracking"]["robot"] == 8
    assert card["extra"]["tracking"]["n_tracked"] == N_FRAMES
    assert "robot" in card["columns"]


def test_sync_robot_on_a_single_robot_table(
    tmp_path: Path, multi_poses: tuple[Path, Path, Path]
) -> None:
    _, single, onboard = multi_poses
    other = r"poses of robot 7 \(scout\) only, not of robot 8; pass robot=7"
    with pytest.raises(InputError, match=other):
        sync_frames(onboard, single, tmp_path / "x", robot=8)
    _, rep = sync_frames(onboard, single, tmp_path / "ok", robot=7)
    assert rep.n_labelled > 0
    # Without robot: the single-robot dataset of old, no robot column nor parameter.
    sync_frames(onboard, single, tmp_path / "plain")
    plain = read_dataset(tmp_path / "plain")
    assert "robot" not in plain.frames.columns
    assert "robot" not in plain.card.provenance[-1].parameters


# ----------------------------------------------------------------------------- report


def test_report_draws_each_robot(tmp_path: Path, multi_poses: tuple[Path, Path, Path]) -> None:
    from labeltools.merge import merge_datasets
    from labeltools.report.trajectory import robot_codes

    poses, _, onboard = multi_poses
    times = np.sort([int(p.stem) - 1_000_000 for p in onboard.iterdir()])
    for rid in (7, 8):
        # Each robot's own onboard camera: frames of their own (own stamps, own ids).
        frames = _onboard(tmp_path, times, lag_ms=rid)
        sync_frames(frames, poses, tmp_path / f"r{rid}", robot=rid, sequence=f"robot{rid}")
    merged = tmp_path / "merged"
    merge_datasets([tmp_path / "r7", tmp_path / "r8"], merged)
    ds = read_dataset(merged)
    codes, names = robot_codes(ds.frames, ds.card.extra)
    assert names == ["robot 7 (scout)", "robot 8"]
    assert codes is not None and sorted(set(codes.tolist())) == [0, 1]
    code, _, err = run("report", str(merged), "-o", str(tmp_path / "rep"))
    assert code == 0, err
    html = (tmp_path / "rep" / "index.html").read_text()
    assert (
        "Trajectories by robot" in html and (tmp_path / "rep" / "trajectories_robots.png").is_file()
    )
    # Each sequence's figure names its robot.
    assert "trajectory_00_robot7.png" in html


def test_cli_tracks_every_robot(tmp_path: Path, sessions: dict[str, Rendered]) -> None:
    s = sessions["ab"]
    out = tmp_path / "poses.parquet"
    args = ["aruco-track", str(s.frames), "--arena", str(s.arena_path)]
    code, stdout, err = run(*args, "--camera", str(s.camera_path), "-o", str(out))
    assert code == 0, err
    assert "2 robots:" in stdout and "Robot 7 (scout): 36 tracked" in stdout
    assert "Robot 8: 36 tracked" in stdout
    back = read_poses(out)
    assert sorted(set(back["robot"])) == [7, 8] and len(back) == 2 * N_FRAMES


def test_each_robot_has_its_own_height_check(tmp_path: Path, sessions: dict[str, Rendered]) -> None:
    s = sessions["ab"]
    arena = load_arena(s.arena_path)
    wrong = dataclasses.replace(arena.robots[1], height=140.0)  # truly 100 mm up
    two = dataclasses.replace(arena, robots=(arena.robot, wrong))
    save_arena(two, tmp_path / "arena.toml")
    df, rep = track_video(s.frames, tmp_path / "arena.toml", camera=s.camera_path, config=CFG)
    height = [w for w in rep.warnings if "apparent size" in w]
    assert len(height) == 1 and height[0].startswith("robot 8: the robot marker's apparent")
    measured = rep.robots[1].marker_height_measured
    assert abs(measured - 100.0) < 10.0 and abs(rep.robots[0].marker_height_measured - 150) < 10
    off = evaluate(df[df["robot"] == 8], s.truth[8])["pos_err_median"]
    cfg = TrackConfig(calib_frames=15, estimate_height=True)
    fixed, rep2 = track_video(s.frames, tmp_path / "arena.toml", camera=s.camera_path, config=cfg)
    good = evaluate(fixed[fixed["robot"] == 8], s.truth[8])["pos_err_median"]
    assert rep2.robots[1].marker_height == pytest.approx(measured, abs=1.0)
    assert good < 0.5 * off and not [w for w in rep2.warnings if "apparent size" in w]
    # Robot 7 is mapped at its own (measured) height, not robot 8's.
    assert abs(rep2.robots[0].marker_height - 150.0) < 10.0


def test_sync_many_picks_the_robot_of_every_session(
    tmp_path: Path, multi_poses: tuple[Path, Path, Path]
) -> None:
    from labeltools.onboard_many import SyncSession, sync_many

    poses, _, onboard = multi_poses
    sessions = [SyncSession(frames=onboard, poses=poses, sequence="s1")]
    with pytest.raises(InputError, match=r"robot=ID"):
        sync_many(sessions, tmp_path / "none")
    sync_many(sessions, tmp_path / "ds", options=SyncOptions(robot=8))
    ds = read_dataset(tmp_path / "ds")
    assert (ds.frames["robot"] == 8).all()
    assert ds.card.provenance[-1].parameters["robot"] == 8


def test_provenance_line_of_a_two_robot_run_counts_each_robot() -> None:
    from labeltools.provenance import tracking_line

    t = {
        "n_frames": 36, "n_tracked": 71, "n_interpolated": 0, "n_lost": 1, "source": "a/s.mp4",
        "robots": [
            {"id": 7, "n_tracked": 36, "n_lost": 0}, {"id": 8, "n_tracked": 35, "n_lost": 1}
        ],
    }  # fmt: skip
    line = tracking_line(t) or ""
    assert line.startswith("36 overhead frames, 2 robots in s.mp4: robot 7 tracked in 36 (100.0%)")
    assert "robot 8 tracked in 35 (97.2%, 1 lost)" in line and "71" not in line
