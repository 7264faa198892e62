"""One execution layer for independent jobs: serially, in local processes, or on Ray.

Demo recording, rollouts within an episode and experiment seeds are independent
jobs. :func:`run_jobs` runs a list of :class:`Job` s on one of three backends and
returns a :class:`JobResult` per job, in the jobs' order:

- ``serial``: one after the other in this process (the default; what tests and
  debuggers want);
- ``local``: ``workers`` processes on this machine, joblib's loky process pool
  (the reusable executor: its workers, and what they keep in :func:`worker_cache`,
  live on across calls until idle for :data:`LOCAL_IDLE_TIMEOUT` seconds);
- ``ray``: Ray tasks (``pip install 'lfd_drake[cluster]'``). ``address=None`` starts
  a local instance with ``num_cpus=workers`` (shut down again at the end unless
  Ray was already initialised); ``"auto"`` or ``"HOST:PORT"`` connects to a running
  cluster (``ray start --head``), whose CPUs bound the parallelism.

A job is a module-level function and plain picklable keyword arguments: workers
build their own Drake objects (nothing of Drake is pickled), results come back as
plain data. Every job runs single-threaded (torch, BLAS, OpenMP) and carries its
seed, so its result does not depend on the backend or the worker count.

Failures never take the batch down:

- a job that raises an ``Exception`` gives ``JobResult.error`` (``"TypeName:
  message"``) with its seed and traceback, the other jobs complete;
- a worker that dies (segfault, ``os._exit``, the OOM killer) breaks a local pool:
  the jobs that finished are kept, the ones that had not started are re-run in a
  fresh pool, and the ones that had started are re-run *alone*, each in a
  one-process pool, so the crash is pinned on the job that causes it
  (``"WorkerCrashed: exit code 3"``) while the innocent ones complete. On Ray, tasks
  run with ``max_retries=0`` and ``ray.exceptions.*`` become errors.

A stop is not a failure: ``KeyboardInterrupt`` (Ctrl-C) or ``SystemExit`` (SIGTERM
with :func:`exit_on_sigterm`, or a job's ``sys.exit``) inside a job ends the whole
run and propagates to the caller, on every backend (the local pool's workers are
killed); the jobs finished before it are in the resume journal.

A batch started by a job of the local or Ray backend with ``backend="local"`` runs
serially inside that worker (the outer batch already keeps the cores busy; no
pool of pools).

Resume: with ``resume=PATH`` every finished job is appended to a journal (one JSON
line per job, its value pickled in base64, flushed and fsync'ed; a torn last line
after a kill is skipped). A re-run returns the journaled results of finished keys
without running them again (``JobResult.resumed``); failed jobs run again.

This module imports neither Drake nor torch at import time; joblib and ray are
imported when a backend needs them.
"""

from __future__ import annotations

import base64
import contextlib
import dataclasses as dc
import gc
import json
import os
import pickle
import re
import signal
import sys
import tempfile
import time
import traceback as tb_module
import warnings
from collections.abc import Callable, Hashable, Iterator, Sequence
from pathlib import Path
from typing import Any, TypedDict, TypeVar, Unpack

__all__ = [
    "BACKENDS",
    "Job",
    "JobResult",
    "RunOptions",
    "backend_session",
    "choose_backend",
    "exit_on_sigterm",
    "gc_paused",
    "iter_jobs",
    "read_journal",
    "run_jobs",
    "single_thread",
    "worker_cache",
]

T = TypeVar("T")

#: The backends :func:`run_jobs` knows.
BACKENDS = ("serial", "local", "ray")

#: Idle seconds after which the local pool's workers exit (and their caches go).
LOCAL_IDLE_TIMEOUT = 300

#: Environment of local workers: one thread per library, so that a job's numbers
#: do not depend on how many jobs share the machine.
_WORKER_ENV = {
    "OMP_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
}

#: Consecutive broken local pools with no started job to blame before giving up.
_MAX_UNATTRIBUTED_BREAKS = 2


@dc.dataclass(frozen=True)
class Job:
    """One independent unit of work: ``fn(**kwargs)``.

    Attributes:
        key: unique and stable across runs (resume and reports use it).
        fn: a module-level function (pickled by reference).
        kwargs: plain picklable arguments (no Drake objects).
        seed: the job's seed, reported with its failures.
    """

    key: str
    fn: Callable[..., Any]
    kwargs: dict[str, Any] = dc.field(default_factory=dict)
    seed: int | None = None


@dc.dataclass
class JobResult:
    """What became of one :class:`Job`.

    Attributes:
        key, seed: the job's.
        value: ``fn``'s return value (None if it failed).
        error: ``"TypeName: message"`` if it raised, or ``"WorkerCrashed: ..."`` if
            its worker process died.
        traceback: the formatted traceback's lines (None without one).
        seconds: wall time of the call in its worker.
        resumed: read back from the resume journal instead of run.
    """

    key: str
    seed: int | None
    value: Any = None
    error: str | None = None
    traceback: list[str] | None = None
    seconds: float = 0.0
    resumed: bool = False

    @property
    def ok(self) -> bool:
        return self.error is None


# --------------------------------------------------------------------------- workers

_CACHE: dict[Hashable, Any] = {}


def worker_cache(key: Hashable, factory: Callable[[], T]) -> T:
    """Per-process memo: ``factory()`` the first time ``key`` is asked for in this
    process, the same object afterwards.

    For what later jobs in the same worker can reuse, e.g. a built Drake diagram
    (workers of the local pool and of Ray live on across jobs; in the serial backend
    the cache is the main process's). The key must name everything the object
    depends on. Entries live as long as the process.
    """
    try:
        return _CACHE[key]
    except KeyError:
        value = _CACHE[key] = factory()
        return value


@contextlib.contextmanager
def gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off for the block (restored afterwards).

    For simulations whose Python systems make many short-lived objects: the
    collector then ran every few hundred allocations, 3-4 % of a rollout's CPU
    (docs/performance.md). Reference counting still frees everything that is
    not in a cycle; cycles wait for the next collection after the block."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


@contextlib.contextmanager
def single_thread() -> Iterator[None]:
    """torch, BLAS and OpenMP limited to one thread (restored afterwards)."""
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a dependency
        torch = None  # type: ignore[assignment]
    prev = torch.get_num_threads() if torch is not None else None
    if torch is not None:
        torch.set_num_threads(1)
    try:
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:  # pragma: no cover - threadpoolctl ships with sklearn
            limits: Any = contextlib.nullcontext()
        else:
            limits = threadpool_limits(limits=1)
        with limits:
            yield
    finally:
        if torch is not None and prev is not None:
            torch.set_num_threads(prev)


def _error_text(exc: BaseException) -> str:
    msg = str(exc)
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


#: True in a worker process of the local or Ray backend (set by its first job).
_IN_WORKER = False


def _execute(job: Job, marker: str | None = None, worker: bool = False) -> JobResult:
    """Runs one job where it lands (worker or main process); never raises for an
    ``Exception`` of the job (``KeyboardInterrupt`` and ``SystemExit`` stop the
    run: they propagate). ``marker``: a file created when the job starts (the
    local backend blames a crash on the jobs that had started). ``worker``: this
    is a worker process (nested ``local`` batches then run serially in it)."""
    global _IN_WORKER
    if worker:
        _IN_WORKER = True
    if marker is not None:
        Path(marker).touch()
    t0 = time.perf_counter()
    try:
        with single_thread():
            value = job.fn(**job.kwargs)
    except Exception as exc:  # noqa: BLE001 - this job's failure
        return JobResult(
            key=job.key,
            seed=job.seed,
            error=_error_text(exc),
            traceback=tb_module.format_exc().rstrip().splitlines(),
            seconds=time.perf_counter() - t0,
        )
    return JobResult(
        key=job.key, seed=job.seed, value=value, seconds=time.perf_counter() - t0
    )


def _failed(job: Job, error: str) -> JobResult:
    return JobResult(key=job.key, seed=job.seed, error=error)


# --------------------------------------------------------------------------- backends


def _run_serial(jobs: Sequence[Job]) -> Iterator[JobResult]:
    for job in jobs:
        yield _execute(job)


def _crash_text(exc: BaseException) -> str:
    """``"WorkerCrashed: exit code N"`` from loky's TerminatedWorkerError."""
    codes = re.findall(r"([A-Z0-9_]+)\((-?\d+)\)", str(exc))
    if codes:
        parts = [code if name == "EXIT" else f"{code} ({name})" for name, code in codes]
        return "WorkerCrashed: exit code " + ", ".join(parts)
    return f"WorkerCrashed: the worker process died ({type(exc).__name__})"


def _local_executor(workers: int) -> Any:
    from joblib.externals.loky import get_reusable_executor

    return get_reusable_executor(
        max_workers=workers, timeout=LOCAL_IDLE_TIMEOUT, env=dict(_WORKER_ENV)
    )


def _quiet_loky_shutdown_race() -> None:
    """Keeps a stop's output to its one line: loky's manager thread, shut down
    with ``kill_workers=True`` while jobs still wait in its queue, drops their
    work items and then looks one of them up again (a ``KeyError`` printed as
    "Exception in thread ExecutorManagerThread" after the workers are already
    killed). From the first stop on, that one exception of that thread is not
    printed; every other thread exception goes to the hook as before."""
    import threading

    previous = threading.excepthook
    if getattr(previous, "lfd_drake_quiet_loky", False):
        return

    def hook(args: Any) -> None:
        thread = args.thread
        if not (
            thread is not None
            and thread.name == "ExecutorManagerThread"
            and issubclass(args.exc_type, KeyError)
        ):
            previous(args)

    hook.lfd_drake_quiet_loky = True  # type: ignore[attr-defined]
    threading.excepthook = hook


def _run_local(jobs: Sequence[Job], workers: int) -> Iterator[JobResult]:
    """The loky pool; on a broken pool, the jobs that had not started go to a fresh
    pool and those that had started each to a one-process pool of their own, side
    by side, so only the guilty job crashes again."""
    from concurrent.futures import as_completed

    from joblib.externals.loky import ProcessPoolExecutor
    from joblib.externals.loky.process_executor import BrokenProcessPool

    order = {job.key: i for i, job in enumerate(jobs)}
    pending, suspects = list(jobs), []
    unattributed = 0
    round_ = 0
    with tempfile.TemporaryDirectory(prefix="lfd_drake_jobs_") as marks:
        while pending or suspects:
            round_ += 1
            marker = {
                j.key: os.path.join(marks, f"{round_}_{order[j.key]}") for j in pending
            }
            futures: dict[Any, tuple[Job, bool]] = {}
            solos = []
            ex = None
            if pending:
                ex = _local_executor(workers)
                for job in pending:
                    futures[ex.submit(_execute, job, marker[job.key], True)] = (
                        job,
                        False,
                    )
            for job in suspects:
                solos.append(ProcessPoolExecutor(max_workers=1, env=dict(_WORKER_ENV)))
                futures[solos[-1].submit(_execute, job, None, True)] = (job, True)
            broken: list[Job] = []
            crash: BaseException | None = None
            stopped = False
            try:
                for fut in as_completed(futures):
                    job, alone = futures[fut]
                    try:
                        yield fut.result()
                    except BrokenProcessPool as exc:
                        if alone:
                            yield _failed(job, _crash_text(exc))
                        else:
                            broken.append(job)
                            crash = exc
                    except Exception as exc:  # noqa: BLE001 - e.g. unpicklable result
                        yield _failed(job, _error_text(exc))
            except BaseException:
                # Stopped from outside (the consumer closed the iterator, an
                # interrupt, SIGTERM in the CLI): the running jobs' results are not
                # wanted, so their workers go too instead of running on, orphaned.
                # The futures are left to the shutdown: loky's manager thread sets
                # an exception on each pending one, and a future cancelled under it
                # makes that thread fail and the interpreter's exit hang.
                stopped = True
                if ex is not None:
                    _quiet_loky_shutdown_race()
                    ex.shutdown(wait=False, kill_workers=True)
                raise
            finally:
                if not stopped:
                    for fut in futures:
                        fut.cancel()
                for solo in solos:
                    solo.shutdown(wait=True, kill_workers=True)
            broken.sort(key=lambda j: order[j.key])
            suspects = [j for j in broken if os.path.exists(marker[j.key])]
            pending = [j for j in broken if not os.path.exists(marker[j.key])]
            if broken and not suspects:
                unattributed += 1
                if unattributed >= _MAX_UNATTRIBUTED_BREAKS:
                    assert crash is not None
                    for job in pending:
                        yield _failed(job, _crash_text(crash) + " outside any job")
                    return
            else:
                unattributed = 0


_RAY_REMOTE: Any = None


def _ray_error(exc: BaseException) -> str:
    import ray.exceptions as rex

    if isinstance(exc, rex.WorkerCrashedError):
        return "WorkerCrashed: the Ray worker process died (WorkerCrashedError)"
    if isinstance(exc, rex.OutOfMemoryError):
        return "WorkerCrashed: killed by Ray's memory monitor (OutOfMemoryError)"
    cause = getattr(exc, "cause", None)  # RayTaskError: what the task raised
    if isinstance(cause, BaseException):
        return _error_text(cause)
    first = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {first[0] if first else ''}".rstrip(": ")


@contextlib.contextmanager
def _ray_session(workers: int, address: str | None) -> Iterator[None]:
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            "the ray backend needs Ray: pip install 'lfd_drake[cluster]'"
        ) from e
    started = False
    if not ray.is_initialized():
        if address is None:
            ray.init(num_cpus=workers, include_dashboard=False)
        else:
            ray.init(address=address)
        started = True
    try:
        yield
    finally:
        if started:
            ray.shutdown()


@contextlib.contextmanager
def backend_session(
    backend: str = "serial", workers: int = 1, address: str | None = None
) -> Iterator[None]:
    """Keeps a backend up across several :func:`run_jobs` calls (e.g. one per
    episode), so workers and their :func:`worker_cache` survive between calls.

    ``ray``: initialises Ray once (a local instance with ``address=None``) and shuts
    it down at the end if it started it; the calls inside reuse it. ``local``: the
    loky pool already lives on between calls (:data:`LOCAL_IDLE_TIMEOUT`); this
    starts it now. ``serial``: nothing to do.
    """
    backend = choose_backend(backend, int(workers), address)
    if backend == "ray":
        with _ray_session(int(workers), address):
            yield
        return
    if backend == "local":
        _local_executor(int(workers))
    yield


def _run_ray(
    jobs: Sequence[Job], workers: int, address: str | None
) -> Iterator[JobResult]:
    global _RAY_REMOTE
    import ray

    with _ray_session(workers, address):
        if _RAY_REMOTE is None:
            _RAY_REMOTE = ray.remote(num_cpus=1, max_retries=0)(_execute)
        refs = {_RAY_REMOTE.remote(job, None, True): job for job in jobs}
        waiting = list(refs)
        try:
            while waiting:
                done, waiting = ray.wait(waiting, num_returns=1)
                for ref in done:
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as exc:
                        # One line of error; the rest (Ray's traceback) apart.
                        lines = _ray_error(exc).splitlines() or [type(exc).__name__]
                        result = _failed(refs[ref], lines[0])
                        result.traceback = lines[1:] or None
                        yield result
        finally:
            for ref in waiting:
                with contextlib.suppress(Exception):
                    ray.cancel(ref, force=True)


# --------------------------------------------------------------------------- journal


def _encode(result: JobResult) -> bytes:
    rec: dict[str, Any] = {
        "key": result.key,
        "seed": result.seed,
        "error": result.error,
        "traceback": result.traceback,
        "seconds": result.seconds,
    }
    if result.ok:
        rec["value"] = base64.b64encode(
            pickle.dumps(result.value, protocol=pickle.HIGHEST_PROTOCOL)
        ).decode("ascii")
    return (json.dumps(rec) + "\n").encode("utf-8")


def read_journal(path: str | os.PathLike[str]) -> dict[str, JobResult]:
    """The results in a resume journal, by key (the last line of a key wins).

    Torn or unreadable lines (a run killed mid-write) are skipped with a
    ``RuntimeWarning`` naming the file and line.
    """
    path = Path(path)
    out: dict[str, JobResult] = {}
    if not path.exists():
        return out
    bad: list[int] = []
    with open(path, "rb") as f:
        for n, line in enumerate(f, start=1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
                value = (
                    pickle.loads(base64.b64decode(rec["value"]))
                    if rec.get("error") is None
                    else None
                )
                out[rec["key"]] = JobResult(
                    key=rec["key"],
                    seed=rec.get("seed"),
                    value=value,
                    error=rec.get("error"),
                    traceback=rec.get("traceback"),
                    seconds=float(rec.get("seconds", 0.0)),
                    resumed=True,
                )
            except Exception:  # noqa: BLE001 - a torn line: skipped
                bad.append(n)
    if bad:
        warnings.warn(
            f"{path}: skipped torn or unreadable line(s) {bad}; those jobs run again",
            RuntimeWarning,
            stacklevel=2,
        )
    return out


class _Journal:
    """Append-only JSON lines; each line flushed and fsync'ed under a file lock."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(path, "ab")  # noqa: SIM115 - closed by close()
        self._path = path

    def append(self, result: JobResult) -> None:
        import fcntl

        try:
            line = _encode(result)
        except Exception as exc:  # noqa: BLE001 - the job just runs again next time
            warnings.warn(
                f"{self._path}: cannot journal {result.key!r} ({_error_text(exc)})",
                RuntimeWarning,
                stacklevel=3,
            )
            return
        fcntl.flock(self._f.fileno(), fcntl.LOCK_EX)
        try:
            # A torn last line of a killed run must not swallow this one.
            size = os.fstat(self._f.fileno()).st_size
            if size:
                with open(self._path, "rb") as r:
                    r.seek(size - 1)
                    if r.read(1) != b"\n":
                        line = b"\n" + line
            self._f.write(line)
            self._f.flush()
            os.fsync(self._f.fileno())
        finally:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)

    def close(self) -> None:
        self._f.close()


# --------------------------------------------------------------------------- driver


def choose_backend(
    backend: str | None, workers: int, address: str | None = None
) -> str:
    """``backend``, or when None: ``ray`` with an ``address``, ``local`` for more
    than one worker, else ``serial``. Raises ``ValueError`` for a bad choice."""
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend is None:
        backend = "ray" if address else ("local" if workers > 1 else "serial")
    if backend not in BACKENDS:
        raise ValueError(
            f"backend must be one of {', '.join(BACKENDS)}; got {backend!r}"
        )
    if address is not None and backend != "ray":
        raise ValueError(f"address {address!r} is for the ray backend, not {backend!r}")
    return backend


def exit_on_sigterm() -> None:
    """Make SIGTERM (a scheduler's cancel or time limit, ``kill``) raise
    ``SystemExit(143)`` in the main thread, so a run unwinds as on Ctrl-C: files
    being written are abandoned atomically and the local pool's workers are killed
    instead of being left behind. Does nothing outside the main thread (where
    Python cannot set signal handlers); the CLI calls it."""
    import threading

    def _raise(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _raise)


class RunOptions(TypedDict, total=False):
    """The keyword options of :func:`iter_jobs` and :func:`run_jobs` (documented
    there; :meth:`lfd_drake.experiments.settings.Execution.execution` gives the
    first three)."""

    backend: str
    workers: int
    address: str | None
    resume: str | os.PathLike[str] | None
    progress: bool | str


def iter_jobs(
    jobs: Sequence[Job],
    *,
    backend: str = "serial",
    workers: int = 1,
    address: str | None = None,
    resume: str | os.PathLike[str] | None = None,
    progress: bool | str = False,
) -> Iterator[JobResult]:
    """Runs independent jobs, yielding each one's :class:`JobResult` as soon as it
    is there (journaled ones first, then in completion order).

    Args:
        jobs: jobs with unique keys.
        backend: ``serial``, ``local`` (loky processes) or ``ray``.
        workers: processes (``local``); CPUs of the local Ray instance (``ray``
            without ``address``; a cluster's own CPUs bound it otherwise).
        address: ``ray`` only: ``"auto"`` or ``"HOST:PORT"`` of a running cluster;
            None starts (and afterwards stops) a local instance.
        resume: a journal file: finished jobs are appended as they finish; jobs
            it holds as finished are not run again but returned from it; failed
            ones run again.
        progress: a tqdm bar on stderr (a string: its description).

    A job that raises or whose worker dies comes back with ``error`` set; the
    others are unaffected (module docstring). Raises ``ValueError`` / ``TypeError``
    for bad arguments (duplicate keys, an unknown backend).
    """
    from tqdm import tqdm

    backend = choose_backend(backend, int(workers), address)
    workers = int(workers)
    if backend == "local" and _IN_WORKER:
        backend = "serial"  # a job's own batch: its worker is one of the cores
    jobs = list(jobs)
    seen: set[str] = set()
    for job in jobs:
        if not isinstance(job, Job):
            raise TypeError(f"expected Job, got {type(job).__name__}")
        if job.key in seen:
            raise ValueError(f"job key {job.key!r} given twice")
        if not callable(job.fn):
            raise TypeError(f"job {job.key!r}: fn is not callable")
        seen.add(job.key)

    journal: _Journal | None = None
    done: dict[str, JobResult] = {}
    if resume is not None:
        done = {k: r for k, r in read_journal(resume).items() if r.ok and k in seen}
        journal = _Journal(Path(resume))
    todo = [job for job in jobs if job.key not in done]

    desc = progress if isinstance(progress, str) else "jobs"
    bar = tqdm(
        total=len(jobs),
        initial=len(jobs) - len(todo),
        desc=desc,
        disable=not progress,
        file=sys.stderr,
    )
    try:
        for job in jobs:
            if job.key in done:
                yield done[job.key]
        if not todo:
            return
        if backend == "serial":
            results = _run_serial(todo)
        elif backend == "local":
            results = _run_local(todo, workers)
        else:
            results = _run_ray(todo, workers, address)
        failed = 0
        try:
            for result in results:
                if journal is not None:
                    journal.append(result)
                failed += not result.ok
                if failed:
                    bar.set_postfix(failed=failed, refresh=False)
                bar.update(1)
                yield result
        finally:
            results.close()
    finally:
        bar.close()
        if journal is not None:
            journal.close()


def run_jobs(jobs: Sequence[Job], **options: Unpack[RunOptions]) -> list[JobResult]:
    """Runs independent jobs; one :class:`JobResult` per job, in the jobs' order.

    The options (:class:`RunOptions`) and the handling of failures are those of
    :func:`iter_jobs`, which this collects.
    """
    by_key = {r.key: r for r in iter_jobs(jobs, **options)}
    return [by_key[job.key] for job in jobs]
