"""Closed forms for the tunnel's soil support (checks of :func:`solver.tunnel.soil_support`).

* Vesic (1961): the subgrade modulus of a beam on an elastic half-space, on the
  thickness-weighted equivalent of the layer table (:func:`vesic_support_estimate`); an
  embedded tunnel is expected to be stiffer (commonly taken as about twice);
* a rigid disc bonded in a homogeneous annulus clamped at its outer radius (plane strain,
  :func:`annulus_inclusion_stiffness_exact`), the check of the FE elements and the rigid tie
  (``reference.fe_annulus``).

They were in solver/tunnel.py; only the tests use them. SI units.
"""

from __future__ import annotations

import math
from typing import Sequence

from solver.tunnel import DEFAULT_SOIL_LAYERS, SoilLayer, TunnelSection, _check_layers
from solver.validation import check_range

__all__ = [
    "vesic_foundation_modulus",
    "equivalent_soil_layer",
    "vesic_support_estimate",
    "annulus_inclusion_stiffness_exact",
]


def vesic_foundation_modulus(E_s: float, nu_s: float, width_m: float, EI_beam: float) -> float:
    """Vesic (1961) subgrade modulus per metre of beam (N/m per m) of a beam on a half-space.

    k = 0.65 (E_s B^4 / (E_b I_b))^(1/12) E_s / (1 - nu_s^2), B the beam width.
    """
    E_s = check_range("E_s", E_s, 0.0, None, low_inclusive=False)
    nu_s = check_range("nu_s", nu_s, 0.0, 0.5, high_inclusive=False)
    B = check_range("width_m", width_m, 0.0, None, low_inclusive=False)
    EI = check_range("EI_beam", EI_beam, 0.0, None, low_inclusive=False)
    return 0.65 * (E_s * B ** 4 / EI) ** (1.0 / 12.0) * E_s / (1.0 - nu_s ** 2)



def equivalent_soil_layer(layers: Sequence[SoilLayer], z_top_m: float = 0.0,
                          z_bottom_m: float | None = None) -> SoilLayer:
    """Thickness-weighted mean layer over depth z_top..z_bottom (default: the whole table).

    E_eq = sum(E_i t_i) / sum(t_i), likewise nu and density, t_i = thickness inside the interval.
    """
    layers = _check_layers(layers)
    total = sum(x.thickness_m for x in layers)
    z0 = check_range("z_top_m", z_top_m, 0.0, total, high_inclusive=False)
    z1 = total if z_bottom_m is None else check_range("z_bottom_m", z_bottom_m, z0, total,
                                                       low_inclusive=False)
    top = 0.0
    w_sum = e_sum = nu_sum = rho_sum = 0.0
    for lay in layers:
        bot = top + lay.thickness_m
        t = max(0.0, min(bot, z1) - max(top, z0))
        w_sum += t
        e_sum += t * lay.youngs_modulus_Pa
        nu_sum += t * lay.poisson
        rho_sum += t * lay.density_kg_m3
        top = bot
    return SoilLayer(w_sum, rho_sum / w_sum, e_sum / w_sum, nu_sum / w_sum, "equivalent")


def vesic_support_estimate(layers: Sequence[SoilLayer] = DEFAULT_SOIL_LAYERS,
                           tunnel: TunnelSection | None = None, z_top_m: float = 0.0,
                           z_bottom_m: float | None = None) -> float:
    """Vesic k (N/m per m) of the tunnel (B = outer diameter, EI = eta E I) on the equivalent soil.

    The equivalent soil is ``equivalent_soil_layer(layers, z_top_m, z_bottom_m)`` (default: the
    thickness-weighted mean of the whole table, E = 4.91 MPa, nu = 0.326 for the default table).
    Vesic's formula is for a beam on the surface of a half-space; an embedded tunnel has soil
    all around, so its support is expected to be stiffer (commonly taken as about twice).
    """
    tunnel = TunnelSection() if tunnel is None else tunnel
    eq = equivalent_soil_layer(layers, z_top_m, z_bottom_m)
    return vesic_foundation_modulus(eq.youngs_modulus_Pa, eq.poisson, tunnel.outer_diameter_m,
                                    tunnel.bending_stiffness_Nm2)


def annulus_inclusion_stiffness_exact(inner_radius_m: float, outer_radius_m: float,
                                      youngs_modulus_Pa: float, poisson: float) -> float:
    """Plane-strain stiffness per unit length (N/m per m) of a rigid disc of radius a, bonded in
    a homogeneous annulus clamped at radius R, for a translation of the disc:

        K = 8 pi G (1 - nu) kappa / (kappa^2 ln(R/a) - (R^2 - a^2)/(R^2 + a^2)),
        kappa = 3 - 4 nu, G = E / (2 (1 + nu)).

    Derived with Kolosov-Muskhelishvili potentials phi = A log z + B z^2, psi = -kappa conj(A)
    log z + C z^-2 (A = -F / (2 pi (1 + kappa)), the Kelvin line-force term), with
    2G(u + iv) = U 2G on |z| = a and 0 on |z| = R. Limits: R -> inf gives the classical
    8 pi G (1 - nu) / (kappa ln(R/a)); a thin annulus h = R - a -> 0 gives
    pi a (lambda + 3G) / h, i.e. compression + shear of a thin layer. (The frequently quoted
    variant without the kappa factors fails the thin-layer limit.)
    """
    a = check_range("inner_radius_m", inner_radius_m, 0.0, None, low_inclusive=False)
    R = check_range("outer_radius_m", outer_radius_m, a, None, low_inclusive=False)
    E = check_range("youngs_modulus_Pa", youngs_modulus_Pa, 0.0, None, low_inclusive=False)
    nu = check_range("poisson", poisson, 0.0, 0.5, high_inclusive=False)
    G = E / (2.0 * (1.0 + nu))
    kap = 3.0 - 4.0 * nu
    den = kap ** 2 * math.log(R / a) - (R ** 2 - a ** 2) / (R ** 2 + a ** 2)
    return 8.0 * math.pi * G * (1.0 - nu) * kap / den

