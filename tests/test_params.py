"""Parameter validation and YAML round trip."""

from __future__ import annotations

import pytest

from solver.params import (
    ContactParams,
    ModelParams,
    SimulationParams,
    TrackParams,
    VehicleParams,
    load_params,
    save_params,
)
from solver.simulate import simulate


def test_roundtrip(tmp_path):
    p = ModelParams().replace(vehicle__car_body_mass_kg=40_000.0, simulation__dt_s=5e-5)
    f = tmp_path / "p.yaml"
    save_params(p, f)
    q = load_params(f)
    assert q == p
    assert q.vehicle.car_body_mass_kg == 40_000.0


def test_partial_file_keeps_defaults(tmp_path):
    f = tmp_path / "p.yaml"
    f.write_text("vehicle:\n  car_body_mass_kg: 45000\n")
    q = load_params(f)
    assert q.vehicle.car_body_mass_kg == 45000
    assert q.track == TrackParams()


@pytest.mark.parametrize("text,needle", [
    ("vehicle:\n  car_body_mas_kg: 1\n", "car_body_mas_kg"),
    ("vehicles:\n  x: 1\n", "vehicles"),
    ("tunnel:\n  soil_layers:\n    - {thickness_m: 5, density: 1}\n", "density"),
    ("tunnel:\n  outer_diameter: 8\n", "outer_diameter"),
])
def test_unknown_keys_rejected_by_name(tmp_path, text, needle):
    f = tmp_path / "p.yaml"
    f.write_text(text)
    with pytest.raises(ValueError, match=needle):
        load_params(f)


def test_missing_and_invalid_file(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_params(tmp_path / "nope.yaml")
    f = tmp_path / "bad.yaml"
    f.write_text("vehicle: [1, 2\n")
    with pytest.raises(ValueError, match="YAML"):
        load_params(f)


@pytest.mark.parametrize("cls,kw,needle", [
    (VehicleParams, {"car_body_mass_kg": -1.0}, "car_body_mass_kg=-1.0"),
    (VehicleParams, {"wheel_radius_m": 0.0}, "wheel_radius_m"),
    (VehicleParams, {"n_cars": 0}, "n_cars"),
    (VehicleParams, {"half_wheelbase_m": 7.0}, "half_wheelbase_m"),
    (VehicleParams, {"car_length_m": 10.0}, "car_length_m"),
    (VehicleParams, {"primary_cz_Ns_m": -5.0}, "primary_cz_Ns_m"),
    (ContactParams, {"friction": 1.5}, "friction"),
    (ContactParams, {"conicity": -0.1}, "conicity"),
    (TrackParams, {"fastener_kz_N_m": 0.0}, "fastener_kz_N_m"),
    (TrackParams, {"rayleigh_f2_hz": 0.5}, "rayleigh_f2_hz"),
    (SimulationParams, {"dt_s": 1.0}, "dt_s"),
    (SimulationParams, {"ring_length_m": 5.0}, "ring_length_m"),
    (SimulationParams, {"taper_m": 50.0}, "taper_m"),
    (SimulationParams, {"record_every": 0}, "record_every"),
])
def test_bad_values_name_parameter_value_and_range(cls, kw, needle):
    with pytest.raises(ValueError, match=needle) as err:
        cls(**kw)
    assert "must be" in str(err.value) or "not" in str(err.value)


def test_tunnel_depth_and_speed_validation():
    from solver.tunnel import TunnelSection
    with pytest.raises(ValueError, match="axis_depth_m"):
        TunnelSection(axis_depth_m=-3.0)
    with pytest.raises(ValueError, match="speed_kmh"):
        simulate(1000.0)
    with pytest.raises(ValueError, match="speed_kmh"):
        simulate(-10.0)
    with pytest.raises(ValueError, match="mode"):
        simulate(80.0, mode="fast")
    with pytest.raises(ValueError, match="irregularity"):
        simulate(80.0, irregularity="bumpy")
