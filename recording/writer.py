"""Writing rosbag2 bags (MCAP or sqlite3, format version 9) with rosbags, no ROS needed.

Messages go in as CDR bytes: an rclpy `raw=True` subscription hands over exactly the bytes
rosbags would produce, so the recorder never deserialises. The machine configuration travels
inside the bag on a latched topic and its name and source in metadata.yaml's custom_data.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

from rosbags.interfaces import Connection, Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys.store import Typestore

from recording.typestore import default_typestore, ensure_type

VERSION = 9
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
MACHINE_TOPIC = "/recording/machine_config"
STRING_TYPE = "std_msgs/msg/String"

# custom_data keys in metadata.yaml
DESCRIPTION_KEY = "description"
MACHINE_NAME_KEY = "machine_name"
MACHINE_SOURCE_KEY = "machine_source"

INFINITE = QosTime(9223372036, 854775807)  # rmw's infinite duration, as rosbag2 writes it
LATCHED_QOS = Qos(QosHistory.KEEP_LAST, 1, QosReliability.RELIABLE, QosDurability.TRANSIENT_LOCAL,
                  INFINITE, INFINITE, QosLiveliness.AUTOMATIC, INFINITE, False)


@dataclass
class TopicStats:
    msgtype: str
    messages: int = 0
    bytes: int = 0


class BagWriter:
    """A bag being written. Use as a context manager, or call open() and close().

    The path must not exist yet (a recording never overwrites). close() also runs when the
    with-block raises, so the messages written so far stay readable.
    """

    def __init__(self, path: str | Path, storage: str = "mcap", typestore: Typestore | None = None):
        if storage not in STORAGES:
            raise ValueError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path} exists already; a recording never overwrites")
        self.storage = storage
        self.typestore = typestore or default_typestore()
        self.stats: dict[str, TopicStats] = {}
        self._writer = Writer(self.path, version=VERSION, storage_plugin=STORAGES[storage])
        self._connections: dict[str, Connection] = {}
        self._dirty = False

    def __enter__(self) -> BagWriter:
        return self.open()

    def __exit__(self, *exc_info) -> None:
        self.close()

    def open(self) -> BagWriter:
        self._writer.open()
        return self

    @property
    def is_open(self) -> bool:
        return self._writer.storage is not None

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[Qos] = ()) -> None:
        """Declare a topic before writing to it; a second call with the same type does nothing.

        Raises ValueError for a topic already declared with another type, LookupError for a
        type whose definition cannot be found.
        """
        if topic in self.stats:
            if self.stats[topic].msgtype != msgtype:
                raise ValueError(f"{topic}: already recorded as {self.stats[topic].msgtype}, not {msgtype}")
            return
        ensure_type(self.typestore, msgtype)
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=self.typestore, offered_qos_profiles=list(qos))
        self.stats[topic] = TopicStats(msgtype)

    def write(self, topic: str, data: bytes | memoryview, timestamp_ns: int) -> None:
        """Write one CDR-serialised message of a declared topic."""
        self._writer.write(self._connections[topic], timestamp_ns, data)
        stats = self.stats[topic]
        stats.messages += 1
        stats.bytes += len(data)
        self._dirty = True

    def write_message(self, topic: str, message: object, timestamp_ns: int) -> None:
        """Serialise a rosbags message object of the topic's type and write it."""
        data = self.typestore.serialize_cdr(message, self.stats[topic].msgtype)
        self.write(topic, data, timestamp_ns)

    def set_custom_data(self, key: str, value: str) -> None:
        """A string in metadata.yaml's custom_data (written at close)."""
        self._writer.set_custom_data(key, value)

    def store_machine(self, yaml_text: str, name: str, source: str, timestamp_ns: int) -> None:
        """Keep the machine configuration in the bag: the YAML text on a latched topic,
        its name and file in custom_data."""
        self.add_topic(MACHINE_TOPIC, STRING_TYPE, [LATCHED_QOS])
        string_type = self.typestore.types[STRING_TYPE]
        self.write_message(MACHINE_TOPIC, string_type(data=yaml_text), timestamp_ns)
        self.set_custom_data(MACHINE_NAME_KEY, name)
        self.set_custom_data(MACHINE_SOURCE_KEY, source)

    def flush(self) -> None:
        """Put everything written so far on disk, so that a killed process loses nothing
        before this call (recording.recover reads such a bag back).

        rosbags keeps sqlite3 inserts in one transaction and MCAP messages in a pending
        chunk until close; this commits the one and writes out the other.
        """
        storage = self._writer.storage
        if storage is None or not self._dirty:
            return
        if self.storage == "sqlite3":
            storage.conn.commit()
        else:
            if storage.chunk.bio.tell():
                storage.close_chunk()
            storage.bio.flush()
        self._dirty = False

    def close(self) -> None:
        """Finish the bag: storage index, summary and metadata.yaml. Safe to call twice."""
        if self.is_open:
            self._writer.close()

    @property
    def message_count(self) -> int:
        return sum(stats.messages for stats in self.stats.values())
