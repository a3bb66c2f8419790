"""The fits of one characterisation recording: read the routine, the machine and the telemetry
back from the bag, run the fit the routine calls for, and return the results (plain values,
for JSON) with the series a figure needs.

Results name the fitted values, the nominal ones the planner used so far and, for a simulated
run, the simulator's true ones, each fit with its RMS current residual (A).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from machine_models.config import MachineConfig, machine_from_yaml
from machine_models.envelope import no_load_speed
from machine_models.inverse_model import plant_from_machine
from model_fitting.characterisation import motor_index, one_motor
from model_fitting.kinematic_fit import axis_motion, fit_axis_friction, moved_motors, predicted_currents, with_friction
from model_fitting.motor_fit import (current_derivative, fit_ke, fit_kt_kd, ke_current_residual,
                                     position_acceleration, predicted_acceleration, with_mechanics)
from model_fitting.recording_io import read_routine, read_setpoint_stream
from model_fitting.rl_fit import fit_rl
from model_fitting.telemetry import (MotorSeries, aligned_current, common_time_base, motion_states,
                                     on_time_base, read_motor_states, stream_due_time)
from recording.reader import BagReader

LOW_SPEED_FRACTION = 0.3   # ke of the winding: below 30% of the no-load speed the lag is small
MOTOR_KEYS = ("kt_nm_per_a", "kd_nm_s_per_rad", "coulomb_friction_nm", "ke_v_s_per_rad")


@dataclass
class Outcome:
    results: dict
    series: dict = field(default_factory=dict)   # arrays for the figure


@dataclass
class Recording:
    machine: MachineConfig
    record: dict
    series: dict[str, MotorSeries]
    stream: tuple | None          # recording_io.read_setpoint_stream


def read_recording(path) -> Recording:
    with BagReader(path) as reader:
        record = read_routine(reader)
        text = reader.machine_yaml()
        if text is None:
            raise ValueError(f"{path}: the recording holds no machine configuration")
        machine = machine_from_yaml(text, source=f"{path} (stored)")
        return Recording(machine, record, read_motor_states(reader), read_setpoint_stream(reader))


def fit_recording(path, motor_fits: dict[str, dict] | None = None, rl_fits: dict[str, dict] | None = None) -> Outcome:
    """motor_fits: {motor: results of a motor test} to use in a chirp's plant; rl_fits: {motor:
    results of an R/L measurement} for the R and L of a motor test's ke fit."""
    recording = read_recording(path)
    machine, record, series = recording.machine, recording.record, recording.series
    kind = record.get("kind")
    if kind == "motor":
        return fit_motor_record(machine, record, series, (rl_fits or {}).get(record["motor"]))
    if kind == "chirp":
        return fit_chirp_record(machine, record, series, motor_fits or {}, recording.stream)
    if kind == "rl":
        return fit_rl_record(machine, record, series)
    raise ValueError(f"{path}: unknown routine kind {kind!r}")


def _motor_values(motors, index: int) -> dict:
    return {key: float(getattr(motors, key)[index]) for key in MOTOR_KEYS + ("resistance_ohm", "inductance_h")}


def _reference(record: dict, nominal: dict, true: dict) -> dict:
    """nominal, and true when the recording is of the simulator."""
    return {"nominal": nominal, **({"true": true} if record.get("simulated") else {})}


def _series_of(series: dict[str, MotorSeries], motor: str) -> MotorSeries:
    if motor not in series or not len(series[motor]):
        raise ValueError(f"the recording holds no telemetry of motor {motor}")
    return series[motor]


def fit_motor_record(machine: MachineConfig, record: dict, series: dict[str, MotorSeries], rl: dict | None) -> Outcome:
    motor = record["motor"]
    index = motor_index(machine, motor)
    data = _series_of(series, motor)
    nominal = one_motor(machine.motors, index)
    inertia = float(record["parameters"]["total_inertia_kg_m2"])
    speed = np.asarray(data.obsv_velocity, dtype=float)
    acceleration, kernel = position_acceleration(data.obsv_position, data.timestamp_us)
    current = aligned_current(data.cur_q, data.timestamp_us)
    mechanics = fit_kt_kd(nominal, inertia, current, speed, acceleration, kernel=kernel)
    resistance = rl["fitted"]["resistance_ohm"] if rl else nominal.resistance_ohm
    inductance = rl["fitted"]["inductance_h"] if rl else nominal.inductance_h
    fitted_motor = with_mechanics(nominal, mechanics.kt_nm_per_a, mechanics.kd_nm_s_per_rad,
                                  mechanics.coulomb_friction_nm, inertia)
    ke_args = (fitted_motor, resistance, inductance, data.time_s, data.vcc_d, data.vcc_q, data.cur_q, speed)
    ke = fit_ke(*ke_args)
    low_speed = LOW_SPEED_FRACTION * no_load_speed(nominal)
    ke_low = fit_ke(*ke_args, max_speed_rad_s=low_speed)
    fitted = {"kt_nm_per_a": mechanics.kt_nm_per_a, "kd_nm_s_per_rad": mechanics.kd_nm_s_per_rad,
              "coulomb_friction_nm": mechanics.coulomb_friction_nm, "ke_v_s_per_rad": ke.ke_v_s_per_rad,
              "ke_low_speed_v_s_per_rad": ke_low.ke_v_s_per_rad}
    results = {"kind": "motor", "motor": motor, "machine": machine.name, "fitted": fitted,
               **_reference(record, _motor_values(machine.motors, index), _motor_values(machine.true_motors, index)),
               "errors": {"kt_kd_rms_current_residual_a": mechanics.rms_current_residual_a,
                          "ke_rms_current_residual_a": ke.rms_current_residual_a,
                          "ke_low_speed_rms_current_residual_a": ke_low.rms_current_residual_a},
               "used": {"total_inertia_kg_m2": inertia, "resistance_ohm": resistance, "inductance_h": inductance,
                        "resistance_from": "R/L fit" if rl else "nominal"},
               "samples": mechanics.samples, "parameters": record["parameters"]}
    nominal_bench = nominal._replace(rotor_inertia_kg_m2=inertia)
    winding = fitted_motor._replace(resistance_ohm=resistance, inductance_h=inductance)
    unexplained = ke_current_residual(winding._replace(ke_v_s_per_rad=ke.ke_v_s_per_rad), data.vcc_q, data.cur_q,
                                      current_derivative(data.time_s, data.cur_q), speed)
    return Outcome(results, {"time_s": data.time_s - data.time_s[0], "speed": speed, "acceleration": acceleration,
                             "current": data.cur_q, "voltage": data.vcc_q,
                             "voltage_model": data.vcc_q - unexplained * resistance,
                             "acceleration_fitted": smoothed(predicted_acceleration(fitted_motor, current, speed), kernel),
                             "acceleration_nominal": smoothed(predicted_acceleration(nominal_bench, current, speed), kernel)})


def smoothed(values, kernel) -> np.ndarray:
    return np.convolve(values, kernel, mode="same")


def apply_motor_fits(plant, machine: MachineConfig, motor_fits: dict[str, dict]):
    """The plant with each fitted motor's kt, kd, Coulomb friction and ke."""
    motors = {key: np.array(getattr(plant.motors, key), dtype=float) for key in MOTOR_KEYS}
    for motor, fit in motor_fits.items():
        index = motor_index(machine, motor)
        for key in MOTOR_KEYS:
            motors[key][index] = fit["fitted"][key]
    return plant._replace(motors=plant.motors._replace(**motors))


def aligned_times(series: dict[str, MotorSeries], recorded, stream) -> dict[str, np.ndarray]:
    """Each recorded motor's sample times on one base: stream time (s from the stream's sample 0)
    when the recording holds the stream, else host time."""
    if stream is None:
        return {name: series[name].host_time_s for name in recorded}
    start_s, interval_s, names, positions = stream
    times = {}
    for name in recorded:
        data = series[name]
        guess = start_s - float(data.host_time_s[0] - data.time_s[0])
        column = positions[:, names.index(name)]
        moved = np.ptp(column) > 0.0
        due = stream_due_time(data, interval_s, column, guess) if moved else guess
        times[name] = data.time_s - due
    return times


def _aligned_motion(machine: MachineConfig, series: dict[str, MotorSeries], needed, stream):
    """(time base, speeds, accelerations, currents), each (n, n_actuators). Motors the chirp
    does not move may be missing: they held still (zeros; their currents are not fitted)."""
    recorded = [name for name in machine.actuator_names if name in series and len(series[name])]
    for name in needed:
        _series_of(series, name)
    times = aligned_times(series, recorded, stream)
    base = common_time_base(times, recorded)
    columns = {"speed": [], "acceleration": [], "current": []}
    for name in machine.actuator_names:
        if name not in recorded:
            for values in columns.values():
                values.append(np.zeros(len(base)))
            continue
        data = series[name]
        speed, acceleration = motion_states(data, "position")
        current = aligned_current(data.cur_q, data.timestamp_us)
        for key, values in (("speed", speed), ("acceleration", acceleration), ("current", current)):
            columns[key].append(on_time_base(values, times[name], base))
    return base, *(np.stack(columns[key], axis=1) for key in ("speed", "acceleration", "current"))


def fit_chirp_record(machine: MachineConfig, record: dict, series: dict[str, MotorSeries],
                     motor_fits: dict[str, dict], stream=None) -> Outcome:
    axis = record["parameters"]["axis"]
    index = machine.axis_names.index(axis)
    needed = [machine.actuator_names[k] for k in moved_motors(machine.kinematic_params, [index])]
    base, speed, acceleration, current = _aligned_motion(machine, series, needed, stream)
    plant = apply_motor_fits(plant_from_machine(machine), machine, motor_fits)
    fit = fit_axis_friction(plant, list(machine.axis_names), [axis], list(machine.actuator_names),
                            speed, acceleration, current)

    def values(axes):
        return {"coulomb_friction_n": float(axes.coulomb_friction_n[index]),
                "viscous_friction_n_s_per_m": float(axes.viscous_friction_n_s_per_m[index])}

    results = {"kind": "chirp", "axis": axis, "machine": machine.name,
               "fitted": {"coulomb_friction_n": fit.coulomb_friction_n[0],
                          "viscous_friction_n_s_per_m": fit.viscous_friction_n_s_per_m[0]},
               **_reference(record, values(machine.axes), values(machine.true_axes)),
               "errors": {"rms_current_residual_a": fit.rms_current_residual_a,
                          "rms_current_residual_start_a": fit.rms_current_residual_start_a},
               "motors_fitted": list(fit.motors), "motor_fits_used": sorted(motor_fits),
               "samples": fit.samples, "parameters": record["parameters"]}
    velocity, accel = axis_motion(plant, speed, acceleration)
    fitted_plant = with_friction(plant, [index], [fit.coulomb_friction_n[0], fit.viscous_friction_n_s_per_m[0]])
    return Outcome(results, {"time_s": base - base[0], "current": current, "motors": list(fit.motors),
                             "names": list(machine.actuator_names), "axis_velocity": velocity[:, index],
                             "current_fitted": predicted_currents(fitted_plant, velocity, accel),
                             "current_start": predicted_currents(plant, velocity, accel)})


def _winding(motors, index: int) -> dict:
    return {"resistance_ohm": float(motors.resistance_ohm[index]), "inductance_h": float(motors.inductance_h[index])}


def fit_rl_record(machine: MachineConfig, record: dict, series: dict[str, MotorSeries]) -> Outcome:
    motor = record["motor"]
    index = motor_index(machine, motor)
    data = _series_of(series, motor)
    nominal = one_motor(machine.motors, index)
    fit = fit_rl(data.time_s, data.vcc_d, data.cur_d, data.vcc_q, data.cur_q, nominal.resistance_ohm,
                 nominal.inductance_h)
    driver = record.get("driver_result") or {}
    agreement = {}
    if driver.get("ok"):
        agreement = {"resistance_relative": fit.resistance_ohm / driver["resistance_ohm"] - 1.0,
                     "inductance_relative": fit.inductance_h / driver["inductance_h"] - 1.0}
    results = {"kind": "rl", "motor": motor, "machine": machine.name,
               "fitted": {"resistance_ohm": fit.resistance_ohm, "inductance_h": fit.inductance_h},
               **_reference(record, _winding(machine.motors, index), _winding(machine.true_motors, index)),
               "driver": driver, "host_vs_driver": agreement,
               "errors": {"rms_current_residual_a": fit.rms_current_residual_a},
               "channel": fit.channel, "voltage_lag_samples": fit.voltage_lag_samples, "samples": fit.samples,
               "parameters": record["parameters"]}
    voltage = data.vcc_d if fit.channel == "d" else data.vcc_q
    measured = data.cur_d if fit.channel == "d" else data.cur_q
    return Outcome(results, {"time_s": data.time_s - data.time_s[0], "voltage": voltage, "current": measured,
                             "resistance_ohm": fit.resistance_ohm, "inductance_h": fit.inductance_h,
                             "lag": fit.voltage_lag_samples})
