bag_recorder:
  ros__parameters:
    storage: mcap             # mcap | sqlite3
    discovery_period_s: 0.5   # how often the graph is searched for the topics below
    topics: [/job/trajectory, /job/status, /planner/setpoints, /planner/status, /model/params, /diagnostics,
             /joint_states, /motors/*/state, /motors/faults]
