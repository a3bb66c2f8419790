"""Where the simulated machine's drivers are: its port directory.

sim_machine makes one pty per driver, a friendly symlink `<port_dir>/ttyMC_<motor>` to each, and
last `<port_dir>/ports.yaml` with its pid and every pty path. A bridge in sim mode opens the pty
that file names for its motor, and only while that pid lives: a symlink left behind by a
machine that died could by now point at someone else's terminal.
"""
from __future__ import annotations

import os

import yaml

PORTS_FILE = "ports.yaml"
LINK_PREFIX = "ttyMC_"
DEFAULT_PORT_DIR = "/tmp/motion_control_sim"


def link_path(port_dir: str, motor: str) -> str:
    return os.path.join(port_dir, f"{LINK_PREFIX}{motor}")


def clear_port_dir(port_dir: str) -> None:
    """Remove a previous machine's ports file and symlinks (the directory stays)."""
    os.makedirs(port_dir, exist_ok=True)
    for name in os.listdir(port_dir):
        if name == PORTS_FILE or name.startswith(LINK_PREFIX):
            os.remove(os.path.join(port_dir, name))


def publish_ports(port_dir: str, ports: dict[str, str], machine: str) -> str:
    """Symlinks, then the ports file (atomically, so a reader never sees half of it)."""
    for motor, path in ports.items():
        os.symlink(path, link_path(port_dir, motor))
    target = os.path.join(port_dir, PORTS_FILE)
    document = {"pid": os.getpid(), "machine": machine, "ports": dict(ports),
                "links": {motor: link_path(port_dir, motor) for motor in ports}}
    temporary = f"{target}.{os.getpid()}.tmp"
    with open(temporary, "w", encoding="utf-8") as stream:
        yaml.safe_dump(document, stream, sort_keys=False)
    os.replace(temporary, target)
    return target


def sim_port(port_dir: str, motor: str) -> str | None:
    """The pty of motor's simulated driver, None while no live sim_machine offers one."""
    try:
        with open(os.path.join(port_dir, PORTS_FILE), encoding="utf-8") as stream:
            document = yaml.safe_load(stream) or {}
    except (OSError, yaml.YAMLError):
        return None
    if not _alive(document.get("pid")):
        return None
    return (document.get("ports") or {}).get(motor)


def _alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
