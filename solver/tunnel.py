"""Shield tunnel as an Euler beam on a soil foundation derived from the soil layer table.

The tunnel is an Euler beam with the equivalent bending stiffness of the jointed lining,
``EI_eq = eta * E_c * I_ring`` (``eta`` = joint stiffness factor < 1). Its foundation (distributed
springs per metre of tunnel, vertical and lateral, and a participating soil mass per metre) is
*computed* from the soil layers (docs/model.md, 'Tunnel and soil') by a 2D plane-strain finite-element model of the
tunnel cross-section (:func:`soil_support`):

* domain: the published box cross-section (100 m wide x 40 m deep), layers horizontal, each with
  its own E, nu, density; bottom and sides fixed (both components, as the published 3D model's
  "fixed outer boundary"), ground surface free;
* elements: 4-node quadrilaterals with Wilson-Taylor incompatible modes (QM6, 2x2 Gauss,
  statically condensed), plane strain; material evaluated at each Gauss point, so layer
  interfaces crossing an element are integrated approximately; lumped (row-sum) mass
  (:mod:`solver.fe2d`);
* mesh: an O-grid around the circular opening (radial grading from ``mesh_size_m`` at the
  lining to the square block), matched to a graded tensor grid filling the rest of the box,
  whose lines include the layer interfaces (:mod:`solver.tunnel_mesh`);
* lining: elastic ring elements with the concrete's own E, nu, density (default), or a rigid
  inclusion (``lining="rigid"``: the outer circle's nodes tied to one translation + rotation);
* stiffness: a unit line load F spread over the lining in proportion to its mass (the load a
  beam cross-section sees), ``k = F / u_mean`` with ``u_mean`` the mass-weighted mean lining
  displacement (= the rigid translation for a rigid inclusion);
* participating mass: from the lowest eigenmodes ``K phi = omega^2 M phi`` (shift-invert
  ``eigsh``) the mode that contributes most to the static compliance of that load,
  ``c_i = (g^T phi_i)^2 / omega_i^2`` (M-normalised ``phi_i``, ``g`` the load distribution), is
  the "vertical-dominant" (or lateral-dominant) mode; the SDOF foundation (k, m_tunnel + m_s)
  is given that mode's frequency: ``m_s = k / omega^2 - m_tunnel``.

The checks of the FE model (a rigid disc in a clamped annulus, closed form and FE; Vesic's
estimate) are test code: ``tests/analytical/tunnel_support.py``, ``tests/reference/fe_annulus.py``.

Default result (the published soil table, TunnelSection(), mesh 0.3 m, ~0.2 s): k_v = 6.69e6 and
k_h = 6.86e6 N/m per m (2.4x the Vesic surface-beam estimate), dominant modes 0.386 Hz vertical
(= the soil column's P-wave mode V_p / 4H) and 0.348 Hz lateral, hence participating soil masses
1.11e6 / 1.41e6 kg/m (about 47x / 59x the 23.8 t/m ring): the foundation represents the whole
box's fundamental mode, far below the wheel-rail excitation band. (A Rayleigh estimate with the
static deflection shape gives 0.68e6 kg/m vertical, i.e. the same order.)

Coordinates: x horizontal (tunnel axis at x = 0), z vertical positive DOWNWARD from the ground
surface. SI units throughout.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .fe2d import assemble, dominant_mode, gauss_points, reduction
from .tunnel_mesh import cross_section_mesh
from .validation import check_range

__all__ = [
    "SoilLayer",
    "DEFAULT_SOIL_LAYERS",
    "TunnelSection",
    "SoilSupport",
    "soil_support",
]


# ----------------------------------------------------------------------------------------------
# Soil layers and tunnel section
# ----------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class SoilLayer:
    """One horizontal soil layer: thickness (m), density (kg/m^3), Young's modulus (Pa), Poisson."""

    thickness_m: float
    density_kg_m3: float
    youngs_modulus_Pa: float
    poisson: float
    name: str = ""

    def __post_init__(self) -> None:
        for f in ("thickness_m", "density_kg_m3", "youngs_modulus_Pa"):
            v = check_range(f"SoilLayer.{f}", getattr(self, f), 0.0, None, low_inclusive=False)
            object.__setattr__(self, f, v)
        v = check_range("SoilLayer.poisson", self.poisson, 0.0, 0.5, high_inclusive=False)
        object.__setattr__(self, "poisson", v)

    @property
    def shear_modulus_Pa(self) -> float:
        """G = E / (2 (1 + nu))."""
        return self.youngs_modulus_Pa / (2.0 * (1.0 + self.poisson))


# Source: Niu et al. 2024, soil table of the published 3D model (docs/model.md, 'Tunnel and soil'), top down;
# density g/cm^3 -> x1000 kg/m^3, E kPa -> x1000 Pa). Total thickness 40 m = the box depth.
DEFAULT_SOIL_LAYERS: tuple[SoilLayer, ...] = (
    SoilLayer(5.0, 1800.0, 7.0e6, 0.32, "silty fine sand"),
    SoilLayer(10.0, 1780.0, 5.0e6, 0.32, "muddy/silty fine sand"),
    SoilLayer(15.0, 1890.0, 3.9e6, 0.32, "silty clay 1"),
    SoilLayer(5.0, 1910.0, 6.6e6, 0.35, "silty clay 2"),
    SoilLayer(5.0, 1890.0, 4.0e6, 0.32, "silty clay 3"),
)


@dataclass(frozen=True)
class TunnelSection:
    """Segment-ring cross-section of the shield tunnel (docs/model.md, 'Tunnel and soil').

    ``axis_depth_m`` = 15.0 m is an ASSUMPTION (typical for a Shanghai metro shield tunnel:
    ~10-11 m of cover over an 8.3 m ring; the published study gives no depth). ``joint_stiffness_factor``
    eta = 0.15 is a *typical* value: equivalent-continuum models of segmental linings (Shiba et
    al. 1988 and later work on Shanghai metro tunnels) give a longitudinal bending-stiffness
    efficiency well below 1, of order 0.1-0.3, because the circumferential joints open in
    bending. Equivalent bending stiffness: EI_eq = eta * E * pi (D_o^4 - D_i^4) / 64.
    """

    outer_diameter_m: float = 8.3
    inner_diameter_m: float = 7.5
    density_kg_m3: float = 2400.0
    youngs_modulus_Pa: float = 3.2e10
    poisson: float = 0.2
    axis_depth_m: float = 15.0
    joint_stiffness_factor: float = 0.15

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "poisson":
                v = check_range("TunnelSection.poisson", self.poisson, 0.0, 0.5,
                                high_inclusive=False)
            elif f.name == "joint_stiffness_factor":
                v = check_range("TunnelSection.joint_stiffness_factor",
                                self.joint_stiffness_factor, 0.0, 1.0, low_inclusive=False)
            else:
                v = check_range(f"TunnelSection.{f.name}", getattr(self, f.name), 0.0, None,
                                low_inclusive=False)
            object.__setattr__(self, f.name, v)
        if self.inner_diameter_m >= self.outer_diameter_m:
            raise ValueError(
                f"TunnelSection.inner_diameter_m={self.inner_diameter_m!r} is out of range: "
                f"must be < outer_diameter_m={self.outer_diameter_m!r}")
        if self.axis_depth_m <= self.outer_radius_m:
            raise ValueError(
                f"TunnelSection.axis_depth_m={self.axis_depth_m!r} is out of range: must be > "
                f"outer radius {self.outer_radius_m:g} m (tunnel below the ground surface)")

    @property
    def outer_radius_m(self) -> float:
        return 0.5 * self.outer_diameter_m

    @property
    def inner_radius_m(self) -> float:
        return 0.5 * self.inner_diameter_m

    @property
    def area_m2(self) -> float:
        """A = pi (D_o^2 - D_i^2) / 4."""
        return math.pi * (self.outer_diameter_m ** 2 - self.inner_diameter_m ** 2) / 4.0

    @property
    def second_moment_m4(self) -> float:
        """I = pi (D_o^4 - D_i^4) / 64 of the annulus."""
        return math.pi * (self.outer_diameter_m ** 4 - self.inner_diameter_m ** 4) / 64.0

    @property
    def mass_per_m_kg_m(self) -> float:
        """m = rho A."""
        return self.density_kg_m3 * self.area_m2

    @property
    def bending_stiffness_Nm2(self) -> float:
        """EI_eq = eta E I (jointed lining)."""
        return self.joint_stiffness_factor * self.youngs_modulus_Pa * self.second_moment_m4


@dataclass(frozen=True)
class SoilSupport:
    """Foundation of the tunnel beam per metre of tunnel, derived from the soil layers.

    Stiffnesses in N/m per m (= N/m^2), participating soil masses in kg/m (to be added to the
    tunnel's own mass), frequencies of the dominant modes in Hz.
    """

    vertical_stiffness_N_m2: float
    lateral_stiffness_N_m2: float
    vertical_participating_mass_kg_m: float
    lateral_participating_mass_kg_m: float
    vertical_frequency_hz: float
    n_nodes: int
    method: str
    lateral_frequency_hz: float = float("nan")
    tunnel_mass_kg_m: float = float("nan")  # lining mass of the FE model (polygonal ring)
    vertical_mode_share: float = float("nan")  # share of static compliance in the chosen mode
    lateral_mode_share: float = float("nan")


# ----------------------------------------------------------------------------------------------
# The soil support
# ----------------------------------------------------------------------------------------------


def _check_layers(layers: Sequence[SoilLayer]) -> tuple[SoilLayer, ...]:
    try:
        t = tuple(layers)
    except TypeError:
        raise ValueError(f"layers={layers!r} is not a sequence of SoilLayer") from None
    if len(t) == 0 or not all(isinstance(x, SoilLayer) for x in t):
        raise ValueError(f"layers={layers!r} is out of range: must be a non-empty sequence of "
                         f"SoilLayer")
    return t


_N_MODES = 16


def soil_support(layers: Sequence[SoilLayer] = DEFAULT_SOIL_LAYERS,
                 tunnel: TunnelSection | None = None, box_width_m: float = 100.0,
                 box_depth_m: float | None = None, mesh_size_m: float | None = None,
                 lining: str = "elastic") -> SoilSupport:
    """Foundation (k_v, k_h in N/m per m; participating soil masses in kg/m) of the tunnel beam
    from a 2D plane-strain FE model of the cross-section (see the module docstring).

    k = F / u_mean for a unit line load F spread over the lining by mass;
    m_s = k / omega^2 - m_tunnel with omega the dominant eigenmode of that load.
    ``box_depth_m`` defaults to the total layer thickness; ``mesh_size_m`` (element size at the
    tunnel, default 0.3 m) scales the whole graded mesh; ``lining`` is "elastic" (ring elements
    with the tunnel's E, nu, density) or "rigid" (rigid inclusion with the ring's mass).
    Results are cached on the (hashable) inputs.
    """
    layers_t = _check_layers(layers)
    tunnel = TunnelSection() if tunnel is None else tunnel
    if not isinstance(tunnel, TunnelSection):
        raise ValueError(f"tunnel={tunnel!r} is out of range: must be a TunnelSection")
    total = sum(x.thickness_m for x in layers_t)
    a_o = tunnel.outer_radius_m
    W = check_range("box_width_m", box_width_m, 4.0 * a_o, None, low_inclusive=False)
    margin = 1.25 * a_o
    D = total if box_depth_m is None else check_range(
        "box_depth_m", box_depth_m, tunnel.axis_depth_m + margin, total)
    if D < tunnel.axis_depth_m + margin:
        raise ValueError(
            f"box_depth_m={D!r} (total layer thickness) is out of range: must be >= tunnel "
            f"axis_depth_m + 1.25 * outer radius = {tunnel.axis_depth_m + margin:g} m")
    if tunnel.axis_depth_m < margin:
        raise ValueError(
            f"tunnel.axis_depth_m={tunnel.axis_depth_m!r} is out of range for the FE mesh: "
            f"must be >= 1.25 * outer radius = {margin:g} m")
    h = 0.3 if mesh_size_m is None else check_range("mesh_size_m", mesh_size_m, 0.05,
                                                    0.5 * a_o)
    if lining not in ("elastic", "rigid"):
        raise ValueError(f"lining={lining!r} is out of range: must be 'elastic' or 'rigid'")
    return _soil_support_cached(layers_t, tunnel, W, D, h, lining)


@functools.lru_cache(maxsize=64)
def _soil_support_cached(layers: tuple[SoilLayer, ...], tunnel: TunnelSection, W: float,
                         D: float, h: float, lining: str) -> SoilSupport:
    bounds = np.cumsum([x.thickness_m for x in layers])
    interfaces = [float(b) for b in bounds[:-1] if b < D]
    mesh = cross_section_mesh(tunnel.outer_radius_m, tunnel.inner_radius_m, tunnel.axis_depth_m,
                              interfaces, W, D, h, lining == "elastic")
    nodes, elems = mesh.nodes, mesh.elems
    zg = gauss_points(nodes[elems])[..., 1]
    li = np.clip(np.searchsorted(bounds, zg, side="right"), 0, len(layers) - 1)
    E = np.array([x.youngs_modulus_Pa for x in layers])[li]
    nu = np.array([x.poisson for x in layers])[li]
    rho = np.array([x.density_kg_m3 for x in layers])[li]
    lin = mesh.is_lining
    E[lin], nu[lin], rho[lin] = tunnel.youngs_modulus_Pa, tunnel.poisson, tunnel.density_kg_m3
    K, m, me = assemble(nodes, elems, E, nu, rho)
    nn = nodes.shape[0]
    centre = (0.0, tunnel.axis_depth_m)
    if lining == "elastic":
        T, _ = reduction(nn, mesh.fixed_nodes, None, nodes, centre)
        lining_nodes = np.unique(elems[lin])
        m_lin = np.bincount(elems[lin].ravel(), me[lin].ravel(), minlength=nn)
        m_t = float(m_lin.sum())
        gx_full = np.zeros(2 * nn)
        gz_full = np.zeros(2 * nn)
        gx_full[2 * lining_nodes] = m_lin[lining_nodes] / m_t
        gz_full[2 * lining_nodes + 1] = m_lin[lining_nodes] / m_t
        gx, gz = T.T @ gx_full, T.T @ gz_full
        Kr = (T.T @ K @ T).tocsc()
        Mr = sp.diags(T.T @ np.repeat(m, 2)).tocsc()
        desc = "elastic lining ring (E, nu, density of the tunnel); u_mean mass-weighted"
    else:
        T, master = reduction(nn, mesh.fixed_nodes, mesh.circle_nodes, nodes, centre)
        m_t = tunnel.mass_per_m_kg_m
        J_t = m_t * (tunnel.outer_radius_m ** 2 + tunnel.inner_radius_m ** 2) / 2.0
        n_red = T.shape[1]
        gx = np.zeros(n_red)
        gz = np.zeros(n_red)
        gx[master], gz[master + 1] = 1.0, 1.0
        Kr = (T.T @ K @ T).tocsc()
        extra = sp.csr_matrix((np.array([m_t, m_t, J_t]),
                               (np.arange(master, master + 3), np.arange(master, master + 3))),
                              shape=(n_red, n_red))
        Mr = (T.T @ sp.diags(np.repeat(m, 2)) @ T + extra).tocsc()
        desc = "rigid lining (outer circle tied to translation + rotation, ring mass)"
    lu = spla.splu(Kr)
    k_h = 1.0 / float(gx @ lu.solve(gx))
    k_v = 1.0 / float(gz @ lu.solve(gz))
    (w_h, share_h), (w_v, share_v) = dominant_mode(lu, Kr, Mr, [gx, gz], _N_MODES)
    method = (
        f"2D plane-strain FE of the cross-section: QM6 quads, O-grid + graded tensor grid, "
        f"box {W:g} m x {D:g} m, sides and bottom fixed, free surface, {len(layers)} layers "
        f"(E, nu, density per Gauss point), {desc}, mesh size {h:g} m; k = F/u_mean for a unit "
        f"line load spread over the lining by mass; m_s = k/omega^2 - m_tunnel, omega = "
        f"eigenmode with the largest share of the static compliance (vertical "
        f"{share_v:.2f}, lateral {share_h:.2f}) among the {_N_MODES} lowest")
    return SoilSupport(
        vertical_stiffness_N_m2=k_v,
        lateral_stiffness_N_m2=k_h,
        vertical_participating_mass_kg_m=k_v / w_v ** 2 - m_t,
        lateral_participating_mass_kg_m=k_h / w_h ** 2 - m_t,
        vertical_frequency_hz=w_v / (2.0 * math.pi),
        n_nodes=int(nn),
        method=method,
        lateral_frequency_hz=w_h / (2.0 * math.pi),
        tunnel_mass_kg_m=m_t,
        vertical_mode_share=share_v,
        lateral_mode_share=share_h,
    )

