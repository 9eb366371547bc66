# Table 4 Case 2 over the ADCS latency and noise: how much do the paper's estimators lose?
# lct-ff campaign config/campaigns/table4_adcs_latency.yaml   (docs/campaigns.md)
experiment: table4
methods: [linear, quaternion_online, quaternion_online_limited]
seeds: [0, 1, 2]
fixed:
  case: case2
grid:
  adcs_latency_s: [0.0, 0.05, 0.1, 0.2]
  adcs_noise_deg: [0.001, 0.003]
