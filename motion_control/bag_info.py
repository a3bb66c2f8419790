"""`motion-control bag-info DIR`: what a recording holds, like `ros2 bag info`: storage, duration,
start and end, messages per topic with types, and the machine it was recorded for."""
from __future__ import annotations

import argparse
import json
import sys
import time

from rosbags.rosbag2 import ReaderError

from recording.reader import BagInfo, BagReader, NotABagError


def _size(size_bytes: int) -> str:
    if size_bytes < 1024:
        return f"{size_bytes} B"
    size = float(size_bytes)
    for unit in ("KiB", "MiB", "GiB"):
        size /= 1024
        if size < 1024:
            break
    return f"{size:.1f} {unit}"


def _when(ns: int | None) -> str:
    if ns is None:
        return "-"
    seconds = ns / 1e9
    local = time.strftime("%b %d %Y %H:%M:%S", time.localtime(seconds))
    return f"{local}.{ns % 10**9 // 10**6:03d} ({seconds:.9f})"


def format_info(info: BagInfo) -> str:
    """The human-readable report, in ros2 bag info's layout."""
    machine = info.machine_name or "none stored"
    if info.machine_source:
        machine += f" (from {info.machine_source})"
    lines = [
        f"Files:             {', '.join(info.files)}",
        f"Bag size:          {_size(info.size_bytes)}",
        f"Storage id:        {info.storage}",
        f"Duration:          {info.duration_ns / 1e9:.9f}s",
        f"Start:             {_when(info.start_ns)}",
        f"End:               {_when(info.end_ns)}",
        f"Messages:          {info.message_count}",
        f"Machine:           {machine}",
        f"Description:       {info.description or '-'}",
    ]
    width = max((len(topic.name) for topic in info.topics), default=0)
    for index, topic in enumerate(info.topics):
        label = "Topic information: " if index == 0 else " " * 19
        latched = " | latched" if topic.latched else ""
        lines.append(f"{label}Topic: {topic.name:<{width}} | Type: {topic.msgtype} | "
                     f"Count: {topic.count}{latched}")
    if not info.topics:
        lines.append("Topic information: none")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="motion-control bag-info",
                                     description="Describe a recording, like ros2 bag info.")
    parser.add_argument("bag", help="bag directory")
    parser.add_argument("--json", action="store_true", help="print the information as JSON")
    args = parser.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        with BagReader(args.bag) as reader:
            info = reader.info()
    except (NotABagError, ReaderError, OSError) as error:
        print(f"bag-info: {error}", file=sys.stderr)
        return 1
    print(json.dumps(info.as_dict(), indent=2) if args.json else format_info(info))
    return 0


if __name__ == "__main__":
    sys.exit(main())
