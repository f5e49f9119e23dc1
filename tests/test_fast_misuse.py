"""FastEvaluator.evaluate refuses misuse (issue 8 item 5): non-2-D input, a transposed
(n_x, n_sections) array or sections shorter than the car's wheel span, a grid too coarse
for the kept band, and positional arguments after ``speed_kmh``."""

from __future__ import annotations

import re

import numpy as np
import pytest

from solver import fast as F
from solver.fast import FastEvaluator, LineEvaluator


def check_grid_band(*args):
    return F.check_grid_band(*args)


@pytest.fixture(scope="module")
def fe():
    return FastEvaluator()


def _trough(dx, length_m=100.0, n_sections=1):
    x = np.arange(0.0, length_m, dx)
    z = np.where(abs(x - 50) < 10, 0.015 * (1 + np.cos(2 * np.pi * (x - 50) / 20)), 0.0)
    return np.tile(z, (n_sections, 1))


def test_arguments_after_speed_are_keyword_only(fe):
    z = _trough(0.5)
    with pytest.raises(TypeError):
        fe.evaluate(80, 0.5, z, z)
    r = fe.evaluate(80, dx_m=0.5, vertical_left_m=z, vertical_right_m=z)
    assert r.car_body_acc_front.shape == (1,)
    with pytest.raises(TypeError):
        fe.histories(80, 0.5, z, z)


@pytest.mark.parametrize("shape", [(2, 3, 200), (200,), ()])
def test_non_2d_input_is_refused(fe, shape):
    z = np.zeros(shape)
    with pytest.raises(ValueError, match=re.escape(f"vertical_left_m has shape {shape}")) as e:
        fe.evaluate(80, dx_m=0.5, vertical_left_m=z, vertical_right_m=z)
    assert "2-D (n_sections, n_x)" in str(e.value)


def test_non_2d_lateral_input_is_named(fe):
    z = _trough(0.5)
    with pytest.raises(ValueError, match="lateral_right_m has shape"):
        fe.evaluate(80, dx_m=0.5, vertical_left_m=z, vertical_right_m=z, lateral_left_m=z,
                    lateral_right_m=z[None])


def test_transposed_array_is_refused(fe):
    z = _trough(0.5, n_sections=12)              # (12, 200): 12 sections of 100 m
    fe.evaluate(80, dx_m=0.5, vertical_left_m=z, vertical_right_m=z)
    with pytest.raises(ValueError, match="wheel span 14.7 m") as e:
        fe.evaluate(80, dx_m=0.5, vertical_left_m=z.T, vertical_right_m=z.T)
    msg = str(e.value)
    assert "n_x=12" in msg and "5.5 m" in msg and "transposed" in msg


def test_sections_shorter_than_the_wheel_span_are_refused(fe):
    assert fe.wheel_span_m == pytest.approx(14.7)
    n_ok = 148                                   # (n_x - 1) dx = 14.7 m: accepted
    fe.evaluate(80, dx_m=0.1, vertical_left_m=np.zeros((1, n_ok)), vertical_right_m=np.zeros((1, n_ok)))
    with pytest.raises(ValueError, match="wheel span"):
        fe.evaluate(80, dx_m=0.1, vertical_left_m=np.zeros((1, n_ok - 1)),
                    vertical_right_m=np.zeros((1, n_ok - 1)))


def test_grid_too_coarse_for_the_kept_band_is_refused(fe):
    """80 km/h on a 2 m grid silently cut acceleration ~3 % and unloading ~9 %."""
    z = _trough(2.0)
    with pytest.raises(ValueError) as e:
        fe.evaluate(80, dx_m=2.0, vertical_left_m=z, vertical_right_m=z)
    msg = str(e.value)
    assert msg.startswith("dx_m=2.0 is out of range") and "speed_kmh=80" in msg
    assert "must be <= 0.5 m" in msg and "5.56 Hz" in msg
    with pytest.raises(ValueError, match="dx_m=1.0 is out of range"):
        z1 = _trough(1.0)
        fe.evaluate(80, dx_m=1.0, vertical_left_m=z1, vertical_right_m=z1)


def test_band_rule():
    """Refused iff v / (2 dx) < min(f_max, v / lambda_min): a 0.5 m grid carries the model's
    whole excitation (wavelengths >= 1 m) at every speed; coarser grids only where
    v / (2 dx) >= f_max."""
    assert F.EXCITATION_WAVELENGTH_MIN_M == 1.0
    for kmh in (5, 25, 45, 60, 80, 110, 400):
        check_grid_band(kmh, 0.5, 25.0)
        check_grid_band(kmh, 0.25, 25.0)
    check_grid_band(110, 0.6, 25.0)          # v / (2 dx) = 25.5 Hz >= 25 Hz
    with pytest.raises(ValueError, match="dx_m=0.6"):
        check_grid_band(80, 0.6, 25.0)       # 18.5 Hz < min(25, 22.2) Hz
    with pytest.raises(ValueError, match="dx_m=0.6"):
        check_grid_band(110, 0.6, 40.0)      # 25.5 Hz < min(40, 30.6) Hz


def test_sample_german_default_band_is_the_excitation_band():
    import inspect

    from solver.irregularity import sample_german, sample_german_fft

    for f in (sample_german, sample_german_fft):
        assert (inspect.signature(f).parameters["wavelength_min_m"].default
                == F.EXCITATION_WAVELENGTH_MIN_M)


def test_other_entry_points_check_the_same(fe):
    u = np.zeros((2, 4, 50))                    # 2 m grid, 98 m
    with pytest.raises(ValueError, match="dx_m=2.0 is out of range"):
        fe.evaluate_rows([80, 80], 2.0, u)
    with pytest.raises(ValueError, match="dx_m=2.0 is out of range"):
        fe.evaluate_runs([80], 2.0, [u[0]], [[[0.0, 90.0]]])
    with pytest.raises(ValueError, match="wheel span"):
        fe.evaluate_rows([80, 80], 0.5, np.zeros((2, 4, 20)))
    with pytest.raises(ValueError, match="wheel span"):
        fe.evaluate_runs([80], 0.5, [np.zeros((4, 20))], [[[0.0, 5.0]]])
    with pytest.raises(ValueError, match="dx_m=2.0 is out of range"):
        LineEvaluator(fe, [80.0, 25.0], 2.0, 60, n_rows=1)
    with pytest.raises(ValueError, match="wheel span"):
        LineEvaluator(fe, [80.0, 25.0], 0.5, 20, n_rows=1)


ENV_IDS = ("tunnelgym/TunnelMaintenanceSmall-v1", "tunnelgym/TunnelMaintenance-v1",
           "tunnelgym/TunnelMaintenanceLarge-v1")


@pytest.mark.parametrize("env_id", ENV_IDS)
def test_shipped_env_configs_pass_the_checks(fe, env_id):
    import gymnasium as gym

    import tunnelgym  # noqa: F401 (registers the ids)

    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    n_x = env.line_evaluator.n_x if getattr(env, "line_evaluator", None) is not None else None
    for v in env.levels_kmh:
        check_grid_band(float(v), env.dx_m, fe.f_max_hz)
    if n_x is not None:
        assert (n_x - 1) * env.dx_m >= fe._span
    env.step(env.action_space.sample())
    env.close()


def test_shipped_scenarios_pass_the_checks(fe):
    import pathlib

    from tunnelgym.scenario import load_scenario

    files = sorted((pathlib.Path(__file__).resolve().parents[1] / "tunnelgym" / "scenarios").glob("*.yaml"))
    assert len(files) >= 4
    for p in files:
        sc = load_scenario(p)
        ln = sc.line
        n_x = sum(int(round(d / ln.grid_dx_m)) for d in
                  (ln.window_lead_m, ln.section_length_m, ln.window_trail_m)) + 1
        assert (n_x - 1) * ln.grid_dx_m >= fe._span, p.name
        for v in sc.speeds.levels_kmh:
            check_grid_band(float(v), ln.grid_dx_m, fe.f_max_hz)
        from tunnelgym.env import TunnelMaintenanceEnv

        env = TunnelMaintenanceEnv(n_sections=3, horizon_months=2, scenario=str(p))
        env.reset(seed=0)
        env.step(env.action_space.sample())
        assert env.line_evaluator.n_x == n_x
