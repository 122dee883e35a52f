"""Run one task per recording: in-process, on a pool of worker processes, or on Dask.

A task is a module-level function called with paths and small options; it reads its
recording, writes its outputs and returns a small picklable summary. :func:`run_tasks`
runs a list of them on the executor :class:`ParallelOptions` chooses:

- ``workers=1`` (default): serially in the calling thread; no pickling, and an exception
  propagates unchanged.
- ``workers=N``: a :class:`concurrent.futures.ProcessPoolExecutor` (``forkserver``).
- ``cluster=ADDRESS``: a Dask ``distributed`` cluster (the ``cluster`` extra), through
  ``Client.get_executor()``.

- INVARIANT: images and tables never travel through the executor or the scheduler: a task
  gets paths and options and returns a small summary; the data stays on the filesystem
  every worker sees.
- INVARIANT: outcomes come back in task order (``outcomes[i]`` is ``tasks[i]``) whatever
  order the tasks finish in; ``on_done`` is called in the parent as each one finishes.
- INVARIANT: without ``keep_going`` the first failure stops the run: tasks not started are
  cancelled, running ones are waited for, and the failure of the lowest index among those
  finished is raised in the parent as the same class with the same message.
- INVARIANT: a worker that dies (SIGKILL, out of memory) is a :class:`WorkerError` naming
  the task it was running, never a hang; with ``keep_going`` the pool's tasks it took down
  with it run again on a fresh pool (Dask retries them itself).
- INVARIANT: tasks never print progress (``LABELTOOLS_PROGRESS=none`` in workers); pool
  workers ignore SIGINT, and Ctrl-C in the parent cancels what has not started and
  terminates them without waiting for long tasks (on Dask: cancels the cluster's tasks).
- INVARIANT: ``import labeltools`` and ``labeltools --help`` never import ``distributed``.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import math
import multiprocessing
import os
import pickle
import signal
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Executor, Future, wait
from concurrent.futures.process import BrokenProcessPool, ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Generic, TypeAlias, TypeVar

from labeltools._threads import opencv_threads, set_opencv_threads, threads_per_worker
from labeltools.errors import (
    ClusterError,
    DependencyError,
    LabeltoolsError,
    ParameterError,
    WorkerError,
)

if TYPE_CHECKING:
    from multiprocessing.queues import SimpleQueue

__all__ = [
    "MAX_WORKERS",
    "ParallelOptions",
    "Task",
    "TaskOutcome",
    "cluster_address",
    "malloc_tuning",
    "run_tasks",
]

R = TypeVar("R")
#: What runs in a worker: ``wrapper(index, fn, args, kwargs)`` calls ``fn(*args, **kwargs)``.
_Wrapper: TypeAlias = Callable[[int, Callable[..., Any], tuple[Any, ...], Mapping[str, Any]], Any]

#: Most worker processes accepted.
MAX_WORKERS = 256
CLUSTER_EXTRA = "--cluster needs the cluster extra: pip install 'labeltools[cluster]'"
_CLUSTER_ENV = ("LABELTOOLS_CLUSTER", "DASK_SCHEDULER_ADDRESS")

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: What a Dask task sets instead of the nanny's ``MALLOC_TRIM_THRESHOLD_=65536``. Setting any
#: threshold (the env var too) turns off glibc's dynamic mmap threshold, so every array over
#: 128 KiB is a fresh mmap, page-faulted in and unmapped when freed. On a numpy/cv2 loop over
#: 640x480 images (cvtColor, GaussianBlur, astype, diff, resize; 2 cores): 3.1 s CPU with
#: glibc's defaults, 7.6 s with the nanny's setting (4.1 s of it in the kernel, 1.0 M minor
#: faults), 7.2 s with only the trim threshold raised, 3.0 s with only the mmap threshold
#: raised, 1.8 s with both (no faults); in a task on a real LocalCluster worker, 8.2 s
#: without and 2.1 s with. Both, then: freed memory up to 128 MiB stays in the process,
#: which a worker running one recording at a time can afford.
_MALLOC_SETTINGS = (
    ("M_MMAP_THRESHOLD", _M_MMAP_THRESHOLD, 32 << 20),  # glibc's maximum on 64-bit
    ("M_TRIM_THRESHOLD", _M_TRIM_THRESHOLD, 128 << 20),
)
#: This process's worker state: the queue telling the parent which task runs where
#: (``started``), and the mallopt settings applied (``malloc``).
_worker: dict[str, Any] = {"started": None, "malloc": None}


@dataclass(frozen=True)
class ParallelOptions:
    """Where the tasks run.

    Args:
        workers: worker processes on this machine (1: in-process, serially).
        cluster: a Dask scheduler address (``tcp://host:8786``); the cluster's workers run
            the tasks, so ``workers`` must stay 1.
        cluster_timeout_s: how long to wait for the scheduler, and for at least one worker.
    """

    workers: int = 1
    cluster: str | None = None
    cluster_timeout_s: float = 60.0

    def __post_init__(self) -> None:
        w = self.workers
        if isinstance(w, bool) or not isinstance(w, int) or not 1 <= w <= MAX_WORKERS:
            raise ParameterError(f"workers must be an integer from 1 to {MAX_WORKERS}, not {w!r}")
        if self.cluster is not None:
            if not isinstance(self.cluster, str) or not self.cluster.strip():
                raise ParameterError(
                    f"cluster must be a Dask scheduler address such as tcp://host:8786, "
                    f"not {self.cluster!r}"
                )
            if w != 1:
                raise ParameterError(
                    f"workers={w} and cluster={self.cluster!r} were both given: on a cluster "
                    f"the tasks run on its workers (start more with: dask worker "
                    f"{self.cluster} --nworkers N); give one or the other"
                )
        t = self.cluster_timeout_s
        if isinstance(t, bool) or not isinstance(t, int | float) or not 0 < t < math.inf:
            raise ParameterError(
                f"cluster_timeout_s must be a finite number of seconds > 0, not {t!r}"
            )

    def describe(self) -> str:
        """``in-process``, ``2 worker processes`` or ``Dask cluster at tcp://...``."""
        if self.cluster is not None:
            return f"Dask cluster at {self.cluster}"
        if self.workers == 1:
            return "in-process"
        return f"{self.workers} worker processes"


@dataclass(frozen=True)
class Task:
    """One call ``fn(*args, **kwargs)``; ``label`` (the recording's name) is for messages."""

    label: str
    args: tuple[Any, ...] = ()
    kwargs: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class TaskOutcome(Generic[R]):
    """What one task gave: its result, or (with ``keep_going``) its error as one line."""

    index: int
    label: str
    result: R | None
    error: str | None
    error_type: str | None

    @property
    def ok(self) -> bool:
        return self.error is None


def cluster_address(explicit: str | None) -> str | None:
    """The Dask scheduler to use: ``explicit``, else ``LABELTOOLS_CLUSTER``, else
    ``DASK_SCHEDULER_ADDRESS``, else None (no cluster)."""
    if explicit:
        return explicit
    for name in _CLUSTER_ENV:
        value = os.environ.get(name, "").strip()
        if value:
            return value
    return None


def malloc_tuning() -> dict[str, int] | None:
    """The mallopt settings a Dask task applied in this process (None: none applied)."""
    tuned: dict[str, int] | None = _worker["malloc"]
    return None if tuned is None else dict(tuned)


def run_tasks(
    fn: Callable[..., R],
    tasks: Sequence[Task],
    *,
    options: ParallelOptions,
    keep_going: bool = False,
    on_done: Callable[[TaskOutcome[R]], None] | None = None,
) -> list[TaskOutcome[R]]:
    """Run ``fn(*task.args, **task.kwargs)`` for every task; outcomes in task order.

    Args:
        fn: a module-level function (workers import it by name).
        tasks: what to run.
        options: where to run it.
        keep_going: a failed task becomes an outcome with ``error`` set and the others
            run; without it the first failure is raised (see the module's invariants).
        on_done: called in the parent with each outcome as its task finishes.

    Raises:
        LabeltoolsError: a task's (without ``keep_going``), :class:`WorkerError` for a
            worker that died, :class:`ClusterError` for a cluster that cannot run tasks,
            :class:`DependencyError` for ``cluster`` without the ``cluster`` extra.
    """
    if not isinstance(options, ParallelOptions):
        raise ParameterError(f"options must be ParallelOptions, not {type(options).__name__}")
    tasks = list(tasks)
    for i, task in enumerate(tasks):
        if not isinstance(task, Task):
            raise ParameterError(f"tasks[{i}] must be a Task, not {type(task).__name__}")
    run = _Run(fn, tasks, keep_going, on_done)
    if not tasks:
        return []
    if options.cluster is not None:
        _run_dask(run, options)
    elif options.workers == 1:
        _run_serial(run)
    else:
        _run_pool(run, min(options.workers, len(tasks)))
    run.raise_first_failure()
    return run.results()


def _one_line(exc: BaseException) -> str:
    try:
        text = " ".join(part.strip() for part in str(exc).splitlines() if part.strip())
    except Exception:  # e.g. KilledWorker's __str__ needs scheduler state a copy lacks
        text = ""
    if isinstance(exc, LabeltoolsError):
        return text
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


class _Run(Generic[R]):
    """The outcomes of one :func:`run_tasks` call, filled in as tasks finish."""

    def __init__(
        self,
        fn: Callable[..., R],
        tasks: list[Task],
        keep_going: bool,
        on_done: Callable[[TaskOutcome[R]], None] | None,
    ) -> None:
        self.fn = fn
        self.tasks = tasks
        self.keep_going = keep_going
        self.on_done = on_done
        self.outcomes: list[TaskOutcome[R] | None] = [None] * len(tasks)
        self.failures: dict[int, BaseException] = {}
        #: Turns an executor's own error for task ``i`` into a labeltools one.
        self.translate: Callable[[int, BaseException], BaseException] = lambda i, exc: exc

    @property
    def stopping(self) -> bool:
        return bool(self.failures) and not self.keep_going

    def finish(self, index: int, result: R | None, exc: BaseException | None) -> None:
        label = self.tasks[index].label
        if exc is None:
            outcome = TaskOutcome(index, label, result, None, None)
        else:
            self.failures[index] = exc
            outcome = TaskOutcome(index, label, None, _one_line(exc), type(exc).__name__)
        self.outcomes[index] = outcome
        if self.on_done is not None:
            self.on_done(outcome)

    def raise_first_failure(self) -> None:
        if self.stopping:
            raise self.failures[min(self.failures)]

    def results(self) -> list[TaskOutcome[R]]:
        return [o for o in self.outcomes if o is not None]  # every path fills them all

    def drive(
        self,
        submit: Callable[[int], Future[Any]],
        todo: list[int],
        poll: Callable[[], None] | None = None,
    ) -> list[int]:
        """Submit ``todo``, record outcomes as they finish (``poll`` after each wait); the
        indices a broken pool lost."""
        futures = {submit(i): i for i in todo}
        not_done: set[Future[Any]] = set(futures)
        lost: list[int] = []
        while not_done:
            done, not_done = wait(not_done, return_when=FIRST_COMPLETED)
            if poll is not None:
                poll()
            for future in sorted(done, key=futures.__getitem__):
                index = futures[future]
                if future.cancelled():
                    continue
                exc = future.exception()
                if isinstance(exc, BrokenProcessPool):
                    lost.append(index)
                    continue
                if exc is not None:
                    self.finish(index, None, self.translate(index, exc))
                else:
                    self.finish(index, future.result(), None)
            if self.stopping:
                for future in not_done:
                    future.cancel()  # running ones cannot be: they are waited for
        return lost


def _run_serial(run: _Run[R]) -> None:
    for i, task in enumerate(run.tasks):
        try:
            result = run.fn(*task.args, **task.kwargs)
        except Exception as exc:
            run.finish(i, None, exc)
            if not run.keep_going:
                raise
        else:
            run.finish(i, result, None)


def _guarded_call(fn: Callable[..., Any], args: tuple[Any, ...], kwargs: Mapping[str, Any]) -> Any:
    """``fn(*args, **kwargs)``; an exception that cannot be pickled back is replaced by a
    RuntimeError with its type and message, so the parent always learns what happened."""
    try:
        return fn(*args, **kwargs)
    except Exception as exc:
        try:
            pickle.loads(pickle.dumps(exc))
        except Exception:
            raise RuntimeError(_one_line(exc)) from None
        raise


# --- worker processes ------------------------------------------------------------------


def _init_pool_worker(started: SimpleQueue[tuple[int, int]], cv_threads: int) -> None:
    _worker["started"] = started
    os.environ["LABELTOOLS_PROGRESS"] = "none"
    # The process is ours for its whole life: its share of the cores, not restored. With
    # OpenCV's default (every core) in each of 2 workers on 2 cores, 8 aruco-track runs
    # took 12.3 s of CPU and 1.21x the in-process time; with one thread each, 10.2 s, 1.40x.
    set_opencv_threads(cv_threads)
    # Ctrl-C reaches the whole process group: the parent decides, and terminates us.
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_call(
    index: int, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: Mapping[str, Any]
) -> Any:
    started = _worker["started"]
    if started is not None:  # tells the parent which task this process runs, should it die
        started.put((index, os.getpid()))
    return _guarded_call(fn, args, kwargs)


def _death(exitcode: int | None) -> str:
    if exitcode is None or exitcode >= 0:
        return "for an unknown reason" if exitcode is None else f"exited with status {exitcode}"
    name = signal.Signals(-exitcode).name if -exitcode in signal.valid_signals() else "a signal"
    oom = ", as the out-of-memory killer does" if -exitcode == signal.SIGKILL else ""
    return f"killed by {name}{oom}"


#: Imported once by the fork server, so that every worker forked from it starts with them
#: (the first server of a process fixes the list). Without them each worker imported its
#: own NumPy, pandas, Arrow, OpenCV and rosbags: bag-extract of 8 bags on 2 workers took
#: 8.5 s more CPU than in-process and ran 1.06x faster; with them 1.71x at the same CPU.
#: A module that cannot be imported is skipped by the server.
_PRELOAD = (
    "labeltools",
    "numpy",
    "pandas",
    "pyarrow.parquet",
    "cv2",
    "rosbags.highlevel",
    "labeltools.bags.extraction",
    "labeltools.tracking.many",
    "labeltools.onboard_many",
)


def _run_pool(run: _Run[R], workers: int) -> None:
    # forkserver: workers are forked from a small server process started fresh (fork+exec)
    # with labeltools preloaded, so they inherit none of the parent's threads (the
    # fingerprint thread, encode pools: fork would copy their held locks) yet start in a
    # fork's time. Measured on 2 cores, 2 workers, first round trip / per no-op task: fork
    # 14-16 ms / 0.27-0.30 ms, forkserver 145-186 ms / 0.22-0.32 ms, spawn 148-336 ms /
    # 0.27-0.49 ms; with numpy, cv2 and pyarrow imported by the task: fork 350-490 ms,
    # forkserver 480-530 ms, spawn 640-740 ms. Per recording (minutes) all of it is noise.
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload([*_PRELOAD, run.fn.__module__])
    todo = list(range(len(run.tasks)))
    while todo:
        started: SimpleQueue[tuple[int, int]] = ctx.SimpleQueue()
        pid_of: dict[int, int] = {}  # task -> the worker process that started it
        drain = functools.partial(_drain, started, pid_of)
        executor = ProcessPoolExecutor(
            workers,
            mp_context=ctx,
            initializer=_init_pool_worker,
            initargs=(started, threads_per_worker(workers)),
        )
        # Private, for exit codes after a crash: the dict is filled as workers start.
        processes: dict[int, Any] | None = getattr(executor, "_processes", None)
        try:
            lost = run.drive(functools.partial(_submit, executor, run, _pool_call), todo, drain)
        except BaseException:
            _terminate(executor)
            raise
        executor.shutdown(wait=True)
        drain()
        started.close()
        todo = _after_break(run, lost, pid_of, processes or {}) if lost else []


def _drain(started: SimpleQueue[tuple[int, int]], pid_of: dict[int, int]) -> None:
    while not started.empty():  # read as we go: a full pipe would block the workers
        index, pid = started.get()
        pid_of[index] = pid


def _submit(executor: Executor, run: _Run[R], wrapper: _Wrapper, i: int) -> Future[Any]:
    task = run.tasks[i]
    return executor.submit(wrapper, i, run.fn, task.args, task.kwargs)


def _after_break(
    run: _Run[R], lost: list[int], pid_of: dict[int, int], processes: dict[int, Any]
) -> list[int]:
    """Blame the task(s) whose process died; the lost tasks to run again (keep_going)."""
    exitcode = {pid: p.exitcode for pid, p in processes.items()}
    running = [i for i in lost if i in pid_of]
    # The pool terminates (SIGTERM) the survivors after one dies: those are not to blame.
    blamed = [i for i in running if exitcode.get(pid_of[i]) != -signal.SIGTERM]
    blamed = blamed or running or lost  # always blame someone: every round makes progress
    for i in blamed:
        pid = pid_of.get(i)
        how = _death(None if pid is None else exitcode.get(pid))
        who = f"worker process {pid}" if pid is not None else "a worker process"
        others = [run.tasks[j].label for j in blamed if j != i]
        also = f" (or the one running {', '.join(others)})" if others else ""
        run.finish(
            i,
            None,
            WorkerError(
                f"{who} died while running {run.tasks[i].label}{also}: {how}; "
                f"if it ran out of memory, use fewer workers"
            ),
        )
    if run.stopping:
        return []
    return [i for i in lost if i not in blamed]


def _terminate(executor: Executor) -> None:
    """Cancel what has not started and end the worker processes now (Ctrl-C, on_done)."""
    processes = list((getattr(executor, "_processes", None) or {}).values())
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)


# --- Dask ------------------------------------------------------------------------------


@functools.cache
def _mallopt() -> Callable[[int, int], int] | None:
    """glibc's ``mallopt``, or None off glibc."""
    if "CS_GNU_LIBC_VERSION" not in getattr(os, "confstr_names", {}):
        return None
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt


def _tune_malloc() -> None:
    """Undo the nanny's ``MALLOC_TRIM_THRESHOLD_`` (see :data:`_MALLOC_SETTINGS`); glibc only.

    Applied before every task, not once per process: it costs two calls, and whatever ran
    on the worker before may have changed them.
    """
    mallopt = _mallopt()
    applied = (
        {} if mallopt is None else {n: v for n, p, v in _MALLOC_SETTINGS if mallopt(p, v) == 1}
    )
    _worker["malloc"] = applied


#: Dask workers sample the Python stack of every running task every 10 ms (their statistical
#: profiler, ``distributed.worker.profile``). On labeltools' tasks, whose readers are Python
#: loops, that cost a fifth of the CPU: 8 recordings through bag-extract on a LocalCluster of
#: 2 workers took 24 s of worker CPU with it and 19-20 s without (the process pool: 17-19 s).
#: It is paused while labeltools tasks run on a worker and started again after the last one.
_profiler: dict[str, Any] = {"tasks": 0, "was_running": False}
_profiler_lock = threading.Lock()


def _worker_profiler() -> tuple[Any, Any] | None:
    """(the profile callback, the worker's event loop) of the Dask worker running this
    task, or None (not on a Dask worker, or its profiler is off in its config)."""
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return None
    callback = getattr(worker, "periodic_callbacks", {}).get("profile")
    return None if callback is None else (callback, worker.loop)


@contextlib.contextmanager
def _profiler_paused() -> Iterator[None]:
    """Pause the worker's statistical profiler around a task (see :data:`_profiler`).

    Tornado's callbacks belong to the worker's event loop: they are stopped and started
    from there (``add_callback`` is the thread-safe way in), so the last samples may still
    be taken just after the task starts.
    """
    found = _worker_profiler()
    if found is None:
        yield
        return
    callback, loop = found
    with _profiler_lock:
        _profiler["tasks"] += 1
        if _profiler["tasks"] == 1:
            _profiler["was_running"] = bool(callback.is_running())
            loop.add_callback(callback.stop)
    try:
        yield
    finally:
        with _profiler_lock:
            _profiler["tasks"] -= 1
            if _profiler["tasks"] == 0 and _profiler["was_running"]:
                loop.add_callback(callback.start)


def _dask_call(
    index: int, fn: Callable[..., Any], args: tuple[Any, ...], kwargs: Mapping[str, Any]
) -> Any:
    _tune_malloc()
    os.environ["LABELTOOLS_PROGRESS"] = "none"
    # One OpenCV thread per task, as the nanny gives OpenMP and BLAS one thread per worker
    # (a worker's task slots are its share of the node's cores).
    with _profiler_paused(), opencv_threads(1):
        return _guarded_call(fn, args, kwargs)


def _dask_error(run: _Run[R], index: int, exc: BaseException) -> BaseException:
    """Dask gives up on a task whose workers keep dying with ``KilledWorker``."""
    if type(exc).__name__ != "KilledWorker":
        return exc
    return WorkerError(
        f"Dask workers died while running {run.tasks[index].label} (killed, or out of "
        f"memory? give them more with dask worker --memory-limit): {_one_line(exc)}"
    )


def _run_dask(run: _Run[R], options: ParallelOptions) -> None:
    # A LocalCluster of your own can skip the nanny's setting at the source, before its
    # workers start: dask.config.set({"distributed.nanny.pre-spawn-environ.
    # MALLOC_TRIM_THRESHOLD_": None}) or the same key in ~/.config/dask/distributed.yaml;
    # each task also resets it (_tune_malloc), for clusters started by someone else.
    try:
        import distributed
    except ImportError:
        raise DependencyError(CLUSTER_EXTRA) from None
    dask: Any = distributed  # untyped
    address = options.cluster
    timeout = options.cluster_timeout_s
    try:
        client = dask.Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError) as exc:
        raise ClusterError(
            f"cannot reach the Dask scheduler at {address} within {timeout:g} s "
            f"({_one_line(exc)}); start one with: dask scheduler"
        ) from None
    try:
        try:
            client.wait_for_workers(1, timeout=timeout)
        except TimeoutError:
            raise ClusterError(
                f"the Dask scheduler at {address} has no workers: none joined within "
                f"{timeout:g} s; start one with: dask worker {address}"
            ) from None
        run.translate = functools.partial(_dask_error, run)
        # pure=False: two tasks with the same arguments are two runs, not one cached key.
        executor = client.get_executor(pure=False)

        submit = functools.partial(_submit, executor, run, _dask_call)
        try:
            run.drive(submit, list(range(len(run.tasks))))
        except BaseException:
            executor.shutdown(wait=False)  # cancels the tasks on the cluster
            raise
    finally:
        client.close(timeout=min(timeout, 10.0))
