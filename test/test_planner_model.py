"""A new machine model for a running planner: ModelParams <-> Plant, what is refused and why,
and the trapezoid re-deriving its limits for the blocks not yet final."""
import dataclasses
import math
import time

import numpy as np
import pytest

from machine_models.config import load_machine
from machine_models.model_limits import model_limits
from motion_control.ros.model_messages import model_message, model_problem, nominal_model_message, plant_from_message
from motion_planner.ingest.moves import MoveBatch
from motion_planner.trapezoid import Blocks, PlannerSettings, TrapezoidPlanner
from motion_planner.trapezoid.limits import DirectionLimits, replace_limits


@pytest.fixture(scope="module")
def machine():
    return load_machine("corexy_printer")


def weaker(plant, kt_scale=0.6):
    """The same plant with weaker motors: kt (torque per amp) scaled down."""
    motors = plant.motors._replace(kt_nm_per_a=np.asarray(plant.motors.kt_nm_per_a) * kt_scale)
    return plant._replace(motors=motors)


def message_for(machine, plant, version=2):
    return model_message(plant, machine, version, origin="fitted: test")


def test_a_message_round_trips_to_the_same_plant(machine):
    plant = plant_from_message(nominal_model_message(machine))
    for ours, theirs in zip(plant.motors, machine.motors):
        assert np.array_equal(ours, theirs)
    for ours, theirs in zip(plant.axes, machine.axes):
        assert np.array_equal(ours, theirs)
    assert np.array_equal(plant.kinematics.matrix, machine.kinematic_params.matrix)
    again = plant_from_message(message_for(machine, weaker(plant)))
    assert np.allclose(again.motors.kt_nm_per_a, 0.6 * machine.motors.kt_nm_per_a)


def test_a_newer_plausible_model_is_accepted(machine):
    plant = plant_from_message(nominal_model_message(machine))
    assert model_problem(message_for(machine, weaker(plant), version=2), machine, 1) is None


def refusal(machine, change, version=2, in_use=1):
    message = message_for(machine, plant_from_message(nominal_model_message(machine)), version)
    change(message)
    return model_problem(message, machine, in_use)


def set_motor(field, value, index=0):
    def change(message):
        setattr(message.motors[index], field, value)
    return change


@pytest.mark.parametrize("change, reason", [
    (lambda m: None, None),
    (lambda m: setattr(m, "machine_name", "cartesian_mill"), "machine_name: this planner drives 'corexy_printer'"),
    (lambda m: setattr(m, "kinematics", "cartesian"), "kinematics: this planner drives 'corexy'"),
    (lambda m: setattr(m, "actuator_names", ["a", "b", "z", "x"]), "actuator_names"),
    (lambda m: setattr(m, "axis_names", ["x", "y", "z"]), "axis_names"),
    (lambda m: m.motors.pop(), "motors[].name"),
    (lambda m: setattr(m, "kinematics_matrix", [2 * v for v in m.kinematics_matrix]), "kinematics_matrix"),
    # A fitter that kept the matrix in float32 (JAX's default) still fits this machine.
    (lambda m: setattr(m, "kinematics_matrix", np.float32(m.kinematics_matrix).astype(float).tolist()), None),
    (set_motor("kt_nm_per_a", math.nan), "motors[a].kt_nm_per_a: must be finite, got nan"),
    (set_motor("resistance_ohm", 0.0), "motors[a].resistance_ohm: must be > 0, got 0.0"),
    (set_motor("kd_nm_s_per_rad", -1e-4, 1), "motors[b].kd_nm_s_per_rad: must be >= 0"),
    (set_motor("kt_nm_per_a", 50.0), "motors[a].kt_nm_per_a: 50.0 is not plausible"),
    (set_motor("pole_pairs", 7), "motors[a].pole_pairs: must stay 50, got 7"),
    (lambda m: setattr(m.axes[2], "gravity_m_s2", -98.1), "axes[z].gravity_m_s2: must be within"),
    (lambda m: setattr(m.axes[0], "moving_mass_kg", math.inf), "axes[x].moving_mass_kg: must be finite"),
])
def test_what_is_refused_and_why(machine, change, reason):
    problem = refusal(machine, change)
    if reason is None:
        assert problem is None
    else:
        assert problem is not None and reason in problem


def test_an_old_or_current_version_is_refused(machine):
    assert "version 3 is not newer than the version in use, 3" in refusal(machine, lambda m: None, 3, 3)
    assert "version 1 is not newer" in refusal(machine, lambda m: None, 1, 4)


def corridor(n_moves=60, feed=0.4, step_m=0.003, wiggle_m=0.0005, x0=0.02):
    """A long run of short moves along x, zigzagging wiggle_m in y, at a feed out of reach."""
    x = x0 + step_m * np.arange(n_moves + 1)
    vertices = np.zeros((n_moves + 1, 4))
    vertices[:, 0], vertices[:, 1] = x, 0.1 + wiggle_m * (np.arange(n_moves + 1) % 2)
    return MoveBatch.from_arrays(vertices[:-1], vertices[1:], np.full(n_moves, feed),
                                 line=np.arange(1, n_moves + 1))


def adopt_and_wait(planner, plant, version, timeout_s=300.0):
    note = planner.adopt_model(plant, version)
    deadline = time.monotonic() + timeout_s
    parts = []
    while planner.model_version != version and time.monotonic() < deadline:
        parts.append(planner.step(0.0))
        time.sleep(0.01)
    assert planner.model_version == version and planner.adopting is None
    return note, parts


def test_trapezoid_derives_limits_from_a_new_model_for_blocks_not_yet_final(machine):
    plant = plant_from_message(nominal_model_message(machine))
    weak = weaker(plant)
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=32))
    planner.add(corridor())
    first = planner.step(0.0)
    assert len(first) and planner.pending > 0
    note, parts = adopt_and_wait(planner, weak, 2)   # mid-job: in the background
    assert "deriving the trapezoid limits" in note
    expected_velocity, expected_accel = model_limits(dataclasses.replace(
        machine, motors=type(machine.motors)(*map(np.asarray, weak.motors))), machine.limits.model_margin)
    assert np.allclose(planner.machine.limits.max_accel_m_s2, expected_accel)
    assert np.all(expected_accel < machine.limits.max_accel_m_s2)
    planner.add(corridor(n_moves=40))
    planner.finish()
    blocks = Blocks.concatenate([first] + parts + [planner.step(0.0)])
    # Continuity: each block enters at the speed the one before left, the switch included.
    assert np.allclose(blocks.v_entry[1:], blocks.v_exit[:-1], rtol=1e-12, atol=1e-15)
    assert blocks.v_entry[0] == 0.0 and blocks.v_exit[-1] == 0.0
    # Blocks planned after the adoption run at the weaker model's limits.
    later = blocks.slice(len(blocks) - 40)
    expected = DirectionLimits(replace_limits(machine, max_velocity_m_s=expected_velocity,
                                              max_accel_m_s2=expected_accel))
    speed, accel = expected.speed_and_accel(later.unit)
    assert np.allclose(later.accel, accel, rtol=1e-12)
    assert np.all(later.v_peak <= speed * (1 + 1e-12))


def test_before_the_first_move_a_new_model_applies_at_once(machine):
    """A job's planner created after a model was adopted starts on that model: no move is ever
    planned with the old limits."""
    weak = weaker(plant_from_message(nominal_model_message(machine)))
    planner = TrapezoidPlanner(machine)
    note = planner.adopt_model(weak, 4)
    assert "before the first move" in note
    assert planner.model_version == 4 and planner.adopting is None
    assert np.all(planner.machine.limits.max_accel_m_s2 < machine.limits.max_accel_m_s2)


def replan_with_accel_scale(machine, scale):
    """Cruising on short straight moves, the acceleration limits scaled mid-job (what a finished
    derivation does in adopt_model, without its JAX work), then more moves and the end."""
    planner = TrapezoidPlanner(machine, PlannerSettings(buffer_size=32))
    planner.add(corridor(n_moves=60, step_m=0.0003, wiggle_m=0.0))
    first = planner.step(0.0)
    pending = planner.pending
    assert len(first) and first.v_exit[-1] > 0 and pending > 0
    planner._use_machine(replace_limits(machine, max_accel_m_s2=machine.limits.max_accel_m_s2 * scale))
    planner._rederive_pending()
    planner.add(corridor(n_moves=60, step_m=0.0003, wiggle_m=0.0, x0=0.02 + 60 * 0.0003))
    planner.finish()
    after = planner.step(0.0)
    assert after.v_entry[0] == pytest.approx(first.v_exit[-1], rel=1e-12)
    assert np.allclose(after.v_entry[1:], after.v_exit[:-1], rtol=1e-12)
    assert after.v_exit[-1] == 0.0
    return float(first.accel[-1]), pending, after


def test_a_weaker_model_keeps_the_stretch_needed_to_stop_and_the_plan_continuous(machine):
    """Cruising, the pending blocks are exactly those needed to stop at the buffer's end from a
    final entry speed: with less acceleration that is not possible, so they keep the old limits."""
    old_accel, pending, after = replan_with_accel_scale(machine, 0.1)
    assert np.allclose(after.accel[:pending], old_accel)
    assert np.allclose(after.accel[pending:], old_accel * 0.1)


def test_a_stronger_model_applies_to_the_pending_blocks_too(machine):
    old_accel, _, after = replan_with_accel_scale(machine, 2.0)
    assert np.allclose(after.accel, old_accel * 2.0)


def test_config_limits_are_kept_and_said_so(machine):
    config = replace_limits(machine, source="config")
    planner = TrapezoidPlanner(config)
    plant = weaker(plant_from_message(nominal_model_message(machine)))
    note = planner.adopt_model(plant, 5)
    assert "limits.source is config, configured limits kept" in note
    assert planner.model_version == 5
    assert np.array_equal(planner.machine.limits.max_accel_m_s2, machine.limits.max_accel_m_s2)


def test_the_trapezoid_derives_its_limits_at_the_margin_it_is_given(machine):
    """A model adopted with a margin (the margin_rule's, machine_models.margin) derives the limits
    at that margin, and the planner says which margin it plans with."""
    plant = plant_from_message(nominal_model_message(machine))
    planner = TrapezoidPlanner(machine)
    assert planner.current_margin == machine.limits.model_margin
    planner.adopt_model(plant, 2, margin=0.95)
    assert planner.current_margin == 0.95
    _, expected_accel = model_limits(machine, 0.95)
    assert np.allclose(planner.machine.limits.max_accel_m_s2, expected_accel)
    assert np.all(expected_accel > machine.limits.max_accel_m_s2)   # more of the current: more acceleration
    kept = TrapezoidPlanner(machine)
    kept.adopt_model(plant, 2)                                       # no margin: limits.model_margin
    assert kept.current_margin == machine.limits.model_margin


def test_the_optimizer_plans_with_the_margin_it_is_given(machine):
    from motion_planner.optimizer.planner import OptimizingPlanner
    plant = plant_from_message(nominal_model_message(machine))
    planner = OptimizingPlanner(machine)
    assert planner.current_margin == machine.limits.model_margin
    note = planner.adopt_model(plant, 3, margin=0.9)
    assert planner.current_margin == 0.9 and planner.model_version == 3 and "margin 0.900" in note
    planner.adopt_model(plant, 4)
    assert planner.current_margin == 0.9                             # no margin given: kept


def test_the_optimizer_takes_its_junction_caps_from_the_adopted_model(machine):
    """The velocity steps allowed where the path's tangent jumps follow the adopted model's
    acceleration limits (derived in the background, applied by a later step)."""
    from motion_planner.trapezoid.limits import junction_velocity_steps
    from motion_planner.optimizer.planner import OptimizingPlanner
    from motion_planner.trapezoid.limits import with_model
    planner = OptimizingPlanner(machine)
    interval = planner.options.sample_interval_s
    assert np.allclose(planner.path.junction_steps, junction_velocity_steps(machine, interval))
    weak = weaker(plant_from_message(nominal_model_message(machine)))
    planner.adopt_model(weak, 2)
    assert planner.model_version == 2                                # the model itself at once
    deadline = time.monotonic() + 300.0
    while planner.deriving_junction_caps and time.monotonic() < deadline:
        planner.step(0.0)
        time.sleep(0.01)
    assert not planner.deriving_junction_caps
    expected = junction_velocity_steps(with_model(machine, weak), interval)
    assert np.allclose(planner.path.junction_steps, expected)
    assert np.all(expected[:2] < junction_velocity_steps(machine, interval)[:2])   # weaker x, y motors
