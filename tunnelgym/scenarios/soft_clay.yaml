# A fast-settling soft-clay line: Bangkok-like regional subsidence (10-20 mm/yr, [spec 2]),
# deeper local troughs, hotspots up to ~300 mm in 10 years (an old soft-clay line reached
# 288 mm in 12.5 years, [spec 2]), more hotspots and events. Values inside the spec's ranges.
base: default
name: soft_clay
description: >-
  Fast-settling soft clay: 15 mm/yr regional drift, 10-year local troughs of ~60 mm on
  average, a hotspot every 200 m growing 3-5x faster (180-300 mm in 10 years, the depth the
  worst point of an old soft-clay line reached), events at 0.1 per km per year.
regional:
  rate_m_per_year: 0.015
troughs:
  mean_depth_10y_m: 0.060
  cv_10y: 0.5
  exponent_b: 0.5
hotspots:
  spacing_m: 200.0
  factor_max: 5.0
events:
  rate_per_km_year: 0.1
  depth_median_m: 0.015
