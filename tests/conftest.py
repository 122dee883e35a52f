"""Shared pytest configuration: hypothesis profiles and the real-fixture locator."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci", max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile("dev", max_examples=30, deadline=None)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

#: Real public files (COLD listings, Cambridge lists, ROS bags, ArUco photos) live beside
#: the checkout, never inside it. Users' clones won't have them: tests skip then.
SHARED_FIXTURES = Path(
    os.environ.get(
        "LABELTOOLS_SHARED_FIXTURES", Path(__file__).resolve().parents[2] / "shared" / "fixtures"
    )
)


def shared_fixture(*parts: str) -> Path:
    """Path of a real fixture under ../shared/fixtures, or skip the test with the reason."""
    p = SHARED_FIXTURES.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real fixture {p} is not available (it lives outside the repository)")
    return p


@pytest.fixture(autouse=True)
def _no_progress_lines(monkeypatch: pytest.MonkeyPatch) -> None:
    """Commands print no progress in tests: whether a plain ``started`` line appears
    depends on how long a step takes on a loaded machine, and tests compare stderr. The
    progress tests (tests/test_progress.py) choose their mode explicitly."""
    monkeypatch.setenv("LABELTOOLS_PROGRESS", "none")


@pytest.fixture(scope="session")
def dask_address() -> Iterator[str]:
    """A Dask ``LocalCluster`` of two worker processes, started once for the whole run
    (its start-up costs seconds); skips when the cluster extra is not installed."""
    distributed = pytest.importorskip(
        "distributed", reason="the cluster extra (distributed) is not installed"
    )
    with distributed.LocalCluster(
        n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0"
    ) as cluster:
        yield cluster.scheduler_address
