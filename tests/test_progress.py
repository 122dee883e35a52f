"""Progress on stderr: honest rate/ETA, plain lines when not a terminal, nothing when quiet."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import pytest

from labeltools.cli._progress import ETA_MIN_SECONDS, Progress, resolve_mode


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_rate_and_eta_wait_for_five_percent_and_two_seconds() -> None:
    clock = _Clock()
    p = Progress(1000, "tracking", "plain", stream=io.StringIO(), clock=clock, interval_s=1.0)
    clock.t += 10.0
    p.update(20)  # 2 %: too early for an ETA however long it took
    assert p.status() == "tracking: 20/1,000 (2%)"
    q = Progress(1000, "tracking", "plain", stream=io.StringIO(), clock=clock, interval_s=1.0)
    q.update(100)  # 10 % at once: too soon
    assert "ETA" not in q.status()
    clock.t += ETA_MIN_SECONDS
    assert q.status() == "tracking: 100/1,000 (10%), 50.0/s, ETA 0:18"


def test_plain_mode_is_silent_for_short_work_and_periodic_for_long_work() -> None:
    clock = _Clock()
    out = io.StringIO()
    short = Progress(10, "thin", "plain", stream=out, clock=clock, interval_s=10.0)
    short.update(10)
    clock.t += 0.5
    short.close()
    assert out.getvalue() == ""
    long = Progress(100, "render", "plain", stream=out, clock=clock, interval_s=10.0)
    for _ in range(50):
        clock.t += 1.0
        long.update(2)
    long.close()
    lines = out.getvalue().splitlines()
    # First line after 2 s, then every 10 s (12, 22, 32, 42), then the last line.
    assert lines[0].startswith("render: 4/100 (4%)")
    assert len(lines) == 1 + 4 + 1
    assert lines[-1] == "render: done, 100/100 in 0:50"


def test_failed_work_gets_no_done_line() -> None:
    clock = _Clock()
    out = io.StringIO()
    p = Progress(100, "sync", "plain", stream=out, clock=clock, interval_s=1.0)
    clock.t += 5.0
    p.update(10)
    p.abort()
    p.close()
    assert "done" not in out.getvalue()


def test_modes(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LABELTOOLS_PROGRESS", raising=False)
    assert resolve_mode(None, quiet=False, stream=io.StringIO()) == "plain"
    assert resolve_mode(None, quiet=False, stream=_Tty()) == "bar"
    assert resolve_mode("bar", quiet=True, stream=_Tty()) == "none"
    monkeypatch.setenv("LABELTOOLS_PROGRESS", "none")
    assert resolve_mode(None, quiet=False, stream=_Tty()) == "none"
    assert resolve_mode("plain", quiet=False, stream=_Tty()) == "plain"


def test_a_long_step_with_stderr_piped_prints_plain_lines(tmp_path: Path) -> None:
    env = {**os.environ, "LABELTOOLS_PROGRESS_INTERVAL": "0"}
    env.pop("LABELTOOLS_PROGRESS", None)
    run = subprocess.run(
        [sys.executable, "-c", "from labeltools.cli import main; main()", "simulate", "-o",
         str(tmp_path / "s"), "--frames", "12", "--width", "320", "--height", "240"],
        capture_output=True, text=True, env=env, check=False, timeout=120,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr
    lines = [ln for ln in run.stderr.splitlines() if ln.startswith("rendering: ")]
    assert len(lines) >= 3, run.stderr
    assert lines[-1].startswith("rendering: done, 12/12 in ")
    assert "\r" not in run.stderr  # no bar redraws in a log
    quiet = subprocess.run(
        [sys.executable, "-c", "from labeltools.cli import main; main()", "-q", "simulate",
         "-o", str(tmp_path / "q"), "--frames", "4", "--width", "320", "--height", "240"],
        capture_output=True, text=True, env=env, check=False, timeout=120,
    )  # fmt: skip
    assert quiet.returncode == 0 and "rendering" not in quiet.stderr


def test_verbosity_flags_work_after_the_command_too(tmp_path: Path) -> None:
    from tests.factories.datasets import make_dataset

    src = make_dataset(tmp_path / "raw", n=20)

    def run(*args: str) -> subprocess.CompletedProcess[str]:
        code = "from labeltools.cli import main; main()"
        return subprocess.run(
            [sys.executable, "-c", code, *args], capture_output=True, text=True, check=False
        )

    after = run("thin", str(src), "--threshold", "2", "-o", str(tmp_path / "a"), "-v")
    before = run("-v", "thin", str(src), "--threshold", "2", "-o", str(tmp_path / "b"))
    for r in (after, before):
        assert r.returncode == 0 and "INFO: thin:" in r.stderr, r.stderr
    plain = run("thin", str(src), "--threshold", "2", "-o", str(tmp_path / "c"))
    assert "INFO" not in plain.stderr
    bad = run("thin", "missing", "--threshold", "2", "-o", str(tmp_path / "d"), "-q")
    assert bad.returncode == 2 and bad.stderr.count("error:") == 1


def test_work_without_updates_says_it_started_once_it_takes_a_while() -> None:
    import time as _time

    out = io.StringIO()
    p = Progress(None, "thinning", "plain", stream=out, interval_s=0.05)
    _time.sleep(0.3)
    p.close()
    lines = out.getvalue().splitlines()
    assert lines[0] == "thinning: started"
    assert lines[-1].startswith("thinning: done, 0 in ")
    quick = io.StringIO()
    q = Progress(None, "thinning", "plain", stream=quick, interval_s=10.0)
    q.close()
    _time.sleep(0.05)
    assert quick.getvalue() == ""
