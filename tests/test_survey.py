"""The survey and works-history readers (tunnelgym.survey, docs/survey.md): the shipped examples
read back in SI units, every check fails naming file, row, column and value, and any valid survey
round-trips through its CSV."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tunnelgym.survey import (
    WORK_TYPES,
    Survey,
    SurveyFileError,
    example_paths,
    read_survey,
    read_works,
)

HEAD = "date,chainage_m,settlement_mm\n"
GOOD = HEAD + "2020-01-01,0,1.0\n2020-01-01,5,2.0\n2020-07-01,0,1.5\n2020-07-01,5,3.0\n"


def _write(tmp_path, text, name="survey.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_work_types_are_the_environments():
    from tunnelgym.env import WORKS_NAMES

    assert WORK_TYPES == tuple(w for w in WORKS_NAMES if w != "none")


def test_example_files_read_back():
    sp, wp = example_paths()
    s = read_survey(sp)
    assert s.n_surveys == 17 and s.n_points == 17 * 401
    assert s.dates.dtype == np.dtype("datetime64[D]")
    assert s.span_years == pytest.approx(8.0, abs=0.01)
    assert s.chainage_range_m == (0.0, 2000.0)
    assert all(c.shape == (401,) and np.all(np.diff(c) == 5.0) for c in s.chainage_m)
    date, c, v = s.latest()
    assert date == np.datetime64("2026-03-01")
    # SI: metres, downward positive; the first survey is at opening (noise only, 0.5 mm)
    assert np.abs(s.settlement_m[0]).max() < 0.003
    assert 0.01 < v.max() < 0.5 and v.mean() > 0
    with open(sp, newline="") as fh:
        rows = list(csv.reader(fh))
    assert v[-1] == pytest.approx(float(rows[-1][2]) * 1e-3)
    w = read_works(wp, survey=s)
    assert len(w) == 6 and set(w.work) == {"shim", "grout"}
    assert np.all(np.isnan(w.shim_m[w.work == "grout"])) and np.all(w.shim_m[w.work == "shim"] < 0.01)
    assert np.all(w.uplift_m[w.work == "grout"] > 0.001)


def test_units_and_section_column(tmp_path):
    s = read_survey(_write(tmp_path, "section,date,chainage_m,settlement_m\n0,2020-01-01,95,0.001\n"
                                     "1,2020-01-01,100,0.002\n1,2020-01-01,105,-0.001\n"))
    assert s.n_surveys == 1 and s.span_years == 0.0
    np.testing.assert_array_equal(s.settlement_m[0], [0.001, 0.002, -0.001])
    np.testing.assert_array_equal(s.section[0], [0, 1, 1])   # a boundary point may carry either id
    s = read_survey(_write(tmp_path, GOOD))
    np.testing.assert_allclose(s.settlement_m[1], [0.0015, 0.003])
    assert s.section is None


def test_on_grid(tmp_path):
    s = read_survey(_write(tmp_path, GOOD))
    np.testing.assert_allclose(s.on_grid([0.0, 2.5, 5.0]), [0.0015, 0.00225, 0.003])
    assert s.on_grid([2.5], None).shape == (2, 1)
    with pytest.raises(ValueError, match="outside"):
        s.on_grid([6.0])
    assert np.isnan(s.on_grid([6.0], 0, fill=np.nan)[0])


H = "date,chainage_m,settlement_mm\n"
BAD_SURVEYS = [
    # (file text, row, column, value, words in the message)
    ("chainage_m,settlement_mm\n0,1\n", 1, "date", None, "missing"),
    ("date,date,chainage_m,settlement_mm\n", 1, "date", None, "duplicate"),
    ("date,chainage_m,settlement_mm,notes\n", 1, "notes", None, "settlement_mm"),
    ("date,chainage_m\n2020-01-01,0\n", 1, None, None, "neither"),
    ("date,chainage_m,settlement_mm,settlement_m\n", 1, None, None, "both"),
    (H + "2020-01-01,0,1\n2020-13-01,5,1\n", 3, "date", "2020-13-01", "not a date"),
    (H + "2020-01-01,0,1\n01/02/2020,5,1\n", 3, "date", "01/02/2020", "YYYY-MM-DD"),
    (H + "2020-01-01,0,1\n2020-01-01,5,abc\n", 3, "settlement_mm", "abc", "not a number"),
    (H + "2020-01-01,0,1\n2020-01-01,5,nan\n", 3, "settlement_mm", "nan", "not finite"),
    (H + "2020-01-01,0,1\n2020-01-01,inf,1\n", 3, "chainage_m", "inf", "not finite"),
    (H + "2020-01-01,0,1\n2020-01-01,,1\n", 3, "chainage_m", "", "empty"),
    (H + "2020-01-01,-5,1\n2020-01-01,5,1\n", 2, "chainage_m", "-5", "negative: expected a chainage >= 0 m"),
    (H + "2020-01-01,0,1\n2020-01-01,5,1\n2020-01-01,5,2\n", 4, "chainage_m", "5", "duplicate point"),
    (H + "2020-01-01,0,1\n2020-01-01,5,1\n2019-01-01,0,1\n2019-01-01,5,1\n", 4, "date", "2019-01-01",
     "unsorted dates"),
    (H + "2020-01-01,5,1\n2020-01-01,0,1\n", 3, "chainage_m", "0", "strictly increasing"),
    (H + "2020-01-01,0,1\n2020-01-01,25,1\n", 3, "chainage_m", "25", "gaps <= 20 m"),
    (H + "2020-01-01,0,1\n2020-01-01,5,1\n2020-07-01,0,1\n", 4, "date", "2020-07-01", "at least 2 points"),
    ("date,chainage_m,settlement_m\n2020-01-01,0,0.01\n2020-01-01,5,12\n", 3, "settlement_m", "12",
     "did you mean settlement_mm?"),
    ("date,chainage_m,settlement_mm,section\n2020-01-01,250,1,3\n2020-01-01,255,1,2\n", 2, "section", "3",
     "expected section 2"),
    ("date,chainage_m,settlement_mm,section\n2020-01-01,250,1,2.0\n2020-01-01,255,1,2\n", 2, "section", "2.0",
     "integer"),
    (H + "2020-01-01,0,1,7\n2020-01-01,5,1\n", 2, None, None, "cells"),
    (H, None, None, None, "no data rows"),
]


@pytest.mark.parametrize("text,row,column,value,words", BAD_SURVEYS)
def test_bad_survey_names_file_row_column_value(tmp_path, text, row, column, value, words):
    p = _write(tmp_path, text)
    with pytest.raises(SurveyFileError) as e:
        read_survey(p)
    msg = str(e.value)
    assert msg.startswith(str(p)) and words in msg, msg
    assert (e.value.row, e.value.column, e.value.value) == (row, column, value), msg
    if row is not None:
        assert f"row {row}" in msg
    if column is not None:
        assert f"column '{column}'" in msg
    if value is not None:
        assert f"value '{value}'" in msg


def test_message_reads_like_the_spec(tmp_path):
    p = _write(tmp_path, H + "2020-01-01,-5,1\n2020-01-01,0,1\n")
    with pytest.raises(SurveyFileError, match=r"survey\.csv, row 2, column 'chainage_m': value '-5' is "
                                              r"negative: expected a chainage >= 0 m$"):
        read_survey(p)


def test_parameters(tmp_path):
    p = _write(tmp_path, H + "2020-01-01,0,1\n2020-01-01,25,1\n")
    assert read_survey(p, max_gap_m=30.0).n_points == 2
    p = _write(tmp_path, "date,chainage_m,settlement_mm,section\n2020-01-01,250,1,5\n2020-01-01,255,1,5\n")
    assert read_survey(p, section_length_m=50.0).section[0].tolist() == [5, 5]


W = "date,start_chainage_m,end_chainage_m,work,shim_mm,uplift_mm\n"
BAD_WORKS = [
    ("date,start_chainage_m,work\n", 1, "end_chainage_m", None, "missing"),
    (W + "2020-01-01,10,5,shim,3,\n", 2, "end_chainage_m", "5", "start_chainage_m < end_chainage_m"),
    (W + "2020-01-01,0,5,tamp,,\n", 2, "work", "tamp", "['shim', 'grout']"),
    (W + "2020-01-01,0,5,grout,3,\n", 2, "shim_mm", "3", "'grout' work"),
    (W + "2020-01-01,0,5,shim,,4\n", 2, "uplift_mm", "4", "'shim' work"),
    (W + "2020-01-01,0,5,shim,-3,\n", 2, "shim_mm", "-3", "negative"),
    (W + "2020-01-01,0,5,shim,3,\n2019-01-01,0,5,grout,,3\n", 3, "date", "2019-01-01", "unsorted dates"),
    (W + "2020-01-01,0,50,shim,3,\n", 2, "end_chainage_m", "50", "within its range [0, 5] m"),
    ("date,start_chainage_m,end_chainage_m,work,uplift_m\n2020-01-01,0,5,grout,8\n", 2, "uplift_m", "8",
     "did you mean uplift_mm?"),
    ("date,start_chainage_m,end_chainage_m,work,shim_mm,shim_m\n", 1, None, None, "both"),
    (W + "2020-01-01,0,5,shim,x,\n", 2, "shim_mm", "x", "not a number"),
]


@pytest.mark.parametrize("text,row,column,value,words", BAD_WORKS)
def test_bad_works_names_file_row_column_value(tmp_path, text, row, column, value, words):
    survey = read_survey(_write(tmp_path, GOOD))
    p = _write(tmp_path, text, "works.csv")
    with pytest.raises(SurveyFileError) as e:
        read_works(p, survey=survey)
    msg = str(e.value)
    assert msg.startswith(str(p)) and words in msg, msg
    assert (e.value.row, e.value.column, e.value.value) == (row, column, value), msg


def test_works_values_in_si(tmp_path):
    p = _write(tmp_path, W + "2020-01-01,0,5,shim,3,\n2020-01-01,0,5,grout,,\n2021-01-01,0,5,grout,,8\n",
               "works.csv")
    w = read_works(p)
    np.testing.assert_allclose(w.shim_m[:1], [0.003])
    assert np.isnan(w.uplift_m[1]) and w.uplift_m[2] == pytest.approx(0.008)


@st.composite
def surveys(draw):
    n = draw(st.integers(1, 4))
    days = sorted(draw(st.lists(st.integers(0, 20000), min_size=n, max_size=n, unique=True)))
    out = []
    for d in days:
        k = draw(st.integers(2, 6))
        gaps = draw(st.lists(st.floats(0.001, 20.0), min_size=k - 1, max_size=k - 1))
        c0 = draw(st.floats(0.0, 1e4))
        c = np.concatenate(([c0], c0 + np.cumsum(gaps)))
        if np.any(np.diff(c) <= 0) or np.any(np.diff(c) > 20.0):
            c = c0 + 5.0 * np.arange(k)
        s = draw(st.lists(st.floats(-2.0, 2.0, allow_nan=False), min_size=k, max_size=k))
        out.append((np.datetime64("1970-01-01") + np.timedelta64(d, "D"), c, np.array(s)))
    return out


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=surveys())
def test_valid_survey_round_trips(tmp_path, data):
    p = tmp_path / "rt.csv"
    with open(p, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["date", "chainage_m", "settlement_m"])
        for d, c, s in data:
            for ci, si in zip(c, s):
                w.writerow([str(d), repr(float(ci)), repr(float(si))])
    sv = read_survey(p)
    assert isinstance(sv, Survey) and sv.n_surveys == len(data)
    np.testing.assert_array_equal(sv.dates, np.array([d for d, _, _ in data], dtype="datetime64[D]"))
    for (_d, c, s), c2, s2 in zip(data, sv.chainage_m, sv.settlement_m):
        np.testing.assert_array_equal(c2, c)
        np.testing.assert_array_equal(s2, s)
    assert math.isfinite(sv.span_years)


def test_docs_example_runs(capsys):
    from pathlib import Path

    page = (Path(__file__).resolve().parents[1] / "docs" / "survey.md").read_text(encoding="utf-8")
    block = page.split("```python\n")[1].split("```")[0]
    exec(compile(block, "docs/survey.md", "exec"), {})
    assert capsys.readouterr().out.splitlines()[0] == "17 8.0 years"


def test_example_files_are_reproducible(tmp_path):
    from tunnelgym.survey_example import make

    for made, shipped in zip(make(tmp_path), example_paths()):
        assert made.read_bytes() == shipped.read_bytes(), \
            f"{shipped.name} is out of date: run `python -m tunnelgym.survey_example --out-dir tunnelgym/data`"
