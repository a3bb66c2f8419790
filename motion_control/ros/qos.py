"""QoS per stream. One place, so that publishers, subscribers and the recorder agree.

- Job trajectory and setpoints: reliable, deep queues: nothing may be lost between planner and
  bridges (loss is a fault there, not a glitch).
- Job status and model parameters: reliable + transient local (latched): a late joiner, the
  recorder or `motion-control echo`, gets the current value.
- Motor state telemetry: best effort, like sensor data: a stale sample is worth less than a late one.
"""
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)

# Subscriptions made to match whatever publishes (recorder, echo): deep enough for a burst of
# setpoint chunks between two executor turns.
MATCHING_DEPTH = 100

TRAJECTORY = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
SETPOINTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=64,
                       reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
STATUS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
LATCHED = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
TELEMETRY = qos_profile_sensor_data


def subscription_qos(offers: list[QoSProfile], depth: int = MATCHING_DEPTH) -> QoSProfile:
    """The strongest QoS every publisher can serve: reliable only if all are, transient_local
    (latched: receive the last values on joining) only if all are."""
    reliable = all(offer.reliability == ReliabilityPolicy.RELIABLE for offer in offers)
    latched = all(offer.durability == DurabilityPolicy.TRANSIENT_LOCAL for offer in offers)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def served_by_all(requested: QoSProfile, offers: list[QoSProfile]) -> bool:
    """Whether every publisher is compatible with a subscription of `requested`."""
    strongest = subscription_qos(offers)
    reliability_ok = (requested.reliability != ReliabilityPolicy.RELIABLE
                      or strongest.reliability == ReliabilityPolicy.RELIABLE)
    durability_ok = (requested.durability != DurabilityPolicy.TRANSIENT_LOCAL
                     or strongest.durability == DurabilityPolicy.TRANSIENT_LOCAL)
    return reliability_ok and durability_ok
