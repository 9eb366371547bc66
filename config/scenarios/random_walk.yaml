# lct-ff simulate --scenario case2 --scenario-file config/scenarios/random_walk.yaml
# A first-order Gauss-Markov body rate (no spectral lines) on the Table 4 bench.
scenario:
  duration_s: 600.0
  motion:
    kind: random_walk
    rate_rms_deg_s: 0.05
    corr_time_s: 5.0
