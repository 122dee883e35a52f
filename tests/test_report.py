"""The visual report: every figure drawn when its data exist, skipped with a reason otherwise."""

from __future__ import annotations

import base64
import json
import re
import shutil
import struct
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from labeltools.cli import cli
from labeltools.dataset import Card, Step, read_dataset, write_dataset
from labeltools.errors import (
    DependencyError,
    InputError,
    OutputError,
    OutputExistsError,
    ParameterError,
)
from labeltools.report import (
    PREDICTION_COLUMNS,
    ReportOptions,
    ReportResult,
    nearest_time_gap_ns,
    parse_arena,
    read_predictions,
    silhouette_curves,
    write_report,
)
from tests.factories.datasets import make_dataset
from tests.factories.trees import blank_png

REPO = Path(__file__).resolve().parents[1]
CHECK_SCRIPT = REPO / "scripts" / "check_report_chromium.sh"
CHROMIUM = Path("/usr/bin/chromium")
T0 = 1_700_000_000_000_000_000
ARENA = {
    "units": "mm",
    "width": 1500.0,
    "height": 1000.0,
    "anchors": [
        {"id": 0, "x": 60.0, "y": 60.0, "size": 70.0},
        {"id": 1, "x": 1440.0, "y": 60.0, "size": 70.0},
        {"id": 2, "x": 1440.0, "y": 940.0, "size": 70.0},
        {"id": 3, "x": 60.0, "y": 940.0, "size": 70.0},
    ],
}
ZONES = {
    "rooms": {
        "A": {"scores": {"2": 0.61, "3": 0.55, "4": 0.42}, "k": 2},
        "B": {"scores": {"2": 0.48, "3": 0.57, "4": 0.50}, "k": 3},
    }
}


# ----------------------------------------------------------------------------- factories


def report_frames(rng: np.random.Generator, n: int, *, sequences: int = 2) -> pd.DataFrame:
    """Frames over a 1500 x 1000 mm arena with rooms, zones, block splits and tracker columns."""
    parts = []
    per = n // sequences
    for s in range(sequences):
        k = np.arange(per)
        phase = rng.uniform(0, 2 * np.pi)
        x = 750 + 600 * np.sin(k / 97 + phase) + rng.normal(0, 5, per)
        y = 500 + 380 * np.sin(k / 61 + 2 * phase) + rng.normal(0, 5, per)
        yaw = np.arctan2(np.gradient(y), np.gradient(x))
        blocks = rng.choice(["train", "train", "train", "val", "test"], size=per // 50 + 1)
        room = np.where(x < 750, "A", "B")
        status = rng.choice(["ok", "ok", "ok", "interpolated", "lost"], per)
        parts.append(
            pd.DataFrame(
                {
                    "frame_id": [f"run{s}/{i:06d}" for i in k],
                    "sequence": f"run{s}",
                    "timestamp_ns": T0 + s * 10**12 + k.astype(np.int64) * 100_000_000,
                    "image_path": [f"images/run{s}/{i:06d}.png" for i in k],
                    "x": x,
                    "y": y,
                    "yaw": yaw,
                    "room": room,
                    "zone": np.where(y < 500, 0, 1).astype(np.int32),
                    "split": blocks[k // 50],
                    "pose_source": "aruco",
                    "pose_dt_ns": rng.integers(0, 16_000_000, per),
                    "status": status,
                    "reproj_err_px": rng.gamma(2.0, 0.4, per),
                    "marker_px": 40 + 5 * np.sin(k / 30) + rng.normal(0, 0.5, per),
                    "n_anchors": rng.integers(2, 5, per).astype(np.int64),
                }
            )
        )
    return pd.concat(parts, ignore_index=True)


def make_report_dataset(root: Path, *, n: int = 600, seed: int = 0, zones: Any = ZONES) -> Path:
    rng = np.random.default_rng(seed)
    frames = report_frames(rng, n)
    card = Card(
        name="arena-demo",
        units="mm",
        columns={
            "status": "tracker status",
            "reproj_err_px": "anchor reprojection error",
            "marker_px": "robot marker side in pixels",
            "n_anchors": "anchors used",
        },
        extra={"arena": ARENA},
    )
    card = card.with_step(Step("aruco-track", {"video": "overhead.mp4"}, summary={"lost": 3}))
    card = card.with_step(Step("split", {"by": "block", "test": 0.2}))
    write_dataset(frames, root, card=card)
    png = blank_png()
    for rel in frames["image_path"]:  # small real images, for the contact sheets
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(png)
    if zones is not None:
        (root / "zones.json").write_text(json.dumps(zones), encoding="utf-8")
    return root


def make_predictions(ds_root: Path, path: Path, *, seed: int = 1) -> Path:
    rng = np.random.default_rng(seed)
    f = read_dataset(ds_root).frames
    test = f[f["split"] == "test"]
    pd.DataFrame(
        {
            "frame_id": test["frame_id"].astype(str),
            "x": test["x"] + rng.normal(10, 20, len(test)),
            "y": test["y"] + rng.normal(0, 20, len(test)),
            "yaw": np.angle(np.exp(1j * (test["yaw"] + rng.normal(0, 0.2, len(test))))),
        }
    ).to_parquet(path)
    return path


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) of a PNG, checking its signature and IHDR chunk."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n", f"{path.name} is not a PNG"
    assert data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    assert data[-8:-4] == b"IEND"
    return int(w), int(h)


def referenced_urls(text: str) -> list[str]:
    return re.findall(r"""(?:src|href)\s*=\s*['"]([^'"]*)['"]""", text) + re.findall(
        r"url\(([^)]*)\)", text
    )


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def rich(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("report")
    ds = make_report_dataset(base / "final")
    raw = base / "raw"
    write_dataset(
        report_frames(np.random.default_rng(5), 1200),
        raw,
        card=Card(name="raw", units="mm"),
    )
    pred = make_predictions(ds, base / "pred.parquet")
    return {"base": base, "ds": ds, "raw": raw, "pred": pred}


@pytest.fixture(scope="module")
def full_report(rich: dict[str, Path]) -> ReportResult:
    return write_report(
        rich["ds"], rich["base"] / "report", compare=rich["raw"], predictions=rich["pred"]
    )


EXPECTED = {
    "contact_split.png",
    "contact_zone.png",
    "trajectories_all.png",
    "trajectory_00_run0.png",
    "trajectory_01_run1.png",
    "density.png",
    "splits_space.png",
    "splits_time.png",
    "leakage_time_gap.png",
    "rooms.png",
    "zones.png",
    "silhouette.png",
    "tracking_quality.png",
    "sync_pose_dt.png",
    "pred_arrows.png",
    "pred_error_hist.png",
    "pred_error_map.png",
}


# ----------------------------------------------------------------------------- tests


def test_full_report_has_every_figure_as_a_sensible_png(full_report: ReportResult) -> None:
    assert set(full_report.figures) == EXPECTED
    on_disk = {p.name for p in full_report.path.iterdir()}
    assert on_disk == EXPECTED | {"index.html", ".labeltools"}
    for name in EXPECTED:
        w, h = png_size(full_report.path / name)
        assert 400 <= w <= 2000 and 250 <= h <= 2000, (name, w, h)
        assert (full_report.path / name).stat().st_size > 5_000, name
    assert full_report.skipped == {}


def test_html_is_self_contained(full_report: ReportResult) -> None:
    text = full_report.index.read_text(encoding="utf-8")
    urls = referenced_urls(text)
    assert urls, "no images referenced"
    for url in urls:
        assert url.startswith(("data:image/png;base64,", "#")), url[:60]
    assert "http://" not in text and "https://" not in text
    assert "<script" not in text and "<link" not in text
    for name in full_report.figures:
        blob = base64.b64encode((full_report.path / name).read_bytes()).decode()
        assert blob in text, f"{name} not embedded"
    # the card header: counts, units, provenance steps
    assert "arena-demo" in text and "mm" in text
    assert "aruco-track" in text and "split" in text and "600" in text
    assert "Errors per room" in text and "<td>A</td>" in text and "<td>all</td>" in text


def test_minimal_dataset_skips_sections_and_says_why(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    r = write_report(ds, tmp_path / "rep")
    assert set(r.figures) == {
        "trajectory_00_run1.png",
        "contact_split.png",
        "density.png",
        "sync_pose_dt.png",
    }
    text = r.index.read_text(encoding="utf-8")
    reasons = " ".join(r.skipped.values())
    for expected in (
        "run `labeltools split` first",
        "split-rooms",
        "aruco-track",
        "--predictions",
        "--compare",
        "zones.json",
    ):
        assert expected in reasons, expected
    assert "run <code>labeltools split</code> first" in text
    assert "No arena outline in the card" in text


def test_same_inputs_same_bytes(
    tmp_path: Path, rich: dict[str, Path], full_report: ReportResult
) -> None:
    # Predictions in another row order must not change anything either.
    shuffled = pd.read_parquet(rich["pred"]).sample(frac=1.0, random_state=7)
    again = write_report(rich["ds"], tmp_path / "b", compare=rich["raw"], predictions=shuffled)
    assert again.figures == full_report.figures
    for name in (*full_report.figures, "index.html"):
        assert (full_report.path / name).read_bytes() == (again.path / name).read_bytes(), name
    assert b"Software" not in (full_report.path / "density.png").read_bytes()


def test_subsampling_is_reported(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds", n=20)
    r = write_report(ds, tmp_path / "rep", max_points=10)
    assert any("at most 10 of 20 frames" in n for n in r.notes)
    text = r.index.read_text(encoding="utf-8")
    assert "seeded random subsample" in text and "Scatter shows 10 of 20 frames" in text


def test_missing_matplotlib_names_the_extra(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    ds = make_dataset(tmp_path / "ds")
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(DependencyError, match=re.escape("pip install 'labeltools[report]'")):
        write_report(ds, tmp_path / "rep")
    assert not (tmp_path / "rep").exists()


def test_existing_output_needs_overwrite(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    out = tmp_path / "rep"
    out.mkdir()
    (out / "old.txt").write_text("x")
    with pytest.raises(OutputExistsError):
        write_report(ds, out)
    # --overwrite replaces only what labeltools wrote: a folder of the user's is kept.
    with pytest.raises(OutputError, match="not written by labeltools"):
        write_report(ds, out, overwrite=True)
    assert (out / "old.txt").read_text() == "x"
    (out / "old.txt").unlink()
    write_report(ds, out, overwrite=True)  # an empty folder may be replaced
    write_report(ds, out, overwrite=True)  # and so may a report
    assert (out / "index.html").is_file() and not (out / "old.txt").exists()


def test_bad_predictions_are_input_errors(tmp_path: Path, rich: dict[str, Path]) -> None:
    bad = tmp_path / "bad.parquet"
    pd.DataFrame({"frame_id": ["run0/000000"], "x": [1.0], "y": [2.0]}).to_parquet(bad)
    with pytest.raises(InputError, match="missing column.*yaw"):
        write_report(rich["ds"], tmp_path / "r1", predictions=bad)
    stranger = pd.DataFrame({"frame_id": ["nope"], "x": [1.0], "y": [2.0], "yaw": [0.0]})
    with pytest.raises(InputError, match="none of its 1 frame ids"):
        write_report(rich["ds"], tmp_path / "r2", predictions=stranger)
    with pytest.raises(InputError, match="does not exist"):
        write_report(rich["ds"], tmp_path / "r3", predictions=tmp_path / "missing.parquet")
    assert not any((tmp_path / n).exists() for n in ("r1", "r2", "r3"))


def test_unknown_zones_json_is_skipped_with_a_note(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds")
    (ds / "zones.json").write_text(json.dumps({"format": "something else"}), encoding="utf-8")
    r = write_report(ds, tmp_path / "rep")
    assert "silhouette.png" not in r.figures
    assert any("understands" in why for why in r.skipped.values())


def test_folds_only_dataset_shows_folds(tmp_path: Path) -> None:
    f = report_frames(np.random.default_rng(2), 300, sequences=1)
    f = f[["frame_id", "sequence", "timestamp_ns", "image_path", "x", "y", "yaw", "pose_source"]]
    f["fold"] = (np.arange(len(f)) // 40 % 4).astype(np.int16)
    write_dataset(f, tmp_path / "ds", card=Card(name="folds", units="mm"))
    r = write_report(tmp_path / "ds", tmp_path / "rep")
    assert {"splits_space.png", "splits_time.png", "leakage_time_gap.png"} <= set(r.figures)
    assert "fold 0" in r.index.read_text(encoding="utf-8")


def test_nearest_time_gap_matches_brute_force() -> None:
    rng = np.random.default_rng(3)
    n = 300
    seq = rng.integers(0, 4, n).astype(np.int64)
    t = rng.integers(0, 10**10, n).astype(np.int64)
    ref = rng.random(n) < 0.5
    ref[seq == 3] = False  # a sequence without reference frames
    query = ~ref
    got = nearest_time_gap_ns(seq, t, ref, query)
    want = []
    for i in np.flatnonzero(query):
        cand = t[ref & (seq == seq[i])]
        want.append(int(np.abs(cand - t[i]).min()) if cand.size else -1)
    assert got.tolist() == want


def test_arena_outline_is_read_tolerantly() -> None:
    a = parse_arena({"arena": {"units": "m", "extent": {"width": 1.5, "height": 1.0}}}, "mm")
    assert a.rect == (0.0, 0.0, 1500.0, 1000.0)
    b = parse_arena({"arena": {"anchor": [{"id": 4, "x": 1, "y": 2}, {"x": "?"}]}}, "m")
    assert b.anchors is not None and b.anchors.tolist() == [[1.0, 2.0]] and b.anchor_ids == ("4",)
    c = parse_arena({"arena": {"outline": [[0, 0], [1, 0], [1, 1]]}}, "m")
    assert c.polygon is not None and c.polygon.shape == (3, 2)
    for junk in ({}, {"arena": "arena.toml"}, {"arena": {"width": -1, "height": "x"}}):
        assert parse_arena(junk, "m").empty()


def test_silhouette_formats() -> None:
    assert silhouette_curves(ZONES) == {
        "A (k = 2)": ([2, 3, 4], [0.61, 0.55, 0.42], 2),
        "B (k = 3)": ([2, 3, 4], [0.48, 0.57, 0.50], 3),
    }
    listed = {"R": {"silhouette": [{"k": 3, "score": 0.2}, [2, 0.4]], "best_k": 2}}
    assert silhouette_curves(listed) == {"R (k = 2)": ([2, 3], [0.4, 0.2], 2)}
    # split-rooms' layout: null where a k was impossible, and how k was chosen
    doc = {"rooms": {"C": {"k": 2, "selected_by": "prefer-fewer", "scores": {"2": 0.5, "3": None}}}}
    assert silhouette_curves(doc) == {"C (k = 2), prefer-fewer": ([2], [0.5], 2)}
    junk: list[Any] = [[], {"rooms": []}, {"rooms": {"A": {"scores": "x"}}}, "text"]
    for doc_ in junk:
        assert silhouette_curves(doc_) is None


def test_reads_the_zones_json_that_split_rooms_writes(tmp_path: Path) -> None:
    zones = pytest.importorskip("labeltools.zones")
    f = report_frames(np.random.default_rng(4), 200, sequences=1)
    f = f[["frame_id", "sequence", "timestamp_ns", "x", "y", "yaw", "room", "pose_source"]]
    f = f.assign(image_path="/nonexistent/" + f["frame_id"] + ".png")  # absolute: not linked
    write_dataset(f, tmp_path / "ds", card=Card(name="rooms", units="mm"))
    zones.split_rooms(tmp_path / "ds", tmp_path / "zoned", k_range=(2, 3))
    r = write_report(tmp_path / "zoned", tmp_path / "rep")
    assert {"zones.png", "silhouette.png"} <= set(r.figures)
    assert not any("silhouette" in key for key in r.skipped)


def test_cli_report_end_to_end(tmp_path: Path) -> None:
    ds = make_dataset(tmp_path / "ds", n=40)
    other = make_dataset(tmp_path / "raw", n=60, seed=1)
    f = read_dataset(ds).frames
    pred = pd.DataFrame(
        {
            "frame_id": [*f["frame_id"].astype(str), "ghost"],
            "x": [*(f["x"] + 3.0), 0.0],
            "y": [*f["y"], 0.0],
            "yaw": [*f["yaw"], 0.0],
        }
    )
    pred.to_parquet(tmp_path / "pred.parquet")
    out = tmp_path / "rep"
    args = ["report", str(ds), "--compare", str(other), "--predictions"]
    args += [str(tmp_path / "pred.parquet"), "--max-points", "500", "-o", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    assert "index.html" in r.stdout and "7 figures" in r.stdout and "40 frames" in r.stdout
    assert "1 predictions name frames not in the dataset" in r.stdout
    assert "Skipped: " in r.stdout and "splits: no split or fold column" in r.stdout
    assert (out / "index.html").is_file() and (out / "pred_error_map.png").is_file()
    again = CliRunner().invoke(cli, args)
    assert again.exit_code == 1 and "already exists" in again.stderr
    missing = CliRunner().invoke(cli, ["report", str(tmp_path / "nope"), "-o", str(tmp_path / "x")])
    assert missing.exit_code == 1 and missing.stderr.startswith("error: ")
    bad = CliRunner().invoke(cli, [*args[:-1], str(tmp_path / "r2"), "--max-points", "5"])
    assert bad.exit_code == 2


def test_result_summary_and_json(full_report: ReportResult) -> None:
    text = full_report.summary()
    assert text.startswith(
        f"Wrote {full_report.index}: {len(EXPECTED)} figures from 600 frames of 'arena-demo'. "
    )
    assert "Skipped:" not in text and "Notes: predictions: " in text
    assert text.endswith("Open it in any browser; every image is embedded.")
    assert full_report.warnings == ()
    doc = json.loads(json.dumps(full_report.to_json()))
    assert doc["figures"] == list(full_report.figures) and doc["frames"] == 600
    assert doc["index"] == str(full_report.index) and doc["skipped"] == {}
    assert doc["options"] == {"max_points": 20000, "seed": 0}


def test_options_are_checked_before_anything_is_written(tmp_path: Path) -> None:
    assert ReportOptions() == ReportOptions(max_points=20000, seed=0)
    with pytest.raises(ParameterError, match="max_points must be positive, got 0"):
        ReportOptions(max_points=0)
    ds = make_dataset(tmp_path / "ds", n=5)
    with pytest.raises(ValueError, match="max_points must be positive"):
        write_report(ds, tmp_path / "rep", max_points=0)
    assert not (tmp_path / "rep").exists()


def test_read_predictions_checks_and_normalises(tmp_path: Path) -> None:
    df = pd.DataFrame({"frame_id": [3, 4], "x": [1, 2], "y": ["0.5", "x"], "yaw": [0.0, 1.0]})
    got, where = read_predictions(df)
    assert where == "predictions" and list(got.columns) == list(PREDICTION_COLUMNS)
    assert got["frame_id"].tolist() == ["3", "4"] and got["x"].dtype == np.float64
    assert got["y"].iloc[0] == 0.5 and np.isnan(got["y"].iloc[1])
    with pytest.raises(InputError, match="frame_id 'a' appears more than once"):
        read_predictions(df.assign(frame_id=["a", "a"]))
    (tmp_path / "p.parquet").write_text("not parquet")
    with pytest.raises(InputError, match="not a readable Parquet file"):
        read_predictions(tmp_path / "p.parquet")


def test_importing_the_package_does_not_load_the_drawing_stack() -> None:
    code = (
        "import sys\n"
        "from labeltools.report import N_SECTIONS, ReportOptions\n"
        "print([m for m in ('matplotlib', 'pandas', 'numpy', 'scipy') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


@pytest.mark.slow
def test_report_renders_in_headless_chromium(tmp_path: Path, full_report: ReportResult) -> None:
    if not CHROMIUM.exists() or shutil.which("bash") is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium)")
    shot = tmp_path / "shot.png"
    proc = subprocess.run(
        ["bash", str(CHECK_SCRIPT), str(full_report.path), str(shot)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert png_size(shot) == (1400, 3000)
    import cv2

    img = cv2.imread(str(shot))
    assert img is not None
    # Rendered figures, not a blank or error page: many distinct colours and real contrast.
    assert float(img.std()) > 20
    assert len(np.unique(img.reshape(-1, 3)[::97], axis=0)) > 200


def test_predictions_say_what_they_cover_and_nav_skips_empty_sections(
    full_report: ReportResult, tmp_path: Path
) -> None:
    text = full_report.index.read_text(encoding="utf-8")
    assert re.search(r"Predictions cover: test [\d,]+ of [\d,]+", text)
    minimal = write_report(make_dataset(tmp_path / "ds"), tmp_path / "rep")
    page = minimal.index.read_text(encoding="utf-8")
    nav = page.split("<nav>", 1)[1].split("</nav>", 1)[0]
    assert "href='#predictions'" not in nav and "Model predictions (skipped)" in nav
    assert "href='#trajectory'" in nav or "href='#" in nav


def test_counting_axes_tick_whole_numbers(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Few frames make matplotlib's default ticks fall at 0.5, 1.5, ...: counts must not.
    from labeltools.report import _figures

    ds = make_report_dataset(tmp_path / "ds", n=8)
    f = read_dataset(ds).frames
    pred = f[["frame_id", "x", "y", "yaw"]].assign(
        x=f["x"] + 5.0, frame_id=f["frame_id"].astype(str)
    )
    seen: dict[str, list[float]] = {}
    save = _figures.Context.save

    def spy(self: Any, fig: Any, name: str) -> str:
        for ax in fig.axes:
            label = ax.get_ylabel()
            if label in ("frames", "n_anchors"):
                lo, hi = sorted(ax.get_ylim())
                ticks = [t for t in ax.get_yticks() if lo <= t <= hi]
                seen[f"{name}:{label}"] = ticks
        return save(self, fig, name)

    monkeypatch.setattr(_figures.Context, "save", spy)
    write_report(ds, tmp_path / "rep", predictions=pred)
    assert {k.split(":")[0] for k in seen} >= {
        "sync_pose_dt.png", "pred_error_hist.png", "leakage_time_gap.png", "tracking_quality.png"
    }  # fmt: skip
    for key, ticks in seen.items():
        assert ticks and all(float(t).is_integer() for t in ticks), (key, ticks)
