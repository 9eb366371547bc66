# Acquisition probability over the field of uncertainty x gyro grade, with and without
# feed-forward: lct-ff campaign config/campaigns/acquisition_fou_arw.yaml
# (docs/campaigns.md describes every key)
experiment: acquisition
trials: 20                     # Monte-Carlo trials per cell
seeds: [0, 1]                  # each seed is lct-ff acquire --seed S at that grid point
fixed:
  pattern: spiral
  knowledge: gyro              # gyro model + Eq 6-7 propagation
grid:
  fou_half_angle_deg: [0.1, 0.2]
  gyro_arw_deg_rt_s: [0.01, 0.02, 0.05]
