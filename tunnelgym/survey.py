"""Reading and checking a line's levelling surveys and works history (docs/survey.md).

Two CSV formats (header row required, one record per row, UTF-8, an optional BOM):

* a **levelling survey** (:func:`read_survey`): one row per levelling point per survey date,
  columns ``date`` (YYYY-MM-DD), ``chainage_m`` (m along the line, >= 0), exactly one of
  ``settlement_mm`` / ``settlement_m`` and optionally ``section`` (integer section id);
* a **works history** (:func:`read_works`): one row per work, columns ``date``,
  ``start_chainage_m``, ``end_chainage_m``, ``work`` (``shim`` or ``grout``: the environment's
  works, ``tunnelgym.env.WORKS_NAMES`` without ``none``) and optionally ``shim_mm`` / ``shim_m``
  (shims laid, ``shim`` rows only) and ``uplift_mm`` / ``uplift_m`` (``grout`` rows only).

Sign convention: settlement is positive **downward**, in the file as in the environment
(:class:`~tunnelgym.settlement_process.SettlementProcess` depths and ``info["settlement"]`` are
metres, positive downward; a heave is negative). Everything read is returned in SI units (m).

Every check runs before anything is returned: a bad file raises :class:`SurveyFileError` (a
``ValueError``) naming the file, the row as a spreadsheet shows it (the header is row 1), the
column, the value and what was expected. This module only reads and checks; it fits nothing.
"""

from __future__ import annotations

import csv
import datetime
import math
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: the works a history may name: the environment's works (``tunnelgym.env.WORKS_NAMES``) but
#: ``none`` (tests/test_survey.py checks the two agree; not imported, so that reading a file does
#: not load the environment and its solver)
WORK_TYPES = ("shim", "grout")
#: |settlement| above this (m) is surely a unit error (2 m: no tunnel in service settles that much)
MAX_SETTLEMENT_M = 2.0
#: a shim or grouting uplift above this (m) is surely a unit error (the scenario fields'
#: ``works.shim_reserve_m`` allow at most 0.2 m)
MAX_WORK_VALUE_M = 0.2
#: default ``max_gap_m`` = this many ``monitoring.point_spacing_m`` of the default scenario
#: (4 x 5 m = 20 m = 40 grid steps ``line.grid_dx_m`` of 0.5 m): up to three missing points in a
#: row; half the longest trough (``troughs.wavelength_max_m`` 80 m) still holds two points
MAX_GAP_POINTS = 4

SURVEY_COLUMNS = ("date", "chainage_m", "settlement_mm", "settlement_m", "section")
WORKS_COLUMNS = ("date", "start_chainage_m", "end_chainage_m", "work", "shim_mm", "shim_m",
                 "uplift_mm", "uplift_m")

_DATE = re.compile(r"\d{4}-\d{2}-\d{2}")
_NUMBER = re.compile(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?")
_NONFINITE = re.compile(r"[+-]?(nan|inf|infinity)", re.I)
_INT = re.compile(r"\+?\d+")


class SurveyFileError(ValueError):
    """A survey or works file is malformed. The message names the file, row (header = row 1),
    column and value, and what was expected; they are also kept as attributes."""

    def __init__(self, file: str, row: int | str | None, column: str | None, value: str | None,
                 problem: str, expected: str | None = None) -> None:
        self.file, self.row, self.column, self.value = file, row, column, value
        self.problem, self.expected = problem, expected
        where = [file]
        if row is not None:
            where.append(f"row {row}")
        if column is not None:
            where.append(f"column '{column}'")
        msg = ", ".join(where) + ": " + (f"value '{value}' " if value is not None else "") + problem
        if expected:
            msg += f": expected {expected}"
        super().__init__(msg)


# ----------------------------------------------------------------------------- the readers' parts
def _rows(path: str | os.PathLike, allowed: tuple[str, ...], name: str
          ) -> tuple[dict[str, int], list[tuple[int, list[str]]]]:
    """(column -> index, [(spreadsheet row, cells)]) of a CSV file; the header checked (no
    unknown, duplicate or empty names), all-empty rows skipped (still counted), short rows padded
    with empty cells, long rows refused unless the extra cells are empty."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            records = list(csv.reader(fh))
    except UnicodeDecodeError as e:
        raise SurveyFileError(name, None, None, None, f"is not UTF-8 text ({e.reason} at byte {e.start})") from None
    except csv.Error as e:
        raise SurveyFileError(name, None, None, None, f"is not a readable CSV file ({e})") from None
    if not records or not any(c.strip() for c in records[0]):
        raise SurveyFileError(name, 1, None, None, "has no header row",
                              f"a header naming the columns, from {list(allowed)}")
    header = [c.strip() for c in records[0]]
    cols: dict[str, int] = {}
    for j, h in enumerate(header):
        if h == "":
            raise SurveyFileError(name, 1, None, None, f"header cell {j + 1} is empty",
                                  f"a column name from {list(allowed)}")
        if h not in allowed:
            raise SurveyFileError(name, 1, h, None, "is not a column of this format",
                                  f"column names from {list(allowed)}")
        if h in cols:
            raise SurveyFileError(name, 1, h, None, f"is a duplicate column (header cells {cols[h] + 1} and {j + 1})",
                                  "each column once")
        cols[h] = j
    rows = []
    n = len(header)
    for i, rec in enumerate(records[1:], start=2):
        cells = [c.strip() for c in rec]
        if not any(cells):
            continue
        if len(cells) > n:
            if any(cells[n:]):
                raise SurveyFileError(name, i, None, None, f"has {len(cells)} cells",
                                      f"at most {n}, one per header column")
            cells = cells[:n]
        cells += [""] * (n - len(cells))
        rows.append((i, cells))
    return cols, rows


def _need(cols: dict[str, int], name: str, column: str) -> None:
    if column not in cols:
        raise SurveyFileError(name, 1, column, None, "is missing from the header",
                              f"columns {list(cols)} to include '{column}'")


def _one_of(cols: dict[str, int], name: str, a: str, b: str, required: bool) -> str | None:
    """The one of columns a / b present (an error if both, or neither when required)."""
    if a in cols and b in cols:
        raise SurveyFileError(name, 1, None, None, f"has both columns '{a}' and '{b}'",
                              "exactly one of the two (the same values in two units)")
    if a not in cols and b not in cols:
        if required:
            raise SurveyFileError(name, 1, None, None, f"has neither column '{a}' nor '{b}'",
                                  "exactly one of the two")
        return None
    return a if a in cols else b


def _date(name: str, row: int, column: str, s: str) -> np.datetime64:
    if s == "":
        raise SurveyFileError(name, row, column, s, "is empty", "a date YYYY-MM-DD")
    try:
        if not _DATE.fullmatch(s):
            raise ValueError
        d = datetime.date.fromisoformat(s)
    except ValueError:
        raise SurveyFileError(name, row, column, s, "is not a date", "an ISO 8601 date YYYY-MM-DD") from None
    return np.datetime64(d, "D")


def _number(name: str, row: int, column: str, s: str, what: str) -> float:
    if s == "":
        raise SurveyFileError(name, row, column, s, "is empty", f"{what}")
    if _NONFINITE.fullmatch(s):
        raise SurveyFileError(name, row, column, s, "is not finite", f"{what}, a finite number")
    if not _NUMBER.fullmatch(s):
        raise SurveyFileError(name, row, column, s, "is not a number", f"{what} (decimal point '.')")
    v = float(s)
    if not math.isfinite(v):
        raise SurveyFileError(name, row, column, s, "is not finite", f"{what}, a finite number")
    return v


def _chainage(name: str, row: int, column: str, s: str) -> float:
    v = _number(name, row, column, s, "a chainage in m")
    if v < 0.0:
        raise SurveyFileError(name, row, column, s, "is negative", "a chainage >= 0 m")
    return v


def _scale(column: str) -> float:
    return 1e-3 if column.endswith("_mm") else 1.0


def _default(field: str) -> float:
    from .scenario import load_scenario

    sc = load_scenario("default")
    return {"section_length_m": sc.line.section_length_m,
            "max_gap_m": MAX_GAP_POINTS * sc.monitoring.point_spacing_m}[field]


# ----------------------------------------------------------------------------- survey
@dataclass(frozen=True)
class Survey:
    """The levelling surveys of a line, in SI units: survey i was levelled on ``dates[i]`` at
    chainages ``chainage_m[i]`` (m, strictly increasing), settlement ``settlement_m[i]`` (m,
    positive downward); ``section[i]`` the section ids of the file (or None without that column).
    Surveys are in date order; each has its own points."""

    source: str
    dates: np.ndarray                       # datetime64[D], shape (n_surveys,)
    chainage_m: tuple[np.ndarray, ...]
    settlement_m: tuple[np.ndarray, ...]
    section: tuple[np.ndarray, ...] | None = None

    @property
    def n_surveys(self) -> int:
        return int(self.dates.size)

    @property
    def n_points(self) -> int:
        """Levelling points over all the surveys (the file's data rows)."""
        return sum(int(c.size) for c in self.chainage_m)

    @property
    def span_years(self) -> float:
        """Years from the first survey to the last (days / 365.25)."""
        return float((self.dates[-1] - self.dates[0]) / np.timedelta64(1, "D")) / 365.25

    @property
    def years(self) -> np.ndarray:
        """Each survey's time since the first one (years, days / 365.25)."""
        return (self.dates - self.dates[0]) / np.timedelta64(1, "D") / 365.25

    @property
    def chainage_range_m(self) -> tuple[float, float]:
        """(lowest, highest) chainage levelled in any survey (m)."""
        return (min(float(c[0]) for c in self.chainage_m), max(float(c[-1]) for c in self.chainage_m))

    def latest(self) -> tuple[np.datetime64, np.ndarray, np.ndarray]:
        """(date, chainage_m, settlement_m) of the last survey."""
        return self.dates[-1], self.chainage_m[-1], self.settlement_m[-1]

    def on_grid(self, x_m: np.ndarray, index: int | None = -1, *, fill: float | None = None) -> np.ndarray:
        """Settlement (m) of survey ``index`` (default the last; None: every survey, shape
        (n_surveys, x.size)) linearly interpolated to the points ``x_m``. A point outside a
        survey's chainages raises ValueError unless ``fill`` is given (its value there, e.g. NaN)."""
        x = np.asarray(x_m, float)
        if index is None:
            return np.stack([self.on_grid(x, i, fill=fill) for i in range(self.n_surveys)])
        c, s = self.chainage_m[index], self.settlement_m[index]
        out = np.interp(x, c, s)
        outside = (x < c[0]) | (x > c[-1])
        if outside.any():
            if fill is None:
                raise ValueError(f"{self.source}: survey {self.dates[index]} covers chainages "
                                 f"[{c[0]:g}, {c[-1]:g}] m, {int(outside.sum())} point(s) of x_m lie outside "
                                 f"(first {float(x[outside][0]):g} m): pass fill= to accept them")
            out[outside] = fill
        return out


def read_survey(path: str | os.PathLike, *, max_gap_m: float | None = None,
                section_length_m: float | None = None) -> Survey:
    """Read and check a levelling survey CSV (module docstring; docs/survey.md).

    ``max_gap_m``: the widest gap allowed between consecutive points of one survey (default
    :data:`MAX_GAP_POINTS` x the default scenario's ``monitoring.point_spacing_m`` = 20 m);
    ``section_length_m``: the sections' length the ``section`` column is checked against
    (section = floor(chainage / length); a point on a boundary may carry either id; default the
    default scenario's ``line.section_length_m``, 100 m). Raises :class:`SurveyFileError`."""
    name = str(path)
    max_gap = float(_default("max_gap_m") if max_gap_m is None else max_gap_m)
    sec_len = float(_default("section_length_m") if section_length_m is None else section_length_m)
    if not (max_gap > 0 and sec_len > 0):
        raise ValueError(f"max_gap_m={max_gap_m!r} and section_length_m={section_length_m!r} must be > 0")
    cols, rows = _rows(path, SURVEY_COLUMNS, name)
    _need(cols, name, "date")
    _need(cols, name, "chainage_m")
    scol = _one_of(cols, name, "settlement_mm", "settlement_m", required=True)
    assert scol is not None
    scale = _scale(scol)
    jd, jc, js, jsec = cols["date"], cols["chainage_m"], cols[scol], cols.get("section")
    if not rows:
        raise SurveyFileError(name, None, None, None, "has no data rows", "one row per levelling point")

    dates, chain, settle, secs, rownum = [], [], [], [], []
    seen: dict[tuple, int] = {}
    for i, cells in rows:
        d = _date(name, i, "date", cells[jd])
        c = _chainage(name, i, "chainage_m", cells[jc])
        v = _number(name, i, scol, cells[js], "a settlement in " + ("mm" if scale < 1 else "m"))
        if abs(v * scale) > MAX_SETTLEMENT_M:
            hint = "did you mean settlement_mm?" if scale == 1.0 else "a unit error?"
            raise SurveyFileError(name, i, scol, cells[js], f"is implausible ({hint})",
                                  f"|settlement| <= {MAX_SETTLEMENT_M:g} m")
        if jsec is not None:
            s = cells[jsec]
            if not _INT.fullmatch(s):
                raise SurveyFileError(name, i, "section", s, "is not a section id", "an integer >= 0")
            k = int(s)
            lo, hi = k * sec_len, (k + 1) * sec_len
            tol = 1e-9 * max(sec_len, c)
            if not (lo - tol <= c <= hi + tol):
                raise SurveyFileError(name, i, "section", s, f"does not match chainage {cells[jc]} m",
                                      f"section {math.floor(c / sec_len + 1e-12)} "
                                      f"(floor(chainage / {sec_len:g} m), section_length_m)")
            secs.append(k)
        key = (d, c)
        if key in seen:
            raise SurveyFileError(name, i, "chainage_m", cells[jc],
                                  f"repeats the point of row {seen[key]} (duplicate point on {d})",
                                  "one row per (date, chainage)")
        seen[key] = i
        if dates and d < dates[-1]:
            raise SurveyFileError(name, i, "date", cells[jd],
                                  f"comes before row {rownum[-1]}'s {dates[-1]} (unsorted dates)",
                                  "dates in non-decreasing order")
        if dates and d == dates[-1]:
            prev = chain[-1]
            if c <= prev:
                raise SurveyFileError(name, i, "chainage_m", cells[jc],
                                      f"is not after row {rownum[-1]}'s {prev:g} m in the survey of {d}",
                                      "chainages strictly increasing within a survey")
            if c - prev > max_gap * (1 + 1e-12):
                raise SurveyFileError(name, i, "chainage_m", cells[jc],
                                      f"lies {c - prev:g} m after row {rownum[-1]}'s {prev:g} m in the "
                                      f"survey of {d}", f"gaps <= {max_gap:g} m (max_gap_m)")
        dates.append(d)
        chain.append(c)
        settle.append(v * scale)
        rownum.append(i)

    d_arr = np.array(dates, dtype="datetime64[D]")
    cuts = np.flatnonzero(d_arr[1:] != d_arr[:-1]) + 1
    bounds = [0, *cuts.tolist(), len(dates)]
    c_arr, s_arr = np.array(chain, float), np.array(settle, float)
    for a, b in zip(bounds[:-1], bounds[1:]):
        if b - a < 2:
            raise SurveyFileError(name, rownum[a], "date", str(d_arr[a]),
                                  f"is a survey of {b - a} point", "at least 2 points per survey")
    sl = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:])]
    sec_arr = np.array(secs, np.int64) if jsec is not None else None
    return Survey(source=name, dates=d_arr[bounds[:-1]],
                  chainage_m=tuple(c_arr[s].copy() for s in sl),
                  settlement_m=tuple(s_arr[s].copy() for s in sl),
                  section=tuple(sec_arr[s].copy() for s in sl) if sec_arr is not None else None)


# ----------------------------------------------------------------------------- works
@dataclass(frozen=True)
class Works:
    """A works history in SI units, one entry per work, in date order: ``work[i]`` (``shim`` or
    ``grout``) on ``dates[i]`` over chainages [``start_chainage_m[i]``, ``end_chainage_m[i]``] (m);
    ``shim_m`` / ``uplift_m`` the shims laid / the grouting uplift (m; NaN where not recorded or
    not that work)."""

    source: str
    dates: np.ndarray               # datetime64[D]
    start_chainage_m: np.ndarray
    end_chainage_m: np.ndarray
    work: np.ndarray                # str
    shim_m: np.ndarray
    uplift_m: np.ndarray

    def __len__(self) -> int:
        return int(self.dates.size)

    @property
    def n_works(self) -> int:
        return len(self)


def read_works(path: str | os.PathLike, *, survey: Survey | None = None) -> Works:
    """Read and check a works history CSV (module docstring; docs/survey.md). With ``survey``,
    every work must lie within the chainages it levelled (:attr:`Survey.chainage_range_m`).
    Raises :class:`SurveyFileError`."""
    name = str(path)
    cols, rows = _rows(path, WORKS_COLUMNS, name)
    for c in ("date", "start_chainage_m", "end_chainage_m", "work"):
        _need(cols, name, c)
    value_cols = {"shim": _one_of(cols, name, "shim_mm", "shim_m", required=False),
                  "grout": _one_of(cols, name, "uplift_mm", "uplift_m", required=False)}
    rng = survey.chainage_range_m if survey is not None else None
    dates, start, end, work, vals, rownum = [], [], [], [], {"shim": [], "grout": []}, []
    for i, cells in rows:
        d = _date(name, i, "date", cells[cols["date"]])
        a = _chainage(name, i, "start_chainage_m", cells[cols["start_chainage_m"]])
        b = _chainage(name, i, "end_chainage_m", cells[cols["end_chainage_m"]])
        w = cells[cols["work"]]
        if w not in WORK_TYPES:
            raise SurveyFileError(name, i, "work", w, "is not a work", f"one of {list(WORK_TYPES)}")
        if not a < b:
            raise SurveyFileError(name, i, "end_chainage_m", cells[cols["end_chainage_m"]],
                                  f"is not after start_chainage_m {cells[cols['start_chainage_m']]}",
                                  "start_chainage_m < end_chainage_m")
        if rng is not None:
            for col, v in (("start_chainage_m", a), ("end_chainage_m", b)):
                if not rng[0] <= v <= rng[1]:
                    raise SurveyFileError(name, i, col, cells[cols[col]], f"lies outside the survey {survey.source}",
                                          f"a chainage within its range [{rng[0]:g}, {rng[1]:g}] m")
        for kind, col in value_cols.items():
            if col is None:
                vals[kind].append(math.nan)
                continue
            s = cells[cols[col]]
            if s == "":
                vals[kind].append(math.nan)
                continue
            if kind != w:
                raise SurveyFileError(name, i, col, s, f"is given for a '{w}' work",
                                      f"'{col}' on '{kind}' rows only (empty here)")
            v = _number(name, i, col, s, f"a {'shim' if kind == 'shim' else 'uplift'} in "
                        + ("mm" if col.endswith("_mm") else "m"))
            if v < 0.0:
                raise SurveyFileError(name, i, col, s, "is negative", "a value >= 0")
            v *= _scale(col)
            if v > MAX_WORK_VALUE_M:
                hint = f"did you mean {col[:-2]}_mm?" if col.endswith("_m") else "a unit error?"
                raise SurveyFileError(name, i, col, s, f"is implausible ({hint})",
                                      f"a value <= {MAX_WORK_VALUE_M:g} m")
            vals[kind].append(v)
        if dates and d < dates[-1]:
            raise SurveyFileError(name, i, "date", cells[cols["date"]],
                                  f"comes before row {rownum[-1]}'s {dates[-1]} (unsorted dates)",
                                  "dates in non-decreasing order")
        dates.append(d)
        start.append(a)
        end.append(b)
        work.append(w)
        rownum.append(i)
    return Works(source=name, dates=np.array(dates, dtype="datetime64[D]"), start_chainage_m=np.array(start, float),
                 end_chainage_m=np.array(end, float), work=np.array(work, dtype=str),
                 shim_m=np.array(vals["shim"], float), uplift_m=np.array(vals["grout"], float))


def example_paths() -> tuple[Path, Path]:
    """(survey, works) paths of the example files shipped in ``tunnelgym/data`` (made by
    ``python -m tunnelgym.survey_example``)."""
    here = Path(__file__).resolve().parent / "data"
    return here / "example_survey.csv", here / "example_works.csv"


__all__ = ["SurveyFileError", "Survey", "Works", "read_survey", "read_works", "example_paths",
           "WORK_TYPES", "SURVEY_COLUMNS", "WORKS_COLUMNS"]
