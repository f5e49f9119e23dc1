"""Parameters of the shield tunnel and the soil around it, and the beam-on-foundation they yield.

The segment geometry and the soil layer table are the published case study's (Niu et al. 2024;
docs/model.md, 'Tunnel and soil'); the foundation stiffness and participating mass are computed
from them by :func:`solver.tunnel.soil_support` (a plane-strain FE model of the cross-section),
never typed in.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from typing import Any

from .tunnel import DEFAULT_SOIL_LAYERS, SoilLayer, SoilSupport, TunnelSection, soil_support
from .validation import check_positive, coerce_fields


@dataclass(frozen=True)
class TunnelParams:
    """Tunnel section, soil layers (top down) and the FE box width of the soil model."""

    section: TunnelSection = field(default_factory=TunnelSection)
    soil_layers: tuple = DEFAULT_SOIL_LAYERS
    box_width_m: float = 100.0

    def __post_init__(self) -> None:
        check_positive("TunnelParams.box_width_m", self.box_width_m)
        layers = tuple(self.soil_layers)
        if not layers:
            raise ValueError("TunnelParams.soil_layers=() is out of range: needs >= 1 layer")
        for i, layer in enumerate(layers):
            if not isinstance(layer, SoilLayer):
                raise ValueError(f"TunnelParams.soil_layers[{i}]={layer!r} is not a SoilLayer")
        object.__setattr__(self, "soil_layers", layers)

    def foundation(self) -> SoilSupport:
        """Soil support of the tunnel beam (cached by :func:`solver.tunnel.soil_support`)."""
        return soil_support(self.soil_layers, self.section, box_width_m=self.box_width_m)

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self.section)
        out["box_width_m"] = self.box_width_m
        out["soil_layers"] = [dataclasses.asdict(layer) for layer in self.soil_layers]
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "tunnel") -> "TunnelParams":
        sec_names = {f.name for f in fields(TunnelSection)}
        allowed = sec_names | {"box_width_m", "soil_layers"}
        bad = sorted(set(data) - allowed)
        if bad:
            raise ValueError(f"{source}: unknown key(s) {bad}; allowed: {sorted(allowed)}")
        section = TunnelSection(**coerce_fields(
            TunnelSection, {k: v for k, v in data.items() if k in sec_names}, source))
        kwargs: dict[str, Any] = {"section": section}
        if "box_width_m" in data:
            kwargs["box_width_m"] = coerce_fields(TunnelParams, {"box_width_m": data["box_width_m"]},
                                                  source)["box_width_m"]
        if "soil_layers" in data:
            layer_names = {f.name for f in fields(SoilLayer)}
            layers = []
            if not isinstance(data["soil_layers"], list) or not data["soil_layers"]:
                raise ValueError(f"{source}.soil_layers={data['soil_layers']!r} is invalid: must "
                                 "be a list of >= 1 layer mappings (thickness_m, density_kg_m3, "
                                 "youngs_modulus_Pa, poisson, name)")
            for i, item in enumerate(data["soil_layers"]):
                if not isinstance(item, dict):
                    raise ValueError(f"{source}: soil_layers[{i}] must be a mapping")
                badl = sorted(set(item) - layer_names)
                if badl:
                    raise ValueError(f"{source}: unknown key(s) {badl} in soil_layers[{i}]; "
                                     f"allowed: {sorted(layer_names)}")
                layers.append(SoilLayer(**coerce_fields(SoilLayer, item, f"{source}.soil_layers[{i}]")))
            kwargs["soil_layers"] = tuple(layers)
        return cls(**kwargs)
