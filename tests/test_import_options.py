"""The importers' options records, their report protocol, and what the CLI shows of them."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from labeltools._typing import StepReport
from labeltools.cli import cli
from labeltools.errors import ParameterError
from labeltools.importers import (
    CambridgeOptions,
    ColdOptions,
    ImportReport,
    SevenScenesOptions,
    WriteOptions,
    import_7scenes,
    import_cambridge,
    import_cold,
    parse_7scenes,
    parse_cambridge,
    parse_cold,
)
from tests.factories.trees import (
    cambridge_line,
    make_7scenes_scene,
    make_cambridge_scene,
    make_cold_listing,
    make_cold_sequence,
)

OPTIONS: list[tuple[type[Any], Callable[..., Any], Callable[..., Any]]] = [
    (ColdOptions, parse_cold, import_cold),
    (CambridgeOptions, parse_cambridge, import_cambridge),
    (SevenScenesOptions, parse_7scenes, import_7scenes),
]


@pytest.mark.parametrize(("options", "parse", "write"), OPTIONS)
def test_the_keywords_are_the_options_fields(
    options: type[Any], parse: Callable[..., Any], write: Callable[..., Any], tmp_path: Path
) -> None:
    fields = {f.name for f in dataclasses.fields(options)}
    writes = {f.name for f in dataclasses.fields(WriteOptions)}
    # odometry is an option of import_cold only; the write keywords are the import's.
    for fn, args, takes in (
        (parse, (tmp_path,), fields - {"odometry"}),
        (write, (tmp_path, tmp_path / "out"), fields | writes),
    ):
        with pytest.raises(TypeError) as refused:
            fn(*args, bogus=1)  # refused before anything is read
        assert str(refused.value) == (
            f"{fn.__name__}() got an unexpected keyword argument 'bogus'; "
            f"it takes {', '.join(sorted(takes))}"
        )
    assert not (tmp_path / "out").exists()


def test_an_options_object_and_keywords_combine(tmp_path: Path) -> None:
    q = (1.0, 0.0, 0.0, 0.0)
    far = cambridge_line("seq1/b.png", (1e6, 2, 3), q)
    scene = make_cambridge_scene(tmp_path, train=[cambridge_line("seq1/a.png", (1, 2, 3), q), far])
    base = CambridgeOptions(max_abs_position=50)
    assert len(parse_cambridge(scene, base)[0]) == 1
    assert len(parse_cambridge(scene, base, keep_absurd=True)[0]) == 2
    out = import_cambridge(scene, tmp_path / "camb", base, keep_absurd=True, name="kings")
    assert _card_parameters(out) == {
        "scenedir": str(scene),
        **dataclasses.asdict(dataclasses.replace(base, keep_absurd=True)),
    }  # the write keywords (name) are not options: the card's name says it
    assert json.loads((out / "dataset.json").read_text())["name"] == "kings"
    with pytest.raises(ParameterError, match="max_abs_position must be a positive finite"):
        parse_cambridge(scene, base, max_abs_position=0.0)
    with pytest.raises(TypeError, match="takes options as a CambridgeOptions, not a ColdOptions"):
        parse_cambridge(scene, ColdOptions())  # type: ignore[arg-type]


def test_options_are_checked_once_when_made() -> None:
    with pytest.raises(ParameterError, match="camera 'fisheye' is not 'std' or 'omni'"):
        ColdOptions(camera="fisheye")  # type: ignore[arg-type]
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ParameterError, match="max_abs_position must be a positive finite"):
            CambridgeOptions(max_abs_position=bad)
    assert CambridgeOptions(max_abs_position=5).max_abs_position == 5


def _card_parameters(out: Path) -> dict[str, Any]:
    card = json.loads((out / "dataset.json").read_text())
    params: dict[str, Any] = card["provenance"][0]["parameters"]
    return params


def test_the_card_records_the_input_then_the_options(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(0), 4)
    seq = make_cold_sequence(tmp_path / "COLD", lines)
    out = import_cold(seq, tmp_path / "cold", part="A", skip_bad_lines=True)
    params = _card_parameters(out)
    assert list(params) == ["seqdirs", "lab", "part", "camera", "odometry", "require_images",
                            "skip_bad_lines"]  # fmt: skip
    assert params == {"seqdirs": [str(seq)], **dataclasses.asdict(
        ColdOptions(part="A", skip_bad_lines=True)
    )}  # fmt: skip
    q = (1.0, 0.0, 0.0, 0.0)
    scene = make_cambridge_scene(tmp_path, train=[cambridge_line("seq1/a.png", (1, 2, 3), q)])
    out = import_cambridge(scene, tmp_path / "camb", max_abs_position=50)
    assert _card_parameters(out) == {
        "scenedir": str(scene),
        **dataclasses.asdict(CambridgeOptions(max_abs_position=50)),
    }
    scene = make_7scenes_scene(tmp_path / "7s", {1: [np.eye(4)], 2: [np.eye(4)]})
    out = import_7scenes(scene, tmp_path / "chess", require_images=True)
    assert _card_parameters(out) == {
        "scenedir": str(scene),
        "require_images": True,
        "skip_bad_lines": False,
    }


def test_report_follows_the_step_report_protocol(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(1), 3)
    seq = make_cold_sequence(tmp_path / "COLD", lines, lab="Some Lab", part=None)
    _, report = parse_cold(seq)
    shown: StepReport = report
    assert len(shown.warnings) == 1 and "'Some Lab' is not a known COLD lab" in shown.warnings[0]
    assert shown.warnings[0] not in shown.summary()
    doc = shown.to_json()
    assert doc["warnings"] == list(report.warnings) and json.dumps(doc)
    assert ImportReport(source="cold", inputs=(), frames=0).warnings == ()


def test_cli_shows_parameters_as_flags(tmp_path: Path) -> None:
    lines = make_cold_listing(np.random.default_rng(2), 3)
    seq = make_cold_sequence(tmp_path / "COLD", lines, lab="freiburg", part=None)
    r = CliRunner().invoke(cli, ["import", "cold", str(seq), "-o", str(tmp_path / "ds")])
    assert r.exit_code == 0, r.output
    assert "pass --part A to record it" in r.stdout and "part='A'" not in r.stdout
    assert r.stdout.rstrip().endswith(f"Wrote {tmp_path / 'ds'}.")
    q = (1.0, 0.0, 0.0, 0.0)
    scene = make_cambridge_scene(tmp_path, train=[cambridge_line("seq1/a.png", (1, 2, 3), q)])
    r = CliRunner().invoke(cli, ["import", "cambridge", str(scene), "-o", str(tmp_path / "c")])
    assert r.exit_code == 0, r.output
    assert "Images were not checked on disk (pass --check-images)." in r.stdout


def test_import_help_does_not_load_the_parsers() -> None:
    code = (
        "import sys\n"
        "from labeltools.cli import cli\n"
        "for args in (['import', '--help'], ['import', 'cold', '--help']):\n"
        "    try:\n        cli(args, prog_name='labeltools')\n"
        "    except SystemExit:\n        pass\n"
        "print([m for m in ('pyarrow', 'labeltools.importers.cold') if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout
