# bag_replay: plays a recording back onto its topics with its original timing (docs/refitting.md).
bag_replay:
  ros__parameters:        # bag (the recording) has no default: --ros-args -p bag:=runs/<...>/bag
    rate: 1.0                   # playback speed factor
    publish_clock: false        # /clock with the recorded times (for nodes with use_sim_time)
    topics: ["/**"]             # names, globs or re:<regex>; /** plays every topic
    start_delay_s: 1.0          # wait before the first message so that subscribers match
