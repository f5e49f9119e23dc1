"""Closed forms for a beam on a Winkler foundation (docs/model.md, 'Closed-form checks', checks 1 and 2).

k: foundation modulus (N/m per m), EI: bending stiffness (N m^2), m: mass per length (kg/m).
Deflection positive in the load direction (downward).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "hetenyi_beta",
    "hetenyi_deflection",
    "critical_speed",
    "moving_load_peak_deflection",
]


def _pos(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}={value!r} is out of range: must be finite and > 0")
    return v


def hetenyi_beta(k: float, EI: float) -> float:
    """beta = (k / (4 EI))^(1/4) in 1/m."""
    return (_pos("k", k) / (4.0 * _pos("EI", EI))) ** 0.25


def hetenyi_deflection(x, P: float, k: float, EI: float) -> np.ndarray:
    """Static deflection of an infinite beam on a Winkler bed under a point load P at x = 0:
    w(x) = P beta/(2k) exp(-beta|x|)(cos beta x + sin beta|x|)."""
    beta = hetenyi_beta(k, EI)
    bx = beta * np.abs(np.asarray(x, dtype=float))
    return float(P) * beta / (2.0 * float(k)) * np.exp(-bx) * (np.cos(bx) + np.sin(bx))


def critical_speed(k: float, EI: float, m: float) -> float:
    """c_cr = (4 k EI / m^2)^(1/4) in m/s."""
    return (4.0 * _pos("k", k) * _pos("EI", EI) / _pos("m", m) ** 2) ** 0.25


def moving_load_peak_deflection(P: float, k: float, EI: float, m: float, v: float) -> float:
    """Steady-state deflection under a constant load P moving at v on an undamped infinite
    Winkler beam: w(0) = P beta / (2 k sqrt(1 - alpha^2)), alpha = v / c_cr, valid for 0 <= v < c_cr."""
    c_cr = critical_speed(k, EI, m)
    vv = float(v)
    if not (math.isfinite(vv) and 0.0 <= vv < c_cr):
        raise ValueError(f"v={v!r} is out of range: must be in [0, c_cr={c_cr:.6g}) m/s")
    alpha = vv / c_cr
    return float(P) * hetenyi_beta(k, EI) / (2.0 * float(k) * math.sqrt(1.0 - alpha * alpha))
