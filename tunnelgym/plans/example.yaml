# A what-if plan for `tunnelgym whatif` (and agents.whatif.run_whatif in Python):
#
#   .venv/bin/tunnelgym whatif --plan tunnelgym/plans/example.yaml --seed 0 --out outputs/whatif
#
# Conventions
#   * months count from 1: month M is the M-th monthly step of the episode (info["month"] == M),
#     allowed 1 .. horizon_months;
#   * sections count from 0, as in the environment's arrays: allowed 0 .. n_sections - 1;
#   * speed limits persist: a planned speed holds from its month until the plan sets another one
#     for that section (`speed_kmh: rest` hands the section back to the rest policy);
#   * works are one-off: ordered in the named month only;
#   * the whole plan is checked before the first month runs; a missing section, a month outside
#     the horizon, an unknown works name or speed fails with an error naming the entry and value.
#   * the environment may still override planned works (shim reserve exhausted, grouting within
#     works.grout_min_interval_months of the last campaign, more works than
#     works.capacity_per_month): each such override is printed as a warning and listed in
#     summary.json under "overridden".

# free text, copied to the summary
description: restrict, shim then grout the deepest section; practice rules elsewhere

# registered environment id (default tunnelgym/TunnelMaintenanceSmall-v1: 4 sections of 100 m)
env: tunnelgym/TunnelMaintenanceSmall-v1

# optional: number of sections (1-200) instead of the id's
# n_sections: 4

# optional: episode length in months (1-1200) instead of the id's 120
horizon_months: 36

# optional: a preset (default, published, soft_clay, stable) or a scenario YAML file (a relative
# path is read from this file's folder); `--scenario` on the command line replaces it
scenario: default

# optional: who decides where the plan is silent (both the speed of sections without a planned
# speed and the works of every section and month the plan does not name):
#   a heuristic: do-nothing, speed-restriction, threshold-maintenance, preventive-grouting,
#   practice-rules; or the path of a saved policy (policy.json written by agents.policy_io,
#   relative to this file's folder). Without `rest`: no works and line speed except as planned.
# Planned works take precedence: when the plan's and the rest policy's works together exceed
# the monthly capacity, the rest policy's are dropped first ("displaced by the plan").
rest: practice-rules

# the plan: a list of entries, each with
#   month:     1 .. horizon_months
#   section:   a section index, or a list of them
#   works:     none | shim | grout        (none forbids the rest policy's works there that month)
#   speed_kmh: one of the scenario's speeds.levels_kmh (80, 60, 45, 25 in the default scenario;
#              80 is the line speed), or rest
# (each entry sets works and/or speed_kmh; one entry per month, section and key)
actions:
  - month: 3                 # precautionary restriction over the deepest trough
    section: 3
    speed_kmh: 60
  - month: 6                 # fastener shimming in the first night possession
    section: 3
    works: shim
  - month: 12                # grouting campaign under the trough
    section: 3
    works: grout
  - month: 13                # lift the restriction: the rest policy decides the speed again
    section: 3
    speed_kmh: rest
  - month: 24                # routine shimming of the two first sections
    section: [0, 1]
    works: shim
