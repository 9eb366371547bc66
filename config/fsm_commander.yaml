# fsm_commander: node settings; the optical/mechanical chain, DAC polynomial and search pattern
# are in config/fsm.yaml. Load both:
#   ros2 run lct_ff fsm_commander --ros-args --params-file config/fsm.yaml \
#       --params-file config/fsm_commander.yaml
fsm_commander:
  ros__parameters:
    compensate: true             # superpose the feed-forward compensation
    target_attitude: [0.0, 0.0, 0.0, 1.0]  # until /lct/target_attitude says otherwise
    output: none                 # none | serial (lct_ff.drivers)
    frame_id: fsm
