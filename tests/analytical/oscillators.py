"""Closed forms for linear oscillators (docs/model.md, 'Closed-form checks', checks 4 and 6).

* single degree of freedom m x'' + c x' + k x = 0: free response;
* two-mass quarter car on a harmonic base r(t) = Re(R e^{i omega t}): complex transfer
  functions of the sprung and unsprung mass, written out by hand (no matrix solve), so the
  tests' own M, C, K assembly is checked against an independent formula.

Coordinates: z_s (sprung), z_u (unsprung), r (base), all positive in the same direction
(downward in the solver's convention; the transfer functions do not depend on the sign choice).

    m_s z_s'' + c_s (z_s' - z_u') + k_s (z_s - z_u) = 0
    m_u z_u'' + c_s (z_u' - z_s') + k_s (z_u - z_s) + c_t (z_u' - r') + k_t (z_u - r) = 0
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "sdof_free_response",
    "quarter_car_transfer",
    "quarter_car_natural_frequencies",
]


def sdof_free_response(t, x0: float, v0: float, omega: float, zeta: float = 0.0) -> np.ndarray:
    """x(t) of x'' + 2 zeta omega x' + omega^2 x = 0 with x(0) = x0, x'(0) = v0 (0 <= zeta < 1)."""
    if not (0.0 <= zeta < 1.0):
        raise ValueError(f"zeta={zeta!r} out of range [0, 1)")
    t = np.asarray(t, dtype=float)
    wd = omega * math.sqrt(1.0 - zeta * zeta)
    s = zeta * omega
    return np.exp(-s * t) * (x0 * np.cos(wd * t) + (v0 + s * x0) / wd * np.sin(wd * t))


def quarter_car_transfer(omega, ms: float, mu: float, ks: float, cs: float, kt: float,
                         ct: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(H_s, H_u): complex steady amplitudes Z_s / R and Z_u / R at circular frequency omega."""
    w = np.asarray(omega, dtype=float)
    a = ks + 1j * w * cs  # suspension impedance
    b = kt + 1j * w * ct  # tyre / contact impedance
    ds = a - w * w * ms  # sprung row: ds Z_s = a Z_u
    hu = b / (b + a - w * w * mu - a * a / ds)
    hs = a * hu / ds
    return hs, hu


def quarter_car_natural_frequencies(ms: float, mu: float, ks: float, kt: float) -> tuple[float, float]:
    """Undamped natural frequencies (Hz) of the quarter car, (body, wheel), from the
    characteristic quadratic  ms mu w^4 - (ks mu + (ks + kt) ms) w^2 + ks kt = 0."""
    a = ms * mu
    b = ks * mu + (ks + kt) * ms
    c = ks * kt
    disc = math.sqrt(b * b - 4.0 * a * c)
    w1 = math.sqrt(2.0 * c / (b + disc))  # no cancellation for a stiff tyre
    w2 = math.sqrt((b + disc) / (2.0 * a))
    return w1 / (2.0 * math.pi), w2 / (2.0 * math.pi)
