"""Parameter documentation agrees with the code and with the spec (issue 8, item 11).

* ``kalker_f33_Nm2`` was validated but used nowhere: it is gone (the spin creep moment is not
  modelled), and a file that still sets it loads with a warning, the value ignored.
* The creep coefficients' reference load is the default car's static wheel load, 75.71 kN,
  in the code and in the text (which once said ~70 kN).
* The equivalent conicity is an assumption (the spec gives no value), tagged [A] with its
  reasoning, not [S].
* The car's [H] values are tagged as assumed and lie inside the spec's typical ranges
  (docs/model.md, 'Vehicle').
"""

from __future__ import annotations

import dataclasses
import re
import warnings

import pytest

import solver.params as params_module
from solver.params import ContactParams, ModelParams, VehicleParams, load_params, params_from_dict, params_to_dict


def _paragraph(doc: str, word: str) -> str:
    """The blank-line separated paragraph of ``doc`` that mentions ``word``."""
    paras = [p for p in re.split(r"\n\s*\n", doc) if word in p]
    assert len(paras) == 1, (word, paras)
    return " ".join(paras[0].split())


def test_f33_is_gone_and_old_files_still_load(tmp_path):
    assert "kalker_f33_Nm2" not in {f.name for f in dataclasses.fields(ContactParams)}
    assert "kalker_f33_Nm2" not in params_to_dict(ModelParams())["contact"]
    f = tmp_path / "old.yaml"
    f.write_text("contact:\n  kalker_f33_Nm2: 16.0\n  friction: 0.25\n")
    with pytest.warns(UserWarning, match=r"contact\.kalker_f33_Nm2 is no longer a parameter "
                                         r"\(the spin creep moment is not modelled.*ignored"):
        p = load_params(f)
    assert p.contact == dataclasses.replace(ContactParams(), friction=0.25)
    # any other unknown key is still an error, named
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['kalker_f44'\]"):
        params_from_dict({"contact": {"kalker_f44": 1.0}})
    # a current file loads without a warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        params_from_dict(params_to_dict(ModelParams()))


def test_creep_reference_load_is_the_static_wheel_load_in_code_and_text():
    cp, vp = ContactParams(), VehicleParams()
    assert cp.kalker_reference_load_N == pytest.approx(vp.static_wheel_load_N, rel=1e-4)
    assert cp.kalker_reference_load_N == pytest.approx(75.71e3, rel=1e-6)
    text = _paragraph(ContactParams.__doc__, "Kalker")
    assert "75.71 kN" in text and "static wheel load" in text
    assert "scaled with the wheel load" in text and "(N/N_ref)^(2/3)" in text
    # the old figure appears only as the correction it is
    assert "~70 kN" not in text.replace("said they were given for ~70 kN", "")


def test_conicity_tagged_as_assumption_with_reasoning():
    text = _paragraph(ContactParams.__doc__, "conicity 0.05")
    assert "[A]" in text and "[S" not in text
    assert "gives no value" in text and "1:20" in text
    assert ContactParams().conicity == 0.05
    # friction keeps the spec's "typical" tag (docs/model.md, 'Contact': friction 0.3 *typical*)
    assert "Friction coefficient 0.3 [S, typical]" in " ".join(ContactParams.__doc__.split())


def test_car_citation_is_honest():
    doc = " ".join(params_module.__doc__.split())
    h = doc[doc.index("* [H]"):doc.index("* [A]")]
    assert h.startswith("* [H] assumed")
    assert "10.1155/2020/1584624" in h and "could not be checked" in h


# docs/model.md, 'Vehicle', typical metro values (per axle box / per side)
SPEC_TYPICAL = {
    "primary_kz_N_m": (1.2e6, 2.5e6),
    "primary_cz_Ns_m": (10e3, 30e3),
    "secondary_kz_N_m": (0.3e6, 0.6e6),
    "secondary_cz_Ns_m": (10e3, 50e3),
    "primary_ky_N_m": (5e6, 8e6),
    "secondary_ky_N_m": (0.15e6, 0.3e6),
    "car_body_pitch_inertia_kgm2": (1.2e6, 1.8e6),
    "car_body_roll_inertia_kgm2": (0.8e5, 1.3e5),
    "wheel_radius_m": (0.42, 0.42),
}


@pytest.mark.parametrize("name", sorted(SPEC_TYPICAL))
def test_assumed_car_values_inside_the_spec_typical_ranges(name):
    lo, hi = SPEC_TYPICAL[name]
    assert lo <= getattr(VehicleParams(), name) <= hi


def test_published_car_masses_and_wheel_load():
    vp = VehicleParams()
    assert (vp.car_body_mass_kg, vp.bogie_mass_kg, vp.wheelset_mass_kg) == (48_800.0, 2_310.0, 2_080.0)
    assert (2 * vp.half_wheelbase_m, 2 * vp.half_bogie_distance_m, vp.car_length_m) == (2.2, 12.5, 19.0)
    assert vp.static_wheel_load_N == pytest.approx(75.71e3, rel=1e-4)
