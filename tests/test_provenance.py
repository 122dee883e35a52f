"""Readable provenance: one line per step, parameters as k=v, in `info` and the report."""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from labeltools.card import Step, read_card
from labeltools.dataset import Card, read_dataset, write_dataset
from labeltools.info import dataset_summary, format_summary
from labeltools.provenance import (
    fingerprint_short,
    inputs_text,
    parameters_text,
    step_line,
    tracking_line,
    value_text,
)
from labeltools.splits import SplitReport, split_dataset
from labeltools.thinning import ThinReport, thin_dataset
from tests.factories.cli import run_cli as run
from tests.factories.datasets import make_dataset, make_frames
from tests.factories.sessions import make_poses
from tests.factories.trees import (
    blank_png,
    cambridge_line,
    make_cambridge_scene,
    make_cold_listing,
    make_cold_sequence,
)


def _last(root: Path) -> Step:
    return read_card(root / "dataset.json").provenance[-1]


@dataclass(frozen=True)
class Pipeline:
    """factory -> thin -> split (and -> split into folds), with each step's report."""

    thinned: Path
    thin: ThinReport
    final: Path
    split: SplitReport
    folds: Path
    fold: SplitReport


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory: pytest.TempPathFactory) -> Pipeline:
    base = tmp_path_factory.mktemp("prov")
    raw = make_dataset(base / "raw", n=200, seed=3)
    thinned, thin = thin_dataset(raw, base / "thinned", threshold=2, cell=40.0, yaw_bins=1)
    final, split = split_dataset(thinned, base / "final", test=0.2, val=0.2, block_s=1.0)
    folds, fold = split_dataset(thinned, base / "folds", folds=3, block_s=1.0)
    return Pipeline(thinned, thin, final, split, folds, fold)


# ----------------------------------------------------------------------------- lines


def test_thin_line_has_the_counts_of_its_report(pipeline: Pipeline) -> None:
    rep = pipeline.thin
    assert rep.capped_removed > 0
    line = step_line(_last(pipeline.thinned))
    assert line.startswith(f"{rep.frames_before} → {rep.frames_after} frames")
    assert f"{rep.capped_removed} capped in {rep.cells_capped} of {rep.cells_occupied} cells" in (
        line
    )
    assert "non-finite" not in line  # nothing of the kind was dropped


def test_split_line_names_the_three_parts(pipeline: Pipeline) -> None:
    rep = pipeline.split
    line = step_line(_last(pipeline.final))
    assert line.startswith(f"{rep.frames_in} → {rep.frames_out} frames: ")
    for part in ("train", "val", "test"):
        assert f"{part} {rep.counts[part]} (" in line
    assert "to the nearest training frame" in line


def test_folds_line_names_every_fold(pipeline: Pipeline) -> None:
    rep = pipeline.fold
    line = step_line(_last(pipeline.folds))
    for name in ("0", "1", "2"):
        assert f"fold {name}: {rep.counts[name]} (" in line
    assert "nearest other fold" in line


def test_parameters_are_k_equals_v_with_none_and_defaults(tmp_path: Path) -> None:
    raw = make_dataset(tmp_path / "raw", n=40)
    out, _ = split_dataset(raw, tmp_path / "s", test=0.25, val=0.25)  # default block_s
    text = parameters_text(_last(out))
    assert text.startswith("test=0.25, val=0.25, by=block, block_s=")
    assert re.search(r"block_s=[0-9.e+-]+ \(default\)", text), text
    assert "stratify=None" in text and "{" not in text
    assert parameters_text(Step("x", {})) == "none recorded"


def test_sync_line(tmp_path: Path) -> None:
    from labeltools.onboard import sync_frames

    poses = make_poses(n=90)
    poses.attrs["units"] = "mm"
    t = poses["timestamp_ns"].to_numpy()
    onboard = tmp_path / "onboard"
    onboard.mkdir()
    # Ten frames inside the poses' time span, two before it (never labelled).
    stamps = [int(t[0]) - 500_000_000, int(t[0]) - 400_000_000]
    stamps += [int(s) for s in np.linspace(t[5], t[-5], 10).astype(np.int64)]
    for s in stamps:
        (onboard / f"{s}.png").write_bytes(blank_png())
    out, rep = sync_frames(onboard, poses, tmp_path / "ds")
    assert rep.n_labelled == 10
    line = step_line(_last(out))
    assert line.startswith("12 frames in, 10 labelled, 2 dropped (2 before the first pose)")
    assert "from 90 poses" in line


def test_import_lines(tmp_path: Path) -> None:
    from labeltools.importers import import_cambridge, import_cold

    rng = np.random.default_rng(4)
    listing = make_cold_listing(rng, 25)
    missing = listing[3].split()[0]
    names = [ln.split()[0] for ln in listing if ln.split()[0] != missing]
    d = make_cold_sequence(tmp_path / "tree", listing, images=names)
    line = step_line(_last(import_cold(d, tmp_path / "cold")))
    assert line.startswith("25 frames imported from 1 sequence")
    assert "1 images missing" in line and "record line" not in line

    lines = [
        cambridge_line(f"seq{1 + i % 2}/frame{i:05d}.png", rng.normal(size=3), [1, 0, 0, 0])
        for i in range(12)
    ]
    scene = make_cambridge_scene(tmp_path, train=lines[:8], test=lines[8:])
    line = step_line(_last(import_cambridge(scene, tmp_path / "cam")))
    assert line.startswith("12 frames imported from 2 sequences (train 8, test 4)")


def test_bag_extract_line(tmp_path: Path) -> None:
    from labeltools.bags import extract
    from tests.factories.bags import make_bag

    sb = make_bag(tmp_path / "in", n_images=12)
    rep = extract([sb.path], tmp_path / "ds", image_topic=sb.image_topic, pose_topic=sb.pose_topic)
    line = step_line(_last(tmp_path / "ds"))
    images = sum(s.images for s in rep.sequences)
    assert line.startswith(f"{rep.frames} frames from 1 recording ({images} images, ")


def test_tracking_and_split_rooms_lines() -> None:
    tracking = {"source": "/data/s1/overhead.mp4", "n_frames": 300, "n_tracked": 297}
    tracking |= {"focal_px": 1115.13, "focal_estimated": True, "median_reproj_err_px": 0.041}
    text = tracking_line(tracking)
    assert text == (
        "297 of 300 overhead frames tracked (99.0%) in overhead.mp4; marker reprojection "
        "median 0.04 px; focal 1115.1 px (estimated)"
    )
    rooms = {"A": {"frames": 40, "k": 3, "selected_by": "silhouette"}, "B": {}}
    zones = {"rooms": rooms, "unselected_rooms": ["C"]}
    assert step_line(Step("split-rooms", {}, summary=zones)) == (
        "room A: 40 frames in 3 zones (by silhouette); room B: ? frames in ? zones; not split: [C]"
    )


# ----------------------------------------------------------------------------- old cards


@pytest.mark.parametrize(
    ("step", "expect"),
    [
        (Step("thin", {"threshold": 3}, summary={"frames_after": 5}), "frames_after=5"),
        (Step("sync", {}, summary={"n_frames": "many", "dropped": [1]}), "n_frames=many"),
        (Step("split", {"by": "block"}, summary={"counts": "?"}), "counts=?"),
        (Step("split", {"test": 0.2}), "no summary recorded"),
        (Step("aruco-track", {"video": "overhead.mp4"}, summary={"lost": 3}), "lost=3"),
        (Step("import cold", {}, summary={"frames": None, "counts": {"a": 1}}), "counts=(a=1)"),
        (Step("bag-extract", {}, summary={"frames": 3, "sequences": None}), "frames=3"),
        (Step("split-rooms", {}, summary={"rooms": {"A": "x"}}), "room A: ? frames in ? zones"),
        (Step("factory", {"seed": 0}, summary={"n": 7, "ok": True, "w": ["a"]}), "n=7, ok=True"),
    ],
)
def test_summaries_missing_keys_render_without_error(step: Step, expect: str) -> None:
    line = step_line(step)
    assert expect in line and "{" not in line
    parameters_text(step)
    inputs_text(step)


def test_old_style_card_in_info(tmp_path: Path) -> None:
    frames = make_frames(np.random.default_rng(0), 6)
    card = Card(name="old", units="mm").with_step(
        Step("thin", {"threshold": 3, "cell": None}, version="0.0.1", summary={"removed": 2})
    )
    write_dataset(frames, tmp_path / "ds", card=card)
    text = format_summary(dataset_summary(read_dataset(tmp_path / "ds")))
    assert "    1. thin (0.0.1): removed=2" in text
    assert parameters_text(card.provenance[0]) == "threshold=3, cell=None"


def test_values_are_shortened() -> None:
    assert value_text("/very/long/path/to/some/session/onboard") == ".../session/onboard"
    assert value_text([1, 2, 3, 4, 5, 6]) == "[1, 2, 3, 4, ... (6)]"
    assert value_text({"a": 1, "b": [2]}) == "(a=1, b=[2])"
    assert value_text(0.1 + 0.2) == "0.3" and value_text(None) == "None"
    assert len(value_text("x" * 100)) == 40
    assert fingerprint_short("listing-sha256:" + "ab" * 32) == "listing-sha256:abababab"
    step = Step("s", {}, inputs={"/a/b/c/d/e/f/g/poses.parquet": "sha256:" + "0" * 64})
    assert inputs_text(step) == ".../g/poses.parquet sha256:00000000"


# ----------------------------------------------------------------------------- info, report


def test_info_prints_a_line_per_step(pipeline: Pipeline) -> None:
    rep = pipeline.thin
    code, out, err = run("info", str(pipeline.final))
    assert code == 0, err
    block = out[out.index("  provenance:") :].splitlines()
    assert block[1] == "    1. factory (0.1.0): no summary recorded"
    assert block[2].startswith(f"    2. thin (0.1.0): {rep.frames_before} → {rep.frames_after}")
    assert block[3].startswith("    3. split (0.1.0): ")
    code, out, _ = run("info", "--json", str(pipeline.final))
    prov = json.loads(out)["provenance"]
    assert [p["step"] for p in prov] == ["factory", "thin", "split"]
    assert prov[1]["line"] == step_line(_last(pipeline.thinned))
    assert prov[1]["parameters"]["threshold"] == 2


def test_report_provenance_is_readable(pipeline: Pipeline, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    from labeltools.report import write_report

    # The thinned dataset: fewer figures to draw than the split one, the same table.
    text = write_report(pipeline.thinned, tmp_path / "rep").index.read_text(encoding="utf-8")
    start = text.index("<h3>Provenance</h3>")
    section = text[start : text.index("</div>", start)]
    head = "<th>step</th><th>what it did</th><th>parameters</th><th>inputs</th><th>version</th>"
    assert head in section
    thin = _last(pipeline.thinned)
    assert f"<td>{step_line(thin)}</td>" in section
    assert "<td>threshold=2, cell=40, yaw_bins=1, by_sequence=False, seed=None</td>" in section
    assert re.search(r"<td>dataset sha256:[0-9a-f]{8}</td>", section)
    factory = "<td>factory</td><td>no summary recorded</td><td>seed=3, n=200</td><td>none recorded"
    assert factory in section
    assert "{" not in section and "&quot;" not in section
