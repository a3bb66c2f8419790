"""bag_recorder and echo as separate processes over Fast DDS, each test in a domain of its own.

Domains are few (1..100) and other test runs may share the machine, so the recording tests tag
their messages with a job id of their own and look only at those."""
import signal
import uuid

import yaml
from diagnostic_msgs.msg import DiagnosticArray
from motion_control_msgs.msg import JobStatus, SetpointChunk
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.serialization import deserialize_message

from motion_control.echo import message_to_plain
from motion_control.ros import qos
from recording import BagReader
from recording.recover import recover
from ros_helpers import (RosNode, diagnostic_values, fresh_domain_id, run_module, start_module, start_node,
                         stop_process)
from test_recording_core import MACHINE_FILE

RECORDER = "recording.bag_recorder_node"


def job_status(job_id="job-1"):
    status = JobStatus(job_id=job_id, source="part.gcode", state=JobStatus.RUNNING, progress=0.5,
                       current_line=7, total_lines=20, errors=["part.gcode:2:1: unknown word"])
    status.header.frame_id = "machine"
    return status


def setpoint_chunk(sequence, job_id="job-1"):
    chunk = SetpointChunk(job_id=job_id, sequence=sequence, sample_interval_s=0.001,
                          actuator_names=["a", "b"], positions=[0.1 * sequence, 0.2, 0.3, 0.4],
                          velocities=[1.0, 2.0, 3.0, 4.0], accelerations=[0.5] * 4, source_line=[7, 7])
    chunk.start_time.sec = sequence
    return chunk


class Recording:
    """A bag_recorder process and the test's publishers of latched status and setpoints."""

    def __init__(self, ros: RosNode, tmp_path, storage: str, domain_id: int):
        self.ros = ros
        self.bag = tmp_path / "bag"
        self.report = {}
        self.job_id = f"job-{uuid.uuid4().hex[:8]}"
        node = ros.node
        self.status_publisher = node.create_publisher(JobStatus, "/job/status", qos.LATCHED)
        self.status = job_status(self.job_id)
        self.status_publisher.publish(self.status)  # before the recorder is up: only latching delivers it
        self.setpoint_publisher = node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diagnostics, 10)
        parameters = {"output": str(self.bag), "storage": storage, "machine": "corexy_printer",
                      "topics": ["/job/status", "/planner/*"], "discovery_period_s": 0.2}
        self.process = start_node(RECORDER, parameters, domain_id, tmp_path / "recorder.log")

    def _on_diagnostics(self, array):
        values = diagnostic_values(array, "bag_recorder")
        if values is not None and values.get("output") == str(self.bag):
            self.report = values

    def written(self, topic: str) -> int:
        return int(self.report.get(f"{topic} messages", 0))

    def publish_setpoints(self, count: int):
        self.ros.wait_for_subscriber(self.setpoint_publisher)
        chunks = [setpoint_chunk(i, self.job_id) for i in range(count)]
        for chunk in chunks:
            self.setpoint_publisher.publish(chunk)
        # the recorder's diagnostics count what it wrote (and flushed) before publishing them
        self.ros.spin_until(lambda: self.written("/planner/setpoints") >= count
                            and self.written("/job/status") >= 1, "the recorder's report of all messages")
        return chunks


def recorded(bag, topic, msg_class, job_id):
    """The topic's messages of this job in the bag, deserialised by rclpy."""
    with BagReader(bag) as reader:
        messages = [deserialize_message(data, msg_class) for _, _, _, data in reader.raw_messages([topic])]
    return [message for message in messages if message.job_id == job_id]


def assert_recorded(bag, status, chunks):
    assert recorded(bag, "/job/status", JobStatus, status.job_id) == [status]
    assert recorded(bag, "/planner/setpoints", SetpointChunk, status.job_id) == chunks
    with BagReader(bag) as reader:
        machine_text = reader.machine_yaml()
        decoded = [m.message for m in reader.messages(["/planner/setpoints"]) if m.message.job_id == status.job_id]
    assert [m.positions.tolist() for m in decoded] == [list(c.positions) for c in chunks]  # rosbags too
    with open(MACHINE_FILE, encoding="utf-8") as stream:
        assert machine_text == stream.read()


def record_then_stop(tmp_path, storage, sig):
    domain_id = fresh_domain_id()
    with RosNode(domain_id) as ros:
        recording = Recording(ros, tmp_path, storage, domain_id)
        try:
            chunks = recording.publish_setpoints(3)
        finally:
            code = stop_process(recording.process, sig)
    return recording, chunks, code


def test_recorder_closes_the_bag_on_sigint(tmp_path):
    recording, chunks, code = record_then_stop(tmp_path, "mcap", signal.SIGINT)
    assert code == 0
    assert_recorded(recording.bag, recording.status, chunks)
    with BagReader(recording.bag) as reader:
        info = reader.info()
    assert info.storage == "mcap" and info.machine_name == "corexy_printer"
    assert {t.name: t.latched for t in info.topics}["/job/status"]
    log = (tmp_path / "recorder.log").read_text()
    assert "recording /job/status (motion_control_msgs/msg/JobStatus; reliable, transient_local)" in log


def test_recorder_closes_the_bag_on_sigterm(tmp_path):
    recording, chunks, code = record_then_stop(tmp_path, "sqlite3", signal.SIGTERM)
    assert code == 0
    assert_recorded(recording.bag, recording.status, chunks)


def test_sigkilled_recording_is_rescued_up_to_the_last_flush(tmp_path):
    recording, chunks, code = record_then_stop(tmp_path, "mcap", signal.SIGKILL)
    assert code == -signal.SIGKILL
    assert not (recording.bag / "metadata.yaml").exists()
    recover(recording.bag, tmp_path / "rescued")
    assert_recorded(tmp_path / "rescued", recording.status, chunks)


def test_recorder_follows_a_publisher_that_offers_less(tmp_path):
    """A volatile publisher joins a latched topic: the transient_local subscription cannot match
    it, so the recorder subscribes again as volatile and gets its messages too."""
    domain_id = fresh_domain_id()
    with RosNode(domain_id) as ros:
        recording = Recording(ros, tmp_path, "mcap", domain_id)
        try:
            ros.spin_until(lambda: recording.written("/job/status") >= 1, "the latched status recorded")
            volatile = ros.node.create_publisher(JobStatus, "/job/status", qos.STATUS)
            ros.wait_for_subscriber(volatile)
            later = job_status(recording.job_id)
            later.state = JobStatus.DONE
            before = recording.written("/job/status")
            volatile.publish(later)
            ros.spin_until(lambda: recording.written("/job/status") > before, "the volatile publisher's status")
        finally:
            code = stop_process(recording.process, signal.SIGINT)
    assert code == 0
    states = [m.state for m in recorded(recording.bag, "/job/status", JobStatus, recording.job_id)]
    assert states == [JobStatus.RUNNING, JobStatus.DONE]
    assert "/job/status: a publisher offers less; now reliable, volatile" in (tmp_path / "recorder.log").read_text()


def _set_parameter(ros, client, name, value: ParameterValue):
    future = client.call_async(SetParameters.Request(parameters=[Parameter(name=name, value=value)]))
    ros.spin_until(future.done, f"the answer to setting {name}")
    return future.result().results[0]


def test_recorder_refuses_bad_parameters_with_the_reason(tmp_path):
    domain_id = fresh_domain_id()
    started = run_module(RECORDER, ["--ros-args", "-p", f"output:={tmp_path}"], domain_id)
    assert started.returncode == 2 and "exists already" in started.stderr
    with RosNode(domain_id) as ros:
        process = start_node(RECORDER, {"output": str(tmp_path / "bag")}, domain_id, tmp_path / "log")
        try:
            client = ros.node.create_client(SetParameters, "/bag_recorder/set_parameters")
            ros.spin_until(client.service_is_ready, "the recorder's parameter service")
            bad_topics = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["x"])
            refused = _set_parameter(ros, client, "topics", bad_topics)
            other_storage = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="sqlite3")
            read_only = _set_parameter(ros, client, "storage", other_storage)
            good_topics = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=["/a/*"])
            accepted = _set_parameter(ros, client, "topics", good_topics)
        finally:
            code = stop_process(process, signal.SIGINT)
    assert not refused.successful and "must be an absolute name" in refused.reason
    assert not read_only.successful and "read-only" in read_only.reason
    assert accepted.successful and code == 0


def test_echo_prints_a_latched_message_as_yaml(tmp_path):
    domain_id = fresh_domain_id()
    with RosNode(domain_id) as ros:
        status = job_status()
        publisher = ros.node.create_publisher(JobStatus, "/job/status", qos.LATCHED)
        publisher.publish(status)
        finished = run_module("motion_control.echo", ["/job/status", "--count", "1"], domain_id)
    assert finished.returncode == 0, finished.stderr
    documents = list(yaml.safe_load_all(finished.stdout))
    assert documents == [message_to_plain(status), None]  # one message, then the closing ---


def test_echo_stops_cleanly_on_sigint(tmp_path):
    domain_id = fresh_domain_id()
    output = tmp_path / "echo.out"
    with RosNode(domain_id) as ros:
        process = start_module("motion_control.echo", ["/planner/setpoints", "--no-arr"], domain_id,
                               output, tmp_path / "echo.err")
        publisher = ros.node.create_publisher(SetpointChunk, "/planner/setpoints", qos.SETPOINTS)
        try:
            ros.wait_for_subscriber(publisher)
            publisher.publish(setpoint_chunk(4))
            ros.spin_until(lambda: "---" in output.read_text(), "echo to print the message")
        finally:
            code = stop_process(process, signal.SIGINT)
    assert code == 0
    printed = yaml.safe_load_all(output.read_text())
    assert next(printed)["positions"] == "<sequence type: double, length: 4>"


def test_echo_gives_up_on_a_topic_that_never_appears():
    finished = run_module("motion_control.echo", ["/nothing/here", "--timeout", "0.5"], fresh_domain_id())
    assert finished.returncode == 1 and "/nothing/here did not appear within 0.5 s" in finished.stderr
