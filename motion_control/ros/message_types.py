"""Message classes by type name, as the graph reports them ('pkg/msg/Name')."""
import importlib


def message_class(msgtype: str):
    """The generated Python class of 'pkg/msg/Name'; ImportError or AttributeError if absent."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)
