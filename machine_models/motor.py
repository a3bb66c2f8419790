"""Motor model (seed 5.3.1, eq. 5.2 and 5.3) and the currents a driver can deliver (5.6.1.3).

Pure JAX functions of MotorParams. Every argument broadcasts, so one call serves a single motor
(scalar parameters), one sample per actuator (n_actuators,) or a time series (..., n_actuators).
Speeds are mechanical rotor speeds in rad/s, positive in the actuator's positive direction.

Two sets of current bounds:
- current_bounds: the seed's hard-clipped amplitude model (V - ke w) / Z.
- smooth_current_bounds: the seed's tanh saturations (eq. 5.6), differentiable everywhere, for
  the optimizer's cost. They are conservative (inside the hard bounds) wherever |w| < V/ke.
- soft_current_bounds: the hard model with softplus corners, also differentiable, but within
  a chosen width of the hard bounds (eq. 5.6 gives away over half the braking current at speed).
- dq_current_bounds: the exact steady-state q-current bounds of a dq current loop, the judge
  the planners use; smooth_dq_current_bounds is its differentiable twin for the optimizer's
  cost, with softplus corners (converging to it) or the seed's tanh saturation.
- dq_current_rate_bounds: the dI_q/dt a dq loop can reach at speed and current (seed 5.6.1.3's
  future work), and current_use: how much of the available current a required one takes.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from machine_models.friction import SMOOTH_RAD_S, actuator_friction_torque
from machine_models.params import MotorParams


def electrical_speed(motor: MotorParams, speed):
    """w_e = p * w: 50 pole pairs make a stepper's windings see 50x the rotor speed."""
    return motor.pole_pairs * jnp.asarray(speed)


def impedance(motor: MotorParams, speed):
    """Z(w) = sqrt(R^2 + (w_e L)^2) in ohm; equals R at standstill."""
    reactance = electrical_speed(motor, speed) * motor.inductance_h
    return jnp.sqrt(motor.resistance_ohm ** 2 + reactance ** 2)


def potential_voltage(motor: MotorParams, applied_voltage, speed):
    """V_p = V_a - ke * w: what is left of the applied voltage after back-EMF."""
    return applied_voltage - motor.ke_v_s_per_rad * jnp.asarray(speed)


def steady_current(motor: MotorParams, applied_voltage, speed):
    """I_ss = V_p / Z (eq. 5.2): current amplitude at constant applied voltage and speed.

    This is the phasor view (phase currents alternate at w_e). The scalar current_rate ODE has
    no reactance and settles at V_p / R instead, so a simulator integrating it lets the motor
    deliver more at speed than the bounds below assume: they stay on the safe side."""
    return potential_voltage(motor, applied_voltage, speed) / impedance(motor, speed)


def current_rate(motor: MotorParams, applied_voltage, current, speed):
    """dI/dt = (V_p - R I) / L in A/s (eq. 5.2)."""
    drop = motor.resistance_ohm * current
    return (potential_voltage(motor, applied_voltage, speed) - drop) / motor.inductance_h


def torque(motor: MotorParams, current):
    """Q = kt * I in N*m (eq. 5.3)."""
    return motor.kt_nm_per_a * current


def rotor_acceleration(motor: MotorParams, current, speed, load_torque=0.0, smooth_rad_s=SMOOTH_RAD_S):
    """dw/dt = (kt I - Fc(w) - Q_load) / J in rad/s^2.

    Eq. 5.3 has only kd * w; the configured rotor Coulomb friction is added through Fc, the same
    friction law the inverse model uses, so the two agree. With coulomb_friction_nm = 0 and no
    load this is the seed's equation, whose constant-current steady speed is kt I / kd."""
    friction = actuator_friction_torque(motor, speed, smooth_rad_s)
    return (torque(motor, current) - friction - load_torque) / motor.rotor_inertia_kg_m2


def current_bounds(motor: MotorParams, speed, margin=1.0):
    """Hard (I_min, I_max) in A the driver can reach in steady state at rotor speed w.

    I_max = clip((+V - ke w) / Z, -I_lim, I_lim), I_min = clip((-V - ke w) / Z, -I_lim, I_lim).
    Signs: with w > 0 back-EMF eats into positive current (accelerating forward) and adds to
    negative current (braking: the back-EMF drives the current the way we want). Beyond
    w = V/ke even I_max < 0: the motor generates whatever we do. Negative speed mirrors this:
    I_max(-w) = -I_min(w).

    (V - ke w)/Z is the seed's magnitude model. For an ideal dq current loop with Id = 0 the
    exact steady-state condition is (R I + ke w)^2 + (w_e L I)^2 <= V^2 (dq_current_bounds).
    Driving (I > 0 at w > 0) this bound satisfies it (R <= Z); braking it does not: the back-EMF
    helps only through R, while the reactance w_e L I takes voltage either way, so I_min is
    optimistic at speed (-2.5 A allowed at 100 rad/s where -1.24 A can be held on the printer's
    motors). The simulated firmware limits with dq_current_bounds, and the planners judge with
    it (envelope.acceleration_interval, inverse_model.current_excess).

    margin in (0, 1] keeps a reserve: each bound moves towards zero by that factor when it has
    its usual sign, and stays put when over-speed has flipped it, so the margined interval always
    lies inside the hard one."""
    z = impedance(motor, speed)
    limit = motor.current_limit_a
    upper = jnp.clip(potential_voltage(motor, motor.supply_voltage_v, speed) / z, -limit, limit)
    lower = jnp.clip(potential_voltage(motor, -motor.supply_voltage_v, speed) / z, -limit, limit)
    return apply_margin(lower, upper, margin)


def apply_margin(lower, upper, margin):
    """Each bound moved towards zero by `margin` when it has its usual sign (lower < 0 < upper),
    left where over-speed has flipped it: the margined interval always lies inside the hard one."""
    return jnp.maximum(lower, margin * lower), jnp.minimum(upper, margin * upper)


def dq_current_bounds(motor: MotorParams, speed, current_d=0.0, voltage=None, margin=1.0):
    """(I_q min, I_q max) in A a dq current loop can hold in steady state at rotor speed w with
    d current I_d, the voltage vector within |v| <= voltage (default: the supply).

    Steady state of the dq winding: v_d = R I_d - X I_q, v_q = R I_q + X I_d + E (X = w_e L,
    E = ke w), so |v|^2 <= V^2 is Z^2 I_q^2 + 2 R E I_q + R^2 I_d^2 + (X I_d + E)^2 - V^2 <= 0.
    Unlike current_bounds (the seed's amplitude model) this is the q current itself: at speed
    the reactance takes most of the voltage, and braking is as limited as driving (w_e L I
    alone is 56 V at 150 rad/s and 2.5 A on a 3 mH, 50 pole-pair stepper). Where no I_q
    satisfies it (E beyond about V Z / X with I_d = 0: only field weakening would help) both
    bounds are the I_q of the smallest voltage, -R E / Z^2. Clipped to the current limit, then
    margined as current_bounds is (apply_margin)."""
    centre, half_width_squared = _dq_voltage_circle(motor, speed, current_d, voltage)
    half_width = jnp.sqrt(jnp.maximum(half_width_squared, 0.0))
    limit = motor.current_limit_a
    lower = jnp.clip(centre - half_width, -limit, limit)
    upper = jnp.clip(centre + half_width, -limit, limit)
    return apply_margin(lower, upper, margin)


def _dq_voltage_circle(motor: MotorParams, speed, current_d=0.0, voltage=None):
    """(centre, half_width^2) in A, A^2 of the I_q interval the voltage allows (dq_current_bounds);
    half_width^2 < 0 where no I_q fits."""
    supply = motor.supply_voltage_v if voltage is None else voltage
    resistance = motor.resistance_ohm
    reactance = electrical_speed(motor, speed) * motor.inductance_h
    emf = motor.ke_v_s_per_rad * jnp.asarray(speed)
    z2 = resistance * resistance + reactance * reactance
    rest = (resistance * current_d) ** 2 + (reactance * current_d + emf) ** 2 - supply * supply
    return -resistance * emf / z2, ((resistance * emf) ** 2 - z2 * rest) / (z2 * z2)


SATURATIONS = ("softplus", "tanh")


def smooth_dq_current_bounds(motor: MotorParams, speed, margin=1.0, saturation="softplus", width_a=0.05):
    """Differentiable (I_q min, I_q max) in A of dq_current_bounds (I_d = 0), for the optimizer.

    saturation "softplus": the square root of the voltage circle and the current-limit clip get
    softplus corners of width_a: within about width_a * ln 2 of the hard bounds (inside them at
    the current limit) and converging to them as width_a -> 0. Only near the no-load speed,
    where the voltage circle closes, is the smooth interval the wider, by at most width_a.
    saturation "tanh": the seed's form (eq. 5.6), limit * tanh(bound / limit) on the exact
    voltage bound: never outside the hard bounds, but it gives away current well before the
    limit (tanh(1) = 0.76: a bound the voltage puts at the limit keeps 76% of it).
    saturation is a Python string, fixed when a function is traced."""
    if saturation not in SATURATIONS:
        raise ValueError(f"saturation must be one of {SATURATIONS}, got {saturation!r}")
    centre, half_width_squared = _dq_voltage_circle(motor, speed)
    limit = motor.current_limit_a
    if saturation == "softplus":
        # sqrt(softplus) keeps a finite gradient where the circle closes (sqrt(max(x, 0)) has none).
        squared_width = width_a * width_a
        half_width = jnp.sqrt(squared_width * jax.nn.softplus(half_width_squared / squared_width))
        # One corner each: the lower bound never nears +limit, nor the upper one -limit.
        lower = centre - half_width + width_a * jax.nn.softplus((half_width - centre - limit) / width_a)
        upper = centre + half_width - width_a * jax.nn.softplus((centre + half_width - limit) / width_a)
    else:
        half_width = jnp.sqrt(jnp.maximum(half_width_squared, 0.0) + 1e-12 * limit * limit)
        lower = jnp.tanh((centre - half_width) / limit) * limit
        upper = jnp.tanh((centre + half_width) / limit) * limit
    return apply_margin(lower, upper, margin)


def dq_current_rate_bounds(motor: MotorParams, speed, current_q, voltage=None):
    """(min, max) dI_q/dt in A/s a dq loop holding I_d = 0 can reach at rotor speed w and I_q.

    With I_d held at 0: v_d = -X I_q (X = w_e L) and L dI_q/dt = v_q - R I_q - E (E = ke w).
    |v| <= V leaves |v_q| <= sqrt(V^2 - (X I_q)^2), so dI_q/dt spans
    [(-sqrt(V^2 - (X I_q)^2) - R I_q - E) / L, (+sqrt(V^2 - (X I_q)^2) - R I_q - E) / L].
    At rest with no current it is eq. 5.7's +-V/L. Where X |I_q| > V the loop cannot hold that
    current at all; both bounds are then the natural rate (-R I_q - E) / L. The square root is
    floored at 1e-6 V so its gradient stays finite where the voltage runs out."""
    supply = motor.supply_voltage_v if voltage is None else voltage
    reactance = electrical_speed(motor, speed) * motor.inductance_h
    current_q = jnp.asarray(current_q)
    spare = jnp.sqrt(jnp.maximum(supply * supply - (reactance * current_q) ** 2, 1e-12 * supply * supply))
    natural = -motor.resistance_ohm * current_q - motor.ke_v_s_per_rad * jnp.asarray(speed)
    return (natural - spare) / motor.inductance_h, (natural + spare) / motor.inductance_h


def current_use(required, lower, upper):
    """Fraction of the available current a required one takes, in its own direction (>= 0):
    required / upper when positive, required / lower when negative; 1 is at the bound, above 1
    outside it. Where the bound on that side has the wrong sign (over-speed: the motor cannot
    push that way at all) any demand counts as inf."""
    required = jnp.asarray(required)
    bound = jnp.where(required >= 0, upper, lower)
    possible = bound * jnp.sign(required) > 0
    ratio = jnp.abs(required) / jnp.where(possible, jnp.abs(bound), 1.0)
    return jnp.where(possible, ratio, jnp.where(required == 0, 0.0, jnp.inf))


def _smooth_bound(motor: MotorParams, voltage, speed):
    """One side of eq. 5.6 for a signed supply voltage (+V for I_max, -V for I_min).

    The seed writes the back-EMF as ke * w_e (electrical speed); ke is per mechanical rad/s
    (V_p = V_a - ke w_m in eq. 5.2, and ke = kt in SI units), so mechanical speed is used here:
    with w_e the bound would reach zero at 1/50th of the real no-load speed."""
    v_max = jnp.tanh(potential_voltage(motor, voltage, speed) / voltage) * voltage
    limit = motor.current_limit_a
    return jnp.tanh(v_max / impedance(motor, speed) / limit) * limit


def smooth_current_bounds(motor: MotorParams, speed):
    """Smooth (I_min, I_max) in A, the seed's eq. 5.6 and its negative-voltage twin.

    tanh saturates the voltage and the current limit without killing gradients. |tanh x| <= |x|
    pulls both bounds towards zero: below the hard ones while |w| < V/ke. Past that speed (where
    the hard I_max is already negative) the smooth I_max is the higher, so it is not a judge."""
    supply = motor.supply_voltage_v
    return _smooth_bound(motor, -supply, speed), _smooth_bound(motor, supply, speed)


def soft_clip(value, lower, upper, width):
    """clip(value, lower, upper) with softplus corners of `width`: differentiable, within
    width * ln 2 of the hard clip, and pulled inwards near each limit."""
    above = width * jax.nn.softplus((value - upper) / width)
    below = width * jax.nn.softplus((lower - value) / width)
    return value - above + below


def soft_current_bounds(motor: MotorParams, speed, width_a=0.05):
    """Smooth (I_min, I_max) in A that converge to the hard bounds as width_a -> 0.

    The sharper saturation the seed names as future work (5.6.1.3). eq. 5.6's first tanh caps
    the usable voltage at V, so it throws away the back-EMF's help when braking: at -150 rad/s
    it allows 1 A of braking current where the hard model allows 2.2 A. Here only the current
    limit is softened, by width_a."""
    z = impedance(motor, speed)
    limit = motor.current_limit_a
    upper = potential_voltage(motor, motor.supply_voltage_v, speed) / z
    lower = potential_voltage(motor, -motor.supply_voltage_v, speed) / z
    return soft_clip(lower, -limit, limit, width_a), soft_clip(upper, -limit, limit, width_a)


def standstill_current_rate_limit(motor: MotorParams):
    """Eq. 5.7: |dI/dt| <= V / L in A/s, exact only at zero speed and zero current."""
    return motor.supply_voltage_v / motor.inductance_h


def current_rate_bounds(motor: MotorParams, speed, current=0.0):
    """(min, max) dI/dt in A/s with back-EMF and the resistive drop (the seed's future work).

    Applied voltage spans [-V, +V]: dI/dt spans [(-V - ke w - R I)/L, (V - ke w - R I)/L].
    current = 0 gives V_p/L with V_p = V - ke w; at w = 0 both reduce to eq. 5.7."""
    supply = motor.supply_voltage_v
    return (current_rate(motor, -supply, current, speed),
            current_rate(motor, supply, current, speed))

