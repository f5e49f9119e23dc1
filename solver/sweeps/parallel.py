"""One executor interface for parameter sweeps: in-process, local processes, or Dask.

:func:`make_executor` is a context manager yielding a :class:`concurrent.futures.Executor`:

* ``workers=1``: :class:`InProcessExecutor` (runs each task at ``submit``, no threads, no
  processes; for debugging and tiny sweeps);
* default: a local :class:`~concurrent.futures.ProcessPoolExecutor` with ``workers`` processes
  (default ``os.cpu_count()``) and an ``initializer`` run once per worker. Start method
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
``progress=False`` or stderr is not a terminal) and returns the results in task order; the first
failing task's exception is re-raised after cancelling the rest.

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
import sys
import threading
from typing import Any, Callable, Iterable, Iterator, Sequence

import numpy  # noqa: F401  (loads numpy's BLAS library before blas_threads looks for it)
import scipy.linalg  # noqa: F401  (and scipy's)
from tqdm import tqdm

from ..fast import fast_indices
from ..params import ModelParams
from ..simulate import cosine_trough, simulate

__all__ = ["InProcessExecutor", "make_executor", "run_tasks", "warm_worker", "is_warm",
           "default_workers", "executor_kind", "chunk", "blas_threads"]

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
        ctx = multiprocessing.get_context(_start_method(mp_context)) if mp_context else None
        ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx,
                                    initializer=initializer, initargs=initargs)
    try:
        yield ex
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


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
              progress: bool = True, desc: str | None = None) -> list[Any]:
    """``[fn(t) for t in tasks]`` on ``executor``, results in task order.

    A tqdm bar on stderr counts finished tasks (``progress=False`` hides it; it is also hidden
    when stderr is not a terminal). A hidden bar is not created at all: tqdm would start its
    monitor thread for it and never stop it. If a task raises, the remaining tasks are
    cancelled and the exception is re-raised.
    """
    tasks = list(tasks)
    futures: list[cf.Future] = []
    try:
        for t in tasks:
            futures.append(executor.submit(fn, t))
        index = {id(f): i for i, f in enumerate(futures)}
        results: list[Any] = [None] * len(futures)
        shown = progress and _is_terminal(sys.stderr)
        with (tqdm(total=len(futures), desc=desc, file=sys.stderr, unit="task", leave=False)
              if shown else contextlib.nullcontext()) as bar:
            for fut in cf.as_completed(futures):
                results[index[id(fut)]] = fut.result()
                if bar is not None:
                    bar.update(1)
        return results
    except BaseException:
        for f in futures:
            f.cancel()
        raise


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
