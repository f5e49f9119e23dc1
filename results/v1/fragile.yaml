# A fragile line for the safety part of the objective: on the calibrated default line no policy
# meets an incident (0 in 1,000 episodes of every id, results/v1/*/bench.md), so the check that
# running near the safety limits does not pay runs here, where Q/P passes its limit at ~0.105.
base: default
name: fragile
safety:
  derailment_coefficient_limit: 0.105
