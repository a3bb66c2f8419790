"""The simulated machine: true physics of every motor and axis, and one simulated closed-loop
driver (FOC current loops, Kalman observer, setpoint interpolation, position PID, state
machine) per actuator, stepped together in jitted chunks. See simulator.MachineSimulator."""
from motor_driver_bridge.simulation.firmware import DriverSettings
from motor_driver_bridge.simulation.simulator import MachineSimulator, SimulationOptions, Telemetry, Truth

__all__ = ["DriverSettings", "MachineSimulator", "SimulationOptions", "Telemetry", "Truth"]
