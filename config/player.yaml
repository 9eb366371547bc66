# player: replay a bag onto its topics (docs/bags.md)
#   ros2 run lct_ff player --ros-args --params-file config/player.yaml -p bag:=bags/run1
player:
  ros__parameters:
    bag: ''                    # bag directory or .mcap file (required)
    rate: 1.0                  # speed factor
    start_offset_s: 0.0        # skip this much bag time
    duration_s: 0.0            # play this much bag time; 0 = to the end
    topics: ['']               # recorded names to play; [''] = all (subject to the regexes)
    include_regex: ''
    exclude_regex: ''          # e.g. '/lct/.*|/fsm/.*' to replay only the sensor inputs
    remap: ['']                # e.g. ['/lct/attitude:=/recorded/lct/attitude']
    loop: false
    publish_clock: false       # true: bag time on /clock (best-effort) for use_sim_time:=true nodes
    clock_rate_hz: 100.0
    wait_for_subscribers_s: 0.0
    exit_when_done: true
