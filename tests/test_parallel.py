"""labeltools._parallel: one task list, three executors (in-process, process pool, Dask)."""

from __future__ import annotations

import os
import pickle
import signal
import subprocess
import sys
import time
from typing import Any

import numpy as np
import pytest

from labeltools import _parallel, errors
from labeltools._parallel import ParallelOptions, Task, TaskOutcome, cluster_address, run_tasks
from labeltools._threads import threads_per_worker
from labeltools.errors import (
    ClusterError,
    DependencyError,
    InputError,
    LabeltoolsError,
    ParameterError,
    WorkerError,
)

# --- tasks (module-level: workers import them by name) -----------------------------------


def summarise(seed: int, n: int, *, scale: float = 1.0) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    xs = rng.normal(size=n) * scale
    return {"seed": seed, "n": n, "sum": float(xs.sum()), "max": float(xs.max())}


def sleepy(i: int, delay_s: float) -> int:
    time.sleep(delay_s)
    return i


def fail_on(i: int, bad: tuple[int, ...], delay_s: float = 0.05) -> int:
    if i in bad:
        raise InputError(f"recording rec-{i} has no camera topic; topics are: /imu")
    time.sleep(delay_s)
    return i


def die_on(i: int, victim: int) -> int:
    if i == victim:
        time.sleep(0.2)  # mid-task: another worker is running too
        os.kill(os.getpid(), signal.SIGKILL)
    time.sleep(0.4)
    return i


def report_worker() -> dict[str, Any]:
    return {
        "malloc": _parallel.malloc_tuning(),
        "env_trim": os.environ.get("MALLOC_TRIM_THRESHOLD_"),
        "progress": os.environ.get("LABELTOOLS_PROGRESS"),
    }


def opencv_threads() -> int:
    import cv2

    return int(cv2.getNumThreads())


def _summary_tasks() -> list[Task]:
    return [Task(f"rec-{s}", (s, 50 + 10 * s), {"scale": 0.5 + s}) for s in range(6)]


# --- fixtures ------------------------------------------------------------------------------


def _pool() -> ParallelOptions:
    return ParallelOptions(workers=2)


# --- options ------------------------------------------------------------------------------


@pytest.mark.parametrize("workers", [0, -1, _parallel.MAX_WORKERS + 1, True, 2.0])
def test_workers_out_of_range_is_a_parameter_error(workers: Any) -> None:
    with pytest.raises(ParameterError, match="workers must be an integer from 1 to 256"):
        ParallelOptions(workers=workers)


def test_workers_and_cluster_together_are_refused() -> None:
    with pytest.raises(ParameterError, match=r"workers=4 and cluster='tcp://h:8786'.*one or"):
        ParallelOptions(workers=4, cluster="tcp://h:8786")


@pytest.mark.parametrize("timeout", [0.0, -1.0, float("nan"), float("inf")])
def test_bad_cluster_timeout_is_a_parameter_error(timeout: float) -> None:
    with pytest.raises(ParameterError, match="cluster_timeout_s"):
        ParallelOptions(cluster="tcp://h:8786", cluster_timeout_s=timeout)


def test_describe() -> None:
    assert ParallelOptions().describe() == "in-process"
    assert ParallelOptions(workers=2).describe() == "2 worker processes"
    assert ParallelOptions(cluster="tcp://h:8786").describe() == "Dask cluster at tcp://h:8786"


def test_cluster_address_resolution(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("LABELTOOLS_CLUSTER", raising=False)
    monkeypatch.delenv("DASK_SCHEDULER_ADDRESS", raising=False)
    assert cluster_address(None) is None
    monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", "tcp://dask:1")
    assert cluster_address(None) == "tcp://dask:1"
    monkeypatch.setenv("LABELTOOLS_CLUSTER", "tcp://lt:2")
    assert cluster_address(None) == "tcp://lt:2"
    assert cluster_address("tcp://cli:3") == "tcp://cli:3"


def test_every_error_class_pickles() -> None:
    for name in errors.__all__:
        cls = getattr(errors, name)
        assert issubclass(cls, LabeltoolsError)
        exc = cls(f"{name}: run1.bag is broken; do X")
        clone = pickle.loads(pickle.dumps(exc))
        assert type(clone) is cls
        assert str(clone) == str(exc)


def test_importing_labeltools_does_not_import_distributed() -> None:
    code = (
        "import sys, labeltools, labeltools._parallel\n"
        "from labeltools.cli import cli\n"
        "try:\n    cli(['--help'], prog_name='labeltools')\nexcept SystemExit:\n    pass\n"
        "assert 'distributed' not in sys.modules, 'distributed imported'\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


# --- the three executors -------------------------------------------------------------------


def test_empty_task_list_starts_nothing() -> None:
    assert run_tasks(summarise, [], options=ParallelOptions(cluster="tcp://nowhere:1")) == []


def test_in_process_runs_in_this_thread_and_errors_propagate_unchanged() -> None:
    seen: list[TaskOutcome[int]] = []
    with pytest.raises(InputError) as info:
        run_tasks(
            fail_on,
            [Task(f"rec-{i}", (i, (1,))) for i in range(3)],
            options=ParallelOptions(),
            on_done=seen.append,
        )
    assert info.value.__traceback__ is not None
    assert [o.index for o in seen] == [0, 1]  # rec-2 never started
    assert seen[1].error_type == "InputError"


def test_pool_and_dask_give_the_in_process_results(dask_address: str) -> None:
    tasks = _summary_tasks()
    serial = run_tasks(summarise, tasks, options=ParallelOptions())
    pooled = run_tasks(summarise, tasks, options=_pool())
    dask = run_tasks(summarise, tasks, options=ParallelOptions(cluster=dask_address))
    assert [o.result for o in serial] == [summarise(*t.args, **t.kwargs) for t in tasks]
    assert pooled == serial
    assert dask == serial
    assert all(o.ok for o in serial)


def test_outcomes_are_in_task_order_when_tasks_finish_out_of_order() -> None:
    delays = [0.6, 0.05, 0.3, 0.05]
    tasks = [Task(f"rec-{i}", (i, d)) for i, d in enumerate(delays)]
    finished: list[int] = []
    outcomes = run_tasks(sleepy, tasks, options=_pool(), on_done=lambda o: finished.append(o.index))
    assert [o.index for o in outcomes] == [0, 1, 2, 3]
    assert [o.result for o in outcomes] == [0, 1, 2, 3]
    assert [o.label for o in outcomes] == ["rec-0", "rec-1", "rec-2", "rec-3"]
    assert sorted(finished) == [0, 1, 2, 3]
    assert finished != [0, 1, 2, 3]  # rec-0 was slowest


@pytest.mark.parametrize("where", ["serial", "pool"])
def test_keep_going_lists_the_failure_and_runs_the_others(where: str) -> None:
    options = ParallelOptions() if where == "serial" else _pool()
    tasks = [Task(f"rec-{i}", (i, (2,))) for i in range(5)]
    outcomes = run_tasks(fail_on, tasks, options=options, keep_going=True)
    assert [o.ok for o in outcomes] == [True, True, False, True, True]
    assert [o.result for o in outcomes] == [0, 1, None, 3, 4]
    bad = outcomes[2]
    assert bad.label == "rec-2"
    assert bad.error == "recording rec-2 has no camera topic; topics are: /imu"
    assert bad.error_type == "InputError"


def test_keep_going_formats_other_exceptions_as_type_and_message() -> None:
    outcomes = run_tasks(
        summarise, [Task("rec-x", ("not a seed", 3))], options=ParallelOptions(), keep_going=True
    )
    assert outcomes[0].error_type == "TypeError"
    assert outcomes[0].error is not None and outcomes[0].error.startswith("TypeError: ")


def test_pool_failure_reaches_the_parent_as_the_same_error() -> None:
    tasks = [Task(f"rec-{i}", (i, (1, 3), 0.1)) for i in range(20)]
    seen: list[int] = []
    with pytest.raises(InputError, match=r"^recording rec-1 has no camera topic"):
        run_tasks(fail_on, tasks, options=_pool(), on_done=lambda o: seen.append(o.index))
    assert 1 in seen
    # The tasks not started were cancelled, not run (a worker still starting up can let
    # the other run a few more first).
    assert len(seen) < len(tasks)


def test_dask_failure_reaches_the_parent_as_the_same_error(dask_address: str) -> None:
    tasks = [Task(f"rec-{i}", (i, (2,))) for i in range(4)]
    with pytest.raises(InputError, match=r"^recording rec-2 has no camera topic"):
        run_tasks(fail_on, tasks, options=ParallelOptions(cluster=dask_address))
    kept = run_tasks(fail_on, tasks, options=ParallelOptions(cluster=dask_address), keep_going=True)
    assert [o.ok for o in kept] == [True, True, False, True]
    assert kept[2].error_type == "InputError"


def test_a_killed_worker_is_an_error_outcome_naming_the_task() -> None:
    tasks = [Task(f"rec-{i}", (i, 1)) for i in range(4)]
    outcomes = run_tasks(die_on, tasks, options=_pool(), keep_going=True)
    assert [o.ok for o in outcomes] == [True, False, True, True]
    assert [o.result for o in outcomes] == [0, None, 2, 3]  # the others ran again
    error = outcomes[1].error
    assert error is not None and "died while running rec-1" in error
    assert "SIGKILL" in error
    assert outcomes[1].error_type == "WorkerError"
    with pytest.raises(WorkerError, match="died while running rec-1"):
        run_tasks(die_on, tasks, options=_pool())


def test_interrupt_terminates_the_workers_without_waiting() -> None:
    tasks = [Task("quick", (0, 0.05)), Task("long", (1, 60.0)), Task("later", (2, 60.0))]

    def interrupt(outcome: TaskOutcome[int]) -> None:
        raise KeyboardInterrupt

    started = time.monotonic()
    with pytest.raises(KeyboardInterrupt):
        run_tasks(sleepy, tasks, options=_pool(), on_done=interrupt)
    assert time.monotonic() - started < 15


def test_workers_do_not_print_progress(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("LABELTOOLS_PROGRESS", "plain")
    outcomes = run_tasks(report_worker, [Task("a"), Task("b")], options=_pool())
    assert [o.result["progress"] for o in outcomes if o.result] == ["none", "none"]
    assert os.environ["LABELTOOLS_PROGRESS"] == "plain"


def test_pool_workers_share_the_cores_among_opencv_threads() -> None:
    """Each worker's OpenCV pool gets its share of the cores, not all of them."""
    outcomes = run_tasks(opencv_threads, [Task("a"), Task("b")], options=_pool())
    assert [o.result for o in outcomes] == [threads_per_worker(2)] * 2
    here = run_tasks(opencv_threads, [Task("here")], options=ParallelOptions())
    assert here[0].result == opencv_threads()  # in-process: left as it is


# --- Dask specifics ------------------------------------------------------------------------


def test_dask_tasks_run_with_one_opencv_thread_and_restore_it(dask_address: str) -> None:
    import distributed

    def worker_threads() -> int:
        import cv2

        return int(cv2.getNumThreads())

    with distributed.Client(dask_address, set_as_default=False) as client:
        before = client.run(worker_threads)
    outcomes = run_tasks(
        opencv_threads,
        [Task(f"t{i}") for i in range(3)],
        options=ParallelOptions(cluster=dask_address),
    )
    assert [o.result for o in outcomes] == [1, 1, 1]
    with distributed.Client(dask_address, set_as_default=False) as client:
        assert client.run(worker_threads) == before  # the worker's own setting, back


def test_malloc_trimming_is_restored_in_dask_tasks(dask_address: str) -> None:
    outcomes = run_tasks(
        report_worker, [Task("a"), Task("b")], options=ParallelOptions(cluster=dask_address)
    )
    glibc = "CS_GNU_LIBC_VERSION" in getattr(os, "confstr_names", {})
    for outcome in outcomes:
        assert outcome.result is not None
        assert outcome.result["env_trim"] == "65536"  # the nanny's setting, undone by mallopt
        assert outcome.result["progress"] == "none"
        expected = {"M_MMAP_THRESHOLD": 32 << 20, "M_TRIM_THRESHOLD": 128 << 20}
        assert outcome.result["malloc"] == (expected if glibc else {})
    serial = run_tasks(report_worker, [Task("here")], options=ParallelOptions())
    assert serial[0].result is not None and serial[0].result["malloc"] is None


def profiler_state() -> bool | None:
    """Whether the Dask worker's statistical profiler runs during this task (None: no
    profiler here). Waits a little: the pause is handed to the worker's event loop."""
    time.sleep(0.3)
    found = _parallel._worker_profiler()
    return None if found is None else bool(found[0].is_running())


def _profilers_running(address: str) -> dict[str, bool]:
    import distributed

    def running(dask_worker: Any) -> bool:
        return bool(dask_worker.periodic_callbacks["profile"].is_running())

    with distributed.Client(address, set_as_default=False) as client:
        for _ in range(50):
            states: dict[str, bool] = client.run(running)
            if all(states.values()):
                break
            time.sleep(0.1)
    return states


def test_the_dask_profiler_is_paused_while_labeltools_tasks_run(dask_address: str) -> None:
    """Dask's 10 ms stack sampling costs a fifth of the CPU of labeltools' tasks: it is
    off while they run and on again afterwards."""
    assert all(_profilers_running(dask_address).values())
    outcomes = run_tasks(
        profiler_state,
        [Task(f"t{i}") for i in range(4)],
        options=ParallelOptions(cluster=dask_address),
    )
    assert [o.result for o in outcomes] == [False] * 4
    assert all(_profilers_running(dask_address).values())
    here = run_tasks(profiler_state, [Task("here")], options=ParallelOptions())
    assert here[0].result is None  # not on a Dask worker: nothing to pause


def test_a_scheduler_without_workers_fails_within_the_timeout() -> None:
    distributed = pytest.importorskip(
        "distributed", reason="the cluster extra (distributed) is not installed"
    )
    with distributed.LocalCluster(n_workers=0, dashboard_address=":0") as cluster:
        address = cluster.scheduler_address
        started = time.monotonic()
        with pytest.raises(ClusterError) as info:
            run_tasks(
                summarise,
                [Task("rec-0", (0, 3))],
                options=ParallelOptions(cluster=address, cluster_timeout_s=2),
            )
        took = time.monotonic() - started
    assert took < 8
    message = str(info.value)
    assert address in message
    assert "none joined within 2 s" in message
    assert f"dask worker {address}" in message


def test_an_unreachable_scheduler_is_a_cluster_error() -> None:
    pytest.importorskip("distributed", reason="the cluster extra (distributed) is not installed")
    with pytest.raises(ClusterError, match=r"cannot reach the Dask scheduler at tcp://127\.0"):
        run_tasks(
            summarise,
            [Task("rec-0", (0, 3))],
            options=ParallelOptions(cluster="tcp://127.0.0.1:9", cluster_timeout_s=1),
        )


def test_cluster_without_the_extra_is_one_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(DependencyError) as info:
        run_tasks(summarise, [Task("rec-0", (0, 3))], options=ParallelOptions(cluster="tcp://h:1"))
    assert str(info.value) == (
        "--cluster needs the cluster extra: pip install 'labeltools[cluster]'"
    )


def test_many_quick_tasks_do_not_fill_the_start_pipe() -> None:
    # Each task tells the parent it started; thousands must not block the workers.
    tasks = [Task(f"rec-{i}", (i, 0.0)) for i in range(3000)]
    outcomes = run_tasks(sleepy, tasks, options=_pool())
    assert [o.result for o in outcomes] == list(range(3000))


class KilledWorker(Exception):
    """Stands in for distributed.scheduler.KilledWorker (matched by name)."""


def test_dask_giving_up_on_dying_workers_is_a_worker_error_naming_the_task() -> None:
    run = _parallel._Run(sleepy, [Task("rec-0"), Task("rec-7")], False, None)
    error = _parallel._dask_error(run, 1, KilledWorker("attempted to run task 'x' on 3 workers"))
    assert isinstance(error, WorkerError)
    assert "died while running rec-7" in str(error)
    other = ValueError("boom")
    assert _parallel._dask_error(run, 1, other) is other
