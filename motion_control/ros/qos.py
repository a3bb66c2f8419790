"""QoS per stream. One place, so that publishers, subscribers and the recorder agree.

- Job trajectory and setpoints: reliable, deep queues: nothing may be lost between planner and
  bridges (loss is a fault there, not a glitch).
- Job status and model parameters: reliable + transient local (latched): a late joiner, the
  recorder or `motion-control echo`, gets the current value.
- Motor state telemetry: best effort, like sensor data: a stale sample is worth less than a late one.
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

TRAJECTORY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
SETPOINTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TELEMETRY = qos_profile_sensor_data
