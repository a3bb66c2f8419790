"""The refit from ordinary jobs (model_fitting.job_fit), on synthetic data made with the shared
models: recovery of known parameters, the velocity weighting, identifiability, the guard, the
margin rule, the fitted machine YAML and the data-contract converters."""
import math
from dataclasses import replace

import numpy as np
import pytest
from motion_control_msgs.msg import MotorState, SetpointChunk

from machine_models import kinematics
from machine_models.config import machine_from_yaml
from machine_models.inverse_model import plant_from_machine, required_currents
from motion_control.setpoint_messages import chunk_arrays
from motion_control.telemetry_messages import clock_offset_ns, sample_times_ns, state_columns, telemetry_records
from model_fitting.job_fit import (CurrentError, FitSettings, NotIdentifiable, current_error, fit_job, flat_velocity_weights,
                                   plan_errors, predict)
from model_fitting.job_samples import JobSamples, PlanSamples, kernel_smoothed
from machine_models.margin import MAX_MARGIN, MIN_MARGIN, current_margin
from model_fitting.refit_guard import judge
from model_fitting.refit_output import fitted_machine_yaml
from model_fitting.telemetry import MotorSeries, encoder_angle, torque_current
from motor_driver_bridge.protocol import ENCODER_COUNTS
from motor_driver_bridge.protocol import TELEMETRY_DTYPE
from refit_fixtures import synthetic_samples


@pytest.fixture(scope="module")
def corexy_fit():
    samples, machine = synthetic_samples(duration_s=8.0)
    fit = fit_job(plant_from_machine(machine), machine.actuator_names, machine.axis_names, samples)
    return fit, machine


def test_fit_recovers_the_true_machine_from_nominal(corexy_fit):
    fit, machine = corexy_fit
    truth = plant_from_machine(machine, truth=True)
    for k, motor in enumerate(machine.actuator_names):
        value, std = fit.fitted[f"motors.{motor}.kt_nm_per_a"]
        true = float(truth.motors.kt_nm_per_a[k])
        # the extruder moves only its rotor (no axis mass): its kt is the least determined
        assert abs(value / true - 1.0) < (0.03 if motor == "e" else 0.01), (motor, value, true)
        assert abs(value - true) < 4.0 * std + 1e-4 * true
    for i, axis in enumerate(("x", "y")):
        for term in ("coulomb_friction_n", "viscous_friction_n_s_per_m"):
            value, std = fit.fitted[f"axes.{axis}.{term}"]
            true = float(getattr(truth.axes, term)[i])
            assert abs(value / true - 1.0) < 0.05, (axis, term, value, true)
    # noise 0.01 A: the fitted model predicts the held-out current to about the noise
    assert fit.after.rms_a < 0.013 < fit.before.rms_a


def test_held_parameters_are_reported_not_fitted(corexy_fit):
    fit, _ = corexy_fit
    # z is 1:1 (cartesian): rotor and axis damping act alike, and so do the Coulomb terms
    assert "motors.z.kd_nm_s_per_rad ~ axes.z.viscous_friction_n_s_per_m" in fit.degenerate
    assert "motors.z.kd_nm_s_per_rad" in fit.held and "motors.z.kd_nm_s_per_rad" not in fit.fitted
    assert set(fit.held).isdisjoint(fit.fitted)
    # the extruder axis has no mass and no friction in the model: its viscous term moves nothing
    assert "axes.e.viscous_friction_n_s_per_m" in fit.not_excited


def test_flat_velocity_weights_flatten_a_skewed_distribution():
    rng = np.random.default_rng(3)
    speed = np.concatenate([rng.uniform(10, 12, 9000), rng.uniform(12, 30, 1000)])[:, None]
    mask = np.ones_like(speed, dtype=bool)
    weights = flat_velocity_weights(speed, mask, bins=10)
    counts, edges = np.histogram(speed[:, 0], bins=10)
    weighted, _ = np.histogram(speed[:, 0], bins=edges, weights=weights[:, 0])
    occupied = counts > 0
    assert np.allclose(weighted[occupied], weighted[occupied][0])
    assert math.isclose(weights[mask].mean(), 1.0)


def test_flat_weighting_keeps_a_skewed_job_from_outvoting_the_rest():
    """A skewed job: x crawls at about 30 mm/s 95% of the time and runs at up to 250 mm/s in
    short bursts; while crawling, the current carries a bias the model lacks (a position-loop
    offset, say). Unweighted, the crawl outvotes the bursts and the Coulomb term takes the
    bias in; flat weighting lets every speed count as much, so the bias moves it far less."""
    _, machine = synthetic_samples(duration_s=1.0)
    t = np.arange(8000) * 0.001
    burst = (t % 2.0) > 1.9
    vx = np.where(burst, 0.25 * np.sin(np.pi * ((t % 2.0) - 1.9) / 0.1), 0.03 * np.sin(2 * np.pi * 0.8 * t))
    velocity = np.zeros((len(t), 4))
    velocity[:, 0], velocity[:, 1] = vx, 0.5 * vx
    acceleration = np.gradient(velocity, 0.001, axis=0)
    params = machine.kinematic_params
    speed, accel = (np.asarray(kinematics.inverse_kinematics(params, v)) for v in (velocity, acceleration))
    names = tuple(machine.actuator_names)
    truth = plant_from_machine(machine, truth=True)
    motion = JobSamples(names, t, speed, accel, np.zeros_like(speed), "setpoint", "synthetic")
    current = predict(truth, motion) + np.where(burst[:, None], 0.0, 0.03 * np.sign(speed))
    skewed = JobSamples(names, t, speed, accel, current, "setpoint", "synthetic")
    prior = plant_from_machine(machine)
    true_x = float(truth.axes.coulomb_friction_n[0])
    error = {}
    for weighting in ("flat_velocity", "none"):
        fit = fit_job(prior, machine.actuator_names, machine.axis_names, skewed, FitSettings(weighting=weighting))
        error[weighting] = abs(fit.fitted["axes.x.coulomb_friction_n"][0] - true_x)
    assert error["flat_velocity"] < 0.5 * error["none"]


def test_degenerate_data_is_reported_not_fitted():
    # only x moves: y's friction is not excited; a and b turn as one, so their rotor friction
    # cannot be told from x's
    samples, machine = synthetic_samples(duration_s=4.0, amplitudes=(0.04, 0.0, 0.0, 0.0))
    fit = fit_job(plant_from_machine(machine), machine.actuator_names, machine.axis_names, samples)
    for name in ("axes.y.coulomb_friction_n", "axes.y.viscous_friction_n_s_per_m", "motors.z.kt_nm_per_a"):
        assert name in fit.not_excited and name not in fit.fitted
    assert any("axes.x.viscous_friction_n_s_per_m" in combination for combination in fit.degenerate)
    assert "axes.x.coulomb_friction_n" in fit.fitted


def test_a_recording_at_rest_identifies_nothing():
    samples, machine = synthetic_samples(duration_s=2.0, amplitudes=(0.0, 0.0, 0.0, 0.0))
    with pytest.raises(NotIdentifiable, match="too few moving samples"):
        fit_job(plant_from_machine(machine), machine.actuator_names, machine.axis_names, samples)


def test_prior_pulls_toward_the_previous_model():
    samples, machine = synthetic_samples(duration_s=4.0, noise_a=0.05)
    prior = plant_from_machine(machine)
    free = fit_job(prior, machine.actuator_names, machine.axis_names, samples)
    tight = fit_job(prior, machine.actuator_names, machine.axis_names, samples, FitSettings(prior_relative_std=0.001))
    name, nominal = "motors.a.kt_nm_per_a", float(prior.motors.kt_nm_per_a[0])
    assert abs(tight.fitted[name][0] - nominal) < abs(free.fitted[name][0] - nominal)
    assert abs(tight.fitted[name][0] / nominal - 1.0) < 0.01


def test_guard_accepts_a_good_fit_and_rejects_worse_or_implausible(corexy_fit):
    fit, machine = corexy_fit
    nominal = plant_from_machine(machine)
    names = (machine.actuator_names, machine.axis_names)
    assert judge(fit, nominal, *names).accepted
    worse = type(fit)(**{**fit.__dict__, "after": current_error(np.ones(4), np.zeros(4), np.ones(4, bool))})
    verdict = judge(worse, nominal, *names)
    assert not verdict.accepted and "is not below" in verdict.reasons[0]
    absurd = dict(fit.fitted, **{"motors.a.kt_nm_per_a": (0.5, 0.001)})
    verdict = judge(type(fit)(**{**fit.__dict__, "fitted": absurd}), nominal, *names)
    assert not verdict.accepted and "motors.a.kt_nm_per_a: 0.5 outside the plausible" in verdict.reasons[0]
    vague = dict(fit.fitted, **{"axes.x.coulomb_friction_n": (2.6, 3.0)})
    assert "std" in judge(type(fit)(**{**fit.__dict__, "fitted": vague}), nominal, *names).reasons[0]


def test_fitted_machine_yaml_loads_with_the_fitted_values(corexy_fit):
    fit, machine = corexy_fit
    with open(machine.source, encoding="utf-8") as handle:
        text = fitted_machine_yaml(handle.read(), fit, "synthetic")
    loaded = machine_from_yaml(text)
    assert np.allclose(loaded.motors.kt_nm_per_a, fit.plant.motors.kt_nm_per_a)
    assert np.allclose(loaded.axes.viscous_friction_n_s_per_m, fit.plant.axes.viscous_friction_n_s_per_m)
    assert text.startswith("# Refitted by motion-control fit from synthetic")


def test_plan_error_is_the_loops_request_against_the_prediction_from_the_setpoints():
    """Per motor: RMS of cur_cmd against the model's current for the setpoints, unfiltered, over
    the moving samples only; NaN for a motor that moved in too few samples."""
    samples, machine = synthetic_samples(duration_s=4.0)
    plant = plant_from_machine(machine)
    velocity = np.asarray(kinematics.forward_kinematics(machine.kinematic_params, samples.speed))
    acceleration = np.asarray(kinematics.forward_kinematics(machine.kinematic_params, samples.acceleration))
    predicted = np.asarray(required_currents(plant, velocity, acceleration), float)
    rng = np.random.default_rng(3)
    loop = rng.normal(0.0, 0.05, predicted.shape) * np.array([1.0, 2.0, 1.0, 1.0])   # b's loop works twice as hard
    speed = samples.speed.copy()
    speed[:, 3] = np.where(np.arange(len(speed)) < 150, 5.0, 0.0)        # e moves in 150 samples only
    commanded = predicted + loop
    commanded[speed == 0.0] += 1.0                                       # at rest: not counted
    errors = plan_errors(plant, PlanSamples(speed, samples.acceleration, commanded), 1.0, 200)
    moving = np.abs(speed) > 1.0
    for k in range(3):
        assert errors[k].samples == int(moving[:, k].sum())
        assert errors[k].rms_a == pytest.approx(float(np.sqrt(np.mean(loop[moving[:, k], k] ** 2))), rel=0.05)
    assert errors[1].rms_a > 1.8 * errors[0].rms_a
    assert math.isnan(errors[3].rms_a) and errors[3].samples == 150
    with_plan = replace(samples, plan=PlanSamples(samples.speed, samples.acceleration, commanded))
    fit = fit_job(plant, machine.actuator_names, machine.axis_names, with_plan)
    assert list(fit.plan_error) == list(machine.actuator_names)
    assert all(math.isfinite(e.rms_a) for e in fit.plan_error.values())
    assert fit_job(plant, machine.actuator_names, machine.axis_names, samples).plan_error == {}


def test_a_published_model_carries_each_motors_plan_error_in_actuator_order(corexy_fit):
    from motion_control.ros.model_messages import fitted_model_message, nominal_model_message
    fit, machine = corexy_fit
    errors = {"e": CurrentError(0.0, 0.04, 900), "a": CurrentError(0.0, 0.12, 900), "z": CurrentError(0.0, 0.16, 900),
              "b": CurrentError(0.0, 0.11, 900)}
    message = fitted_model_message(machine, replace(fit, plan_error=errors), 2, "synthetic")
    assert list(message.plan_error_a) == pytest.approx([errors[m].rms_a for m in machine.actuator_names])
    margin = current_margin("model_error", 0.8, [m.current_limit_a for m in message.motors],
                            list(message.plan_error_a), [m.name for m in message.motors])
    assert margin.value == pytest.approx(1.0 - 3 * 0.16 / 2.5) and "motor z" in margin.reason
    nominal = nominal_model_message(machine)
    assert list(nominal.plan_error_a) == []
    assert current_margin("model_error", 0.8, [2.5] * 4, list(nominal.plan_error_a)).value == 0.8


def test_margin_rules():
    limits = [2.5, 2.5, 2.0]
    assert current_margin("fixed", 0.8, limits, [0.01, 0.01, 0.01]).value == 0.8
    three = current_margin("model_error", 0.8, limits, [0.1, 0.05, 0.05], ["a", "b", "z"])
    assert math.isclose(three.value, 1.0 - 3 * 0.1 / 2.5) and three.rule == "model_error"
    assert "motor a" in three.reason
    by_limit = current_margin("model_error", 0.8, limits, [0.1, 0.05, 0.09], ["a", "b", "z"])
    assert math.isclose(by_limit.value, 1.0 - 3 * 0.09 / 2.0) and "motor z" in by_limit.reason   # the worst relative to its limit
    five = current_margin("model_error", 0.8, limits, [0.1, 0.1, 0.1], sigmas=5.0)
    assert math.isclose(five.value, 1.0 - 5 * 0.1 / 2.0)
    assert current_margin("model_error", 0.8, limits, [0.0001] * 3).value == MAX_MARGIN
    assert current_margin("model_error", 0.8, limits, [1.0] * 3).value == MIN_MARGIN
    for unknown, why in (([], "without a plan error"), ([0.01, math.nan, 0.01], "for b")):
        fallback = current_margin("model_error", 0.8, limits, unknown, ["a", "b", "z"])
        assert fallback.value == 0.8 and fallback.rule == "fixed" and why in fallback.reason
    with pytest.raises(ValueError, match="margin rule must be one of fixed, model_error"):
        current_margin("hope", 0.8, limits)
    with pytest.raises(ValueError, match="sigmas must be > 0"):
        current_margin("model_error", 0.8, limits, [0.1] * 3, sigmas=0.0)
    with pytest.raises(ValueError, match="current limits must be > 0"):
        current_margin("model_error", 0.8, [2.5, 0.0, 2.5], [0.1] * 3)


def test_telemetry_converter_round_trips_a_motor_state():
    records = np.zeros(5, dtype=TELEMETRY_DTYPE)
    for name in TELEMETRY_DTYPE.names:
        records[name] = np.arange(5) + 1
    state = MotorState(actuator_name="a", **state_columns(records, python_arrays=True))
    assert np.array_equal(telemetry_records(state), records)
    assert clock_offset_ns(state) is None
    received_ns = 9_000_000
    assert list(sample_times_ns(state, received_ns)) == [received_ns - 4000 + 1000 * k for k in range(5)]
    state.clock_offset_known, state.clock_offset_ns = True, -42
    assert clock_offset_ns(state) == -42
    assert list(sample_times_ns(state, received_ns)) == [1000 * (k + 1) - 42 for k in range(5)]   # receipt ignored
    state.cur_q = state.cur_q[:3]
    with pytest.raises(ValueError, match="arrays differ in length"):
        telemetry_records(state)


def test_setpoint_converter_decodes_rows_and_refuses_ragged_chunks():
    chunk = SetpointChunk(job_id="j", sequence=3, sample_interval_s=0.001, actuator_names=["a", "b"],
                          positions=[1.0, 2.0, 3.0, 4.0], velocities=[0.0] * 4, accelerations=[0.0] * 4)
    chunk.start_time.sec, chunk.start_time.nanosec = 7, 500
    arrays = chunk_arrays(chunk)
    assert arrays.start_ns == 7 * 10**9 + 500 and arrays.positions.shape == (2, 2)
    assert list(arrays.column("b")[0]) == [2.0, 4.0]
    with pytest.raises(KeyError, match="no column for motor z"):
        arrays.column("z")
    chunk.positions = [1.0, 2.0, 3.0]
    with pytest.raises(ValueError, match="do not fill rows of 2 actuators"):
        chunk_arrays(chunk)


def test_encoder_angle_is_the_raw_reading_on_the_observers_revolution():
    """The encoder's own angle, not the driver's Kalman estimate: known modulo a revolution,
    placed on the revolution obsv_position is in (with any constant offset between the frames),
    robust to a telemetry gap over which the rotor turns more than half a revolution."""
    step = 2 * np.pi / ENCODER_COUNTS
    t = np.arange(3000) * 1e-3
    true = 40.0 * t + 0.3 * np.sin(9.0 * t)                 # rad: many revolutions
    keep = np.ones(len(t), bool)
    keep[1000:1100] = False                                  # 0.1 s lost: 4 rad, over half a turn
    offset = 1.234                                           # the observer's frame against the encoder's
    fields = {name: np.zeros(keep.sum()) for name in TELEMETRY_DTYPE.names if name not in ("timestamp_us",)}
    fields["encoder_raw"] = np.mod(np.rint(true[keep] / step), ENCODER_COUNTS)
    fields["obsv_position"] = true[keep] + offset + 2e-3 * np.sin(200.0 * t[keep])   # filtered, a little off
    series = MotorSeries(name="a", host_time_s=t[keep], timestamp_us=np.rint(t[keep] * 1e6).astype(np.int64),
                         **fields)
    angle = encoder_angle(series)
    assert np.max(np.abs(angle - true[keep])) <= step / 2 + 1e-9


def test_friction_is_filtered_with_the_current_not_taken_at_a_filtered_speed():
    """With acceleration and current seen through a long kernel (the refit's 39 taps), the model's
    friction must be filtered the same way (job_fit.filtered_currents): then the fit is exact;
    friction evaluated at the filtered speed misreads every reversal (tens of % on Coulomb and
    viscous terms here)."""
    samples, machine = synthetic_samples(duration_s=8.0, noise_a=0.0)
    kernel = np.convolve(np.ones(20), np.ones(20)) / 400
    stamps = np.arange(len(samples.time_s)) * 1000
    smooth = lambda x: np.stack([kernel_smoothed(stamps, x[:, k], kernel) for k in range(x.shape[1])], axis=1)
    filtered = replace(samples, acceleration=smooth(samples.acceleration), current=smooth(samples.current),
                       kernel=kernel)
    at_filtered_speed = replace(filtered, speed=smooth(samples.speed), kernel=np.ones(1))
    truth = plant_from_machine(machine, truth=True)

    def worst_error(fitted_samples) -> float:
        fit = fit_job(plant_from_machine(machine), machine.actuator_names, machine.axis_names, fitted_samples)
        errors = []
        for i, axis in enumerate(("x", "y")):
            for term in ("coulomb_friction_n", "viscous_friction_n_s_per_m"):
                true = float(getattr(truth.axes, term)[i])
                errors.append(abs(fit.fitted[f"axes.{axis}.{term}"][0] / true - 1.0))
        return max(errors)

    assert worst_error(filtered) < 1e-3
    assert worst_error(at_filtered_speed) > 0.1


def test_torque_current_pairs_tick_averages_and_falls_back_to_cur_q():
    """cur_q_avg[k] is the mean over the tick that starts at sample k; sample k's centred motion
    spans ticks k-1 and k, so their mean goes with it (within runs without gaps). Without
    cur_q_avg (a protocol 1.2 driver, an older recording) the pairing of cur_q is used."""
    stamps = np.array([0, 1000, 2000, 3000, 10000, 11000], dtype=np.int64)
    fields = {name: np.zeros(len(stamps)) for name in TELEMETRY_DTYPE.names if name != "timestamp_us"}
    fields["cur_q_avg"] = np.array([1.0, 2.0, 4.0, 8.0, 16.0, 32.0])
    fields["cur_q"] = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    series = MotorSeries(name="a", host_time_s=stamps * 1e-6, timestamp_us=stamps, **fields)
    current, which = torque_current(series)
    assert which == "cur_q_avg"
    np.testing.assert_allclose(current, [1.0, 1.5, 3.0, 6.0, 16.0, 24.0])
    current, which = torque_current(replace(series, cur_q_avg=np.full(len(stamps), np.nan)))
    assert which == "cur_q"
    np.testing.assert_allclose(current, [0.5, 1.5, 2.5, 3.0, 4.5, 5.0])
