"""The documentation's table of scenario fields, generated from the default scenario file.

``python -m tunnelgym.scenario_docs --out docs/scenario_fields.md`` writes one table per section
of ``tunnelgym/scenarios/default.yaml``: each field's default (as :func:`tunnelgym.scenario.load_scenario`
reads it), its unit (from the field's name), the allowed values (the checks of
:mod:`tunnelgym.scenario`) and the source and note of its comment in the YAML file. The source
tags are those of the file's header: ``[spec N]`` is section N of the environment page
(``docs/environment.md``), ``[spec/solver N]`` section N of the model page (``docs/model.md``),
``[A]`` an engineering assumption. A field without a comment of its own shares the comment of the
field above it (``wavelength_max_m`` under ``wavelength_min_m``). ``--check PAGE`` exits 1 when the
page differs from what would be written (the test suite runs it).
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from .scenario import Scenario, load_scenario

#: headings of the environment page (docs/environment.md) by section number, with their anchors
ENV_SECTIONS = {
    1: ("The line", "s1"),
    2: ("Settlement growth and monitoring", "s2"),
    3: ("Actions and works", "s3"),
    4: ("Judging", "s4"),
    5: ("Reward, costs and incidents", "s5"),
    6: ("Interface", "s6"),
    7: ("What the environment is for", "s7"),
}
#: headings of the model page (docs/model.md) by section number, with their anchors
MODEL_SECTIONS = {
    1: ("Pipeline of one evaluation", "m1"),
    2: ("Settlement to rail deformation", "m2"),
    3: ("Vehicle", "m3"),
    4: ("Track, tunnel and soil", "m4"),
    5: ("Track irregularity", "m5"),
    6: ("Contact, cyclic model and time integration", "m6"),
    7: ("Indices and limits", "m7"),
    8: ("What the published study reports", "m8"),
    9: ("Closed-form checks", "m9"),
}

#: unit of a field from the end of its name (the first match wins)
UNITS = (
    ("_cny_per_h", "CNY/h"), ("_cny", "CNY"), ("_m_per_year", "m/yr"), ("_m_s2", "m/s²"),
    ("_per_km_year", "1/(km yr)"), ("_per_km", "1/km"), ("_per_month", "1/month"), ("_kmh", "km/h"),
    ("_months", "month"), ("_years", "yr"), ("_hours", "h"), ("_per_h", "1/h"), ("_h", "h"),
    ("_m", "m"), ("_per_day", "1/day"), ("_noise", "relative sd"), ("_fraction", "–"),
    ("_probability", "–"), ("_per_mm_chord", "1/mm"),
)

_KEY = re.compile(r"^(?P<indent> *)(?P<key>[A-Za-z_][A-Za-z0-9_]*):(?P<value>[^#]*)(?:#(?P<comment>.*))?$")
_TAG = re.compile(r"^\s*\[(?P<tag>[^\]]*)\]\s*(?P<rest>.*)$")

COMMAND = "python -m tunnelgym.scenario_docs --out docs/scenario_fields.md"


def _default_yaml() -> str:
    return (resources.files("tunnelgym") / "scenarios" / "default.yaml").read_text(encoding="utf-8")


def parse_comments(text: str) -> tuple[dict[tuple[str, str], str], dict[str, list[str]], list[str]]:
    """The comments of a scenario YAML file.

    Returns ``(field_comments, section_notes, header)``: the comment of each ``(section, field)``
    (continuation lines joined, a field without a comment sharing the one above), the comment
    blocks written just above a section, and the file's opening comment lines.
    """
    comments: dict[tuple[str, str], str] = {}
    notes: dict[str, list[str]] = {}
    header: list[str] = []
    pending: list[str] = []
    section: str | None = None
    last: tuple[str, str] | None = None
    seen_key = False
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("#"):
            body = stripped[1:]
            indent = len(line) - len(line.lstrip())
            if indent == 0:
                (pending if seen_key else header).append(body.strip())
            elif indent <= 2 and section is not None:  # a comment line among the fields: a note on the section
                notes.setdefault(section, []).append(body.strip())
            elif last is not None:  # a comment line aligned with the comments: continues the field above
                comments[last] = (comments.get(last, "") + " " + body.strip()).strip()
            continue
        if not stripped:
            continue
        m = _KEY.match(line)
        if m is None:
            continue
        seen_key = True
        key, raw = m["key"], m["comment"] or ""
        comment = raw.strip()
        if not m["indent"]:
            section, last = key, None
            if pending:
                notes[key] = pending
                pending = []
            continue
        if section is None:
            continue
        here = (section, key)
        if comment and raw.startswith("   ") and last is not None:  # continues the comment of the field above
            comments[last] = comments[here] = (comments.get(last, "") + " " + comment).strip()
        elif comment:
            comments[here] = comment
        elif last is not None:
            comments[here] = comments.get(last, "")
        last = here
    return comments, notes, header


def _tag_link(tag: str) -> str:
    """Markdown for a source tag: a link to the docs section for ``spec N``, the tag otherwise."""
    m = re.match(r"^spec(?P<solver>/solver)? (?P<n>\d+)(?P<rest>.*)$", tag)
    if m is None:
        return "assumption" if tag == "A" else tag
    n = int(m["n"])
    table, page = (MODEL_SECTIONS, "model.md") if m["solver"] else (ENV_SECTIONS, "environment.md")
    if n not in table:
        raise ValueError(f"source tag [{tag}] names section {n}, which {page} does not have")
    title, anchor = table[n]
    rest = m["rest"].strip(" :")
    return f"[{page[:-3]} §{n} {title}]({page}#{anchor})" + (f" ({rest})" if rest else "")


def _unit(name: str) -> str:
    for suffix, unit in UNITS:
        if name.endswith(suffix) or name == suffix[1:]:
            return unit
    return "–"


def _allowed(meta: dict[str, Any]) -> str:
    if meta.get("choices"):
        return ", ".join(f"`{c}`" for c in meta["choices"])
    kind = meta.get("kind", float)
    if kind is bool:
        return "true, false"
    if kind is tuple:
        return "list of numbers"
    low, high = meta.get("low"), meta.get("high")
    if low is None and high is None:
        return "–"
    left = "(" if meta.get("low_open") else "["
    kind_word = "integer " if kind is int else ""
    return f"{kind_word}{left}{low:g}, {high:g}]"


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, float):
        return f"{v:g}"
    return str(v)


def _prose(text: str) -> str:
    """``text`` with its source tags as links and its ``docs/PAGE.md`` paths as links to the pages."""
    text = re.sub(r"\[(spec[^\]]*)\]", lambda m: "(" + _tag_link(m[1]) + ")", text)
    return re.sub(r"\bdocs/([a-z_]+)\.md\b", r"[\1](\1.md)", text)


def _cell(text: str) -> str:
    return _prose(text).replace("|", "\\|")


def markdown(text: str | None = None) -> str:
    """The page: one table per section of the default scenario, every field of :class:`Scenario`."""
    text = _default_yaml() if text is None else text
    comments, notes, _ = parse_comments(text)
    scenario = load_scenario("default")
    out = [
        "# Scenario fields",
        "",
        f"Generated by `{COMMAND}` (`tunnelgym/scenario_docs.py`) from `tunnelgym/scenarios/default.yaml`; "
        "do not edit by hand.",
        "",
        "Every number of the maintenance environment lives in one scenario file. This page lists each field "
        "of the default scenario: its default, its unit, the values the loader accepts (anything else "
        "raises `ScenarioError` naming the field) and its source as the YAML file records it. Sources: a "
        "section of the [environment page](environment.md) or of the [model page](model.md) (published "
        "monitoring data and practice, as summarised there), or *assumption*: an engineering assumption "
        "where no source gave a number, to be changed for another line. Presets (`published`, "
        "`soft_clay`, `stable`) and user files override fields of this one (`base: <preset>`).",
        "",
    ]
    for f in dataclasses.fields(Scenario):
        if f.name in ("name", "description", "model"):
            continue
        section = getattr(scenario, f.name)
        cls = type(section)
        out += [f"## `{f.name}`", "", (cls.__doc__ or "").strip().replace("\n    ", " ").replace("\n", " "), ""]
        if f.name in notes:
            out += [_prose(" ".join(notes[f.name])), ""]
        out += ["| field | default | unit | allowed | source | note |", "|---|---|---|---|---|---|"]
        for sf in dataclasses.fields(cls):
            comment = comments.get((f.name, sf.name))
            if comment is None:
                raise ValueError(f"tunnelgym/scenarios/default.yaml has no field {f.name}.{sf.name} (or no "
                                 "comment for it): every field of the default scenario carries its source")
            m = _TAG.match(comment)
            source, note = (_tag_link(m["tag"]), m["rest"]) if m else ("–", comment)
            value = getattr(section, sf.name)
            out.append(f"| `{sf.name}` | `{_value(value)}` | {_unit(sf.name)} | {_allowed(dict(sf.metadata))} "
                       f"| {source} | {_cell(note)} |")
        out.append("")
    model = scenario.model
    out += ["## `model`", "",
            "Solver parameters (the sections of `solver.params.ModelParams`, or `{preset: NAME}`); `{}` "
            f"(default: `{_value(model) if model else '{}'}`) takes the solver's defaults, each with its "
            "source in the [API reference](api/solver.md) of `solver.params`. The `published` scenario sets "
            "`{preset: published_calibrated}` ([calibration](calibration.md)).", ""]
    return "\n".join(out)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tunnelgym.scenario_docs", allow_abbrev=False,
                                 description="Write or check the documentation's table of scenario fields.")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", metavar="PAGE", help="write the page to PAGE")
    mode.add_argument("--check", metavar="PAGE", help="exit 1 if PAGE differs from the generated page")
    args = ap.parse_args(argv)
    page = markdown()
    if args.out:
        from solver.atomic_io import atomic_write_text

        atomic_write_text(args.out, page)
        return 0
    path = Path(args.check)
    if not path.is_file() or path.read_text(encoding="utf-8") != page:
        print(f"{path} is out of date: run `{COMMAND}`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
