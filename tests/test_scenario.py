"""Scenario files: presets load, every bad field fails before an episode with a named error."""

from __future__ import annotations

import dataclasses

import pytest

from solver.params import ModelParams
from tunnelgym.scenario import PRESETS, SECTIONS, ScenarioError, load_scenario, save_scenario


@pytest.mark.parametrize("name", PRESETS)
def test_presets_load(name):
    sc = load_scenario(name)
    assert sc.name == name
    for sec in SECTIONS:
        assert dataclasses.is_dataclass(getattr(sc, sec))


def test_published_uses_the_calibrated_preset():
    from solver.params import load_preset

    published = load_scenario("published").model_params()
    assert published == load_preset("published_calibrated")
    assert published != ModelParams()  # the fit moved the secondary suspension
    assert load_scenario("default").model_params() == ModelParams()


def test_presets_differ_where_they_say():
    soft, stable, default = (load_scenario(n) for n in ("soft_clay", "stable", "default"))
    assert soft.troughs.mean_depth_10y_m > default.troughs.mean_depth_10y_m > stable.troughs.mean_depth_10y_m
    assert soft.regional.rate_m_per_year > default.regional.rate_m_per_year > stable.regional.rate_m_per_year


def test_file_overrides_its_base(tmp_path):
    p = tmp_path / "mine.yaml"
    p.write_text("base: soft_clay\ntroughs:\n  per_km: 3.0\n")
    sc = load_scenario(p)
    assert sc.troughs.per_km == 3.0
    assert sc.troughs.mean_depth_10y_m == load_scenario("soft_clay").troughs.mean_depth_10y_m
    assert sc.name == "mine"


def test_save_and_reload_round_trip(tmp_path):
    sc = load_scenario("soft_clay")
    save_scenario(sc, tmp_path / "s.yaml")
    again = load_scenario(tmp_path / "s.yaml")
    assert again == sc


BAD = [
    ("troughs:\n  per_km: many\n", "troughs.per_km='many'"),
    ("troughs:\n  per_km: -1\n", "troughs.per_km=-1 is out of range"),
    ("troughs:\n  exponent_b: 3\n", "troughs.exponent_b=3 is out of range"),
    ("troughs:\n  shape: square\n", "troughs.shape='square' is invalid: must be one of"),
    ("troughs:\n  depth: 1\n", "troughs.depth"),
    ("trough:\n  per_km: 1\n", "unknown section(s) ['trough']"),
    ("troughs:\n  wavelength_min_m: 60\n  wavelength_max_m: 20\n", "troughs.wavelength_min_m=60"),
    ("works:\n  capacity_per_month: 1.5\n", "works.capacity_per_month=1.5 is invalid: must be an integer"),
    ("feedback:\n  enabled: 1\n", "feedback.enabled=1 is invalid: must be true or false"),
    ("speeds:\n  levels_kmh: [60, 80]\n", "speeds.levels_kmh=[60, 80]"),
    ("speeds:\n  levels_kmh: [80, 2]\n", "speeds.levels_kmh=[80, 2] is out of range"),
    ("base: clay\n", "base='clay' is invalid"),
    ("model:\n  vehicle:\n    car_body_mass_kg: -5\n", "car_body_mass_kg=-5"),
    ("model:\n  vehicle:\n    wheels: 3\n", "wheels"),
    ("troughs: [1, 2]\n", "troughs must be a mapping"),
    ("troughs:\n  per_km: .inf\n", "troughs.per_km=inf is out of range: must be finite"),
    ("monitoring:\n  point_spacing_m: 7\n", "monitoring.point_spacing_m=7"),
    ("a: [\n", "not valid YAML"),
]


@pytest.mark.parametrize("text,message", BAD)
def test_bad_scenario_names_the_field(tmp_path, text, message):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_scenario(p)
    assert message in str(err.value)


def test_missing_file_or_preset():
    with pytest.raises(ScenarioError, match="not a preset"):
        load_scenario("no_such_preset_or_file")


def test_bad_scenario_fails_at_make(tmp_path):
    import gymnasium as gym

    import tunnelgym  # noqa: F401

    p = tmp_path / "bad.yaml"
    p.write_text("events:\n  rate_per_km_year: -0.5\n")
    with pytest.raises(ValueError, match="events.rate_per_km_year=-0.5 is out of range"):
        gym.make("tunnelgym/TunnelMaintenanceSmall-v1", scenario=str(p))
