"""The "Typical pipeline" of ``labeltools --help`` runs as printed, and each step does work."""

from __future__ import annotations

import json
import shlex
from pathlib import Path

import pytest

from labeltools.cli import cli
from tests.factories.cli import run_cli


def _pipeline() -> list[list[str]]:
    """The pipeline's commands from the group's help, continuation lines joined."""
    text = cli.help or ""
    lines = text.split("Typical pipeline", 1)[1].split("\n\n", 1)[0].splitlines()[1:]
    joined = " ".join(line.strip() for line in lines).replace("\\\\ ", "").replace("\\ ", "")
    commands = [shlex.split(c) for c in joined.split("labeltools ") if c.strip()]
    assert len(commands) >= 5, joined
    return commands


def test_the_help_pipeline_runs_verbatim(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    outputs: dict[str, str] = {}
    for argv in _pipeline():
        code, out, err = run_cli(*argv)
        assert code == 0, f"labeltools {shlex.join(argv)} failed:\n{err}"
        assert "warning" not in err.lower(), f"labeltools {argv[0]}: {err}"
        outputs[argv[0]] = out + err
    # Every step did something: sync labelled, thin thinned, split made three parts.
    assert "0 not labelled" in outputs["sync"]
    assert "0 removed" not in outputs["thin"]
    card = json.loads((tmp_path / "final" / "dataset.json").read_text())
    assert set(card["counts"]["per_split"]) == {"train", "val", "test"}
    assert card["onboard_camera"]["mount"]["translation_m"] == [0.0, 0.0, 0.11]


def test_simulate_takes_seconds_or_frames_not_both(tmp_path: Path) -> None:
    code, _, err = run_cli("simulate", "-o", str(tmp_path / "a"), "--seconds", "1", "--frames", "9")
    assert code == 2 and "--seconds or --frames" in err
    code, _, err = run_cli("simulate", "-o", str(tmp_path / "s"), "--seconds", "0.2", "--fps", "30")
    assert code == 0, err
    doc = json.loads((tmp_path / "s" / "session.json").read_text())
    assert doc["counts"]["overhead_frames"] == 6
