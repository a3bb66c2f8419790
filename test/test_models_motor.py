"""Motor model: closed-form checks of eq. 5.2 / 5.3, the current bounds and the dI/dt bounds."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from machine_models import loop_tuning, motor
from machine_models.params import MotorParams

NEMA17 = MotorParams(resistance_ohm=1.5, inductance_h=0.003, pole_pairs=50.0, ke_v_s_per_rad=0.17,
                     kt_nm_per_a=0.17, kd_nm_s_per_rad=5e-5, coulomb_friction_nm=0.0,
                     rotor_inertia_kg_m2=5.4e-6, supply_voltage_v=24.0, current_limit_a=2.5)
NO_LOAD = 24.0 / 0.17  # rad/s where V = ke w


def integrate(rate, y0, t_end):
    solution = solve_ivp(lambda t, y: [float(rate(y[0]))], (0.0, t_end), [y0], rtol=1e-8, atol=1e-9)
    return solution.y[0, -1]


@pytest.mark.parametrize("friction_nm", [0.0, 0.004])
def test_constant_current_settles_at_kt_i_minus_friction_over_kd(friction_nm):
    bare = NEMA17._replace(coulomb_friction_nm=friction_nm)
    current = 0.1
    jitted = jax.jit(lambda w: motor.rotor_acceleration(bare, current, w))
    speed = integrate(jitted, 0.0, t_end=30 * 5.4e-6 / 5e-5)  # 30 time constants J/kd
    assert speed == pytest.approx((0.17 * current - friction_nm) / 5e-5, rel=1e-5)


def test_locked_rotor_current_follows_the_rl_step_response():
    applied, t_end = 6.0, 0.003
    jitted = jax.jit(lambda i: motor.current_rate(NEMA17, applied, i, 0.0))
    current = integrate(jitted, 0.0, t_end)
    assert current == pytest.approx(applied / 1.5 * (1 - np.exp(-t_end * 1.5 / 0.003)), rel=1e-6)


def test_current_rate_is_zero_at_the_dc_steady_state():
    speed = 40.0
    steady = (12.0 - 0.17 * speed) / 1.5
    assert float(motor.current_rate(NEMA17, 12.0, steady, speed)) == pytest.approx(0.0, abs=1e-3)


def test_impedance_is_resistance_at_standstill_and_grows_with_electrical_speed():
    assert float(motor.impedance(NEMA17, 0.0)) == pytest.approx(1.5)
    speed = 100.0
    assert float(motor.impedance(NEMA17, speed)) == pytest.approx(np.hypot(1.5, 50 * speed * 0.003), rel=1e-6)
    assert float(motor.impedance(NEMA17, -speed)) == float(motor.impedance(NEMA17, speed))


def test_steady_current_and_torque():
    speed = 30.0
    expected = (24.0 - 0.17 * speed) / np.hypot(1.5, 50 * speed * 0.003)
    assert float(motor.steady_current(NEMA17, 24.0, speed)) == pytest.approx(expected, rel=1e-6)
    assert float(motor.torque(NEMA17, 2.0)) == pytest.approx(0.34)


def test_hard_bounds_are_symmetric_at_standstill():
    lower, upper = motor.current_bounds(NEMA17, 0.0)
    assert float(upper) == pytest.approx(2.5) and float(lower) == pytest.approx(-2.5)


def test_hard_bounds_shrink_with_speed_and_reach_zero_at_v_over_ke():
    speeds = jnp.linspace(0.0, NO_LOAD, 200)
    _, upper = motor.current_bounds(NEMA17, speeds)
    assert np.all(np.diff(np.asarray(upper)) <= 1e-6)
    assert float(upper[-1]) == pytest.approx(0.0, abs=1e-5)
    assert float(upper[100]) < 2.5


def test_braking_gets_help_from_back_emf_and_negative_speed_mirrors():
    speeds = jnp.linspace(1.0, NO_LOAD, 50)
    lower, upper = motor.current_bounds(NEMA17, speeds)
    assert np.all(np.asarray(-lower) >= np.asarray(upper))
    lower_back, upper_back = motor.current_bounds(NEMA17, -speeds)
    np.testing.assert_allclose(upper_back, -lower, rtol=1e-6)
    np.testing.assert_allclose(lower_back, -upper, rtol=1e-6)


def test_over_speed_forces_generating_current():
    _, upper = motor.current_bounds(NEMA17, 1.2 * NO_LOAD)
    assert float(upper) < 0.0


def test_margin_keeps_bounds_inside_the_hard_ones():
    speeds = jnp.linspace(-1.3 * NO_LOAD, 1.3 * NO_LOAD, 101)
    lower, upper = motor.current_bounds(NEMA17, speeds)
    lower_m, upper_m = motor.current_bounds(NEMA17, speeds, 0.8)
    assert np.all(np.asarray(upper_m) <= np.asarray(upper)) and np.all(np.asarray(lower_m) >= np.asarray(lower))
    np.testing.assert_allclose(motor.current_bounds(NEMA17, 0.0, 0.8), (-2.0, 2.0), rtol=1e-6)


def test_tanh_bounds_lie_inside_the_hard_ones_below_no_load_speed():
    speeds = jnp.linspace(-0.999 * NO_LOAD, 0.999 * NO_LOAD, 301)
    lower, upper = motor.current_bounds(NEMA17, speeds)
    smooth_lower, smooth_upper = motor.smooth_current_bounds(NEMA17, speeds)
    assert np.all(np.asarray(smooth_upper) <= np.asarray(upper) + 1e-6)
    assert np.all(np.asarray(smooth_lower) >= np.asarray(lower) - 1e-6)
    assert np.all(np.asarray(smooth_upper) > 0) and np.all(np.asarray(smooth_lower) < 0)


def test_soft_bounds_stay_within_width_of_the_hard_ones():
    speeds = jnp.linspace(-1.2 * NO_LOAD, 1.2 * NO_LOAD, 301)
    hard = motor.current_bounds(NEMA17, speeds)
    for width in (0.1, 0.01):
        soft = motor.soft_current_bounds(NEMA17, speeds, width)
        for h, s in zip(hard, soft):
            assert np.max(np.abs(np.asarray(s) - np.asarray(h))) <= width * np.log(2.0) + 1e-5


@pytest.mark.parametrize("bounds", [motor.smooth_current_bounds, motor.soft_current_bounds])
def test_gradients_of_smooth_bounds_are_finite_everywhere(bounds):
    speeds = jnp.concatenate([jnp.zeros(1), jnp.linspace(-2 * NO_LOAD, 2 * NO_LOAD, 81)])
    grads = jax.vmap(jax.grad(lambda w: sum(bounds(NEMA17, w))))(speeds)
    assert np.all(np.isfinite(np.asarray(grads)))
    by_params = jax.grad(lambda p: jnp.sum(bounds(p, speeds)[1]))(NEMA17)
    assert all(np.isfinite(float(g)) for g in by_params)


def test_standstill_rate_limit_is_eq_5_7_and_back_emf_tilts_the_rate_bounds():
    assert float(motor.standstill_current_rate_limit(NEMA17)) == pytest.approx(24.0 / 0.003)
    np.testing.assert_allclose(motor.current_rate_bounds(NEMA17, 0.0), (-8000.0, 8000.0), rtol=1e-6)
    speed, current = 50.0, 1.0
    lower, upper = motor.current_rate_bounds(NEMA17, speed, current)
    assert float(upper) == pytest.approx((24.0 - 0.17 * speed - 1.5) / 0.003, rel=1e-6)
    assert float(lower) == pytest.approx((-24.0 - 0.17 * speed - 1.5) / 0.003, rel=1e-6)


def test_current_loop_gains_cancel_the_winding_pole():
    kp, ki = loop_tuning.current_loop_gains(NEMA17, 1000.0)
    crossover = 2 * np.pi * 1000.0
    assert float(kp) == pytest.approx(crossover * 0.003) and float(ki) == pytest.approx(crossover * 1.5)
    assert float(ki / kp) == pytest.approx(1.5 / 0.003)


def test_per_actuator_arrays_broadcast_against_time_series():
    pair = MotorParams(*(np.array([v, v]) for v in NEMA17))._replace(current_limit_a=np.array([2.5, 1.0]))
    lower, upper = motor.current_bounds(pair, jnp.zeros((7, 2)))
    assert upper.shape == (7, 2)
    np.testing.assert_allclose(upper[0], [2.5, 1.0])


def steady_dq_voltage(m, speed, current_d, current_q):
    """|v| of the dq winding in steady state: v_d = R i_d - X i_q, v_q = R i_q + X i_d + ke w."""
    reactance = m.pole_pairs * speed * m.inductance_h
    v_d = m.resistance_ohm * current_d - reactance * current_q
    v_q = m.resistance_ohm * current_q + reactance * current_d + m.ke_v_s_per_rad * speed
    return np.hypot(v_d, v_q)


@pytest.mark.parametrize("speed", [20.0, 60.0, -60.0, 100.0])
@pytest.mark.parametrize("current_d", [0.0, -0.5])
def test_dq_current_bounds_put_the_steady_voltage_on_the_supply(speed, current_d):
    wide = NEMA17._replace(current_limit_a=100.0)          # no clipping: the voltage alone binds
    lower, upper = (float(b) for b in motor.dq_current_bounds(wide, speed, current_d))
    assert lower < upper
    for bound in (lower, upper):
        assert steady_dq_voltage(NEMA17, speed, current_d, bound) == pytest.approx(24.0, rel=1e-5)   # float32
    assert steady_dq_voltage(NEMA17, speed, current_d, 0.5 * (lower + upper)) < 24.0


def test_dq_current_bounds_are_the_current_limit_at_rest_and_limit_braking_at_speed():
    assert [float(b) for b in motor.dq_current_bounds(NEMA17, 0.0)] == [-2.5, 2.5]
    lower, upper = (float(b) for b in motor.dq_current_bounds(NEMA17, 100.0))
    amplitude_lower, amplitude_upper = (float(b) for b in motor.current_bounds(NEMA17, 100.0))
    assert 0.0 < amplitude_upper < upper           # the seed's amplitude model is conservative driving,
    assert amplitude_lower < lower < -0.5          # optimistic braking: the reactance takes w_e L |i_q|
    # field weakening (negative d current) widens what q can do
    _, weakened = motor.dq_current_bounds(NEMA17, 100.0, -1.0)
    assert float(weakened) > upper


def test_dq_current_bounds_collapse_to_the_least_voltage_point_past_the_no_load_speed():
    speed = 1.05 * NO_LOAD
    lower, upper = (float(b) for b in motor.dq_current_bounds(NEMA17, speed))
    reactance = 50 * speed * 0.003
    assert lower == upper == pytest.approx(-1.5 * 0.17 * speed / (1.5 ** 2 + reactance ** 2))


@pytest.mark.parametrize("width", [0.2, 0.05, 0.01])
def test_softplus_dq_bounds_converge_to_the_hard_ones(width):
    speeds = jnp.linspace(-120.0, 120.0, 49)
    hard = np.asarray(motor.dq_current_bounds(NEMA17, speeds))
    soft = np.asarray(motor.smooth_dq_current_bounds(NEMA17, speeds, 1.0, "softplus", width))
    assert np.max(np.abs(soft - hard)) <= width * np.log(2.0) + 1e-4


def test_tanh_dq_bounds_stay_inside_the_hard_ones_and_give_away_more():
    speeds = jnp.linspace(-120.0, 120.0, 49)
    hard_lower, hard_upper = (np.asarray(b) for b in motor.dq_current_bounds(NEMA17, speeds, margin=0.8))
    lower, upper = (np.asarray(b) for b in motor.smooth_dq_current_bounds(NEMA17, speeds, 0.8, "tanh"))
    assert np.all(lower >= hard_lower - 1e-6) and np.all(upper <= hard_upper + 1e-6)
    _, soft_upper = motor.smooth_dq_current_bounds(NEMA17, speeds, 0.8, "softplus", 0.02)
    assert np.sum(hard_upper - upper) > 5 * np.sum(hard_upper - np.asarray(soft_upper))
    with pytest.raises(ValueError, match="saturation"):
        motor.smooth_dq_current_bounds(NEMA17, speeds, 0.8, "relu")


@pytest.mark.parametrize("speed, current", [(0.0, 0.0), (40.0, 1.0), (-60.0, 0.5), (80.0, -1.5)])
def test_dq_current_rate_bounds_put_the_voltage_vector_on_the_supply(speed, current):
    lower, upper = (float(b) for b in motor.dq_current_rate_bounds(NEMA17, speed, current))
    reactance = 50 * speed * 0.003
    for rate in (lower, upper):
        v_q = 0.003 * rate + 1.5 * current + 0.17 * speed
        assert np.hypot(reactance * current, v_q) == pytest.approx(24.0, rel=1e-4)
    if speed == 0.0 and current == 0.0:
        assert upper == pytest.approx(24.0 / 0.003, rel=1e-6) and lower == pytest.approx(-upper, rel=1e-6)


def test_current_use_is_the_share_of_the_bound_in_the_demanded_direction():
    use = np.asarray(motor.current_use(jnp.array([1.0, -1.0, 0.0, 0.5]), jnp.array([-2.0, -4.0, -1.0, 0.1]),
                                       jnp.array([2.0, 4.0, 1.0, 0.2])))
    np.testing.assert_allclose(use[:3], [0.5, 0.25, 0.0])
    assert use[3] == pytest.approx(2.5)
    assert float(motor.current_use(jnp.array(-0.1), 0.1, 0.2)) == np.inf
