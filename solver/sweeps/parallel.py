"""One executor interface for parameter sweeps: in-process, local processes, or Dask.

:func:`make_executor` is a context manager yielding a :class:`concurrent.futures.Executor`:

* ``workers=1``: :class:`InProcessExecutor` (runs each task at ``submit``, no threads, no
  processes; for debugging and tiny sweeps);
* default: a local :class:`~concurrent.futures.ProcessPoolExecutor` with ``workers`` processes
  (default ``os.cpu_count()``) and an ``initializer`` run once per worker (after
  :func:`pool_worker_setup`: see "Stopping" below). Start method
  ``"auto"``: ``fork`` while the parent runs a single thread, tqdm's monitor aside (instant
  start, the children inherit the compiled kernels), else ``spawn`` (forking a multi-threaded
  parent, e.g. one holding a Dask client, can deadlock). With ``spawn`` the main module is
  re-imported in each worker: scripts must guard their entry point with
  ``if __name__ == "__main__":``;
* ``dask_address="tcp://host:8786"`` (or a ``distributed`` Client / cluster object): the
  ``concurrent.futures`` facade of a Dask distributed cluster,
  ``distributed.Client(address).get_executor(pure=False)``; the initializer is run once on every
  current worker with ``Client.run``.

Numba kernels are compiled with ``cache=True``: a fresh worker process loads them from disk in
about a second. :func:`warm_worker` (the default initializer of the sweeps) runs one short
simulation so that this happens once per worker, before the first task, and also fills the
per-process model cache (:func:`solver.model.build_model`). Tasks are coarse (one task = one
(speed, wavelength, seed) cell running many simulations), so the per-task overhead is small.

:func:`run_tasks` submits ``fn(task)`` for each task, shows a tqdm bar on stderr (hidden when
``progress=False`` or stderr is not a terminal) and returns the results in task order; an
``on_result(i, result)`` callback sees each result the moment it arrives (the sweeps store it
in their cache there), so an interruption loses only the tasks still running. The first failing
task's exception is re-raised after cancelling the rest.

Stopping. The workers of a local pool ignore SIGINT (a Ctrl-C in a terminal reaches the whole
process group: only the parent handles it) and end by themselves when their parent process
dies, however it dies (SIGKILL included): a daemon thread in each worker checks every
:data:`PARENT_POLL_S` seconds that the parent is still there (``os.getppid()``; a forkserver's
child: the parent's pid; on Windows its handle) and ends the worker with ``os._exit`` when it is
not. The kernels release the
GIL (``nogil=True``), so the thread runs during a long simulation too. (``prctl(PR_SET_PDEATHSIG)``
would act sooner on Linux, but it fires when the *thread* that started the worker ends, and the
pool starts workers from whichever thread submits.) When the block of :func:`make_executor`
raises (a KeyboardInterrupt, a failed task), its pool's workers are terminated at once instead
of finishing their running tasks; on Dask the pending tasks are cancelled. A Dask worker lost
mid-sweep costs nothing but time: the scheduler runs its tasks on another worker (up to
``distributed.scheduler.allowed-failures`` losses per task, default 3).

:func:`blas_threads` (a context manager) sets the thread count of every loaded OpenBLAS library
(numpy's and scipy's, through their C API with ctypes; a no-op where none is found) and restores
it on exit. The sweep tasks run inside ``blas_threads(1)``: the solver's small dense solves gain
nothing from BLAS threads (one thread is ~15 % faster even alone, and N worker processes x M
BLAS threads oversubscribe the cores: ~40 % slower on 2 cores), and the summation order, hence
the last bits of every result, then no longer depend on the executor (Dask workers already run
with OMP/OPENBLAS_NUM_THREADS=1): in-process, local-pool and Dask sweeps agree bit for bit.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import ctypes
import functools
import multiprocessing
import os
import re
import signal
import sys
import threading
import time
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy  # noqa: F401  (loads numpy's BLAS library before blas_threads looks for it)
import scipy.linalg  # noqa: F401  (and scipy's)
from tqdm import tqdm

from ..fast import fast_indices
from ..params import ModelParams
from ..simulate import cosine_trough, simulate

__all__ = ["InProcessExecutor", "make_executor", "run_tasks", "warm_worker", "is_warm",
           "default_workers", "executor_kind", "chunk", "blas_threads", "pool_worker_setup",
           "PARENT_POLL_S"]

#: seconds between a local pool worker's checks that its parent process is alive
PARENT_POLL_S = 0.5

_WARMED: set[tuple] = set()
_WARM_LOCK = threading.Lock()


_OPENBLAS_SET = ("openblas_set_num_threads", "scipy_openblas_set_num_threads64_",
                 "scipy_openblas_set_num_threads")
_OPENBLAS_GET = ("openblas_get_num_threads", "scipy_openblas_get_num_threads64_",
                 "scipy_openblas_get_num_threads")


@functools.lru_cache(maxsize=1)
def _openblas_controls() -> tuple[tuple[Any, Any], ...]:
    """(get, set) C functions of every OpenBLAS library loaded in this process (Linux)."""
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted(set(re.findall(r"(/\S*openblas\S*\.so\S*)", fh.read())))
    except OSError:
        return ()
    out = []
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        get = next((getattr(lib, n) for n in _OPENBLAS_GET if hasattr(lib, n)), None)
        set_ = next((getattr(lib, n) for n in _OPENBLAS_SET if hasattr(lib, n)), None)
        if get is not None and set_ is not None:
            get.restype = ctypes.c_int
            set_.argtypes = [ctypes.c_int]
            out.append((get, set_))
    return tuple(out)


@contextlib.contextmanager
def blas_threads(n: int = 1) -> Iterator[None]:
    """Run the block with ``n`` OpenBLAS threads (numpy's and scipy's); restore afterwards."""
    controls = _openblas_controls()
    before = [get() for get, _ in controls]
    try:
        for _, set_ in controls:
            set_(int(n))
        yield
    finally:
        for (_, set_), k in zip(controls, before):
            set_(int(k))


def default_workers() -> int:
    """Number of local worker processes by default: ``os.cpu_count()`` (at least 1)."""
    return max(1, os.cpu_count() or 1)


class InProcessExecutor(cf.Executor):
    """Runs every task synchronously inside ``submit`` (no threads, no processes).

    The returned futures are already done; exceptions are stored in them like a real pool.
    """

    def __init__(self, initializer: Callable[..., Any] | None = None, initargs: tuple = ()):
        self._shutdown = False
        if initializer is not None:
            initializer(*initargs)

    def submit(self, fn: Callable[..., Any], /, *args, **kwargs) -> cf.Future:  # noqa: D401 - Executor API
        if self._shutdown:
            raise RuntimeError("cannot schedule new futures after shutdown")
        fut: cf.Future = cf.Future()
        fut.set_running_or_notify_cancel()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # stored, re-raised by .result()
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                raise
            fut.set_exception(exc)
        return fut

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        self._shutdown = True


def executor_kind(executor: cf.Executor) -> str:
    """"inprocess", "processes", "dask" or the class name (for reports)."""
    if isinstance(executor, InProcessExecutor):
        return "inprocess"
    if isinstance(executor, cf.ProcessPoolExecutor):
        return "processes"
    if type(executor).__module__.startswith("distributed"):
        return "dask"
    return type(executor).__name__


@contextlib.contextmanager
def make_executor(workers: int | None = None, dask_address: Any = None, *,
                  initializer: Callable[..., Any] | None = None, initargs: tuple = (),
                  mp_context: str | None = "auto") -> Iterator[cf.Executor]:
    """Context manager yielding an Executor (see the module docstring); shut down on exit.

    ``dask_address``: a scheduler address string, or an object with a ``scheduler_address``
    attribute (``distributed.LocalCluster``) or a ``distributed.Client`` (used, not closed).
    ``workers`` is ignored with Dask (the cluster decides). ``mp_context``: start method of the
    local pool (``"auto"``, ``"spawn"``, ``"forkserver"``, ``"fork"``; None = the platform
    default).
    """
    if dask_address is not None:
        with _dask_executor(dask_address, initializer, initargs) as ex:
            yield ex
        return
    if workers is None:
        workers = default_workers()
    if isinstance(workers, bool) or int(workers) != workers or workers < 1:
        raise ValueError(f"workers={workers!r} is out of range: must be an integer >= 1")
    workers = int(workers)
    if workers == 1:
        ex: cf.Executor = InProcessExecutor(initializer, initargs)
    else:
        ctx = multiprocessing.get_context(_start_method(mp_context) if mp_context else None)
        ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_pool_worker_init,
                                    initargs=(os.getpid(), initializer, initargs))
    try:
        yield ex
    except BaseException:
        _stop_workers(ex)
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def _stop_workers(ex: cf.Executor, timeout_s: float = 5.0) -> None:
    """Terminate the worker processes of a local pool now (SIGTERM, SIGKILL after ``timeout_s``);
    the pool then fails its unfinished futures and shuts down without waiting for them."""
    if not isinstance(ex, cf.ProcessPoolExecutor):
        return
    procs = list((getattr(ex, "_processes", None) or {}).values())
    manager = getattr(ex, "_executor_manager_thread", None)
    # first let the pool drop its cancelled futures: the manager thread of a broken pool sets an
    # exception on every future it still holds, and a cancelled one raises there (Python 3.11)
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        with contextlib.suppress(Exception):
            p.terminate()
    deadline = time.monotonic() + timeout_s
    for p in procs:
        with contextlib.suppress(Exception):
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
    if manager is not None:
        manager.join(max(0.1, deadline - time.monotonic()))


def pool_worker_setup(parent_pid: int | None = None, poll_s: float = PARENT_POLL_S) -> None:
    """Prepare this process as a worker of a local pool: ignore SIGINT, and start a daemon thread
    that ends the process (``os._exit(1)``) once the process ``parent_pid`` (default: this
    process's parent) is gone; a worker whose parent is already gone ends at once. Idempotent.

    The check: the parent pid as ``os.getppid()`` sees it (an orphan is re-parented to init or a
    subreaper) for a child of ``parent_pid`` (fork, spawn); for a forkserver's child, whose parent
    is the forkserver (which outlives the process that made the pool while its children run),
    whether ``parent_pid`` is still running (not a zombie, the same start time: ``/proc`` on
    Linux, else ``os.kill(pid, 0)``); on Windows the parent's process handle.
    """
    global _WATCHING
    with contextlib.suppress(ValueError):  # not the main thread: nothing to ignore there
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    with _WARM_LOCK:
        if _WATCHING == os.getpid():  # (a forked child inherits its parent's value)
            return
        _WATCHING = os.getpid()
    pid = os.getppid() if parent_pid is None else int(parent_pid)
    alive = _parent_check(pid)
    if not alive():
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(alive, float(poll_s)), name="tunnelgym-parent-watch",
                     daemon=True).start()


#: pid of the process whose parent watch runs (:func:`pool_worker_setup`)
_WATCHING: int | None = None


def _proc_stat(pid: int) -> tuple[str, str] | None:
    """(state, start time) of process ``pid`` from ``/proc/<pid>/stat``; None where unreadable."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            text = fh.read()
    except OSError:
        return None
    fields = text[text.rindex(")") + 2:].split()
    return fields[0], fields[19]


def _parent_check(pid: int) -> Callable[[], bool]:
    """A function telling whether process ``pid`` (this worker's pool maker) is alive."""
    if sys.platform == "win32":  # a dead parent's pid is not re-parented here: ask its handle
        parent = multiprocessing.parent_process()
        return (lambda: True) if parent is None else parent.is_alive
    if os.getppid() == pid:
        return lambda: os.getppid() == pid
    first = _proc_stat(pid)
    if first is not None:
        return lambda: (st := _proc_stat(pid)) is not None and st[0] not in "ZX" and st[1] == first[1]

    def exists() -> bool:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except OSError:  # e.g. no permission: it exists
            pass
        return True

    return exists


def _watch_parent(alive: Callable[[], bool], poll_s: float) -> None:
    while alive():
        time.sleep(poll_s)
    os._exit(1)


def _pool_worker_init(parent_pid: int, initializer: Callable[..., Any] | None,
                      initargs: tuple) -> None:
    """The initializer of every local pool worker: :func:`pool_worker_setup`, then the caller's."""
    pool_worker_setup(parent_pid)
    if initializer is not None:
        initializer(*initargs)


def _start_method(name: str) -> str:
    if name != "auto":
        return name
    if "fork" in multiprocessing.get_all_start_methods() and not _other_threads():
        return "fork"
    return "spawn"


def _other_threads() -> list[threading.Thread]:
    """Threads of this process besides the calling one and tqdm's monitor.

    tqdm starts its monitor thread for every bar, even a disabled one, and a disabled bar never
    stops it. The monitor is a daemon that sleeps on an event and holds only tqdm's own lock,
    for microseconds every 10 s; the sweep tasks draw no bars, so it does not make forking
    unsafe.
    """
    me = threading.current_thread()
    return [t for t in threading.enumerate()
            if t is not me and not (type(t).__name__ == "TMonitor"
                                    and type(t).__module__.startswith("tqdm"))]


@contextlib.contextmanager
def _dask_executor(address: Any, initializer: Callable[..., Any] | None,
                   initargs: tuple) -> Iterator[cf.Executor]:
    try:
        from distributed import Client
    except ImportError:  # pragma: no cover - optional dependency
        raise ValueError("--dask needs the optional dependency dask[distributed] "
                         "(pip install 'tunnelgym[dask]')") from None
    own = True
    if isinstance(address, Client):
        client, own = address, False
    else:
        target = getattr(address, "scheduler_address", address)
        if not isinstance(target, str) or not target:
            raise ValueError(f"dask address {address!r} is out of range: must be a scheduler "
                             "address such as 'tcp://127.0.0.1:8786'")
        try:
            client = Client(target, timeout="20s")
        except OSError as exc:
            raise ValueError(f"cannot connect to the Dask scheduler at {target!r}: {exc}") from None
    try:
        if initializer is not None:
            client.run(initializer, *initargs)
        ex = client.get_executor(pure=False)
        try:
            yield ex
        except BaseException:
            ex.shutdown(wait=False)  # cancels the tasks still pending or running
            raise
        finally:
            ex.shutdown(wait=True)
    finally:
        if own:
            client.close()


def warm_worker(params: Any = None, mode: str = "full") -> None:
    """Load (or compile) the numba kernels and build the model once in this process.

    Runs one 2 m simulation over a 1 mm trough; later calls with the same arguments return
    at once. Used as the worker initializer of the sweeps.
    """
    params = params if params is not None else ModelParams()
    key = (hash(params), mode)
    with _WARM_LOCK:
        if key in _WARMED:
            return
        if mode == "fast":
            fast_indices(100.0, cosine_trough(10.0, 1e-3), params=params)
        else:
            simulate(100.0, cosine_trough(10.0, 1e-3), irregularity="none", params=params,
                     mode=mode, distance_m=2.0)
        _WARMED.add(key)


def is_warm(params: Any = None, mode: str = "full") -> bool:
    """True once :func:`warm_worker` has run in this process for (params, mode)."""
    params = params if params is not None else ModelParams()
    return (hash(params), mode) in _WARMED


def run_tasks(fn: Callable[[Any], Any], tasks: Iterable[Any], executor: cf.Executor,
              progress: bool = True, desc: str | None = None,
              on_result: Callable[[int, Any], None] | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]`` on ``executor``, results in task order.

    ``on_result(i, result)`` is called in this thread as each task ``i`` (its index in
    ``tasks``) returns, in the order they finish (on an :class:`InProcessExecutor`: before the
    next task starts). A tqdm bar on stderr counts finished tasks (``progress=False`` hides it;
    it is also hidden when stderr is not a terminal). A hidden bar is not created at all: tqdm
    would start its monitor thread for it and never stop it. If a task raises, or this thread is
    interrupted, the remaining tasks are cancelled and the exception is re-raised.
    """
    tasks = list(tasks)
    futures: list[cf.Future] = []
    index: dict[cf.Future, int] = {}
    results: list[Any] = [None] * len(tasks)
    shown = progress and _is_terminal(sys.stderr)
    bar = tqdm(total=len(tasks), desc=desc, file=sys.stderr, unit="task", leave=False) if shown else None

    def take(fut: cf.Future) -> None:
        i = index[fut]
        results[i] = fut.result()
        if on_result is not None:
            on_result(i, results[i])
        if bar is not None:
            bar.update(1)

    try:
        running = []
        for i, t in enumerate(tasks):
            fut = executor.submit(fn, t)
            futures.append(fut)
            index[fut] = i
            if fut.done():  # in-process: taken before the next task runs
                take(fut)
            else:
                running.append(fut)
        for fut in cf.as_completed(running):
            take(fut)
        return results
    except BaseException:
        for f in futures:
            f.cancel()
        raise
    finally:
        if bar is not None:
            bar.close()


def _is_terminal(stream: Any) -> bool:
    """tqdm's own test for ``disable=None``: a stream without ``isatty`` counts as a terminal."""
    isatty = getattr(stream, "isatty", None)
    return isatty is None or bool(isatty())


def chunk(seq: Sequence[Any], n: int) -> list[list[Any]]:
    """Split ``seq`` into ``n`` contiguous, nearly equal chunks (empty chunks dropped)."""
    n = max(1, int(n))
    k, r = divmod(len(seq), n)
    out, start = [], 0
    for i in range(n):
        stop = start + k + (1 if i < r else 0)
        if stop > start:
            out.append(list(seq[start:stop]))
        start = stop
    return out
