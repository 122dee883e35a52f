"""``labeltools calibrate``: a known camera recovered from rendered board views.

Views are rendered by :mod:`tests.factories.charuco` through a known pinhole camera
with plumb_bob distortion, so every recovered number has a true value to compare with.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from labeltools.arena import load_camera
from labeltools.cli import COMMANDS
from labeltools.errors import InputError, OutputError, ParameterError
from labeltools.rig.calibrate import (
    BoardDetector,
    Scan,
    calibrate,
    calibrate_views,
    coverage_grid,
    coverage_image,
    parse_board,
    select_views,
)
from labeltools.rig.options import CalibrateOptions
from tests.factories.charuco import (
    BOARD_CHARUCO,
    BOARD_CHESS,
    corner_poses,
    known_camera,
    render_views,
    spread_poses,
    write_views,
)
from tests.factories.cli import run_cli


@pytest.fixture(autouse=True)
def _command(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(COMMANDS, "calibrate", "calibrate:calibrate")


@pytest.fixture(scope="module")
def charuco_views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """20 ChArUco views spread over the image of :func:`known_camera`, as PNG files."""
    cam = known_camera()
    images = render_views(cam, BOARD_CHARUCO, spread_poses(cam, n=20, seed=3), seed=3)
    return write_views(tmp_path_factory.mktemp("charuco") / "views", images)


@pytest.fixture(scope="module")
def corner_views(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 views that keep the board in the top-left quarter of the image."""
    cam = known_camera()
    images = render_views(cam, BOARD_CHARUCO, corner_poses(cam, n=8, seed=1), seed=1)
    return write_views(tmp_path_factory.mktemp("corner") / "views", images)


# ----------------------------------------------------------------------------- board specs


def test_parse_board_reads_both_kinds() -> None:
    b = parse_board("charuco:7x5:40:30:dict_5x5_100")
    assert (b.kind, b.cols, b.rows, b.square_mm, b.marker_mm) == ("charuco", 7, 5, 40.0, 30.0)
    assert b.dictionary == "DICT_5X5_100"
    assert b.text == "charuco:7x5:40:30:DICT_5X5_100"
    assert b.n_corners == 24
    assert parse_board(b.text) == b
    c = parse_board("chessboard:9x6:25")
    assert (c.kind, c.corner_grid, c.n_corners, c.size_mm) == (
        "chessboard",
        (9, 6),
        54,
        (250.0, 175.0),
    )
    # Corner ids and object points agree with OpenCV's own board.
    ours = b.object_points()
    theirs = np.asarray(b.cv2_board().getChessboardCorners(), dtype=np.float64)
    np.testing.assert_allclose(ours, theirs)


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ("aruco:7x5:40:30:DICT_5X5_100", "not a board spec"),
        ("charuco:7x5:40:DICT_5X5_100", "has 4 ':'-separated parts"),
        ("charuco:7by5:40:30:DICT_5X5_100", "is not COLSxROWS"),
        ("charuco:7x5:40:45:DICT_5X5_100", "must be smaller than the square"),
        ("charuco:7x5:-4:3:DICT_5X5_100", "not a positive number"),
        ("charuco:7x5:40:30:DICT_5X5_7", "unknown ArUco dictionary"),
        ("charuco:12x12:40:30:DICT_4X4_50", "has only 50"),
        ("chessboard:6x6:25", "different counts"),
        ("chessboard:9x6:nan", "not a positive number"),
    ],
)
def test_parse_board_refuses_with_the_fix(spec: str, words: str) -> None:
    with pytest.raises(ParameterError, match=words) as info:
        parse_board(spec)
    assert "\n" not in str(info.value)


# ----------------------------------------------------------------------------- recovery


def test_recovers_the_known_camera(charuco_views: Path, tmp_path: Path) -> None:
    truth = known_camera()
    out, report = calibrate(charuco_views, BOARD_CHARUCO, tmp_path / "camera.yaml")
    cal = report.calibration
    k, d = cal.camera.camera_matrix, cal.camera.dist_coeffs
    kt, dt = truth.camera_matrix, truth.dist_coeffs
    assert abs(k[0, 0] / kt[0, 0] - 1) < 0.005
    assert abs(k[1, 1] / kt[1, 1] - 1) < 0.005
    assert abs(k[0, 2] - kt[0, 2]) < 2.0
    assert abs(k[1, 2] - kt[1, 2]) < 2.0
    assert abs(d[0] - dt[0]) < 0.02
    assert cal.rms < 0.3
    assert len(cal.per_view_rms) == 20 and np.all(cal.per_view_rms < 0.3)
    assert report.warnings == ()
    assert cal.coverage_fraction >= 0.8
    # The file is what aruco-track --camera reads, with the extras alongside.
    cam = load_camera(out)
    np.testing.assert_allclose(cam.camera_matrix, k)
    np.testing.assert_allclose(cam.dist_coeffs, d)
    assert (cam.image_width, cam.image_height) == (800, 600)
    fs = cv2.FileStorage(str(out), cv2.FILE_STORAGE_READ)
    assert fs.getNode("board").string() == BOARD_CHARUCO
    assert fs.getNode("distortion_model").string() == "plumb_bob"
    assert fs.getNode("rms").real() == pytest.approx(cal.rms)
    assert fs.getNode("per_view_rms").mat().shape == (20, 1)
    assert fs.getNode("coverage_grid").mat().shape == (6, 8)
    fs.release()
    assert "RMS" in report.summary() and "#" in report.coverage_map()
    assert report.to_json()["board"] == BOARD_CHARUCO


def test_fix_k3_holds_k3_at_zero(charuco_views: Path) -> None:
    spec = parse_board(BOARD_CHARUCO)
    detect = BoardDetector(spec)
    images = sorted(charuco_views.glob("*.png"))[:10]
    views = [
        d
        for d in (
            detect(np.asarray(cv2.imread(str(p), cv2.IMREAD_GRAYSCALE), np.uint8)) for p in images
        )
        if d
    ]
    cal = calibrate_views(views, (800, 600), spec, fix_k3=True)
    assert cal.camera.dist_coeffs[4] == 0.0
    assert cal.fix_k3
    picture = coverage_image(cal, views)
    assert picture.shape == (480, 640, 3)


def test_views_in_one_corner_are_refused_or_warned(corner_views: Path, tmp_path: Path) -> None:
    out = tmp_path / "camera.yaml"
    with pytest.raises(InputError, match=r"cells \(\d+%, only top.* left\).*force=True"):
        calibrate(corner_views, BOARD_CHARUCO, out)
    assert not out.exists()
    assert list(tmp_path.iterdir()) == []
    out, report = calibrate(corner_views, BOARD_CHARUCO, out, force=True)
    assert load_camera(out).image_width == 800
    assert any("min_coverage=0.4" in w for w in report.warnings)
    assert report.calibration.coverage_fraction < 0.25


@pytest.mark.parametrize(
    ("fields", "words"),
    [
        ({"min_coverage": 1.5}, "min_coverage=1.5 must be a fraction from 0 to 1"),
        ({"max_rms": float("nan")}, "max_rms=nan must be a positive number of pixels"),
        ({"max_rms": 0.0}, "max_rms=0.0 must be a positive number of pixels"),
        ({"max_views": 3}, "max_views=3 must be at least 4"),
    ],
)
def test_options_are_checked_before_anything_is_read(
    fields: dict[str, float], words: str, tmp_path: Path
) -> None:
    with pytest.raises(ParameterError, match=words):
        CalibrateOptions(**fields)  # type: ignore[arg-type]
    # The same check, given as single keywords, runs before the source is looked at.
    with pytest.raises(ParameterError, match=words):
        calibrate(tmp_path / "no such folder", BOARD_CHARUCO, tmp_path / "c.yaml", **fields)  # type: ignore[arg-type]
    assert list(tmp_path.iterdir()) == []


def test_options_record_and_single_keywords_agree(corner_views: Path, tmp_path: Path) -> None:
    by_record = calibrate(
        corner_views, BOARD_CHARUCO, tmp_path / "a.yaml", options=CalibrateOptions(force=True)
    )[1]
    base = CalibrateOptions(force=True, max_views=10)
    by_override = calibrate(
        corner_views, BOARD_CHARUCO, tmp_path / "b.yaml", options=base, max_views=40
    )[1]
    assert by_record.views == by_override.views
    assert by_record.warnings == by_override.warnings
    with pytest.raises(TypeError, match="max_view"):
        calibrate(corner_views, BOARD_CHARUCO, tmp_path / "c.yaml", max_view=10)  # type: ignore[call-arg]
    assert not (tmp_path / "c.yaml").exists()


def test_chessboard_path() -> None:
    cam = known_camera()
    images = render_views(cam, BOARD_CHESS, spread_poses(cam, n=10, seed=2, board=BOARD_CHESS))
    spec = parse_board(BOARD_CHESS)
    detect = BoardDetector(spec)
    views = [d for d in map(detect, images) if d is not None]
    assert len(views) == 10 and all(len(v) == 54 for v in views)
    cal = calibrate_views(views, (800, 600), spec)
    k = cal.camera.camera_matrix
    assert abs(k[0, 0] / 620.0 - 1) < 0.01
    assert abs(k[0, 2] - 405.0) < 3 and abs(k[1, 2] - 296.0) < 3
    assert abs(cal.camera.dist_coeffs[0] + 0.21) < 0.03
    assert cal.rms < 0.3


# ----------------------------------------------------------------------------- selection


def _scan(n: int, rng: np.random.Generator) -> Scan:
    spec = parse_board(BOARD_CHARUCO)
    obj = spec.object_points()
    from labeltools.rig.calibrate import Detection

    dets: list[Detection | None] = []
    for i in range(n):
        if i % 7 == 3:
            dets.append(None)  # the board not found
            continue
        shift = rng.uniform([50, 50], [500, 350])
        uv = obj[:, :2] * rng.uniform(0.8, 1.2) + shift
        dets.append(Detection(np.arange(24, dtype=np.int64), uv, obj))
    sharp = rng.uniform(80.0, 120.0, n)
    sharp[::5] = 5.0  # motion blur
    return Scan(tuple(f"frame {i}" for i in range(n)), tuple(dets), sharp, (800, 600), n)


def test_select_views_is_capped_sharp_and_deterministic() -> None:
    scan = _scan(120, np.random.default_rng(0))
    chosen = select_views(scan, parse_board(BOARD_CHARUCO), max_views=20)
    assert len(chosen) == 20 and np.all(np.diff(chosen) > 0)
    assert all(scan.detections[i] is not None for i in chosen)
    assert all(scan.sharpness[i] > 50 for i in chosen)  # no blurred frame
    again = select_views(scan, parse_board(BOARD_CHARUCO), max_views=20)
    np.testing.assert_array_equal(chosen, again)
    # Diverse: the chosen views' board centres spread wider than a run of neighbours.
    centres = np.array([scan.detections[i].image_points.mean(axis=0) for i in chosen])
    assert np.ptp(centres[:, 0]) > 300 and np.ptp(centres[:, 1]) > 200
    # Few views: all those with the board.
    few = _scan(10, np.random.default_rng(1))
    assert len(select_views(few, parse_board(BOARD_CHARUCO), max_views=20)) == 9


def test_coverage_grid_cells() -> None:
    grid = coverage_grid([np.array([[0.0, 0.0], [799.0, 599.0], [420.0, 310.0]])], (800, 600))
    assert grid.shape == (6, 8)
    assert grid[0, 0] and grid[5, 7] and grid[3, 4] and grid.sum() == 3


# ----------------------------------------------------------------------------- CLI


def test_cli_writes_a_camera_file_aruco_track_reads(charuco_views: Path, tmp_path: Path) -> None:
    out = tmp_path / "cam" / "camera.yaml"
    code, stdout, stderr = run_cli(
        "calibrate", str(charuco_views), "--board", BOARD_CHARUCO, "-o", str(out)
    )
    assert code == 0, stderr
    assert "Calibrated 800x600 from 20 views" in stdout and f"Wrote {out}." in stdout
    assert load_camera(out).camera_matrix[0, 0] == pytest.approx(620.0, rel=0.005)
    # Again: refused without --overwrite; replaced with it.
    code, _, stderr = run_cli(
        "calibrate", str(charuco_views), "--board", BOARD_CHARUCO, "-o", str(out)
    )
    assert code == 1 and stderr.startswith("error:") and "--overwrite" in stderr
    code, _, stderr = run_cli(
        "calibrate", str(charuco_views), "--board", BOARD_CHARUCO, "-o", str(out), "--overwrite"
    )
    assert code == 0, stderr
    assert sorted(p.name for p in out.parent.iterdir()) == ["camera.yaml"]


def test_cli_refuses_the_corner_set_then_forces(corner_views: Path, tmp_path: Path) -> None:
    out = tmp_path / "camera.yaml"
    args = ["calibrate", str(corner_views), "--board", BOARD_CHARUCO, "-o", str(out)]
    code, _, stderr = run_cli(*args)
    assert code == 1 and len(stderr.strip().splitlines()) == 1
    assert stderr.startswith("error: the board's corners were seen in") and "--force" in stderr
    assert not out.exists()
    code, stdout, stderr = run_cli(*args, "--force")
    assert code == 0 and "warning:" in stderr and "--min-coverage 0.4" in stderr
    assert out.exists()


def _one_error(code: int, stderr: str, status: int = 1) -> None:
    assert code == status, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr


def test_cli_errors_are_one_line_and_write_nothing(charuco_views: Path, tmp_path: Path) -> None:
    out = tmp_path / "out" / "camera.yaml"

    code, _, err = run_cli(
        "calibrate", str(tmp_path / "nope"), "--board", BOARD_CHARUCO, "-o", str(out)
    )
    _one_error(code, err)
    assert "nope does not exist" in err
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "a.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\0" * 20)
    code, _, err = run_cli("calibrate", str(broken), "--board", BOARD_CHARUCO, "-o", str(out))
    _one_error(code, err)
    assert "a.png" in err and "remove or replace it" in err
    code, _, err = run_cli(
        "calibrate", str(charuco_views), "--board", "charuco:7x5:40", "-o", str(out)
    )
    _one_error(code, err)
    assert "--board 'charuco:7x5:40'" in err or "charuco:7x5:40" in err
    code, _, err = run_cli(
        "calibrate", str(charuco_views), "--board", BOARD_CHARUCO, "-o", str(tmp_path / "c.txt")
    )
    _one_error(code, err)
    assert ".yaml" in err
    code, _, err = run_cli(
        "calibrate",
        str(charuco_views),
        "--board",
        BOARD_CHARUCO,
        "-o",
        str(out),
        "--min-coverage",
        "2",
    )
    _one_error(code, err, status=2)
    # The output never goes into the input folder, nor replaces a file that is not ours.
    code, _, err = run_cli(
        "calibrate",
        str(charuco_views),
        "--board",
        BOARD_CHARUCO,
        "-o",
        str(charuco_views / "c.yaml"),
    )
    _one_error(code, err)
    assert "inside the input folder" in err
    other = tmp_path / "other.yaml"
    other.write_text("%YAML:1.0\n---\nsomething: 1\n", encoding="utf-8")
    code, _, err = run_cli(
        "calibrate",
        str(charuco_views),
        "--board",
        "chessboard:9x6:25",
        "-o",
        str(other),
        "--overwrite",
    )
    _one_error(code, err)
    assert "is not a labeltools camera file" in err
    assert other.read_text(encoding="utf-8") == "%YAML:1.0\n---\nsomething: 1\n"
    assert not out.exists() and not out.parent.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["broken", "other.yaml"]


def test_cli_reads_a_video(tmp_path: Path) -> None:
    cam = known_camera()
    images = render_views(cam, BOARD_CHARUCO, spread_poses(cam, n=10, seed=5), seed=5)
    video = tmp_path / "board.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter.fourcc(*"MJPG"), 10.0, (800, 600))
    for img in images:
        for _ in range(2):  # held still for a moment: near-duplicate frames
            writer.write(cv2.cvtColor(img, cv2.COLOR_GRAY2BGR))
    writer.release()
    out = tmp_path / "camera.json"
    code, stdout, stderr = run_cli(
        "calibrate", str(video), "--board", BOARD_CHARUCO, "-o", str(out), "--max-views", "10"
    )
    assert code == 0, stderr
    assert "from 10 views" in stdout and "20 of 20 frames" in stdout
    cam_read = load_camera(out)
    assert cam_read.camera_matrix[0, 0] == pytest.approx(620.0, rel=0.01)


def test_overwrite_replaces_only_our_camera_file(charuco_views: Path, tmp_path: Path) -> None:
    target = tmp_path / "camera.yaml"
    target.mkdir()
    with pytest.raises(OutputError, match="is a folder"):
        calibrate(charuco_views, BOARD_CHARUCO, target, overwrite=True)


def test_high_rms_and_outlier_views_are_warned() -> None:
    from labeltools.rig.calibrate import Calibration, check_calibration

    errors = np.array([0.1, 0.12, 0.09, 0.11, 1.4, 0.1])
    cal = Calibration(
        camera=known_camera(),
        rms=0.62,
        per_view_rms=errors,
        coverage=np.ones((6, 8), dtype=np.bool_),
        board=parse_board(BOARD_CHARUCO),
        n_corners=144,
    )
    names = [f"v{i}.png" for i in range(6)]
    warnings = check_calibration(cal, names, max_rms=0.5)
    assert len(warnings) == 2
    assert "RMS 0.62 px is above max_rms=0.5" in warnings[0]
    assert "v4.png (1.40 px)" in warnings[1] and "v0.png" not in warnings[1]
    assert check_calibration(cal, names, max_rms=1.0)[0].startswith("1 view(s)")


# ----------------------------------------------------------------------------- printing


def _raster(
    groups: tuple[object, ...], kind: str, w_mm: float, h_mm: float, ppm: int
) -> np.ndarray:
    img = np.full((round(h_mm * ppm), round(w_mm * ppm)), 255, dtype=np.uint8)
    for g in groups:
        if getattr(g, "kind", None) != kind:
            continue
        for b in g.boxes:  # type: ignore[attr-defined]
            x0, y0 = round(b.x * ppm), round(b.y * ppm)
            x1, y1 = round((b.x + b.w) * ppm), round((b.y + b.h) * ppm)
            img[y0:y1, x0:x1] = 0
    return img


@pytest.mark.parametrize("spec", ["charuco:5x7:30:22:DICT_4X4_50", "chessboard:7x10:20"])
def test_board_sheet_prints_the_board_at_exact_size(spec: str, tmp_path: Path) -> None:
    from labeltools.rig.calibrate import board_sheet, write_board_sheet

    sheet = board_sheet(spec)
    assert (sheet.width_mm, sheet.height_mm) == (210.0, 297.0)
    ppm = 5
    img = _raster(sheet.groups, "board", sheet.width_mm, sheet.height_mm, ppm)
    board = parse_board(spec)
    found = BoardDetector(board)(img)
    assert found is not None and len(found) == board.n_corners
    # Detected corners sit at origin + object points (mm), whatever the pixel convention.
    # (A chessboard's corners may come numbered from the opposite corner: match by place.)
    want = (np.array(sheet.origin_mm) + board.object_points()[:, :2]) * ppm - 0.5
    gaps = np.linalg.norm(found.image_points[:, None, :] - want[None, :, :], axis=2)
    assert gaps.min(axis=1).max() < 0.3 and len(set(gaps.argmin(axis=1))) == len(want)
    out, report = write_board_sheet(spec, tmp_path / "board")
    assert sorted(p.name for p in out.iterdir()) == [".labeltools", "board.pdf", "board.svg"]
    assert (out / "board.pdf").read_bytes().startswith(b"%PDF-1.6")
    assert "actual size" in report.summary()


def test_board_sheet_refuses_a_board_too_large() -> None:
    from labeltools.rig.calibrate import board_sheet

    with pytest.raises(ParameterError, match="does not fit on one A4 page.*at most 3\\d mm"):
        board_sheet(BOARD_CHARUCO)
    assert board_sheet("charuco:7x5:30:22:DICT_5X5_100").width_mm == 297.0  # landscape


@pytest.mark.parametrize("spec", [BOARD_CHARUCO, "chessboard:9x6:25"])
def test_board_image_is_detected_whole(spec: str) -> None:
    from labeltools.rig.calibrate import board_image

    board = parse_board(spec)
    found = BoardDetector(board)(board_image(board, px_per_mm=3.0))
    assert found is not None and len(found) == board.n_corners


@pytest.mark.parametrize("suffix", [".xml", ".json", ".yml"])
def test_camera_file_formats_read_back(suffix: str, tmp_path: Path) -> None:
    from labeltools.rig.calibrate import Calibration, camera_file_text, write_camera_file

    cal = Calibration(
        camera=known_camera(),
        rms=0.1,
        per_view_rms=np.full(5, 0.1),
        coverage=np.ones((6, 8), dtype=np.bool_),
        board=parse_board(BOARD_CHARUCO),
        n_corners=120,
    )
    out = write_camera_file(camera_file_text(cal, suffix=suffix), tmp_path / f"cam{suffix}")
    cam = load_camera(out)
    np.testing.assert_allclose(cam.camera_matrix, known_camera().camera_matrix)
    np.testing.assert_allclose(cam.dist_coeffs, known_camera().dist_coeffs)
    # Ours, so --overwrite may replace it; a foreign camera file it may not.
    write_camera_file(camera_file_text(cal, suffix=suffix), out, overwrite=True)
    foreign = tmp_path / f"foreign{suffix}"
    from labeltools.arena import save_camera

    save_camera(known_camera(), foreign)
    with pytest.raises(OutputError, match="is not a labeltools camera file"):
        write_camera_file(camera_file_text(cal, suffix=suffix), foreign, overwrite=True)


def test_cli_markers_board_prints_the_board_and_needs_one_source(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from labeltools.cli import cli

    out = tmp_path / "board"
    r = CliRunner().invoke(
        cli, ["markers", "--board", "charuco:5x7:30:22:DICT_4X4_50", "-o", str(out)]
    )
    assert r.exit_code == 0, r.output
    assert (out / "board.pdf").read_bytes().startswith(b"%PDF") and (out / "board.svg").is_file()
    r = CliRunner().invoke(cli, ["markers", "-o", str(tmp_path / "none")])
    assert r.exit_code == 2 and "ARENA" in r.output and "--board" in r.output
    assert not (tmp_path / "none").exists()
