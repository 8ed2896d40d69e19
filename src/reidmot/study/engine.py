"""Execution of a study grid: tasks with dependencies, run in a local process pool or as Ray tasks.

A task is a picklable ``(function, spec)`` pair whose function is a top-level function of this package
(so a Ray worker or a spawned process can import it); it writes its own result file atomically and
returns a small dict. The scheduler submits a task once every task it depends on has finished, and
advances one progress bar for the whole grid. Tasks whose result file is already complete are never
submitted (the caller leaves them out and counts them as done), so an interrupted grid resumes.

Backends:

* ``local`` (default): ``workers`` processes (``spawn``), or in this process when ``workers`` is 1.
  Needs nothing beyond the core dependencies.
* ``ray``: each task is a Ray task (``num_cpus=1``) on a local Ray instance started for the run
  (``workers`` CPUs) or, with ``address``, on an existing cluster (``ray.init(address=...)``; its workers
  must be able to import this version of reidmot and read the output folder). Needs ``pip install -e
  ".[study]"``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

BACKENDS = ("local", "ray")


def digest(obj) -> str:
    """A task's content key: the first 16 hex digits of the SHA-256 of ``obj`` as sorted JSON."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def read_json(path) -> dict | None:
    """A task's result file, or ``None`` when it is missing or unreadable (a torn write counts as missing)."""
    import json
    from pathlib import Path

    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return None


def machine_label() -> str:
    """The machine a task ran on, for the records and the figures: host name, CPU, core count."""
    import os
    import platform

    cpu = platform.processor() or platform.machine()
    return f"{platform.node() or 'host'} ({cpu}, {os.cpu_count()} CPU cores)"


def finished_result(path, key: str) -> dict | None:
    """The result stored in ``path`` when it was made with content key ``key`` (the task is then skipped)."""
    rec = read_json(path)
    return rec if rec and rec.get("key") == key else None


@dataclass
class Task:
    """One unit of work: ``fn(spec)`` after every task named in ``deps`` has finished."""

    name: str
    fn: Callable[[dict], dict]
    spec: dict
    deps: tuple[str, ...] = field(default_factory=tuple)
    priority: int = 0  # among ready tasks, higher first (e.g. the trainings every appearance cell waits for)


class _InlineBackend:
    def __init__(self):
        self._done = {}

    def submit(self, task: Task):
        self._done[task.name] = task.fn(task.spec)
        return task.name

    def wait_any(self, handles):
        h = handles[0]
        return [h], [self._done.pop(h)]

    def close(self):
        pass


#: the thread pools of NumPy's BLAS, OpenMP and PyTorch: one thread per task, as Ray does for ``num_cpus=1``
THREAD_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def one_thread_per_task() -> None:
    """Pin a worker process to one thread (each task has one CPU). ``workers`` processes that each start
    ``nproc`` threads oversubscribe the machine: training ran several times slower than single-threaded."""
    import os
    import sys

    for k in THREAD_ENV:
        os.environ[k] = "1"
    if "torch" in sys.modules:  # already imported: set it directly (the environment is read at import)
        sys.modules["torch"].set_num_threads(1)


class _PoolBackend:
    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                         initializer=one_thread_per_task)

    def submit(self, task: Task):
        return self._pool.submit(task.fn, task.spec)

    def wait_any(self, handles):
        from concurrent.futures import FIRST_COMPLETED, wait

        done, _ = wait(handles, return_when=FIRST_COMPLETED)
        done = list(done)
        return done, [f.result() for f in done]

    def close(self):
        self._pool.shutdown(wait=True, cancel_futures=True)


class _RayBackend:
    def __init__(self, workers: int, address: str | None):
        try:
            import ray
        except ImportError as e:
            raise RuntimeError('--backend ray needs Ray: pip install -e ".[study]" (or use --backend local)') from e
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            kwargs = dict(include_dashboard=False, log_to_driver=False, configure_logging=False)
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=workers, **kwargs)
        self._remote = {}

    def submit(self, task: Task):
        fn = self._remote.get(task.fn)
        if fn is None:
            fn = self._remote[task.fn] = self._ray.remote(num_cpus=1, max_retries=0)(task.fn)
        return fn.remote(task.spec)

    def wait_any(self, handles):
        done, _ = self._ray.wait(list(handles), num_returns=1)
        return done, self._ray.get(done)

    def close(self):
        if self._started:
            self._ray.shutdown()


def check_backend(backend: str, address: str | None = None) -> None:
    """Raise ``ValueError`` (one line) before any work when the backend cannot run here."""
    import importlib.util

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}: choose {' or '.join(BACKENDS)}")
    if address and backend != "ray":
        raise ValueError("--address names a Ray cluster: it needs --backend ray")
    if backend == "ray":
        try:
            found = importlib.util.find_spec("ray") is not None
        except ValueError:  # a module set to None in sys.modules
            found = False
        if not found:
            raise ValueError('--backend ray needs Ray, which is not installed: pip install -e ".[study]" '
                             "(or use --backend local)")


def make_backend(backend: str, workers: int = 1, address: str | None = None):
    check_backend(backend, address)
    if backend == "ray":
        return _RayBackend(max(1, workers), address)
    return _InlineBackend() if workers <= 1 else _PoolBackend(workers)


def run_tasks(tasks: list[Task], backend: str = "local", workers: int = 1, address: str | None = None,
              already_done: int = 0, progress: bool = True, desc: str = "study") -> dict[str, dict]:
    """Run ``tasks`` respecting their dependencies; returns ``{task name: result}``.

    A dependency that names no task in the list counts as already finished (its result file exists).
    ``already_done`` tasks (skipped by the caller) start the progress bar's count. At most ``workers`` tasks are
    in flight; each free slot takes the ready task of highest ``priority`` (then by name), so a long chain (the
    simulations a training needs, the training, its cells) is not queued behind hundreds of short cells.
    """
    by_name = {t.name: t for t in tasks}
    if len(by_name) != len(tasks):
        raise ValueError("run_tasks: two tasks share a name")
    pending = {t.name: {d for d in t.deps if d in by_name} for t in tasks}
    results: dict[str, dict] = {}
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(tasks) + already_done, initial=already_done, desc=desc, unit="task", disable=None)
    be = make_backend(backend, workers, address) if tasks else None
    slots = max(1, workers)
    in_flight: dict = {}
    try:
        while pending or in_flight:
            ready = sorted((n for n, deps in pending.items() if not deps), key=lambda n: (-by_name[n].priority, n))
            for name in ready[:max(0, slots - len(in_flight))]:
                del pending[name]
                in_flight[be.submit(by_name[name])] = name
            if not in_flight:
                raise RuntimeError(f"run_tasks: dependency cycle among {', '.join(sorted(pending))}")
            done, values = be.wait_any(list(in_flight))
            for h, value in zip(done, values, strict=True):
                name = in_flight.pop(h)
                results[name] = value
                for deps in pending.values():
                    deps.discard(name)
                if bar is not None:
                    bar.update(1)
    finally:
        if be is not None:
            be.close()
        if bar is not None:
            bar.close()
    return results
