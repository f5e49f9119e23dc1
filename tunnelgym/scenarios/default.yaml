# Every default of the maintenance environment, with its source.
#   [spec N]        docs/environment.md, section N (published monitoring data and practice)
#   [spec/solver N] docs/model.md, section N (the solver's model and its published sources)
#   [A]    engineering assumption (no source gave a number): change it for your line.
# Presets and user files override fields of this file (`base: <preset>`, default: this one).
name: default
description: >-
  A metro shield tunnel between two stations on moderately soft ground: 3 mm/yr regional drift,
  train-induced local troughs (35 mm on average after 10 years, hotspots included) with a hotspot
  every 250 m growing 3-5x faster, rare construction or leakage events; the deepest point of a
  1.2 km line reaches ~130 mm in 10 years (median).

line:
  section_length_m: 100.0      # [spec 1] maintenance sections of 100 m
  grid_dx_m: 0.5               # [spec 1] profile grid (<= 1 m; rings 1.0-1.5 m); suits the fast evaluator
  window_lead_m: 80.0          # [A] the window reaches back the longest trough (80 m, > one car + the solver's
                               #     20 m lead-in), so a trough ending at a section's start lies whole in its
                               #     window (with 40 m the next section's peak came out up to 46 % low)
  window_trail_m: 5.0          # [A] and 5 m ahead (the zero-phase 20 Hz filter looks ~1 m ahead)

regional:
  rate_m_per_year: 0.003       # [spec 2] 3 mm/yr (0-20; Shanghai today a few mm/yr)
  spatial_variation: 0.3       # [A] +-30 % of the rate along the line
  variation_wavelength_m: 2000.0  # [A] the drift varies over kilometres

# troughs and hotspots are calibrated together (docs/settlement_calibration.md, made by
# `python -m tunnelgym.settlement_stats`, 300 lines): after 10 years the deepest point of a 1.2 km line
# lies around 60-150 mm and seldom beyond 300 mm [spec 2]. That point is the drift (~30 mm) plus the
# deepest hotspot, F times the regular troughs' mean: the hotspots carry a large share of the mean and the
# regular troughs are shallow. Undoing any one choice below (10 troughs per km, a 40 mm mean, F up to 10)
# puts the median deepest point at 145-150 mm, the edge of the target range.
troughs:
  per_km: 6.0                  # [A] a regular local trough every ~170 m (Poisson); 10 per km: median 150 mm
  shape: cosine                # [spec 2] full-wave cosine (gaussian allowed)
  wavelength_min_m: 10.0       # [spec 2] 10-80 m, uniform
  wavelength_max_m: 80.0
  exponent_b: 0.4              # [spec 2] power-law mean exponent (0.25-0.7)
  age_t0_years: 0.0            # [spec 2] t0 of E[D(t)] ~ (t + t0)^b - t0^b: settlement counted from opening
  mean_depth_10y_m: 0.035      # [spec 2] mean 10-year local depth ~40 mm (10-300 mm), the mean over ALL the
                               #     troughs a line starts with, hotspots included; the regular troughs' mean
                               #     is derived: mu_r = mean (per_km + n_h) / (per_km + n_h E[F]),
                               #     n_h = 1000 / spacing_m, E[F] = (factor_min + factor_max) / 2 (15.9 mm
                               #     here). 35 rather than 40 mm: 40 mm puts the median deepest point at 145 mm
  depth_log_sigma: 0.5         # [A] lognormal spread of the regular troughs' 10-year means (mean kept); a
                               #     hotspot's spread is its factor alone
  cv_10y: 0.35                 # [spec 2] coefficient of variation of D(10 yr), 0.3-0.5

hotspots:
  spacing_m: 250.0             # [spec 2] about one per 200-500 m (Poisson), on top of the regular troughs
  factor_min: 3.0              # [spec 2] grow 3-10x faster (F uniform); the lower part 3-5 used: up to 10,
  factor_max: 5.0              #     the median deepest point is 148 mm

events:
  rate_per_km_year: 0.05       # [spec 2] 0.02-0.1 per km per year (Poisson)
  depth_median_m: 0.010        # [spec 2] lognormal, median 10 mm
  depth_log_sigma: 0.66        # [spec 2] 3-40 mm as the central 95 %: ln(40/10)/1.96 ~ ln(10/3)/1.96
  new_trough_probability: 0.5  # [A] half the events open a new trough, half deepen and speed up the nearest
  speedup_factor: 2.0          # [A] an event doubles the growth rate of the trough it hits

feedback:
  enabled: false               # [spec 2] optional
  rate_per_mm_chord: 0.05      # [spec 2] train-induced rate x (1 + 0.05 per mm of 10 m chord offset)
  train_induced_fraction: 1.0  # [A] local troughs are train-induced
  speed_exponent: 1.0          # [A] train-induced rate x (v / v_line)^exponent

monitoring:
  levelling_noise_m: 0.0005    # [spec 2] sigma 0.3-1 mm
  point_spacing_m: 5.0         # [A] a levelling point every ~4 rings
  growth_smoothing: 0.2        # [A] exponential smoothing of the monthly depth increments
  irregularity: german-low     # [spec/solver 5] track irregularity of each section (fixed per episode)
  # the indices as an operator measures them (relative sd; 0 = the solver's exact values) [spec 2: "with noise"]
  car_body_acc_noise: 0.05     # [A] onboard car-body accelerometer, peak of the filtered signal: +-5 %
  wheel_unloading_noise: 0.10  # [A] unloading estimated from an instrumented inspection run: +-10 %
  derailment_coefficient_noise: 0.10  # [A] Q/P from the same run: +-10 %

speeds:
  levels_kmh: [80.0, 60.0, 45.0, 25.0]  # [spec 3] line speed, then the restrictions

works:
  capacity_per_month: 2        # [spec 3] night possessions
  shim_reserve_m: 0.030        # [spec 3] adjustment reserve of common metro fasteners
  shim_min_reserve_m: 0.001    # [A] below 1 mm left, shimming is masked
  shim_min_change_m: 0.0005    # [A] a 10 m cell counts as shimmed when its shims change by > 0.5 mm
  shim_runout_m: 10.0          # [A] the correction runs out linearly over 10 m beyond the section
  grout_uplift_mean_m: 0.008   # [spec 3] ~8 mm per campaign
  grout_uplift_sd_m: 0.003     # [A] campaign-to-campaign spread (normal, then clipped)
  grout_uplift_min_m: 0.002    # [spec 3] clipped 2-20 mm
  grout_uplift_max_m: 0.020
  grout_loss_fraction_min: 0.2 # [spec 3] 20-60 % of the uplift lost (uniform)
  grout_loss_fraction_max: 0.6
  grout_loss_months_min: 1     # [spec 3] over 1-3 months (uniform integer)
  grout_loss_months_max: 3
  grout_rate_factor_min: 0.4   # [spec 3] settlement resumes at 40-100 % of the earlier rate
  grout_rate_factor_max: 1.0
  grout_taper_m: 5.0           # [A] the uplift fades out over 5 m beyond the section
  grout_min_interval_months: 3 # [A] no new campaign in a section while the last one consolidates

costs:
  shim_per_cell_cny: 2000.0        # [spec 3] ~2 k per 10 m cell
  grout_per_cell_cny: 120000.0     # [spec 3] 50-250 k per 10 m cell
  cell_length_m: 10.0              # [spec 3]
  survey_per_km_cny: 1000.0        # [spec 3] 0.5-2 k per km (every step)
  trains_per_day: 300.0            # [spec 5] per direction; one bore carries one direction
  passengers_per_train: 600.0      # [spec 5]
  value_of_time_cny_per_h: 30.0    # [spec 5] 15-60
  train_hour_cny: 2000.0           # [spec 5] extra train-hours ~2 k CNY/h
  train_length_m: 140.0            # [spec 5]
  acceleration_m_s2: 0.8           # [spec 5] a
  deceleration_m_s2: 0.8           # [spec 5] b
  days_per_step: 30.4375           # one month
  comfort_cost_per_passage_cny: 0.5  # [spec 5] per passenger passage over the comfort limit
  operating_hours_per_day: 18.0    # [A] service 05:30-23:30: trains_per_day spread over these hours
  bus_bridge_detour_h: 0.5         # [A] a closed section: each passenger's extra time on the replacement bus
  bus_bridge_cny_per_h: 20000.0    # [A] the bus bridge's operating cost (~40 buses at ~500 CNY/h with crews)
  reward_unit_cny: 1000000.0       # [A] reward and its parts in million CNY (costs stay in CNY in info)

safety:
  car_body_acc_limit_m_s2: 1.3     # [spec 4] comfort
  wheel_unloading_limit: 0.6       # [spec 4] safety
  derailment_coefficient_limit: 0.8  # [spec 4] safety
  incident_penalty_cny: 5000000.0  # [spec 5] risk cost of an incident (unloading, Q/P over its limit, contact lost)
  closure_hours: 4.0               # [A] the section closed for inspection after an incident (a track walk and a
                                   #     geometry check), priced per hour: passengers per hour x bus_bridge_detour_h
                                   #     x value_of_time + bus_bridge_cny_per_h
  emergency_restriction: true      # [spec 5] then the lowest speed level, not liftable until works in the section
  terminate_on_incident: false     # [spec 5] the episode goes on; true ends it and charges the months left as a
                                   #     closed line (closure cost per hour x operating hours x days)

model: {}                          # solver parameters (solver.params sections); {} = the defaults
