"""The jitted heart of the simulator: a chunk of position ticks, each with its current ticks.

    run_chunk(state, constants, config, inputs, noise) -> (state, rows)

is a pure function: a loop over up to chunk_ticks position ticks (the trip count is traced, so
advancing by any number of ticks reuses one compilation), each with its current ticks unrolled;
every motor is a lane of the same arrays. On the CPU the cost is the number of kernels
and operations per current tick, not their width, so the inner tick avoids library sin/cos: the
encoder error and the rotor's turn over the tick are taken exactly once per position tick, and
followed within it by a Taylor series and small-angle rotations (encoder.py, phasor.py); and
values with many consumers go through `materialised`, since XLA's CPU fusion otherwise
recomputes them in each (the tick's arithmetic was three times what it needs).
"""
from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from motor_driver_bridge.protocol import TELEMETRY_DTYPE, Fault, State
from motor_driver_bridge.simulation import encoder as enc
from motor_driver_bridge.simulation import firmware as fw
from motor_driver_bridge.simulation import packing
from motor_driver_bridge.simulation import plant as pl
from motor_driver_bridge.simulation.phasor import rotate, small_angle_cos_sin

# Columns of the telemetry rows: protocol.TELEMETRY_DTYPE's fields, timestamp_us apart (the
# host side knows the tick clock exactly).
TELEMETRY_FIELDS = TELEMETRY_DTYPE.names[1:]
# Per-motor truth columns at the same instants (axis columns follow: position, velocity);
# current_q_mean is the q current averaged over the tick that starts there: the one that made torque.
TRUTH_FIELDS = ("actuator_angle", "actuator_speed", "current_d", "current_q", "current_q_mean")


class SimState(NamedTuple):
    plant: pl.PlantState
    energy: pl.EnergyLedger
    firmware: fw.FirmwareState


class LoopConstants(NamedTuple):
    plant: pl.PlantConstants
    encoder: enc.EncoderModel
    supply_v: jnp.ndarray        # (n,) true supply, what vcc_rails measures
    period_s: jnp.ndarray        # position tick
    identity: jnp.ndarray        # (n, n): see materialised


class Statics(NamedTuple):
    """Shapes and switches fixed at compile time."""
    chunk_ticks: int
    sub_ticks: int
    with_detent: bool
    energy_ledger: bool     # account the energy every current tick (a quarter of its cost)


class SubCarry(NamedTuple):
    plant: pl.PlantState
    energy: pl.EnergyLedger
    integral_d: jnp.ndarray
    integral_q: jnp.ndarray
    voltage_d: jnp.ndarray
    voltage_q: jnp.ndarray
    peak_current2: jnp.ndarray  # largest measured |i|^2 of the position tick so far, A^2
    sum_q: jnp.ndarray          # sum of the current ticks' mean q currents, A (the tick's torque)
    sum_measured_q: jnp.ndarray  # sum of the firmware's q readings of the tick, A (telemetry cur_q_avg)


class TickStart(NamedTuple):
    """What the inner ticks take from the position tick's start."""
    theta: jnp.ndarray
    speed: jnp.ndarray
    taylor: tuple              # the encoder error's Taylor coefficients (encoder.error_taylor)
    turn_cos: jnp.ndarray
    turn_sin: jnp.ndarray


def commutation_error(constants: LoopConstants, start: TickStart, theta):
    """(encoder count, cos and sin of the firmware's electrical-angle error) at angle theta."""
    error = enc.calibration_error_near(constants.encoder, start.taylor, start.theta, theta)
    count = enc.unwrapped_count(constants.encoder, theta, error)
    electrical = constants.plant.motors.pole_pairs * (count * constants.encoder.count_rad - theta)
    cos, sin = small_angle_cos_sin(electrical)
    return count, cos, sin


def materialised(identity, *rows):
    """rows, computed once: XLA's CPU fusion copies a cheap expression into every consumer,
    and the commutation error has a dozen; a product with an identity held in the arguments
    (so it cannot be folded away) makes them read one result."""
    stacked = jnp.stack(rows) @ identity
    return tuple(stacked[k] for k in range(len(rows)))


def current_tick(constants: LoopConstants, config: fw.FirmwareConfig, plan: fw.TickPlan, start: TickStart,
                 statics: Statics, carry: SubCarry, noise) -> SubCarry:
    plant_c = constants.plant
    state = carry.plant
    _, err_cos, err_sin = commutation_error(constants, start, state.angle)
    measured_d, measured_q = fw.measure_current(state.current_d, state.current_q, err_cos, err_sin,
                                                noise[:, 0], noise[:, 1])
    err_cos, err_sin, measured_d, measured_q = materialised(constants.identity, err_cos, err_sin, measured_d, measured_q)
    peak = jnp.maximum(carry.peak_current2, measured_d * measured_d + measured_q * measured_q)
    bridges_on = plan.bridges_on
    voltage_d, voltage_q, integral_d, integral_q = fw.current_loop(
        config, plan, measured_d, measured_q, carry.integral_d, carry.integral_q, constants.supply_v,
        bridges_on, plant_c.dt)
    true_d, true_q = rotate(voltage_d, voltage_q, err_cos, err_sin)
    late_cos, late_sin = small_angle_cos_sin(plant_c.motors.pole_pairs * (state.speed - start.speed) * plant_c.dt)
    turn_cos = start.turn_cos * late_cos - start.turn_sin * late_sin
    turn_sin = start.turn_sin * late_cos + start.turn_cos * late_sin
    voltage_d, voltage_q, integral_d, integral_q, true_d, true_q, turn_cos, turn_sin = materialised(
        constants.identity, voltage_d, voltage_q, integral_d, integral_q, true_d, true_q, turn_cos, turn_sin)
    winding = pl.electrical_step(plant_c, state.current_d, state.current_q, true_d, true_q, state.speed,
                                 turn_cos, turn_sin, bridges_on)
    kept = len(winding) if statics.energy_ledger else 3     # the energies are dead without the ledger
    winding = pl.WindingStep(*materialised(constants.identity, *winding[:kept]), *winding[kept:])
    torque = (plant_c.motors.kt_nm_per_a * winding.mean_q
              + pl.brake_torque(state.angle, state.speed, plan.brake_on, plan.brake_angle))
    position, velocity, angle, speed, rotor_loss, axis_loss = pl.mechanical_step(plant_c, state, torque,
                                                                                 statics.with_detent)
    energy = carry.energy
    if statics.energy_ledger:
        energy = pl.EnergyLedger(energy.supplied + winding.supplied, energy.copper + winding.copper,
                                 energy.rotor_friction + rotor_loss, energy.axis_friction + axis_loss)
    return SubCarry(pl.PlantState(position, velocity, angle, speed, winding.current_d, winding.current_q), energy,
                    integral_d, integral_q, voltage_d, voltage_q, peak, carry.sum_q + winding.mean_q,
                    carry.sum_measured_q + measured_q)


def settle(firmware: fw.FirmwareState, config: fw.FirmwareConfig, sub: SubCarry) -> fw.FirmwareState:
    """Fold the current ticks' outcome into the firmware state: a measured current beyond
    over_current_a while the bridges drove disables the driver and latches OVER_CURRENT (at
    the end of the tick: within 1 ms, the bridge's own limit holds the current meanwhile);
    the PI integrators and last voltages carry on."""
    tripped = ((config.over_current_a > 0.0) & (sub.peak_current2 > config.over_current_a ** 2)
               & (firmware.mode != State.DISABLED))
    return firmware._replace(
        mode=jnp.where(tripped, State.DISABLED, firmware.mode),
        faults=firmware.faults | jnp.where(tripped, Fault.OVER_CURRENT, 0),
        integral_d=sub.integral_d, integral_q=sub.integral_q, voltage_d=sub.voltage_d, voltage_q=sub.voltage_q)


def position_tick(constants: LoopConstants, config: fw.FirmwareConfig, window: fw.StreamWindow, contact,
                  statics: Statics, tick, state: SimState, noise):
    """One position tick and its current ticks; returns (state, telemetry row, truth row).

    The current ticks are unrolled: on the CPU backend a loop nested in the tick loop costs
    some 30 us per pass on top of its body, more than all ten current ticks."""
    plant_c = constants.plant
    plant = pl.synchronised(plant_c, state.plant)
    theta, speed = plant.angle, plant.speed
    turn = plant_c.motors.pole_pairs * speed * plant_c.dt
    start = TickStart(theta, speed, enc.error_taylor(constants.encoder, theta), jnp.cos(turn), jnp.sin(turn))
    count, err_cos, err_sin = commutation_error(constants, start, theta)
    measured_d, measured_q = fw.measure_current(plant.current_d, plant.current_q, err_cos, err_sin,
                                                noise[0, :, 0], noise[0, :, 1])
    firmware, plan = fw.position_tick(state.firmware, config, window, tick, count * constants.encoder.count_rad,
                                      constants.supply_v, contact & (tick == 0), constants.period_s)
    sub = SubCarry(plant, state.energy, firmware.integral_d, firmware.integral_q, firmware.voltage_d,
                   firmware.voltage_q, jnp.zeros_like(theta), jnp.zeros_like(theta), jnp.zeros_like(theta))
    for k in range(statics.sub_ticks):
        sub = current_tick(constants, config, plan, start, statics, sub, noise[k])
    reference, observer = firmware.reference, firmware.observer
    telemetry = jnp.stack([
        enc.raw_reading(constants.encoder, count), reference.position, reference.velocity, reference.accel,
        reference.jerk, observer.position, observer.velocity, observer.accel, constants.supply_v,
        state.firmware.voltage_d, state.firmware.voltage_q, plan.target_q, measured_d, measured_q,
        sub.sum_measured_q / statics.sub_ticks])
    truth = jnp.concatenate([theta, speed, plant.current_d, plant.current_q, sub.sum_q / statics.sub_ticks,
                             plant.position, plant.velocity])
    return SimState(sub.plant, sub.energy, settle(firmware, config, sub)), telemetry, truth


class ChunkInputs(NamedTuple):
    """What the host sets afresh for every chunk, packed into one float vector: each numpy
    argument of a jitted call is a transfer of its own."""
    window: fw.StreamWindow
    contact: jnp.ndarray        # (n,) 1.0: the host was heard since the last chunk
    first_tick: jnp.ndarray     # the chunk's first row of the noise block
    n_ticks: jnp.ndarray        # position ticks to run, <= chunk_ticks


class Layouts(NamedTuple):
    """How each jit argument vector unpacks (static: part of the compilation key)."""
    state: packing.Layout
    constants: packing.Layout
    config: packing.Layout
    inputs: packing.Layout


def run_chunk(statics: Statics, layouts: Layouts, state_vector, constants_vector, config_vector, inputs_vector,
              noise):
    """inputs.n_ticks (<= chunk_ticks) position ticks from state_vector (a packed SimState).

    noise: current-sense noise (n_block_ticks, sub_ticks, n_motors, 2) of which this chunk uses
    the rows from inputs.first_tick on. Returns the new state vector and rows (chunk_ticks,
    n_columns): telemetry (n_fields x n_motors, field-major) then truth, of which the first
    n_ticks are filled."""
    state = packing.unpack(layouts.state, state_vector)
    constants = packing.unpack(layouts.constants, constants_vector)
    config = packing.unpack(layouts.config, config_vector)
    inputs = packing.unpack(layouts.inputs, inputs_vector)
    window, contact = inputs.window, inputs.contact > 0.5
    n_motors = state.plant.current_d.shape[0]
    n_axes = state.plant.position.shape[0]
    width = len(TELEMETRY_FIELDS) * n_motors + len(TRUTH_FIELDS) * n_motors + 2 * n_axes
    rows = jnp.zeros((statics.chunk_ticks, width))

    chunk_noise = jax.lax.dynamic_slice_in_dim(noise, inputs.first_tick.astype(jnp.int32), statics.chunk_ticks)

    def body(tick, carry):
        vector, table = carry
        sim = packing.unpack(layouts.state, vector)
        sim, telemetry, truth = position_tick(constants, config, window, contact, statics, tick, sim, chunk_noise[tick])
        return packing.pack(sim, jnp), table.at[tick].set(jnp.concatenate([telemetry.ravel(), truth]))

    return jax.lax.fori_loop(0, inputs.n_ticks.astype(jnp.int32), body, (state_vector, rows))


@functools.lru_cache(maxsize=None)
def compiled_chunk(statics: Statics, layouts: Layouts):
    """One jitted run_chunk per set of statics and layouts, shared by every simulator.

    Eigen's thread pool off: each tick's small products would otherwise be handed to a pool
    thread and waited for (a quarter of the chunk's time, even with one core to run on)."""
    return jax.jit(functools.partial(run_chunk, statics, layouts),
                   compiler_options={"xla_cpu_multi_thread_eigen": False})


def current_noise(key, ticks: int, sub_ticks: int, n_motors: int, std_a: float):
    """Current-sense noise of a block of position ticks (one jax.random draw for all)."""
    return std_a * jax.random.normal(key, (ticks, sub_ticks, n_motors, 2), dtype=jnp.float64)
