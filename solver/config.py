"""Numba compilation flags, kept in one place (every kernel imports ``JIT`` from here)."""

from __future__ import annotations

from typing import Any, Callable

from numba import njit

#: Options of every solver kernel: cached on disk so a second process starts warm; no fastmath
#: (results must be reproducible to the last bit across runs of the same build).
JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": False}


def jit(func: Callable[..., Any]) -> Callable[..., Any]:
    """``@njit`` with the project's options."""
    return njit(**JIT_OPTIONS)(func)


#: Options of the fast evaluator's array kernels (solver/fast.py): fastmath lets LLVM vectorise
#: the complex multiply-adds; a given build still gives the same result run after run.
FAST_JIT_OPTIONS = {"cache": True, "nogil": True, "fastmath": True}


#: The fast evaluator's options for the judged-sample passes of ``solver.fast._reduce_common``, less
#: ``arcp`` (which lets LLVM replace a vectorised division by a reciprocal estimate: other bits)
#: and with numpy's error model (Python's raises on a zero divisor, and that branch keeps the
#: loop scalar): a division is then the same correctly rounded division, sixteen lanes wide.
#: The divisors are >= min_load > 0, so the error model changes nothing.
PASS_JIT_OPTIONS = {**FAST_JIT_OPTIONS, "error_model": "numpy",
                    "fastmath": {"nnan", "ninf", "nsz", "contract", "afn", "reassoc"}}


def jit_fast(func: Callable[..., Any]) -> Callable[..., Any]:
    """``@njit`` with the fast evaluator's options."""
    return njit(**FAST_JIT_OPTIONS)(func)
