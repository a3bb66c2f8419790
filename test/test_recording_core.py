"""The ROS-free recording core: writer, reader, typestore, recovery, topic patterns."""
import shutil

import pytest
from motion_control_msgs.msg import AxisParams, JobStatus, ModelParams, MotorParams, SetpointChunk
from rclpy.serialization import serialize_message
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from motion_control.paths import config_dir
from recording import BagReader, BagWriter, NotABagError, TopicFilter
from recording.recover import recover
from recording.writer import MACHINE_TOPIC

MACHINE_FILE = f"{config_dir()}/machines/corexy_printer.yaml"
TYPES = {
    "/job/status": "motion_control_msgs/msg/JobStatus",
    "/planner/setpoints": "motion_control_msgs/msg/SetpointChunk",
    "/model/params": "motion_control_msgs/msg/ModelParams",
}


def sample_messages():
    """(topic, rclpy message, receive time ns) in time order."""
    status = JobStatus(job_id="job-7", source="part.gcode", state=JobStatus.RUNNING, progress=0.25,
                       current_line=12, total_lines=40, path_length_m=1.5, errors=["a.gcode:3:1: bad"])
    status.header.stamp.sec, status.header.frame_id = 17, "machine"
    chunk = SetpointChunk(job_id="job-7", sequence=3, sample_interval_s=0.001,
                          actuator_names=["a", "b"], positions=[0.0, 0.1, 0.2, 0.3],
                          velocities=[1.0, 2.0, 3.0, 4.0], accelerations=[0.0] * 4,
                          source_line=[12, 12], end_of_job=True)
    chunk.start_time.sec, chunk.start_time.nanosec = 5, 250
    model = ModelParams(version=2, machine_name="corexy_printer", origin="nominal: x.yaml",
                        kinematics="corexy", axis_names=["x", "y"], actuator_names=["a", "b"],
                        kinematics_matrix=[1.0, -1.0, 1.0, 1.0], fit_error_a=float("nan"),
                        motors=[MotorParams(name="a", resistance_ohm=1.5, pole_pairs=50)],
                        axes=[AxisParams(name="x", moving_mass_kg=0.45, gravity_m_s2=0.0)])
    return [("/job/status", status, 1_000), ("/planner/setpoints", chunk, 2_000),
            ("/model/params", model, 3_000), ("/job/status", status, 4_000)]


def write_sample_bag(path, storage):
    """The bag, and the (topic, stamp, CDR bytes) written (rclpy leaves CDR padding bytes
    unset, so the same message serialised twice may differ in them: keep what was written)."""
    records = [(topic, stamp, serialize_message(message)) for topic, message, stamp in sample_messages()]
    with BagWriter(path, storage) as writer:
        with open(MACHINE_FILE, encoding="utf-8") as stream:
            writer.store_machine(stream.read(), "corexy_printer", MACHINE_FILE, 500)
        writer.set_custom_data("description", "a test recording")
        for topic, msgtype in TYPES.items():
            writer.add_topic(topic, msgtype)
        for topic, stamp, data in records:
            writer.write(topic, data, stamp)
    return path, records


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_round_trip_keeps_bytes_counts_and_metadata(tmp_path, storage):
    bag, written = write_sample_bag(tmp_path / "bag", storage)
    with BagReader(bag) as reader:
        info = reader.info()
        raw = [(topic, stamp, bytes(data)) for topic, _, stamp, data in reader.raw_messages(TYPES)]
        machine_text = reader.machine_yaml()
    assert raw == written
    assert info.storage == storage and info.message_count == 5
    assert (info.start_ns, info.end_ns, info.duration_ns) == (500, 4_000, 3_500)
    counts = {topic.name: (topic.msgtype, topic.count, topic.latched) for topic in info.topics}
    assert counts == {"/job/status": (TYPES["/job/status"], 2, False),
                      "/model/params": (TYPES["/model/params"], 1, False),
                      "/planner/setpoints": (TYPES["/planner/setpoints"], 1, False),
                      MACHINE_TOPIC: ("std_msgs/msg/String", 1, True)}
    assert (info.machine_name, info.machine_source, info.description) == (
        "corexy_printer", MACHINE_FILE, "a test recording")
    with open(MACHINE_FILE, encoding="utf-8") as stream:
        assert machine_text == stream.read()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_custom_types_deserialise_to_the_published_values(tmp_path, storage):
    bag, _ = write_sample_bag(tmp_path / "bag", storage)
    with BagReader(bag) as reader:
        decoded = {m.topic: m.message for m in reader.messages(["/planner/setpoints", "/model/params"])}
        status = next(m.message for m in reader.messages(["/job/status"]))
    assert (status.job_id, status.state, status.current_line, status.errors) == ("job-7", 2, 12, ["a.gcode:3:1: bad"])
    assert (status.header.stamp.sec, status.header.frame_id) == (17, "machine")
    chunk = decoded["/planner/setpoints"]
    assert chunk.positions.tolist() == [0.0, 0.1, 0.2, 0.3] and chunk.source_line.tolist() == [12, 12]
    assert (chunk.start_time.sec, chunk.start_time.nanosec, chunk.end_of_job) == (5, 250, True)
    model = decoded["/model/params"]
    assert model.motors[0].name == "a" and model.motors[0].pole_pairs == 50
    assert model.axes[0].moving_mass_kg == 0.45 and model.kinematics_matrix.tolist() == [1.0, -1.0, 1.0, 1.0]


def test_mcap_bag_decodes_in_the_independent_mcap_reader(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, _ = write_sample_bag(tmp_path / "bag", "mcap")
    with open(bag / "bag.mcap", "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        decoded = [(channel.topic, message.log_time, ros_msg)
                   for _, channel, message, ros_msg in reader.iter_decoded_messages()]
    by_topic = {topic: msg for topic, _, msg in decoded}
    assert [(topic, stamp) for topic, stamp, _ in decoded] == [
        (MACHINE_TOPIC, 500), ("/job/status", 1_000), ("/planner/setpoints", 2_000),
        ("/model/params", 3_000), ("/job/status", 4_000)]
    assert by_topic["/job/status"].job_id == "job-7" and by_topic["/job/status"].errors == ["a.gcode:3:1: bad"]
    assert list(by_topic["/planner/setpoints"].velocities) == [1.0, 2.0, 3.0, 4.0]
    assert by_topic["/model/params"].motors[0].resistance_ohm == 1.5


def test_bag_decodes_by_its_own_definitions(tmp_path):
    """A bag recorded with an older (here: different) JobStatus still reads as recorded."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(get_types_from_msg("string job_id\nuint32 attempt", "motion_control_msgs/msg/JobStatus"))
    older = store.types["motion_control_msgs/msg/JobStatus"]
    with BagWriter(tmp_path / "bag", "mcap", typestore=store) as writer:
        writer.add_topic("/job/status", "motion_control_msgs/msg/JobStatus")
        writer.write_message("/job/status", older(job_id="old", attempt=3), 10)
    with BagReader(tmp_path / "bag") as reader:
        message = next(reader.messages()).message
    assert (message.job_id, message.attempt) == ("old", 3)


def test_writer_refuses_what_it_cannot_do(tmp_path):
    with pytest.raises(ValueError, match="storage must be one of mcap, sqlite3"):
        BagWriter(tmp_path / "a", "rosbag1")
    (tmp_path / "exists").mkdir()
    with pytest.raises(FileExistsError, match="never overwrites"):
        BagWriter(tmp_path / "exists")
    with BagWriter(tmp_path / "b") as writer:
        writer.add_topic("/job/status", TYPES["/job/status"])
        writer.add_topic("/job/status", TYPES["/job/status"])  # the same again: nothing happens
        with pytest.raises(ValueError, match="already recorded as"):
            writer.add_topic("/job/status", "std_msgs/msg/String")
        with pytest.raises(LookupError):
            writer.add_topic("/x", "no_such_msgs/msg/Thing")
    assert [t.name for t in BagReader(tmp_path / "b").open().info().topics] == ["/job/status"]


def test_reader_names_what_is_missing(tmp_path):
    with pytest.raises(NotABagError, match="no metadata.yaml"):
        BagReader(tmp_path)
    bag, _ = write_sample_bag(tmp_path / "bag", "mcap")
    with BagReader(bag) as reader, pytest.raises(KeyError, match="/nope"):
        list(reader.messages(["/nope"]))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_flushed_messages_survive_a_killed_writer(tmp_path, storage):
    """A copy of the bag directory taken after flush() is what a SIGKILL leaves behind."""
    records = [(topic, stamp, serialize_message(message)) for topic, message, stamp in sample_messages()]
    writer = BagWriter(tmp_path / "bag", storage).open()
    writer.store_machine("machine: {}", "m", "m.yaml", 1)
    for topic, msgtype in TYPES.items():
        writer.add_topic(topic, msgtype)
    for topic, stamp, data in records[:3]:
        writer.write(topic, data, stamp)
    writer.flush()
    topic, stamp, data = records[3]
    writer.write(topic, data, stamp)  # not flushed: lost
    shutil.copytree(tmp_path / "bag", tmp_path / "killed")
    writer.close()
    assert not (tmp_path / "killed" / "metadata.yaml").exists()

    assert recover(tmp_path / "killed", tmp_path / "rescued") == 4
    with BagReader(tmp_path / "rescued") as reader:
        raw = [(topic, stamp, bytes(data)) for topic, _, stamp, data in reader.raw_messages(TYPES)]
        info = reader.info()
        machine_text = reader.machine_yaml()
    assert raw == records[:3]
    assert info.storage == storage and machine_text == "machine: {}"
    assert info.custom_data["recovered_from"] == str(tmp_path / "killed")
    assert next(t for t in info.topics if t.name == MACHINE_TOPIC).latched


def test_topic_patterns():
    topics = TopicFilter(["/job/status", "/motors/*/state", "/planner/**", "re:^/joint_states$"])
    assert topics.matches("/job/status") and not topics.matches("/job/status2")
    assert topics.matches("/motors/a/state") and not topics.matches("/motors/a/b/state")
    assert topics.matches("/planner/setpoints") and topics.matches("/planner/a/b")
    assert topics.matches("/joint_states") and not topics.matches("/joint_states_raw")
    for bad, reason in [("job/status", "absolute"), ("/a//b", "empty segment"), ("/a/", "empty segment"),
                        ("/a-b", "only letters"), ("re:(", "bad regular expression"), ("", "non-empty")]:
        with pytest.raises(ValueError, match=reason):
            TopicFilter([bad])
    with pytest.raises(ValueError, match="at least one"):
        TopicFilter([])
