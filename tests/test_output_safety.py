"""The output rules of labeltools._io, tested as a user (and an adversary) would meet them.

Confinement against inputs, what --overwrite may replace, two writers to one output,
something appearing at the output during a run, killed runs and their leftovers, a
full disk, and the final rename that never replaces anything.
"""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path
from typing import Any

import pytest

import labeltools as lt
from labeltools import _io, _rename
from labeltools._io import MARKER_NAME, atomic_dir, atomic_file, claim_output, recognise
from labeltools.errors import OutputError, OutputExistsError
from tests.bad_inputs.harness import snapshot
from tests.factories.cli import run_cli
from tests.factories.datasets import make_dataset


@pytest.fixture
def ds(tmp_path: Path) -> Path:
    return make_dataset(tmp_path / "ds", n=12)


# ----------------------------------------------------------------------------- confinement


@pytest.mark.parametrize(
    ("out", "message"),
    [
        ("ds", "is the input"),
        ("ds/../ds", "is the input"),
        ("./ds/.", "is the input"),
        (".", "contains the input"),
        ("ds/sub", "lies inside the input folder"),
        ("ds/images/new", "lies inside the input folder"),
        ("link_to_ds", "is the input"),
        ("link_to_here/ds", "is the input"),
    ],
)
def test_output_may_not_be_contain_or_lie_inside_the_input(
    ds: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, out: str, message: str
) -> None:
    (tmp_path / "link_to_ds").symlink_to(ds)
    (tmp_path / "link_to_here").symlink_to(tmp_path)
    monkeypatch.chdir(tmp_path)
    before = snapshot(tmp_path)
    code, _, err = run_cli("thin", "ds", "--threshold", "1", "-o", out, "--overwrite")
    assert code == 1 and message in err, err
    assert snapshot(tmp_path) == before


def test_a_file_input_is_never_the_output(tmp_path: Path) -> None:
    src = tmp_path / "in.parquet"
    src.write_bytes(b"x")
    with (
        pytest.raises(OutputError, match="is the input"),
        atomic_file(src, overwrite=True, inputs=[src]),
    ):
        pass
    with (
        pytest.raises(OutputError, match="contains the input"),
        atomic_dir(tmp_path, overwrite=True, inputs=[src]),
    ):
        pass
    assert src.read_bytes() == b"x"


def test_a_hard_link_to_the_input_is_the_input(tmp_path: Path) -> None:
    src = tmp_path / "in.parquet"
    src.write_bytes(b"x")
    os.link(src, tmp_path / "alias.parquet")
    with pytest.raises(OutputError, match="is the input"):
        _io.check_inputs(tmp_path / "alias.parquet", [src])


# ----------------------------------------------------------------------------- overwrite


def test_overwrite_replaces_a_labeltools_dataset_and_nothing_else(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run_cli("thin", ds, "--threshold", "2", "-o", out)[0] == 0
    assert recognise(out) == "dataset" and (out / MARKER_NAME).is_file()
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", out)
    assert code == 1 and "already exists" in err and "--overwrite" in err
    assert run_cli("thin", ds, "--threshold", "1", "-o", out, "--overwrite")[0] == 0

    (out / "my_notes.txt").write_text("mine")
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", out, "--overwrite")
    assert code == 1 and "did not write (my_notes.txt)" in err
    assert (out / "my_notes.txt").read_text() == "mine"

    home = tmp_path / "home"
    (home / "thesis").mkdir(parents=True)
    (home / "thesis" / "chapter1.tex").write_text("years of work")
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", home, "--overwrite")
    assert code == 1 and "not written by labeltools" in err
    assert (home / "thesis" / "chapter1.tex").read_text() == "years of work"


def test_overwrite_needs_the_same_kind(ds: Path, tmp_path: Path) -> None:
    pytest.importorskip("matplotlib")
    rep = tmp_path / "rep"
    assert run_cli("report", ds, "-o", rep)[0] == 0
    assert recognise(rep) == "report"
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", rep, "--overwrite")
    assert code == 1 and "is a labeltools report, not a dataset" in err
    assert (rep / "index.html").is_file()


def test_a_file_output_never_removes_a_folder(tmp_path: Path) -> None:
    folder = tmp_path / "poses.parquet"
    folder.mkdir()
    (folder / "keep.txt").write_text("k")
    with pytest.raises(OutputError, match="is a folder"), atomic_file(folder, overwrite=True):
        pass
    assert (folder / "keep.txt").read_text() == "k"


def test_overwrite_refuses_a_parquet_file_labeltools_did_not_write(tmp_path: Path) -> None:
    import pandas as pd

    theirs = tmp_path / "poses.parquet"
    pd.DataFrame({"a": [1]}).to_parquet(theirs)
    data = theirs.read_bytes()
    poses = pd.DataFrame({"timestamp_ns": [1], "x": [0.0], "y": [0.0], "yaw": [0.0]})
    with pytest.raises(OutputError, match="not a labeltools poses table"):
        lt.dataset.write_table(poses, theirs, kind="poses", overwrite=True)
    assert theirs.read_bytes() == data
    mine = tmp_path / "mine.parquet"
    lt.dataset.write_table(poses, mine, kind="poses")
    lt.dataset.write_table(poses, mine, kind="poses", overwrite=True)
    assert recognise(mine) == "poses"


def test_overwrite_does_not_follow_a_symlink(ds: Path, tmp_path: Path) -> None:
    (tmp_path / "link").symlink_to(tmp_path / "elsewhere")
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", tmp_path / "link", "--overwrite")
    assert code == 1 and "symbolic link" in err


def test_demo_overwrite_replaces_only_a_demo_folder(tmp_path: Path) -> None:
    victim = tmp_path / "victim"
    victim.mkdir()
    (victim / "data.bin").write_bytes(b"precious")
    code, _, err = run_cli("demo", victim, "--overwrite")
    assert code == 1 and "not written by labeltools" in err
    assert (victim / "data.bin").read_bytes() == b"precious"


def test_legacy_outputs_without_a_marker_are_recognised(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert run_cli("thin", ds, "--threshold", "2", "-o", out)[0] == 0
    (out / MARKER_NAME).unlink()  # as written by labeltools before the marker existed
    assert recognise(out) == "dataset"
    assert run_cli("thin", ds, "--threshold", "1", "-o", out, "--overwrite")[0] == 0


# ----------------------------------------------------------------------------- races

_HOLD = textwrap.dedent(
    """
    import sys, time
    from labeltools._io import atomic_dir
    with atomic_dir(sys.argv[1]) as tmp:
        (tmp / "part").write_bytes(b"x" * 1000)
        print("ready", flush=True)
        time.sleep(60)
    """
)


def _start_holder(out: Path) -> subprocess.Popen[str]:
    proc = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(out)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    assert proc.stdout.readline().strip() == "ready"
    return proc


def test_a_second_writer_is_refused_naming_the_first(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    holder = _start_holder(out)
    try:
        code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", out, "--overwrite")
        assert code == 1, err
        assert "being written by another labeltools run" in err and f"pid {holder.pid}" in err
    finally:
        holder.kill()
        holder.wait()
    assert not out.exists()


def test_two_concurrent_thin_runs_one_wins_one_is_told(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-c",
        "from labeltools.cli import main; main()",
        "thin",
        str(ds),
        "--threshold",
        "1",
        "-o",
        str(out),
    ]
    procs = [subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True) for _ in range(2)]
    results = [(p.wait(), p.stderr.read() if p.stderr else "") for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 1], results
    err = next(e for c, e in results if c == 1)
    assert "being written by another labeltools run" in err or "already exists" in err
    assert lt.read_dataset(out).frames.shape[0] > 0
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_a_folder_that_appears_during_the_run_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(OutputExistsError, match="appeared while this run"):  # noqa: SIM117
        with atomic_dir(out) as tmp:
            (tmp / "result").write_text("ours")
            out.mkdir()  # the user (or another program) makes the folder meanwhile
            (out / "theirs.txt").write_text("theirs")
    assert sorted(p.name for p in out.iterdir()) == ["theirs.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_an_empty_folder_appearing_is_not_replaced_either(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(OutputExistsError), atomic_dir(out):
        out.mkdir()
    assert out.is_dir() and not any(out.iterdir())


def test_with_overwrite_a_foreign_folder_appearing_is_kept(tmp_path: Path) -> None:
    out = tmp_path / "out"
    with pytest.raises(OutputError, match="changed during this run"):  # noqa: SIM117
        with atomic_dir(out, overwrite=True) as tmp:
            (tmp / "result").write_text("ours")
            out.mkdir()
            (out / "theirs.txt").write_text("theirs")
    assert (out / "theirs.txt").read_text() == "theirs"


@pytest.mark.parametrize("have_renameat2", [True, False])
def test_the_commit_never_replaces(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, have_renameat2: bool
) -> None:
    if not have_renameat2:
        monkeypatch.setattr(_rename, "renameat2", lambda src, dst, flags: False)
    for make in (lambda p: p.mkdir(), lambda p: p.write_text("theirs")):
        dst = tmp_path / f"dst{have_renameat2}"
        src_dir = tmp_path / "src_dir"
        src_dir.mkdir()
        make(dst)
        with pytest.raises(FileExistsError):
            _rename.move_noreplace(src_dir, dst)
        src_dir.rmdir()
        src_file = tmp_path / "src_file"
        src_file.write_text("ours")
        with pytest.raises(FileExistsError):
            _rename.move_noreplace(src_file, dst)
        src_file.unlink()
        _io._remove(dst)


def test_overwrite_without_exchange_moves_the_old_aside(
    ds: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    real = _rename.renameat2
    monkeypatch.setattr(
        _rename,
        "renameat2",
        lambda s, d, f: False if f == _rename.RENAME_EXCHANGE else real(s, d, f),
    )
    out = tmp_path / "out"
    assert run_cli("thin", ds, "--threshold", "3", "-o", out)[0] == 0
    assert run_cli("thin", ds, "--threshold", "1", "-o", out, "--overwrite")[0] == 0
    assert lt.read_dataset(out).card.provenance[-1].parameters["threshold"] == 1
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


# ----------------------------------------------------------------------------- killed runs


def test_sigkill_then_rerun_sweeps_the_leftovers(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    holder = _start_holder(out)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    left = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".out."))
    assert any(n.endswith(".tmp") for n in left) and ".out.lock" in left
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", out)
    assert code == 0, err
    assert "removed 1 temporary output" in err and "killed" in err
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_sigterm_removes_the_temporary_output(ds: Path, tmp_path: Path) -> None:
    out = tmp_path / "rendered"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "from labeltools.cli import main; main()",
            "simulate",
            "--frames",
            "400",
            "--out",
            str(out),
        ],
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not any(tmp_path.glob(".rendered.*.tmp")):
        time.sleep(0.05)
    assert any(tmp_path.glob(".rendered.*.tmp")), "the run never started writing"
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_a_stale_lock_of_a_dead_writer_is_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "out"
    (tmp_path / ".out.lock").write_text(json.dumps({"pid": 999999, "command": "x", "started": 0}))
    with atomic_dir(out) as tmp:
        (tmp / "f").write_text("1")
    assert (out / "f").read_text() == "1"
    assert not (tmp_path / ".out.lock").exists()


# ----------------------------------------------------------------------------- disk full


def test_disk_full_is_one_error_and_leaves_nothing(
    ds: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import labeltools.dataset as dataset_mod

    def full(*args: object, **kwargs: object) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(dataset_mod, "write_parquet", full)
    before = snapshot(tmp_path)
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", tmp_path / "out")
    assert code == 1
    assert err.count("error:") == 1 and "no space left" in err and "out" in err
    assert snapshot(tmp_path) == before


def test_disk_full_on_a_real_small_filesystem(ds: Path, tmp_path: Path) -> None:
    mnt = tmp_path / "small"
    mnt.mkdir()
    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    r = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mnt)], capture_output=True
    )
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
    try:
        big = make_dataset(tmp_path / "big", n=10, size=(160, 120))
        code, _, err = run_cli("thin", big, "--threshold", "5", "--materialize", "-o", mnt / "out")
        assert code == 1, err
        assert err.count("error:") == 1 and "no space left" in err
        assert list(mnt.iterdir()) == []
    finally:
        subprocess.run(["umount", str(mnt)], check=False)


# ----------------------------------------------------------------------------- names


def test_a_non_utf8_output_name_is_one_clear_error(ds: Path, tmp_path: Path) -> None:
    bad = os.fsdecode(os.fsencode(str(tmp_path)) + b"/out\xff")
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", bad)
    assert code == 1 and "not a valid UTF-8 name" in err and "out\\xff" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ds"]


def test_output_under_a_file_is_one_clear_error(ds: Path, tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    code, _, err = run_cli("thin", ds, "--threshold", "1", "-o", tmp_path / "afile" / "sub" / "o")
    assert code == 1 and "is a file, not a folder" in err


def test_parents_made_for_a_refused_output_are_removed(ds: Path, tmp_path: Path) -> None:
    (ds / "marker").write_text("m")
    with claim_output(tmp_path / "new" / "deeper" / "out", kind="dataset") as final:
        assert final.parent.is_dir()
    assert (tmp_path / "new" / "deeper").is_dir()  # success keeps the folders made
    with pytest.raises(OutputExistsError), claim_output(ds, kind="dataset"):
        pass
    with pytest.raises(RuntimeError), claim_output(tmp_path / "x1" / "x2" / "out"):
        raise RuntimeError("the step failed")
    assert not (tmp_path / "x1").exists()


@pytest.mark.parametrize("which", ["atomic_dir", "atomic_file", "work_dir"])
def test_an_interrupt_while_the_temporary_is_made_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, which: str
) -> None:
    """Ctrl-C or SIGTERM (which the CLI turns into KeyboardInterrupt) can land just after
    the temporary sibling exists and before the block that removes it on failure: the
    run must still leave nothing (seen once under load: `simulate` killed with SIGTERM the
    moment its temporary folder appeared)."""
    out = tmp_path / "out"

    def interrupted(make: Any) -> Any:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            make(*args, **kwargs)  # the temporary exists...
            raise KeyboardInterrupt  # ...and the signal lands before the caller has it

        return wrapper

    if which == "work_dir":
        monkeypatch.setattr(Path, "mkdir", interrupted(Path.mkdir))
        block = _io.work_dir(out)
    elif which == "atomic_dir":
        monkeypatch.setattr(_io.tempfile, "mkdtemp", interrupted(tempfile.mkdtemp))
        block = _io.atomic_dir(out)
    else:
        monkeypatch.setattr(_io.tempfile, "mkstemp", interrupted(tempfile.mkstemp))
        block = _io.atomic_file(out)
    with pytest.raises(KeyboardInterrupt), block:
        pytest.fail("the block must not run")
    monkeypatch.undo()
    left = sorted(p.name for p in tmp_path.iterdir())
    if which == "work_dir":  # a work folder is left for --resume, as a kill leaves it
        assert left in ([], [_io.work_path(out).name])
    else:
        assert left == []
