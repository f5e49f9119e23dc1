# The published case study (Niu et al. 2024, docs/model.md): its metro car (2.2 m
# wheelbase, 12.5 m bogie distance, 19 m car, 48.8 t body, 2.31 t bogie, 2.08 t wheelset), its
# CHN60 rails on slab track and its 8.3 m / 7.5 m segment in the five-layer soil of the study's
# table (docs/model.md, 'Tunnel and soil'). The car's suspension was not published: the scenario
# uses the parameter preset `published_calibrated` (solver/presets/published_calibrated.yaml),
# the solver defaults with the secondary vertical stiffness and damping fitted by `tunnelgym
# calibrate` to the study's comfort thresholds (80 and 100 km/h). The published values below are
# stated on top of it (they equal the defaults).
base: default
name: published
description: >-
  The published case study: its car (secondary vertical suspension calibrated to the study's
  comfort thresholds, preset published_calibrated), track, segment and five soil layers (silty
  fine sand over silty clays), line speed 80 km/h, the default settlement process (calibrated
  to the spec's 10-year figures).
model:
  preset: published_calibrated  # solver.presets: every parameter; the sections below override it
  vehicle:
    car_body_mass_kg: 48800.0
    bogie_mass_kg: 2310.0
    wheelset_mass_kg: 2080.0
    half_wheelbase_m: 1.1
    half_bogie_distance_m: 6.25
    car_length_m: 19.0
  track:
    rail_youngs_modulus_Pa: 2.059e+11
    rail_Iy_m4: 3.217e-5
    rail_mass_kg_m: 60.64
    fastener_spacing_m: 0.6
  tunnel:                       # segment ring and the soil layer table of the study ([spec/solver 4])
    outer_diameter_m: 8.3
    inner_diameter_m: 7.5
    density_kg_m3: 2400.0
    youngs_modulus_Pa: 3.2e+10
    poisson: 0.2
    soil_layers:
      - {name: silty fine sand, thickness_m: 5.0, density_kg_m3: 1800.0, youngs_modulus_Pa: 7.0e+6, poisson: 0.32}
      - {name: muddy/silty fine sand, thickness_m: 10.0, density_kg_m3: 1780.0, youngs_modulus_Pa: 5.0e+6, poisson: 0.32}
      - {name: silty clay 1, thickness_m: 15.0, density_kg_m3: 1890.0, youngs_modulus_Pa: 3.9e+6, poisson: 0.32}
      - {name: silty clay 2, thickness_m: 5.0, density_kg_m3: 1910.0, youngs_modulus_Pa: 6.6e+6, poisson: 0.35}
      - {name: silty clay 3, thickness_m: 5.0, density_kg_m3: 1890.0, youngs_modulus_Pa: 4.0e+6, poisson: 0.32}
