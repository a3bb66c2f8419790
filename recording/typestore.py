"""rosbags typestores: ROS 2 Jazzy's standard types plus ours, parsed from the .msg texts.

rosbags needs every message type spelled out to serialise, hash (RIHS01) and write the
message definitions into a bag. Ours come from the installed share directory of
motion_control_msgs (or the source tree's msg_defs/msg when the package is not installed).
"""
from __future__ import annotations

import contextlib
import functools
import os
import sys
from pathlib import Path
from typing import Mapping

from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

PACKAGE = "motion_control_msgs"
_SOURCE_MSG_DIR = Path(__file__).resolve().parent.parent / "msg_defs" / "msg"


def msg_dirs(package: str) -> list[Path]:
    """Directories that hold `package`'s .msg files: installed share dirs first."""
    prefixes = [sys.prefix, *os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)]
    candidates = [Path(prefix) / "share" / package / "msg" for prefix in prefixes if prefix]
    if package == PACKAGE:
        candidates.append(_SOURCE_MSG_DIR)
    unique = dict.fromkeys(path.resolve() for path in candidates if path.is_dir())
    return list(unique)


def package_types(package: str) -> dict:
    """Every message type of `package`, as rosbags parse trees, from its .msg files."""
    dirs = msg_dirs(package)
    if not dirs:
        raise LookupError(f"no .msg files found for package {package!r}")
    types: dict = {}
    for path in sorted(dirs[0].glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{package}/msg/{path.stem}"))
    return types


def new_typestore() -> Typestore:
    """A fresh Jazzy typestore with motion_control_msgs registered."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(package_types(PACKAGE))
    return store


@functools.lru_cache(maxsize=1)
def default_typestore() -> Typestore:
    """One shared typestore for writers (types only ever get added to it)."""
    return new_typestore()


def ensure_type(store: Typestore, msgtype: str) -> None:
    """Make `msgtype` ('pkg/msg/Name') known to `store`, loading its package's .msg files if needed.

    Raises LookupError when the type cannot be found.
    """
    if msgtype in store.fielddefs:
        return
    package = msgtype.split("/", 1)[0]
    store.register({k: v for k, v in package_types(package).items() if k not in store.fielddefs})
    if msgtype not in store.fielddefs:
        raise LookupError(f"message type {msgtype!r} not found in package {package!r}")


def typestore_for_definitions(definitions: Mapping[str, MessageDefinition]) -> Typestore:
    """A typestore that decodes a bag by the definitions stored in it ({msgtype: definition}).

    A bag is self-describing: a recording made before a .msg file changed still decodes with
    the definitions it was written with. Standard Jazzy types keep the store's own definition.
    A type with no definition in the bag falls back to the installed .msg files; one found in
    neither stays unknown, and only deserialising its messages fails.
    """
    store = get_typestore(Stores.ROS2_JAZZY)
    for msgtype, definition in definitions.items():
        if msgtype in store.fielddefs:
            continue
        if definition.format == MessageDefinitionFormat.MSG:
            parsed = get_types_from_msg(definition.data, msgtype)
        elif definition.format == MessageDefinitionFormat.IDL:
            parsed = get_types_from_idl(definition.data)
        else:
            with contextlib.suppress(LookupError):
                ensure_type(store, msgtype)
            continue
        store.register({k: v for k, v in parsed.items() if k not in store.fielddefs})
    return store
