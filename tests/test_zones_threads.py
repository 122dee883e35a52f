"""split-rooms' one-thread limit holds on a process's first call (the CLI's only call).

``threadpool_limits`` reaches only the thread pools loaded when it is entered; scipy's BLAS
and scikit-learn's OpenMP load with their modules, which the kernel imports lazily. Each
test runs its first call in a fresh interpreter whose pools default to 2 threads, and
records ``threadpool_info()`` on entry to and exit from the kernel's building blocks inside
the limited block: every pool the process ends up with must already be there, at 1 thread.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from tests.test_cli_zones import make_rooms_dataset
from tests.test_zones import corridor

# Defaults of 2 threads, so that an unlimited pool shows up on any machine (even 1 core).
_ENV = {"OMP_NUM_THREADS": "2", "OPENBLAS_NUM_THREADS": "2", "MKL_NUM_THREADS": "2"}

# Wraps the blocks that run inside the limited block; prints what they saw as JSON.
_SPY = """
import json, sys
import labeltools.zones.kernel as kernel
from threadpoolctl import threadpool_info

def pools():
    return {p["filepath"]: [p["internal_api"], p["num_threads"]] for p in threadpool_info()}

seen = []

def spy(name):
    real = getattr(kernel, name)
    def wrapped(*args, **kwargs):
        seen.append([name, pools()])
        try:
            return real(*args, **kwargs)
        finally:
            seen.append([name, pools()])
    setattr(kernel, name, wrapped)

for name in ("spectral_embedding", "weighted_kmeans", "_silhouette"):
    spy(name)
heavy = sorted(m for m in ("scipy.linalg", "sklearn") if m in sys.modules)
before = pools()
"""

_REPORT = """
print("POOLS " + json.dumps({"heavy": heavy, "before": before, "after": pools(), "seen": seen}))
"""


def _first_call(body: str) -> dict[str, Any]:
    env = {**os.environ, **_ENV}
    code = _SPY + body + _REPORT
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, check=False
    )
    assert out.returncode == 0, out.stderr
    (line,) = [s for s in out.stdout.splitlines() if s.startswith("POOLS ")]
    report: dict[str, Any] = json.loads(line.removeprefix("POOLS "))
    return report


def _assert_one_thread_inside(report: dict[str, Any]) -> None:
    # A real first call: scipy's BLAS and scikit-learn's OpenMP are not loaded yet.
    assert report["heavy"] == []
    after = report["after"]
    assert {api for api, _ in after.values()} >= {"openmp"}
    assert set(after) - set(report["before"])
    # Outside the block the pools run their 2 threads; the limit is what makes them 1.
    assert all(n == 2 for api, n in after.values() if api == "openmp")
    seen = report["seen"]
    assert {name for name, _ in seen} == {"spectral_embedding", "weighted_kmeans", "_silhouette"}
    for name, pools in seen:
        assert set(pools) == set(after), f"{name}: pools loaded inside the limited block"
        threads = {path: n for path, (_, n) in pools.items()}
        assert set(threads.values()) == {1}, f"{name}: {threads}"


def test_first_library_call_runs_every_pool_with_one_thread(tmp_path: Path) -> None:
    path = tmp_path / "xy.npy"
    np.save(path, corridor(seed=0)[0])
    report = _first_call(
        "import numpy as np\n"
        "from labeltools.zones import spectral_zones\n"
        f"r = spectral_zones(np.load({str(path)!r}))\n"
        "assert r.k > 1 and r.n_representatives >= 300, r  # ARPACK and k-means both ran\n"
    )
    _assert_one_thread_inside(report)


def test_first_cli_call_runs_every_pool_with_one_thread(tmp_path: Path) -> None:
    ds = make_rooms_dataset(tmp_path / "ds")
    args = ["split-rooms", str(ds), "-o", str(tmp_path / "out")]
    report = _first_call(
        "from labeltools.cli import cli\n"
        f"cli.main({args!r}, prog_name='labeltools', standalone_mode=False)\n"
    )
    _assert_one_thread_inside(report)
    assert (tmp_path / "out" / "zones.json").is_file()


def test_debug_log_names_the_thread_count_of_every_pool(tmp_path: Path) -> None:
    ds = make_rooms_dataset(tmp_path / "ds")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "labeltools",
            "-vv",
            "split-rooms",
            str(ds),
            "-o",
            str(tmp_path / "out"),
        ],
        capture_output=True,
        text=True,
        env={**os.environ, **_ENV},
        check=False,
    )
    assert out.returncode == 0, out.stderr
    lines = [s for s in out.stderr.splitlines() if "threads per pool" in s]
    assert lines
    for line in lines:
        counts = [p.rsplit(": ", 1)[1] for p in line.split("block: ", 1)[1].split(", ")]
        assert counts and set(counts) == {"1"}, line
