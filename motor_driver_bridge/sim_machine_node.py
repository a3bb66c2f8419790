"""sim_machine: the simulated machine, its drivers on pseudo-terminals, for the driver bridges.

One MachineSimulator for the whole machine (a CoreXY couples its motors) in real time, one pty
per driver speaking the serial protocol exactly as the hardware does. The ptys are published in
`port_dir`: a symlink ttyMC_<motor> to each (for a bridge in serial mode, or a person) and
ports.yaml (what a bridge in sim mode reads), and logged. Publishes /diagnostics.
"""
from __future__ import annotations

import gc

from rclpy.node import Node

from machine_models.config import load_machine, machine_problem
from motion_control.ros.diagnostics import OK, WARN, DiagnosticsPublisher
from motion_control.ros.parameters import ParamSpec, above, at_least, declare, non_empty
from motion_control.ros.spin import run
from motor_driver_bridge.protocol import State
from motor_driver_bridge.sim_firmware import SETPOINT_CAPACITY
from motor_driver_bridge.sim_machine import DEFAULT_COMPILE_CACHE, SimMachine, enable_compile_cache
from motor_driver_bridge.sim_ports import DEFAULT_PORT_DIR, clear_port_dir

LAG_WARNING_US = 50_000   # the physics this far behind the driver clock: real time is not kept

SPECS = [
    ParamSpec("machine", "corexy_printer", "machine name (config/machines) or machine YAML path", read_only=True),
    ParamSpec("port_dir", DEFAULT_PORT_DIR, "directory for the ttyMC_<motor> symlinks and ports.yaml",
              non_empty, read_only=True),
    ParamSpec("seed", 0, "seed of the sensor noise and encoder errors", at_least(0), read_only=True),
    ParamSpec("setpoint_capacity", SETPOINT_CAPACITY, "setpoint buffer of each driver, samples",
              at_least(64), read_only=True),
    ParamSpec("start_when_enabled", "all", "the machine keeps still until these drivers are enabled "
              "('all', '' = at once, or motor names separated by commas): it has no end stops, and an "
              "unpowered Z bed would fall", read_only=True),
    ParamSpec("compile_cache_dir", DEFAULT_COMPILE_CACHE, "JAX compilation cache ('' = none)", read_only=True),
    ParamSpec("diagnostics_period_s", 1.0, "diagnostics period, s", above(0.0)),
]


def held_drivers(text: str, machine) -> tuple[str, ...]:
    if text.strip() == "all":
        return tuple(machine.actuator_names)
    return tuple(name.strip() for name in text.split(",") if name.strip())


def _check(values: dict) -> str | None:
    problem = machine_problem(values["machine"])
    if problem:
        return problem
    machine = load_machine(values["machine"])
    unknown = [m for m in held_drivers(values["start_when_enabled"], machine) if m not in machine.actuator_names]
    if unknown:
        return f"start_when_enabled: no driver {', '.join(unknown)} ({', '.join(machine.actuator_names)})"
    return None


class SimMachineNode(Node):
    def __init__(self):
        super().__init__("sim_machine")
        self.values = declare(self, SPECS, extra_check=_check)
        if self.values["compile_cache_dir"]:
            enable_compile_cache(self.values["compile_cache_dir"])
        machine = load_machine(self.values["machine"])
        self.rig = SimMachine(machine, seed=self.values["seed"], capacity=self.values["setpoint_capacity"],
                              hold_until_enabled=held_drivers(self.values["start_when_enabled"], machine))
        self.rig.warm_up()
        gc.freeze()   # the compiled loops live as long as the process: no full collection walks them again
        ports = self.rig.open_ports(self.values["port_dir"])
        self.rig.start()
        for motor, path in ports.items():
            self.get_logger().info(f"driver {motor}: {path} ({self.values['port_dir']}/ttyMC_{motor})")
        self.diagnostics = DiagnosticsPublisher(self, hardware_id=self.rig.machine.name)
        self.create_timer(self.values["diagnostics_period_s"], self._publish_diagnostics)

    def _publish_diagnostics(self) -> None:
        with self.rig.lock:
            stats = self.rig.stats
            values = {"sim_time_s": self.rig.sim.time_us * 1e-6, "chunks": stats.chunks,
                      "busy_fraction": stats.busy_s / max(self.rig.sim.time_us * 1e-6, 1e-9),
                      "lag_ms": stats.lag_us / 1e3, "max_lag_ms": stats.max_lag_us / 1e3, "max_advance_ms": stats.max_advance_s * 1e3,
                      "dropped_bytes": stats.dropped_bytes}
            for driver in self.rig.drivers:
                values[f"{driver.name}.state"] = State(driver.state).name
                values[f"{driver.name}.faults"] = int(driver.faults)
                values[f"{driver.name}.bad_frames"] = driver.endpoint.rejected
                values[f"{driver.name}.port"] = self.rig.ports[driver.name].path
        late = stats.lag_us > LAG_WARNING_US
        self.diagnostics.publish(WARN if late else OK, "behind real time" if late else "running", values)

    def close(self) -> None:
        self.rig.close()
        clear_port_dir(self.values["port_dir"])


def main(args=None) -> int:
    return run(SimMachineNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
