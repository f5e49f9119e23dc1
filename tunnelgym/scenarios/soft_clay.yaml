# A fast-settling soft-clay line: Bangkok-like regional subsidence (10-20 mm/yr, [spec 2]), deeper
# local troughs, more hotspots and events. Calibrated (docs/settlement_calibration.md, 300 lines): the
# deepest point of a 1.2 km line reaches 150-300 mm in 10 years [spec 2] (median ~245 mm; the worst point
# of an old soft-clay line reached 288 mm in 12.5 years). Values inside the ranges of [spec 2], except where
# a comment says otherwise.
base: default
name: soft_clay
description: >-
  Fast-settling soft clay: 10 mm/yr regional drift, 10-year local troughs of 45 mm on average
  (hotspots included), a hotspot every 200 m growing 3-5x faster, events at 0.1 per km per
  year; the deepest point of a 1.2 km line reaches ~245 mm in 10 years (median).
regional:
  rate_m_per_year: 0.010      # [spec 2] Bangkok's soft-clay districts 10-20 mm/yr, the lower end: the drift
                              #     is most of the deepest point (15 mm/yr put its median at ~300 mm)
troughs:
  mean_depth_10y_m: 0.045     # [spec 2] ~40 mm (10-300 mm), deeper than the default's 35 mm; over all troughs
  cv_10y: 0.5                 # [spec 2] 0.3-0.5, the upper end
  exponent_b: 0.5             # [spec 2] 0.25-0.7: more of the 10-year depth comes late (consolidation goes on)
hotspots:
  spacing_m: 200.0            # [spec 2] about one per 200-500 m, the dense end
events:
  rate_per_km_year: 0.1       # [spec 2] 0.02-0.1 per km per year, the upper end
  depth_median_m: 0.015       # [A] 1.5x the median 10 mm of [spec 2] (3-40 mm): softer ground, deeper events
