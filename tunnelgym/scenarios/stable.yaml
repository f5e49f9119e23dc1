# A stable line on stiff ground: little regional drift, shallow troughs, no hotspots worth
# naming, rare events (the lower ends of the spec's ranges).
base: default
name: stable
description: >-
  Stiff ground: 0.5 mm/yr regional drift, 10-year local troughs of ~10 mm, a hotspot per 2 km,
  events at 0.02 per km per year.
regional:
  rate_m_per_year: 0.0005
troughs:
  mean_depth_10y_m: 0.010
  cv_10y: 0.3
  exponent_b: 0.3
hotspots:
  spacing_m: 2000.0
  factor_max: 3.0
events:
  rate_per_km_year: 0.02
  depth_median_m: 0.005
