"""Parameter presets shipped with the package: parameter YAML files (``--params`` format) next
to this module; a preset lists the values it changes, every other parameter takes its default.

``published_calibrated``: the defaults with the secondary vertical suspension of the car
(``vehicle.secondary_kz_N_m``, ``vehicle.secondary_cz_Ns_m``) fitted by ``tunnelgym calibrate``
to the published comfort thresholds (Niu et al. 2024, Table 3, rows 80 and 100 km/h:
``solver/data/published_comfort_thresholds.json``, shipped with the package); the file's comment
lines record the command, the estimates and the fit. Used by the environment's ``published`` scenario
(``model: {preset: published_calibrated}``). The defaults themselves are unchanged.

A preset name is accepted wherever a parameter file is: :func:`solver.params.load_params`
(``load_params("published_calibrated")``) and every ``--params`` option of the CLI (a file of
that name, if one exists, wins). ``tunnelgym params --list-presets`` lists them.

This module knows the files only (their names, paths and contents as mappings) and imports no
other solver module; the preset as validated parameters is :func:`solver.params.load_preset`.

>>> from solver.params import load_preset
>>> load_preset("published_calibrated").vehicle.secondary_kz_N_m  # doctest: +SKIP
"""

from __future__ import annotations

from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

__all__ = ["PRESETS", "PRESET_DESCRIPTIONS", "preset_path", "preset_dict", "list_presets"]

#: name -> file name of every shipped parameter preset
PRESETS = {"published_calibrated": "published_calibrated.yaml"}

#: name -> one-line description of every shipped parameter preset (same keys as PRESETS)
PRESET_DESCRIPTIONS = {
    "published_calibrated": "the defaults with the car's secondary vertical suspension "
                            "(vehicle.secondary_kz_N_m, vehicle.secondary_cz_Ns_m) fitted to "
                            "the published comfort thresholds (Niu et al. 2024, Table 3, 80 and "
                            "100 km/h); used by the `published` scenario",
}


def _check(name: str) -> str:
    if not isinstance(name, str) or name not in PRESETS:
        raise ValueError(f"parameter preset {name!r} does not exist: must be one of "
                         f"{sorted(PRESETS)}")
    return PRESETS[name]


def preset_path(name: str) -> Path:
    """Path of the preset's YAML file (pass it as ``--params``)."""
    return Path(str(resources.files(__name__).joinpath(_check(name))))


@lru_cache(maxsize=None)
def _text(name: str) -> str:
    return resources.files(__name__).joinpath(_check(name)).read_text(encoding="utf-8")


def preset_dict(name: str) -> dict[str, Any]:
    """The preset as a nested mapping of sections (a fresh copy)."""
    _check(name)
    data = yaml.safe_load(_text(name)) or {}
    if not isinstance(data, dict):
        raise ValueError(f"parameter preset {name!r}: top level must be a mapping")
    return data


def list_presets() -> list[tuple[str, str, Path]]:
    """``(name, description, file path)`` of every shipped preset, sorted by name."""
    return [(name, PRESET_DESCRIPTIONS[name], preset_path(name)) for name in sorted(PRESETS)]
