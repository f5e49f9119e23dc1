# Parameter preset 'published_calibrated' (solver.presets.load_preset("published_calibrated")),
# used by the environment's `published` scenario. The solver defaults with the car's secondary
# vertical suspension (stiffness and damping per side of a bogie) fitted to the published
# comfort thresholds, Niu et al. 2024, Table 3, rows 80 and 100 km/h
# (solver/data/published_comfort_thresholds.json). With it the body bounce is 0.70 Hz
# (defaults: 0.91 Hz), below the 0.8-1.2 Hz guide for the defaults (docs/model.md, 'Vehicle'): the published
# table wants a softer, better damped car than the assumed one. Regenerate it with the
# command below (run from the repository root).
# tunnelgym calibrate: fitted to solver/data/published_comfort_thresholds.json
# target: threshold table solver/data/published_comfort_thresholds.json: comfort, 2 speed(s) x 8 wavelength(s), 16 cell(s), 3 null cell(s) = not reached below 0.334 m (the deepest depth reported); no irregularity; comfort index car_body_acc_front
# command: tunnelgym calibrate --target solver/data/published_comfort_thresholds.json --fit vehicle.secondary_kz_N_m,vehicle.secondary_cz_Ns_m --bounds vehicle.secondary_kz_N_m=1e5:1e6 vehicle.secondary_cz_Ns_m=5e3:1.5e5 --out solver/presets/published_calibrated.yaml --only-fitted
# fitted vehicle.secondary_kz_N_m = 251635 (start 450000, 95 % 1.999e+05 .. 3.167e+05; ok)
# fitted vehicle.secondary_cz_Ns_m = 57555.1 (start 30000, 95 % 4.837e+04 .. 6.848e+04; ok)
# start: rms log ratio 0.3022 (x1.353), worst ratio 1.647 (comfort 80 km/h 30 m)
# fitted (fast): rms log ratio 0.1064 (x1.112), worst ratio 1.202 (comfort 100 km/h 60 m)
# fitted (full solver): rms log ratio 0.1065 (x1.112), worst ratio 1.203 (comfort 100 km/h 60 m)
# only the fitted values: every other parameter takes its default. SI units.
vehicle:
  secondary_kz_N_m: 251634.61584959834
  secondary_cz_Ns_m: 57555.107754234494
