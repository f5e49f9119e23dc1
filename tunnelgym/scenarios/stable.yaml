# A stable line on stiff ground: little regional drift, shallow troughs and hotspots, rare small events.
# Calibrated (docs/settlement_calibration.md, 300 lines): the deepest point of a 1.2 km line stays within
# ~30 mm over 10 years [spec 2] (99th percentile ~26 mm). Where that needs a value outside the spec's
# ranges, the comment says why.
base: default
name: stable
description: >-
  Stiff ground: 0.5 mm/yr regional drift, 10-year local troughs of ~4 mm on average (hotspots
  included), a hotspot per 500 m growing 3x faster, events at 0.02 per km per year; the deepest
  point of a 1.2 km line stays within ~30 mm in 10 years.
regional:
  rate_m_per_year: 0.0005     # [spec 2] 0-20 mm/yr, near the lower end
troughs:
  mean_depth_10y_m: 0.004     # [A] below the 10-300 mm of [spec 2]: a 10 mm mean puts the median deepest point at
                              #     ~30 mm (overlapping troughs, a hotspot, the drift), 6 mm its 99th percentile
                              #     at ~36 mm
  cv_10y: 0.3                 # [spec 2] 0.3-0.5, the lower end
  exponent_b: 0.3             # [spec 2] 0.25-0.7: half of the 10-year depth in year 1
hotspots:
  spacing_m: 500.0            # [spec 2] about one per 200-500 m, the sparse end
  factor_max: 3.0             # [spec 2] grow 3-10x faster, the lower end
events:
  rate_per_km_year: 0.02      # [spec 2] 0.02-0.1 per km per year, the lower end
  depth_median_m: 0.003       # [A] the lower end 3 mm (of 3-40 mm, [spec 2]) as the median: with the
                              #     median 10 mm the 99th percentile of the deepest point is ~42 mm
