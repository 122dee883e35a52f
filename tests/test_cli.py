"""The CLI shell: entry points, error mapping, fast --help, info."""

from __future__ import annotations

import importlib.util
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from labeltools import __version__
from labeltools.cli import COMMANDS
from tests.factories.cli import run_cli as run
from tests.factories.datasets import make_dataset

HEAVY = ("cv2", "sklearn", "rosbags", "mcap", "scipy", "matplotlib")


def test_every_registered_command_exists() -> None:
    for name, target in COMMANDS.items():
        module, attr = target.split(":")
        assert importlib.util.find_spec(f"labeltools.cli.{module}"), f"{name}: no module {module}"
        mod = importlib.import_module(f"labeltools.cli.{module}")
        assert hasattr(mod, attr), f"{name}: {module} has no {attr}"


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_help_has_example(name: str) -> None:
    code, out, _ = run(name, "--help")
    assert code == 0
    assert "Example" in out, f"`labeltools {name} --help` shows no example"


def test_help_does_not_import_heavy_libraries() -> None:
    code = (
        "import sys\n"
        "from labeltools.cli import cli\n"
        "try:\n    cli(['--help'], prog_name='labeltools')\nexcept SystemExit:\n    pass\n"
        f"print([m for m in {HEAVY!r} if m in sys.modules])\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]", out.stdout


def test_version() -> None:
    code, out, _ = run("--version")
    assert code == 0 and __version__ in out


def test_console_script_and_module_entry(tmp_path: Path) -> None:
    exe = Path(sys.executable).with_name("labeltools")
    script = str(exe) if exe.exists() else shutil.which("labeltools")
    assert script, "console script `labeltools` is not installed in this environment"
    r = subprocess.run([script, "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and __version__ in r.stdout
    r = subprocess.run(
        [sys.executable, "-m", "labeltools", "info", str(tmp_path / "nope")],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 1
    assert r.stderr.strip().splitlines() == [f"error: dataset {tmp_path / 'nope'} does not exist"]


def test_info_counts(tmp_path: Path) -> None:
    root = make_dataset(tmp_path / "ds", n=7)
    code, out, _ = run("info", str(root))
    assert code == 0
    assert "frames: 7" in out and "run1: 7" in out and "1. factory (" in out
    code, out, _ = run("info", "--json", str(root))
    assert json.loads(out)["per_sequence"] == {"run1": 7}


def test_info_lists_at_most_twelve_names_per_count() -> None:
    from labeltools.info import counts_text

    counts = {f"s{i:02d}": 1000 + i for i in range(14)}
    text = counts_text(counts)
    assert text.startswith("s00: 1000, s01: 1001") and "s11: 1011" in text
    assert "s12" not in text and text.endswith(", ... (14 in all)")
    assert counts_text({"a": 1234}, thousands=True) == "a: 1,234"
    assert counts_text({}) == ""


def _break(root: Path, how: str) -> None:
    p = root / "frames.parquet"
    t = pq.read_table(p)
    if how == "missing":
        t = t.drop(["x"])
    elif how == "type":
        import pyarrow as pa

        i = t.schema.get_field_index("x")
        t = t.set_column(i, "x", pa.array(["a"] * t.num_rows))
    elif how == "version":
        meta = dict(t.schema.metadata)
        meta[b"labeltools.schema_version"] = b"2.0"
        t = t.replace_schema_metadata(meta)
    pq.write_table(t, p)


@pytest.mark.parametrize(
    ("how", "expect"),
    [
        ("missing", "missing required column(s) x"),
        ("type", "column x has type string"),
        ("version", "schema version 2.0 is not readable"),
    ],
)
def test_bad_dataset_one_line_exit_1(tmp_path: Path, how: str, expect: str) -> None:
    root = make_dataset(tmp_path / "ds", n=3)
    _break(root, how)
    code, out, err = run("info", str(root))
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and expect in lines[0], err
    assert "Traceback" not in err


def test_verbose_shows_traceback(tmp_path: Path) -> None:
    code, _, err = run("-v", "info", str(tmp_path / "nope"))
    assert code == 1 and "Traceback" in err and "error: dataset" in err


def test_schemas_export(tmp_path: Path) -> None:
    code, out, _ = run("schemas", "export", str(tmp_path / "s"))
    assert code == 0
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == [
        "frames.schema.json",
        "poses.schema.json",
    ]


def test_cli_reference_is_up_to_date() -> None:
    """docs/cli.md is generated from the commands' --help; regenerate it after a change."""
    from labeltools.cli._docgen import render_cli_docs

    committed = (Path(__file__).resolve().parents[1] / "docs" / "cli.md").read_text()
    assert committed == render_cli_docs(), (
        "docs/cli.md is stale: run `python -m labeltools.cli._docgen > docs/cli.md`"
    )


def test_public_api_submodules_resolve() -> None:
    import types

    import labeltools as lt

    for name in dir(lt):
        if name.startswith("_"):
            continue
        value = getattr(lt, name)  # raises AttributeError if the lazy entry is broken
        if isinstance(value, types.ModuleType):
            assert value.__name__ == f"labeltools.{name}", name
        else:
            home = importlib.import_module(value.__module__)
            assert getattr(home, name) is value, name  # the name is its module's own
    assert lt.read_dataset is lt.dataset.read_dataset
