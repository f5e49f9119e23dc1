"""An interrupted sweep keeps what finished (solver.sweeps.driver.run_cells, the CLI sweeps).

Each cell's result is stored in the per-cell cache the moment it returns; a Ctrl-C stops the
sweep within seconds, exits 130 and says how many cells were kept; the same command then computes
only the missing cells and prints the table an uninterrupted run prints, bit for bit. Here: a
driver-level interruption after k cells (in-process), the CLI interrupted the same way, and the
CLI as a user runs it, a local pool of 2 workers, stopped by SIGINT to its process group (what a
terminal's Ctrl-C sends) once its first cell is cached.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from solver.sweeps import driver
from solver.sweeps.result_cache import ResultCache
from tunnelgym.cli import main

ROOT = Path(__file__).resolve().parents[1]
#: the interruption the driver raises (a KeyboardInterrupt)
SweepInterrupted = getattr(driver, "SweepInterrupted", KeyboardInterrupt)
FAST = ["thresholds", "--mode", "fast", "--max-depth", "0.3", "--no-progress"]


@dataclass(frozen=True)
class _Cell:
    x: float

    def cache_payload(self) -> dict:
        return {"kind": "interrupt-test-cell", "x": self.x}

    def cost(self) -> float:
        return self.x


_CALLS: list[float] = []
_INTERRUPT_AT: list[int] = []  # interrupt at this call (1-based), if any


def _cell(task: _Cell) -> dict:
    _CALLS.append(task.x)
    if _INTERRUPT_AT and len(_CALLS) == _INTERRUPT_AT[0]:
        raise KeyboardInterrupt
    return {"x": task.x, "y": math.sin(task.x) / 3.0, "z": [math.exp(-task.x), 1e-300 * task.x]}


def _run(tasks, cache, interrupt_at=None):
    _CALLS.clear()
    _INTERRUPT_AT[:] = [] if interrupt_at is None else [interrupt_at]
    return driver.run_cells(_cell, tasks, cache=cache, to_dict=dict, from_dict=dict, workers=1)


def test_driver_keeps_the_cells_finished_before_an_interrupt(tmp_path):
    tasks = [_Cell(0.1 * (i + 1)) for i in range(6)]
    cache = ResultCache(tmp_path, "cells")
    with pytest.raises(SweepInterrupted) as info:
        _run(tasks, cache, interrupt_at=3)
    kept = sorted(cache.root.glob("*.json"))
    assert len(kept) == 2, "the two cells finished before the interrupt are in the cache"
    assert info.value.n_kept == 2 and info.value.n_cells == 6
    assert "2 of 6 cells kept" in str(info.value) and "run the same command again" in str(info.value)
    results, n_hit, kind = _run(tasks, cache)
    assert n_hit == 2 and len(_CALLS) == 4, "the rerun computes only the missing cells"
    assert kind == "inprocess"
    fresh, _, _ = _run(tasks, ResultCache(tmp_path, "cells", enabled=False))
    assert results == fresh  # bit for bit (floats compared with ==)
    # without a cache nothing is kept, and the message says so
    with pytest.raises(SweepInterrupted, match="result cache is disabled"):
        _run(tasks, ResultCache(tmp_path, "off", enabled=False), interrupt_at=2)


def _main(argv, monkeypatch, cache_dir) -> tuple[int, str, str]:
    monkeypatch.setenv("TUNNELGYM_CACHE_DIR", str(cache_dir))
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(argv)
    return code, out.getvalue(), err.getvalue()


def test_cli_interrupt_exits_130_keeps_cells_and_the_rerun_resumes(tmp_path, monkeypatch):
    from solver.sweeps import thresholds

    argv = FAST + ["--speeds", "80,100,110", "--wavelengths", "20", "--workers", "1", "--json"]
    real = thresholds.threshold_cell
    calls: list[object] = []

    def interrupt_second(task):
        calls.append(task)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(task)

    monkeypatch.setattr(thresholds, "threshold_cell", interrupt_second)
    code, out, err = _main(argv, monkeypatch, tmp_path)
    assert code == 130 and out == ""
    assert "tunnelgym: interrupted: 1 of 3 cells kept in the result cache" in err, err
    assert "run the same command again to resume" in err and "Traceback" not in err
    assert len(list(tmp_path.glob("*/*.json"))) == 1
    monkeypatch.setattr(thresholds, "threshold_cell", real)
    code, resumed, _ = _main(argv, monkeypatch, tmp_path)
    assert code == 0
    code, text, _ = _main(argv[:-1], monkeypatch, tmp_path)  # the table: all cells from the cache now
    assert code == 0 and "all cells from the cache" in text
    code, uninterrupted, _ = _main(argv + ["--no-cache"], monkeypatch, tmp_path / "unused")
    assert code == 0
    assert resumed == uninterrupted  # bit for bit: JSON floats are exact


def _pids_alive(pids: list[int]) -> list[int]:
    alive = []
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if state not in ("Z", "X"):
            alive.append(pid)
    return alive


@pytest.mark.skipif(sys.platform != "linux", reason="reads /proc; sends a signal to a process group")
def test_ctrl_c_on_a_local_pool_sweep_keeps_the_finished_cells(tmp_path):
    argv = [sys.executable, "-m", "tunnelgym.cli"] + FAST + ["--speeds", "80,100", "--wavelengths", "20,40,60",
                                                             "--workers", "2"]
    env = dict(os.environ, TUNNELGYM_CACHE_DIR=str(tmp_path))
    proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob("*/*.json")) and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        children = [int(p) for p in Path(f"/proc/{proc.pid}/task/{proc.pid}/children").read_text().split()] \
            if proc.poll() is None else []
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)  # a terminal's Ctrl-C: the parent and its workers
        out, err = proc.communicate(timeout=30)
        stopped_s = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    kept = len(list(tmp_path.glob("*/*.json")))
    assert proc.returncode == 130, (proc.returncode, err)
    assert stopped_s < 10, f"took {stopped_s:.1f} s to stop"
    assert f"tunnelgym: interrupted: {kept} of 6 cells kept in the result cache" in err, err
    assert 1 <= kept < 6 and "run the same command again" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert out == ""
    time.sleep(1.0)
    assert not _pids_alive(children), "the pool's workers outlived the interrupted command"
