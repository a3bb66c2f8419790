"""echo's YAML, bag-info's report, and the recorder's parameter and QoS rules (no DDS)."""
import json

import yaml
from diagnostic_msgs.msg import DiagnosticStatus
from motion_control_msgs.msg import JobStatus, SetpointChunk
from rclpy.duration import Infinite
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability

from motion_control import bag_info
from motion_control.echo import element_type, message_to_plain, message_to_yaml
from motion_control.ros import qos
from motion_control.ros.qos import served_by_all, subscription_qos
from recording.bag_recorder_node import SPECS, rosbags_qos
from recording.writer import INFINITE
from test_recording_core import MACHINE_FILE, write_sample_bag


def test_echo_yaml_follows_field_order_and_nesting():
    status = JobStatus(job_id="j", errors=["x", "y"], progress=0.5)
    status.header.stamp.sec = 3
    plain = message_to_plain(status)
    assert list(plain) == list(JobStatus.get_fields_and_field_types())
    assert plain["header"] == {"stamp": {"sec": 3, "nanosec": 0}, "frame_id": ""}
    assert yaml.safe_load(message_to_yaml(status)) == plain
    assert message_to_yaml(status).startswith("header:\n  stamp:\n    sec: 3\n")


def test_echo_arrays_in_full_inline_or_abbreviated():
    chunk = SetpointChunk(positions=[1.0, 2.5], source_line=[4, 5], actuator_names=["a"])
    assert message_to_plain(chunk)["positions"] == [1.0, 2.5]
    assert "positions: [1.0, 2.5]" in message_to_yaml(chunk, flow_style=True)
    assert "positions:\n- 1.0\n- 2.5" in message_to_yaml(chunk)
    short = message_to_plain(chunk, no_arr=True)
    assert short["positions"] == "<sequence type: double, length: 2>"
    assert short["actuator_names"] == "<sequence type: string, length: 1>"
    assert element_type("uint32[3]") == "uint32" and element_type("sequence<int8, 5>") == "int8"


def test_echo_prints_byte_fields_as_numbers():
    assert message_to_plain(DiagnosticStatus(level=DiagnosticStatus.WARN))["level"] == 1


def test_bag_info_report_and_json(tmp_path, capsys):
    bag, _ = write_sample_bag(tmp_path / "bag", "sqlite3")
    assert bag_info.main([str(bag)]) == 0
    text = capsys.readouterr().out
    assert "Storage id:        sqlite3" in text and "Messages:          5" in text
    assert f"Machine:           corexy_printer (from {MACHINE_FILE})" in text
    assert "Topic: /job/status " in text and "Type: motion_control_msgs/msg/JobStatus | Count: 2" in text
    assert bag_info.main([str(bag), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["duration_ns"] == 3_500 and data["machine_name"] == "corexy_printer"
    assert {t["name"]: t["count"] for t in data["topics"]}["/planner/setpoints"] == 1


def test_bag_info_refuses_a_directory_that_is_no_bag(tmp_path, capsys):
    assert bag_info.main([str(tmp_path)]) == 1
    assert "no metadata.yaml" in capsys.readouterr().err


def _check(name, value):
    spec = next(spec for spec in SPECS if spec.name == name)
    return spec.validate(value)


def test_recorder_parameter_validation(tmp_path):
    assert _check("output", str(tmp_path / "new")) is None
    assert "required" in _check("output", "")
    assert "exists already" in _check("output", str(tmp_path))
    assert "must be one of mcap, sqlite3" in _check("storage", "bag")
    assert _check("topics", ["/job/status", "/motors/*/state"]) is None
    assert "absolute" in _check("topics", ["job/status"])
    assert _check("machine", "") is None and _check("machine", "corexy_printer") is None
    assert "no such file or machine name" in _check("machine", "nope")
    assert "must be in [0.05, 60]" in _check("discovery_period_s", 0.0)


def test_subscription_qos_matches_what_all_publishers_offer():
    latched = subscription_qos([qos.LATCHED, qos.LATCHED])
    assert (latched.reliability, latched.durability) == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL)
    mixed = subscription_qos([qos.LATCHED, qos.TELEMETRY])
    assert (mixed.reliability, mixed.durability) == (ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE)
    assert served_by_all(latched, [qos.LATCHED]) and not served_by_all(latched, [qos.LATCHED, qos.SETPOINTS])
    assert served_by_all(mixed, [qos.LATCHED, qos.TELEMETRY, qos.SETPOINTS])


def test_publisher_qos_is_stored_as_rosbag2_writes_it():
    # as get_publishers_info_by_topic reports a latched publisher: durations infinite
    offered = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL, deadline=Infinite,
                         lifespan=Infinite, liveliness_lease_duration=Infinite)
    stored = rosbags_qos(offered)
    assert (stored.reliability, stored.durability, stored.depth) == (
        QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL, 1)
    assert stored.deadline == stored.lifespan == stored.liveliness_lease_duration == INFINITE
    assert rosbags_qos(qos.LATCHED).deadline == (0, 0)  # unset stays unset
