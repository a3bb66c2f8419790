"""Rescue an interrupted recording (SIGKILL, a crash) into a new, finished bag.

A recorder killed before close leaves its storage file without metadata.yaml, and an MCAP
file without its summary and footer. Everything the recorder flushed (BagWriter.flush,
once a second in bag_recorder) is still there: committed sqlite3 rows, complete MCAP chunks.
This reads those and writes them into a new bag of the same storage.

    python -m recording.recover DAMAGED_BAG_DIR OUTPUT_BAG_DIR
"""
from __future__ import annotations

import argparse
import sqlite3
import struct
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat, Qos
from rosbags.rosbag2.metadata import parse_qos

from recording.typestore import typestore_for_definitions
from recording.writer import DESCRIPTION_KEY, BagWriter

RECOVERED_FROM_KEY = "recovered_from"
_FORMATS = {"ros2msg": MessageDefinitionFormat.MSG, "ros2idl": MessageDefinitionFormat.IDL}


@dataclass
class Salvage:
    """What an interrupted bag still holds."""
    storage: str
    definitions: dict[str, MessageDefinition] = field(default_factory=dict)
    topics: dict[str, tuple[str, list[Qos]]] = field(default_factory=dict)  # topic: (type, qos)


def storage_file(path: Path) -> Path:
    """The one .mcap or .db3 file of a bag directory."""
    files = sorted(path.glob("*.mcap")) + sorted(path.glob("*.db3"))
    if len(files) != 1:
        raise ValueError(f"{path}: expected one .mcap or .db3 file, found {len(files)}")
    return files[0]


def _definition(encoding: str, text: str) -> MessageDefinition:
    return MessageDefinition(_FORMATS.get(encoding, MessageDefinitionFormat.NONE), text)


def _sqlite_salvage(connection: sqlite3.Connection) -> Salvage:
    salvage = Salvage("sqlite3")
    rows = connection.execute("SELECT topic_type, encoding, encoded_message_definition FROM message_definitions")
    for msgtype, encoding, text in rows:
        salvage.definitions[msgtype] = _definition(encoding, text)
    for name, msgtype, qos in connection.execute("SELECT name, type, offered_qos_profiles FROM topics"):
        salvage.topics[name] = (msgtype, parse_qos(qos))
    return salvage


def _sqlite_messages(connection: sqlite3.Connection) -> Iterator[tuple[str, int, bytes]]:
    query = ("SELECT topics.name, messages.timestamp, messages.data FROM messages "
             "JOIN topics ON topics.id = messages.topic_id ORDER BY messages.timestamp")
    yield from connection.execute(query)


def _mcap_records(path: Path) -> Iterator[object]:
    """Records of the complete chunks, in file order; stops at the first cut-short record."""
    from mcap.exceptions import McapError
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    with path.open("rb") as stream:
        try:
            for record in StreamReader(stream, emit_chunks=True).records:
                if not isinstance(record, Chunk):
                    continue
                if not record.compression and len(record.data) != record.uncompressed_size:
                    return  # the chunk being written when the process died
                yield from breakup_chunk(record)
        except (McapError, struct.error, ValueError):
            return  # a killed writer leaves its last record cut short


def _mcap_salvage(path: Path) -> Salvage:
    from mcap.records import Channel, Schema

    salvage = Salvage("mcap")
    schemas = {}
    for record in _mcap_records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
            salvage.definitions[record.name] = _definition(record.encoding, record.data.decode())
        elif isinstance(record, Channel):
            qos = parse_qos(record.metadata.get("offered_qos_profiles", ""))
            salvage.topics[record.topic] = (schemas[record.schema_id].name, qos)
    return salvage


def _mcap_messages(path: Path) -> Iterator[tuple[str, int, bytes]]:
    from mcap.records import Channel, Message

    topics = {}
    for record in _mcap_records(path):
        if isinstance(record, Channel):
            topics[record.id] = record.topic
        elif isinstance(record, Message):
            yield topics[record.channel_id], record.log_time, record.data


def _copy(salvage: Salvage, messages: Iterator[tuple[str, int, bytes]], damaged: Path, output: Path,
          description: str | None) -> int:
    store = typestore_for_definitions(salvage.definitions)
    with BagWriter(output, salvage.storage, typestore=store) as writer:
        for topic, (msgtype, qos) in salvage.topics.items():
            writer.add_topic(topic, msgtype, qos)
        for topic, timestamp, data in messages:
            writer.write(topic, data, timestamp)
        writer.set_custom_data(RECOVERED_FROM_KEY, str(damaged))
        if description:
            writer.set_custom_data(DESCRIPTION_KEY, description)
        return writer.message_count


def recover(damaged: str | Path, output: str | Path, description: str | None = None) -> int:
    """Write what the interrupted bag `damaged` holds into the new bag `output`; returns the
    number of messages rescued. custom_data (machine name, description) is written at close
    and so is lost (give the description again here); the machine YAML topic is kept."""
    damaged, output = Path(damaged), Path(output)
    source = storage_file(damaged)
    if source.suffix == ".mcap":
        return _copy(_mcap_salvage(source), _mcap_messages(source), damaged, output, description)
    # read-write on purpose: sqlite rolls back a half-written transaction (hot journal) on open
    connection = sqlite3.connect(source)
    try:
        return _copy(_sqlite_salvage(connection), _sqlite_messages(connection), damaged, output, description)
    finally:
        connection.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m recording.recover", description="Rescue an interrupted recording into a new, finished bag.")
    parser.add_argument("damaged", help="bag directory left by an interrupted recording")
    parser.add_argument("output", help="new bag directory to write (must not exist)")
    args = parser.parse_args(argv)
    try:
        count = recover(args.damaged, args.output)
    except (OSError, ValueError, LookupError, sqlite3.Error) as error:
        print(f"recover: {error}", file=sys.stderr)
        return 1
    print(f"recovered {count} messages into {args.output}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
