"""Vehicle matrices, static equilibrium, stability limit and divergence detection."""

from __future__ import annotations

import numpy as np
import pytest

from solver.exceptions import SolverDivergenceError, StabilityLimitError
from solver.excitation import build_excitation, run_geometry
from solver.model import build_model, stable_dt_limit
from solver.params import ModelParams, VehicleParams
from solver.simulate import cosine_trough, run, simulate
from solver.vehicle import DOF_PER_CAR, assemble_vehicle, dof_names, vertical_frequencies_fixed_wheels

# Reference set of docs/model.md, 'Vehicle' (high-speed power car, per side / per axle box). The
# reference figures come from a planar model: suspension heights set to zero.
REFERENCE_CAR = VehicleParams(
    car_body_mass_kg=59364.2, car_body_pitch_inertia_kgm2=1.723e6, bogie_mass_kg=5630.8,
    bogie_pitch_inertia_kgm2=9487.0, wheelset_mass_kg=1843.5, primary_kz_N_m=2.3996e6,
    secondary_kz_N_m=0.8858e6, half_bogie_distance_m=5.73, half_wheelbase_m=1.5,
    car_length_m=25.0, h_body_secondary_m=0.0, h_bogie_secondary_m=0.0, h_bogie_primary_m=0.0)


@pytest.mark.parametrize("name,expected", [("body_bounce", 1.127), ("body_pitch", 1.198),
                                           ("bogie_bounce", 7.17), ("bogie_pitch", 7.59)])
def test_reference_natural_frequencies(name, expected):
    f = vertical_frequencies_fixed_wheels(REFERENCE_CAR)
    assert f[name] == pytest.approx(expected, rel=5e-3)


def test_default_metro_car_frequencies_in_spec_band():
    f = vertical_frequencies_fixed_wheels(VehicleParams())
    assert 0.8 <= f["body_bounce"] <= 1.2
    assert 6.0 <= f["bogie_bounce"] <= 10.0


def test_matrices_shape_symmetry_and_rigid_body_modes():
    vm = assemble_vehicle(VehicleParams())
    assert vm.n_dof == DOF_PER_CAR == 35
    assert np.allclose(vm.stiffness, vm.stiffness.T)
    assert np.allclose(vm.damping, vm.damping.T)
    ev = np.linalg.eigvalsh(vm.stiffness)
    assert ev.min() > -1e-3 * ev.max() * 1e-9
    # the free vehicle (no contact) has rigid-body modes: vertical, lateral, roll, pitch, yaw
    # translations of the whole car and the 4 free wheelset spins
    assert np.sum(ev < 1e-6 * ev.max()) >= 5
    # the whole car translating vertically stores no energy
    u = np.zeros(35)
    u[[1, 6, 11, 16, 21, 26, 31]] = 1.0
    assert np.abs(vm.stiffness @ u).max() < 1e-6
    assert len(dof_names()) == 35


def test_multi_car_is_block_diagonal():
    vm = assemble_vehicle(VehicleParams(n_cars=2))
    assert vm.n_dof == 70
    assert np.all(vm.stiffness[:35, 35:] == 0)
    assert np.allclose(vm.stiffness[:35, :35], vm.stiffness[35:, 35:])
    assert vm.wheelset_x_m[4] == pytest.approx(-19.0)


def test_static_equilibrium_wheel_load_and_hertz_compression():
    p = ModelParams()
    m = build_model(p)
    P0 = p.vehicle.static_wheel_load_N
    assert P0 == pytest.approx(75.71e3, rel=1e-4)
    # symmetric car: each wheel carries P0 (track flexibility shifts it by < 0.01 %)
    assert np.allclose(m.static_wheel_load_N, P0, rtol=1e-4)
    assert m.static_wheel_load_N.sum() == pytest.approx(8 * P0, rel=1e-9)
    # Hertz compression at P0 and R = 0.42 m: 93.1 um
    dz = m.hertz_G * P0 ** (2 / 3)
    assert dz == pytest.approx(93.1e-6, rel=2e-3)
    # a run over smooth track stays at rest: no acceleration, loads stay P0
    r = simulate(80, None, "none", params=p, distance_m=20.0, x_start_m=0.0)
    assert r.raw_indices["car_body_acc_front"] < 1e-3
    # start transient (quasi-static initial track velocity vs the dynamic steady state) < 0.5 %
    assert np.allclose(r.wheel_load_N, P0, rtol=5e-3)


def test_dt_beyond_stability_is_refused_and_divergence_is_detected():
    base = ModelParams()
    limit = stable_dt_limit(build_model(base), "full", 100 / 3.6)
    assert 5e-5 < limit < 1e-3
    big = base.replace(simulation__dt_s=limit * 1.5)
    with pytest.raises(StabilityLimitError, match="dt_s"):
        simulate(100, cosine_trough(20, 0.01), params=big)
    # bypass the check: the blow-up is caught and reported, never returned as NaN
    m = build_model(base.replace(simulation__dt_s=limit * 3))
    st = cosine_trough(20, 0.01)
    x0, dist = run_geometry(m, st, None, None, None)
    exc = build_excitation(m, st, None, None, x0, dist)
    with pytest.raises(SolverDivergenceError, match="diverged"):
        run(m, exc, 100 / 3.6, x0, dist, "full")


def test_low_speed_lateral_model_needs_smaller_dt():
    """At 8 km/h the creep damping of the lateral model limits dt below 1e-4 s: an explicit
    1e-4 s is refused, the automatic dt (None) runs with 95 % of the limit."""
    explicit = ModelParams().replace(simulation__dt_s=1e-4)
    with pytest.raises(StabilityLimitError, match="creep"):
        simulate(8, cosine_trough(20, 0.01), params=explicit)
    r = simulate(8, cosine_trough(20, 0.01), distance_m=5.0)
    assert np.isfinite(r.indices["car_body_acc_front"])
    dt_used = r.time_s[1] - r.time_s[0]
    assert dt_used < 10e-4  # record_every = 10 steps of the reduced dt
    r = simulate(8, cosine_trough(20, 0.01), mode="vertical", distance_m=5.0, params=explicit)
    assert np.isfinite(r.indices["car_body_acc_front"])


def test_two_cars_run():
    p = ModelParams(vehicle=VehicleParams(n_cars=2))
    r = simulate(100, cosine_trough(20, 0.02), params=p, mode="vertical")
    assert r.body.shape[1] == 2
    a0 = np.abs(r.body[:, 0, 0]).max()
    a1 = np.abs(r.body[:, 1, 0]).max()
    assert a1 == pytest.approx(a0, rel=0.05)
