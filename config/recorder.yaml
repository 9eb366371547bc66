# recorder: every topic of the graph into a rosbag2 MCAP bag (docs/bags.md)
#   ros2 run lct_ff recorder --ros-args --params-file config/recorder.yaml -p output:=bags/run1
recorder:
  ros__parameters:
    output: ''                 # bag directory; '' = rosbag2_YYYY_MM_DD-HH_MM_SS
    topics: ['']               # exact names; [''] = none (then include_regex decides)
    include_regex: ''          # full-match regex; '' with no topics = everything
    exclude_regex: ''          # e.g. '/rosout|/parameter_events'
    include_hidden: false
    compression: zstd          # zstd | lz4 | none (per chunk)
    chunk_size_bytes: 262144   # also the most a hard kill can lose
    max_file_size_bytes: 0     # split at this size; 0 = never
    max_file_duration_s: 0.0   # split after this long; 0 = never
    flush_period_s: 1.0        # write a partly filled chunk after this long
    discovery_period_s: 0.5    # graph re-scan for topics that appear later
    queue_depth: 1000          # subscription history per topic
