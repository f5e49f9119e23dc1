"""The workers of a local pool (solver.sweeps.parallel.make_executor) never outlive their parent.

A parent killed with SIGKILL runs no cleanup: each worker notices by itself (a watchdog thread
polling its parent) and ends within a few seconds, busy or idle, whatever the start method. A
block that raises (an interrupt, a failed task) terminates the pool's workers at once instead of
waiting for their running tasks.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from solver.sweeps.parallel import make_executor, run_tasks

ROOT = Path(__file__).resolve().parents[1]

#: makes a pool of 2 workers, both busy with a 60 s task (a third task waits), prints their pids
_POOL = """
import sys, time
from solver.sweeps.parallel import make_executor, run_tasks

with make_executor(workers=2, mp_context=sys.argv[1]) as ex:
    futures = [ex.submit(time.sleep, 60) for _ in range(3)]
    while len(ex._processes) < 2:
        time.sleep(0.01)
    print(" ".join(str(pid) for pid in ex._processes), flush=True)
    time.sleep(120)
"""


def _alive(pids: list[int]) -> list[int]:
    """The pids still running (a zombie or a missing /proc entry counts as gone)."""
    out = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                continue
            except OSError:
                pass
            out.append(pid)
            continue
        if state not in ("Z", "X"):
            out.append(pid)
    return out


def _methods() -> list:
    available = multiprocessing.get_all_start_methods()
    return [pytest.param(m, marks=[] if m == "fork" else [pytest.mark.slow])
            for m in ("fork", "spawn", "forkserver") if m in available]


@pytest.mark.skipif(sys.platform == "win32", reason="SIGKILL")
@pytest.mark.parametrize("method", _methods())
def test_workers_end_when_their_parent_is_killed(method):
    proc = subprocess.Popen([sys.executable, "-c", _POOL, method], cwd=ROOT, stdout=subprocess.PIPE, text=True)
    pids: list[int] = []
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
        assert len(pids) == 2, "the pool did not start"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        t0 = time.monotonic()
        while _alive(pids) and time.monotonic() - t0 < 20:
            time.sleep(0.05)
        left = _alive(pids)
        assert not left, f"workers {left} outlived their parent (killed {time.monotonic() - t0:.0f} s ago)"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _alive(pids):
            os.kill(pid, signal.SIGKILL)


def test_an_interrupted_block_terminates_the_running_workers(monkeypatch):
    thread_errors = []
    monkeypatch.setattr(threading, "excepthook", thread_errors.append)
    for cancelled in (False, True):  # the block raises; or run_tasks, which cancels its pending futures first
        t0 = time.monotonic()
        pids: list[int] = []
        with pytest.raises(KeyboardInterrupt):
            with make_executor(workers=2) as ex:
                if cancelled:
                    def on_result(i, result, ex=ex, pids=pids):
                        pids.extend(ex._processes)
                        raise KeyboardInterrupt
                    run_tasks(time.sleep, [0.0] + [30] * 9, ex, progress=False, on_result=on_result)
                futures = [ex.submit(time.sleep, 30) for _ in range(3)]
                while len(ex._processes) < 2:
                    time.sleep(0.01)
                pids = list(ex._processes)
                raise KeyboardInterrupt
        assert time.monotonic() - t0 < 10, "the pool waited for its running tasks"
        assert len(pids) == 2 and not _alive(pids)
        if not cancelled:
            assert all(f.done() for f in futures)
    assert not thread_errors, thread_errors
