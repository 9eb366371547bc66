# lct-ff simulate --scenario case2 --scenario-file config/scenarios/case2_bursts.yaml
# The Table 4 Case 2 bursts as data: every --seed (or --motion-seed) draws a new sequence of
# bursts from these ranges (docs/estimation.md, "Motions as data").
scenario:
  duration_s: 600.0
  motion:
    kind: bursts            # bursts | random_walk | eq19 | sinusoids | hil
    seed: 7                 # motion draw; --motion-seed (or --seed) overrides
    freq_hz: [[0.25, 0.7], [0.25, 0.7]]   # two sinusoid bands per axis
    max_rate_deg_s: 0.1
    max_accel_deg_s2: 0.4
