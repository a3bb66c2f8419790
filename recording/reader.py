"""Reading rosbag2 bags (MCAP or sqlite3) with rosbags, no ROS needed.

Messages come back deserialised as rosbags objects (dataclasses with the .msg field names;
arrays as numpy arrays), decoded by the definitions stored in the bag itself.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Iterable, Iterator

import yaml
from rosbags.interfaces import Connection, QosDurability
from rosbags.rosbag2 import Reader

from recording.typestore import typestore_for_definitions
from recording.writer import DESCRIPTION_KEY, MACHINE_NAME_KEY, MACHINE_SOURCE_KEY, MACHINE_TOPIC

METADATA_FILE = "metadata.yaml"


class NotABagError(ValueError):
    """The path is not a finished rosbag2 bag directory; the message says why."""


@dataclass(frozen=True)
class TopicInfo:
    name: str
    msgtype: str
    count: int
    latched: bool  # offered transient_local: a late subscriber gets the last message(s)


@dataclass(frozen=True)
class BagInfo:
    path: str
    storage: str
    files: tuple[str, ...]
    size_bytes: int
    message_count: int
    start_ns: int | None  # first message; None for a bag without messages
    end_ns: int | None    # last message
    topics: tuple[TopicInfo, ...]
    custom_data: dict[str, str] = field(default_factory=dict)
    machine_name: str = ""
    machine_source: str = ""

    @property
    def duration_ns(self) -> int:
        return 0 if self.start_ns is None else self.end_ns - self.start_ns

    @property
    def description(self) -> str:
        return self.custom_data.get(DESCRIPTION_KEY, "")

    def as_dict(self) -> dict:
        data = asdict(self)
        data["duration_ns"] = self.duration_ns
        return data


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int  # receive time, ns since the epoch
    message: object


def read_metadata(path: Path) -> dict:
    """The rosbag2_bagfile_information mapping of a bag directory's metadata.yaml."""
    metadata_path = path / METADATA_FILE
    if not path.is_dir():
        raise NotABagError(f"{path}: not a directory")
    if not metadata_path.is_file():
        raise NotABagError(f"{path}: no {METADATA_FILE}, so not a finished bag (an interrupted "
                           f"recording can be rescued with: python -m recording.recover {path} OUTPUT)")
    document = yaml.safe_load(metadata_path.read_text(encoding="utf-8")) or {}
    info = document.get("rosbag2_bagfile_information") if isinstance(document, dict) else None
    if not isinstance(info, dict):
        raise NotABagError(f"{metadata_path}: no rosbag2_bagfile_information")
    return info


def machine_name_in_yaml(text: str) -> str:
    """machine.name from a machine YAML (ros__parameters form), '' when absent."""
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError:
        return ""
    for section in (document or {}).values() if isinstance(document, dict) else ():
        parameters = section.get("ros__parameters", {}) if isinstance(section, dict) else {}
        machine = parameters.get("machine", {}) if isinstance(parameters, dict) else {}
        if isinstance(machine, dict) and isinstance(machine.get("name"), str):
            return machine["name"]
    return ""


def _latched(connection: Connection) -> bool:
    profiles = connection.ext.offered_qos_profiles
    return bool(profiles) and all(qos.durability == QosDurability.TRANSIENT_LOCAL for qos in profiles)


class BagReader:
    """An open bag. Use as a context manager, or call open() and close()."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.metadata = read_metadata(self.path)
        self._reader = Reader(self.path)
        self.typestore = None

    def __enter__(self) -> BagReader:
        return self.open()

    def __exit__(self, *exc_info) -> None:
        self.close()

    def open(self) -> BagReader:
        self._reader.open()
        self.typestore = typestore_for_definitions(
            {connection.msgtype: connection.msgdef for connection in self._reader.connections})
        return self

    def close(self) -> None:
        self._reader.close()

    def topics(self) -> dict[str, TopicInfo]:
        """Every topic in the bag by name, in name order."""
        topics = {}
        for name, info in sorted(self._reader.topics.items()):
            connections = info.connections
            topics[name] = TopicInfo(name, connections[0].msgtype, info.msgcount,
                                     any(_latched(c) for c in connections))
        return topics

    def offered_qos(self) -> dict[str, list]:
        """Every topic's recorded publishers' offered QoS profiles (rosbags Qos; may be empty)."""
        return {name: [qos for c in info.connections for qos in c.ext.offered_qos_profiles]
                for name, info in sorted(self._reader.topics.items())}

    @property
    def start_ns(self) -> int | None:
        """Receive time of the first message; None for a bag without messages."""
        return self._reader.start_time if self._reader.message_count else None

    def info(self) -> BagInfo:
        files = tuple(str(name) for name in self.metadata.get("relative_file_paths", []))
        count = self._reader.message_count
        custom = dict(self.metadata.get("custom_data") or {})
        name, source = self.machine()
        return BagInfo(
            path=str(self.path),
            storage=str(self.metadata.get("storage_identifier", "")),
            files=files,
            size_bytes=sum((self.path / Path(f).name).stat().st_size for f in files),
            message_count=count,
            start_ns=self._reader.start_time if count else None,
            end_ns=self._reader.end_time - 1 if count else None,  # rosbags' end is exclusive
            topics=tuple(self.topics().values()),
            custom_data=custom,
            machine_name=name,
            machine_source=source,
        )

    def _connections(self, topics: Iterable[str] | None) -> list[Connection]:
        if topics is None:
            return list(self._reader.connections)
        wanted = set(topics)
        unknown = wanted - set(self._reader.topics)
        if unknown:
            raise KeyError(f"not in {self.path}: {', '.join(sorted(unknown))}")
        return [c for c in self._reader.connections if c.topic in wanted]

    def raw_messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, msgtype, timestamp_ns, CDR bytes) in time order; all topics when None."""
        connections = self._connections(topics)
        if not connections:
            return
        for connection, timestamp, data in self._reader.messages(connections=connections):
            yield connection.topic, connection.msgtype, timestamp, data

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Deserialised messages in time order; all topics when None."""
        for topic, msgtype, timestamp, data in self.raw_messages(topics):
            yield BagMessage(topic, msgtype, timestamp, self.typestore.deserialize_cdr(data, msgtype))

    def machine_yaml(self) -> str | None:
        """The machine configuration YAML stored by the recorder, None when there is none."""
        if MACHINE_TOPIC not in self._reader.topics:
            return None
        for message in self.messages([MACHINE_TOPIC]):
            return message.message.data
        return None

    def machine(self) -> tuple[str, str]:
        """(machine name, config source) of the recording; ('', '') when none was stored."""
        custom = self.metadata.get("custom_data") or {}
        name = custom.get(MACHINE_NAME_KEY, "")
        if not name:
            name = machine_name_in_yaml(self.machine_yaml() or "")
        return name, custom.get(MACHINE_SOURCE_KEY, "")
