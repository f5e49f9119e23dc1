"""Calibration targets (solver.targets): both forms parse; every bad target fails on reading,
with an error naming the file and the entry, before any simulation."""

from __future__ import annotations

import json
from importlib import resources

import numpy as np
import pytest
import yaml

from solver.targets import ObservationTarget, TargetError, ThresholdTarget, check_target_mode, load_target

PUBLISHED = {"comfort": {"80": {"10": 0.034, "20": 0.057, "70": None},
                         "100": {"10": 0.029, "20": 0.044}},
             "source": "test"}


def write(tmp_path, name, content):
    p = tmp_path / name
    if isinstance(content, (dict, list)):
        content = json.dumps(content) if name.endswith(".json") else yaml.safe_dump(content, sort_keys=False)
    p.write_text(content)
    return p


def obs_entry(**over):
    e = {"speed_kmh": 80, "settlement": {"wavelength_m": 30, "depth_m": 0.04},
         "irregularity": "none", "index": "car_body_acc_front", "value": 0.5}
    e.update(over)
    return {k: v for k, v in e.items() if v is not None}


def test_threshold_table_json_and_yaml_agree(tmp_path):
    a = load_target(write(tmp_path, "t.json", PUBLISHED))
    b = load_target(write(tmp_path, "t.yaml", PUBLISHED))
    assert isinstance(a, ThresholdTarget)
    assert a.cells == b.cells
    assert a.labels[0] == "comfort 80 km/h 10 m"
    np.testing.assert_array_equal(np.isnan(a.values), [False, False, True, False, False])
    # a null cell means: not reached below the deepest reported depth (no max_depth_m given)
    assert a.null_bound_m == 0.057
    assert load_target(write(tmp_path, "m.json", dict(PUBLISHED, max_depth_m=0.5))).null_bound_m == 0.5
    assert load_target(write(tmp_path, "m2.json", PUBLISHED), max_depth_m=0.4).null_bound_m == 0.4
    assert a.summary()["comfort"]["80"]["70"] is None


def test_shipped_published_table_loads():
    """The published table ships with the package (solver/data), its citation in its source field."""
    table = resources.files("solver") / "data" / "published_comfort_thresholds.json"
    assert table.is_file()
    assert json.loads(table.read_text(encoding="utf-8"))["source"].startswith("Niu et al. 2024, ")
    with resources.as_file(table) as path:
        t = load_target(path)
    assert len(t.cells) == 16 and t.null_bound_m == 0.334


def test_observations_yaml_and_csv_agree(tmp_path):
    (tmp_path / "prof.csv").write_text("x_m,z_mm\n-10,0\n0,20\n10,0\n")
    (tmp_path / "irr.csv").write_text(
        "distance_m,left_vertical_m,right_vertical_m,left_lateral_m,right_lateral_m\n"
        + "\n".join(f"{x},0,0,0,0" for x in range(-100, 101, 10)) + "\n")
    y = {"observations": [
        obs_entry(name="a"),
        obs_entry(name="b", settlement={"file": "prof.csv"}, index="wheel_unloading",
                  irregularity={"level": "german-low", "seeds": [1, 2]}, weight=2.0),
        obs_entry(name="c", irregularity={"file": "irr.csv"}, value=0.3)]}
    t1 = load_target(write(tmp_path, "o.yaml", y))
    csv = ("name,speed_kmh,wavelength_m,depth_m,settlement_file,irregularity,seed,index,value,weight\n"
           "a,80,30,0.04,,none,,car_body_acc_front,0.5,\n"
           "b,80,,,prof.csv,german-low,1;2,wheel_unloading,0.5,2\n"
           "c,80,30,0.04,,irr.csv,,car_body_acc_front,0.3,\n")
    t2 = load_target(write(tmp_path, "o.csv", csv))
    for t in (t1, t2):
        assert isinstance(t, ObservationTarget)
        assert t.labels == ["a", "b", "c"]
        assert t.observations[1].seeds == (1, 2) and t.observations[1].weight == 2.0
        assert float(t.observations[1].settlement(np.array([0.0]))[0]) == pytest.approx(0.02)
        assert t.observations[2].irregularity_desc == "measured irr.csv"
    np.testing.assert_array_equal(t1.values, t2.values)


BAD_TABLES = [
    ({"comfort": {"80": {"10": 0.03}}, "colour": 1}, "unknown key(s) ['colour']"),
    ({"comfort": {"fast": {"10": 0.03}}}, "speed 'fast'"),
    ({"comfort": {"1000": {"10": 0.03}}}, "is out of range: must be >= 5"),
    ({"comfort": {"80": {"ten": 0.03}}}, "wavelength 'ten'"),
    ({"comfort": {"80": {"10": 0}}}, "comfort.80.10=0 is out of range: must be > 0"),
    ({"comfort": {"80": {"10": -0.1}}}, "comfort.80.10=-0.1 is out of range"),
    ({"comfort": {"80": {"10": "deep"}}}, "comfort.80.10='deep' is not a number"),
    ({"comfort": {"80": {"10": 0.6}}, "max_depth_m": 0.5}, "must be <= max_depth_m=0.5"),
    ({"comfort": {"80": {"10": 0.03}}, "max_depth_m": -1}, "max_depth_m=-1 is out of range"),
    ({"comfort": {"80": {"10": 0.03}}, "comfort_index": "car_body_acc_top"},
     "comfort_index='car_body_acc_top' is an unknown index"),
    ({"comfort": {"80": {"10": 0.03}}, "irregularity": "bumpy"}, "irregularity='bumpy' is invalid"),
    ({"comfort": {"80": {"10": 0.03}}, "n_seeds": 0}, "n_seeds=0 is out of range"),
    ({"comfort": {"80": {"10": None}}}, "every cell is null and no max_depth_m"),
    ({"comfort": [0.03]}, "comfort must be a non-empty mapping"),
    ({"comfort": {"80": 0.03}}, "comfort.80 must be a non-empty mapping"),
    ({"comfort": {"80": {"10": 0.03}, "80.0": {"10": 0.03}}}, "speed '80.0' is given twice"),
    ({"comfort": {"80": {"10": 0.03}}, "kind": "table"}, "kind='table' is invalid"),
    ({"comfort": {"80": {"10": 0.03}}, "observations": []}, "give one form per file"),
    ({"speeds": [80]}, "not a target: needs 'comfort'/'safety'"),
]


@pytest.mark.parametrize("data, message", BAD_TABLES)
def test_bad_threshold_table(tmp_path, data, message):
    p = write(tmp_path, "bad.json", data)
    with pytest.raises(TargetError) as e:
        load_target(p)
    assert message in str(e.value)
    assert str(p) in str(e.value)


BAD_OBS = [
    (obs_entry(speed_kmh=None), "observations[0]: missing field 'speed_kmh'"),
    (obs_entry(index=None), "missing field 'index'"),
    (obs_entry(value=None), "missing field 'value'"),
    (obs_entry(settlement=None), "missing field 'settlement'"),
    (obs_entry(index="comfort"), "observations[0].index='comfort' is an unknown index"),
    (obs_entry(value=0), "observations[0].value=0 is out of range: must be > 0"),
    (obs_entry(value="high"), "observations[0].value='high' is not a number"),
    (obs_entry(weight=0), "observations[0].weight=0 is out of range"),
    (obs_entry(speed_kmh=1), "observations[0].speed_kmh=1 is out of range"),
    (obs_entry(colour="red"), "unknown field(s) ['colour']"),
    (obs_entry(settlement={"wavelength_m": 30}), "missing field 'depth_m'"),
    (obs_entry(settlement={"wavelength_m": 30, "depth_m": 0.1, "shape": "gaussian"}),
     "shape='gaussian' is invalid"),
    (obs_entry(settlement={"file": "nowhere.csv"}), "settlement profile file does not exist"),
    (obs_entry(settlement=[30, 0.1]), "settlement=[30, 0.1] is invalid"),
    (obs_entry(irregularity="german-low"), "needs its seed(s)"),
    (obs_entry(irregularity={"level": "german-mid", "seed": 1}), "level='german-mid' is invalid"),
    (obs_entry(irregularity={"level": "german-low", "seed": 1.5}), "seed=1.5 is not an integer"),
    (obs_entry(irregularity={"level": "german-low", "seed": 1, "seeds": [2]}),
     "give exactly one of seed"),
    (obs_entry(irregularity={"file": "missing_irr.csv"}), "irregularity file does not exist"),
    (obs_entry(irregularity="bumpy"), "irregularity='bumpy' is invalid"),
    (obs_entry(settlement={"wavelength_m": 30, "depth_m": 0.0}), "the track is smooth"),
]


@pytest.mark.parametrize("entry, message", BAD_OBS)
def test_bad_observation(tmp_path, entry, message):
    p = write(tmp_path, "bad.yaml", {"observations": [entry]})
    with pytest.raises(TargetError) as e:
        load_target(p)
    assert message in str(e.value)
    assert str(p) in str(e.value)


def test_bad_files(tmp_path):
    cases = [
        (tmp_path / "absent.json", None, "does not exist"),
        (write(tmp_path, "t.txt", "comfort: {}"), None, "unknown format"),
        (write(tmp_path, "t.json", "{not json"), None, "not valid JSON"),
        (write(tmp_path, "t.yaml", "a: [1,"), None, "not valid YAML"),
        (write(tmp_path, "l.yaml", [1, 2]), None, "top level must be a mapping"),
        (write(tmp_path, "e.yaml", {"observations": []}), None, "must be a non-empty list"),
        (write(tmp_path, "d.yaml", {"observations": [obs_entry(name="x"), obs_entry(name="x")]}),
         None, "name='x' is given twice"),
        (write(tmp_path, "o.csv", ""), None, "file is empty"),
        (write(tmp_path, "c1.csv", "speed_kmh,index\n80,car_body_acc_front\n"), None,
         "missing column 'value'"),
        (write(tmp_path, "c2.csv", "speed_kmh,index,value,colour\n"), None,
         "unknown column(s) ['colour']"),
        (write(tmp_path, "c3.csv", "speed_kmh,index,value\n80,car_body_acc_front,1\n"), None,
         "give wavelength_m and depth_m"),
        (write(tmp_path, "c4.csv", "speed_kmh,wavelength_m,depth_m,index,value\n80,30,0.04,"
                                   "car_body_acc_front\n"), None, "line 2: 4 value(s)"),
        (write(tmp_path, "c5.csv", "speed_kmh,wavelength_m,depth_m,index,value\n80,30,0.04,"
                                   "acc,1\n"), None, "line 2: row.index='acc' is an unknown index"),
        (write(tmp_path, "c6.csv", "speed_kmh,wavelength_m,depth_m,index,value\n"), None,
         "no observation rows"),
        (write(tmp_path, "x.csv", "speed_kmh,wavelength_m,depth_m,index,value\n80,30,0.04,"
                                  "car_body_acc_front,1\n"), 0.5, "max depth applies to threshold"),
        (write(tmp_path, "p.yaml", {"observations": [obs_entry(settlement={"file": "p.csv"})]}),
         None, "settlement profile needs columns x_m and z_m"),
    ]
    (tmp_path / "p.csv").write_text("x,z\n0,0\n1,1\n")
    for path, depth, message in cases:
        with pytest.raises(TargetError) as e:
            load_target(path, max_depth_m=depth)
        assert message in str(e.value), (path, str(e.value))


def test_fast_mode_refuses_indices_it_lacks(tmp_path):
    t = load_target(write(tmp_path, "o.yaml", {"observations": [obs_entry(index="sperling_vertical")]}))
    check_target_mode(t, "full")
    with pytest.raises(ValueError, match=r"\['sperling_vertical'\] are not computed by the fast"):
        check_target_mode(t, "fast")
    t2 = load_target(write(tmp_path, "t.json", dict(PUBLISHED, comfort_index="car_body_acc_rear")))
    with pytest.raises(ValueError, match="use --mode full"):
        check_target_mode(t2, "fast")
