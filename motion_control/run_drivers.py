"""The drivers of a run: the simulated machine (--driver sim, the default) or hardware on serial
ports (--driver serial --port a=/dev/ttyACM0,b=/dev/ttyACM1,...). The graph names one
driver_bridge per motor and the sim_machine; this sets their modes and ports, and leaves the
sim_machine out when the drivers are real."""
from __future__ import annotations

from motion_control.graph import BRIDGE_NODE as BRIDGE
from motion_control.graph import NodeSpec

SIM_MACHINE = "sim_machine"
DRIVERS = ("sim", "serial")


def parse_ports(text: str) -> dict[str, str]:
    """'a=/dev/ttyACM0,b=/dev/ttyACM1' -> {'a': '/dev/ttyACM0', 'b': '/dev/ttyACM1'}."""
    ports = {}
    for entry in filter(None, (part.strip() for part in (text or "").split(","))):
        motor, sep, port = entry.partition("=")
        if not sep or not motor.strip() or not port.strip():
            raise ValueError(f"--port: {entry!r} is not motor=port")
        if motor.strip() in ports:
            raise ValueError(f"--port: motor {motor.strip()!r} given twice")
        ports[motor.strip()] = port.strip()
    return ports


def wire_drivers(specs: list[NodeSpec], driver: str, ports: dict[str, str], sim_dir: str) -> list[NodeSpec]:
    """The specs with the bridges set up for `driver`; ValueError says what does not fit."""
    bridges = [spec for spec in specs if spec.executable == BRIDGE]
    motors = [spec.parameters.get("motor", "") for spec in bridges]
    if driver == "sim":
        if ports:
            raise ValueError("--port goes with --driver serial")
        if bridges and not any(spec.executable == SIM_MACHINE for spec in specs):
            raise ValueError("the graph has driver bridges but no sim_machine: use --driver serial")
        for spec in specs:
            if spec.executable == SIM_MACHINE:
                spec.parameters.update(port_dir=sim_dir)
            elif spec.executable == BRIDGE:
                spec.parameters.update(mode="sim", sim_port_dir=sim_dir)
        return specs
    if driver != "serial":
        raise ValueError(f"--driver must be one of {', '.join(DRIVERS)}, got {driver!r}")
    missing = [motor for motor in motors if motor not in ports]
    unknown = [motor for motor in ports if motor not in motors]
    if missing or unknown:
        raise ValueError(f"--port must name a port for each motor ({', '.join(motors)})"
                         + (f"; missing {', '.join(missing)}" if missing else "")
                         + (f"; no bridge for {', '.join(unknown)}" if unknown else ""))
    for spec in bridges:
        spec.parameters.update(mode="serial", port=ports[spec.parameters["motor"]])
    return [spec for spec in specs if spec.executable != SIM_MACHINE]


def bridge_names(specs: list[NodeSpec]) -> set[str]:
    return {spec.name for spec in specs if spec.executable == BRIDGE}
