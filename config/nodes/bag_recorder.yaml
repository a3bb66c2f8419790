bag_recorder:
  ros__parameters:
    storage: mcap             # mcap | sqlite3
    discovery_period_s: 0.5   # how often the graph is searched for the topics to record
    # topics: the default (recording/topics.py DEFAULT_TOPICS) is every topic of the graph;
    # set a list of names, globs (/motors/*/state) or re:<regex> to record fewer.
