"""Refitting the planner's model from an ordinary job (seed 5.5.1, 5.7.3): motor kt, kd and
Coulomb friction, axis Coulomb and viscous friction, by least squares through the inverse model
the planner uses (machine_models.inverse_model.required_currents, CoreXY mixing included).

    minimise  sum_n,k  w_nk (K * I_model(theta; v, a)_nk - K * I_measured_nk)^2  [+ prior terms]

K: the triangle kernel the acceleration estimate applies (job_samples.ACCEL_SPAN); the measured
current and the model's friction are filtered by it too (filtered_currents).

- Samples: every (time, motor) pair where the motor turns faster than min_speed_rad_s (at rest
  the current is whatever static friction and the position loop leave: the model's tanh
  friction says nothing about it). w_nk = 1 / (count of the motor's samples in the same signed
  speed bin), scaled to mean 1: a flat velocity distribution (seed 5.5.1), so long cruises at
  one speed do not outvote the rest.
- Held out: time blocks (every holdout_every-th block of block_s) are never fitted; the quality
  figures (the seed's MAE of predicted against measured current, and RMS) are taken on them,
  for the model the fit started from (before) and for the fitted one (after).
- Identifiability, from the Jacobian of the weighted residuals with unit-norm columns: a
  parameter whose effect on the current is below min_effect_a (RMS over the fitted samples of
  the change a 100% change in it makes), or that acts on fewer than min_samples_per_parameter
  fitted samples (a motor that moved for a second: too few time blocks for its uncertainty to
  mean anything), is "not excited"; then while the smallest singular
  value is below collinearity_limit times the largest, the parameters of that singular
  vector form a degenerate combination: it is reported, and its member the job says least
  about by nature (rotor friction before axis friction, viscous before Coulomb, kt last) is
  held at the prior. Last, while the least certain fitted parameter has a standard deviation
  above max_relative_std of max(|value|, its scale), it is held too ("weak") and the rest
  refitted. What is held is reported, never returned as fitted.
- Uncertainty: the larger of the classic covariance s^2 (J^T W J)^-1 and the time-block
  robust (sandwich) covariance, whose blocks (cov_block_s) absorb the correlation of
  neighbouring 1 kHz samples that the classic one ignores.
- ke stays from characterisation (a job's currents do not excite back-EMF: the current loop
  hides it), like R, L, masses and inertias.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import least_squares

from machine_models.inverse_model import Plant, required_currents
from machine_models.kinematics import forward_kinematics
from model_fitting.job_samples import JobSamples, PlanSamples

MOTOR_TERMS = ("kt_nm_per_a", "kd_nm_s_per_rad", "coulomb_friction_nm")
AXIS_TERMS = ("coulomb_friction_n", "viscous_friction_n_s_per_m")
# what a degenerate combination gives up first: the job's currents say least about rotor
# friction (characterisation measures it on a flywheel), then viscous terms, kt last
HOLD_ORDER = ("kd_nm_s_per_rad", "coulomb_friction_nm", "viscous_friction_n_s_per_m", "coulomb_friction_n",
              "kt_nm_per_a")
# parameter scales where the prior value is 0 (an axis without friction, the extruder)
FALLBACK_SCALE = {"kt_nm_per_a": 0.1, "kd_nm_s_per_rad": 1e-4, "coulomb_friction_nm": 0.005,
                  "coulomb_friction_n": 1.0, "viscous_friction_n_s_per_m": 1.0}


@dataclass(frozen=True)
class FitSettings:
    min_speed_rad_s: float = 1.0        # samples of a motor slower than this are not fitted
    speed_bins: int = 20                # for the flat velocity weighting
    block_s: float = 0.5                # held-out time blocks
    holdout_every: int = 5              # every 5th block held out (20%)
    cov_block_s: float = 0.1            # blocks of the robust covariance
    min_effect_a: float = 0.001         # a parameter moving the current less than this is not excited
    min_samples_per_parameter: int = 2000   # nor one that acts on fewer fitted samples (2 s of one motor)
    min_plan_error_samples: int = 200   # a motor's plan error over fewer moving samples is not reported (NaN)
    collinearity_limit: float = 0.02    # smallest / largest singular value of the unit-column Jacobian
    max_relative_std: float = 0.5       # a parameter less certain than this (std / max(|value|, scale)) is held
    prior_relative_std: float = 0.0     # > 0: the prior model enters as values +- this fraction
    weighting: str = "flat_velocity"    # flat_velocity | none

    def problems(self) -> list[str]:
        found = []
        for name in ("min_speed_rad_s", "block_s", "cov_block_s", "min_effect_a", "collinearity_limit",
                     "max_relative_std"):
            if not getattr(self, name) > 0.0:
                found.append(f"{name}: must be > 0, got {getattr(self, name)}")
        if self.min_plan_error_samples < 1:
            found.append(f"min_plan_error_samples: must be >= 1, got {self.min_plan_error_samples}")
        if self.min_samples_per_parameter < 1:
            found.append(f"min_samples_per_parameter: must be >= 1, got {self.min_samples_per_parameter}")
        if self.speed_bins < 1:
            found.append(f"speed_bins: must be >= 1, got {self.speed_bins}")
        if self.holdout_every < 2:
            found.append(f"holdout_every: must be >= 2 (1 would hold out everything), got {self.holdout_every}")
        if self.prior_relative_std < 0.0:
            found.append(f"prior_relative_std: must be >= 0, got {self.prior_relative_std}")
        if self.weighting not in ("flat_velocity", "none"):
            found.append(f"weighting: must be flat_velocity or none, got {self.weighting!r}")
        return found


@dataclass(frozen=True)
class CurrentError:
    mae_a: float
    rms_a: float
    samples: int


@dataclass
class JobFit:
    """A refit's outcome. fitted: name -> (value, std) for what the data identified; held: name
    -> value kept from the prior; degenerate, not_excited and weak say why."""
    plant: Plant                                     # the prior with the fitted values in
    prior: Plant
    fitted: dict[str, tuple[float, float]]
    held: dict[str, float]
    degenerate: list[str]
    not_excited: list[str]
    weak: list[str]                                  # fitted with a std above max_relative_std: held
    before: CurrentError                             # held-out, the prior model
    after: CurrentError                              # held-out, the fitted model
    training_rms_a: float
    samples_fitted: int
    source: str
    clock: str
    singular_values: list[float] = field(default_factory=list)
    condition: float = float("nan")
    current_source: str = "cur_q"                    # which telemetry current was fitted (JobSamples')
    plan_error: dict[str, CurrentError] = field(default_factory=dict)   # per actuator, the fitted model's
    #                                                 (plan_errors); empty where the plan was not recorded

    @property
    def identified(self) -> bool:
        return bool(self.fitted)


class NotIdentifiable(ValueError):
    """The recording identifies none of the parameters; the message says why."""


def parameter_name(group: str, member: str, term: str) -> str:
    return f"{group}.{member}.{term}"


def term_of(name: str) -> str:
    return name.rsplit(".", 1)[1]


def candidates(plant: Plant, actuator_names, axis_names) -> list[tuple[str, str, int]]:
    """(name, term, index) of every parameter a job could refit."""
    found = [(parameter_name("motors", m, t), t, i) for i, m in enumerate(actuator_names) for t in MOTOR_TERMS]
    found += [(parameter_name("axes", a, t), t, i) for i, a in enumerate(axis_names) for t in AXIS_TERMS]
    return found


def value_of(plant: Plant, name: str, index: int) -> float:
    group = plant.motors if name.startswith("motors.") else plant.axes
    return float(np.asarray(getattr(group, term_of(name)))[index])


def with_values(plant: Plant, entries, values) -> Plant:
    """plant with the given (name, term, index) entries set to values (jax-traceable)."""
    motors = {t: jnp.asarray(getattr(plant.motors, t), dtype=jnp.result_type(float)) for t in MOTOR_TERMS}
    axes = {t: jnp.asarray(getattr(plant.axes, t), dtype=jnp.result_type(float)) for t in AXIS_TERMS}
    for (name, term, index), value in zip(entries, values):
        target = motors if name.startswith("motors.") else axes
        target[term] = target[term].at[index].set(value)
    return plant._replace(motors=plant.motors._replace(**motors), axes=plant.axes._replace(**axes))


def plant_with(plant: Plant, entries, values) -> Plant:
    """with_values in numpy float64: the plant a fit hands on."""
    motors = {t: np.array(getattr(plant.motors, t), dtype=float) for t in MOTOR_TERMS}
    axes = {t: np.array(getattr(plant.axes, t), dtype=float) for t in AXIS_TERMS}
    for (name, term, index), value in zip(entries, values):
        (motors if name.startswith("motors.") else axes)[term][index] = value
    return plant._replace(motors=plant.motors._replace(**motors), axes=plant.axes._replace(**axes))


def flat_velocity_weights(speed: np.ndarray, mask: np.ndarray, bins: int) -> np.ndarray:
    """(n, k) weights: per motor, 1 / (its samples in the same signed speed bin), mean 1 over the mask."""
    weights = np.zeros_like(speed, dtype=float)
    for k in range(speed.shape[1]):
        rows = mask[:, k]
        if not rows.any():
            continue
        values = speed[rows, k]
        edges = np.histogram_bin_edges(values, bins=bins)
        which = np.clip(np.digitize(values, edges[1:-1]), 0, bins - 1)
        counts = np.bincount(which, minlength=bins)
        weights[rows, k] = 1.0 / counts[which]
    total = weights[mask]
    return weights / total.mean() if total.size else weights


def block_index(time_s: np.ndarray, block_s: float) -> np.ndarray:
    return np.floor((time_s - time_s[0]) / block_s).astype(int)


def current_error(predicted: np.ndarray, measured: np.ndarray, mask: np.ndarray) -> CurrentError:
    error = (predicted - measured)[mask]
    if not error.size:
        return CurrentError(float("nan"), float("nan"), 0)
    return CurrentError(float(np.mean(np.abs(error))), float(np.sqrt(np.mean(error * error))), int(error.size))


def plan_errors(plant: Plant, plan: PlanSamples, min_speed_rad_s: float, min_samples: int) -> tuple[CurrentError, ...]:
    """Per actuator: the current the drivers' position loops asked for (cur_cmd) against what
    plant predicts from the setpoints they followed, unfiltered, over the samples where the
    setpoint moves the motor faster than min_speed_rad_s: the current a plan made with plant
    misses as it is run (the loop's corrections, belt resonance, unmodelled terms and the model's
    own error). machine_models.margin reads it; NaN for a motor with fewer than min_samples.
    Every recorded sample counts, not only the held-out ones: the fit does not minimise this
    error (it fits the filtered measured current), and a motor that moves briefly in a job (z at
    layer changes) needs all of them."""
    velocity, acceleration = _axis_motion(plant, plan.speed, plan.acceleration)
    with jax.enable_x64(True):
        predicted = np.array(_required_currents(_float64(plant), jnp.asarray(velocity), jnp.asarray(acceleration)))
    moving = (np.isfinite(plan.speed) & np.isfinite(plan.acceleration) & np.isfinite(plan.commanded)
              & (np.abs(np.nan_to_num(plan.speed)) > min_speed_rad_s))
    errors = []
    for k in range(moving.shape[1]):
        error = current_error(predicted[:, k], plan.commanded[:, k], moving[:, k])
        errors.append(error if error.samples >= min_samples else CurrentError(float("nan"), float("nan"), error.samples))
    return tuple(errors)


_required_currents = jax.jit(required_currents)


def _float64(plant: Plant) -> Plant:
    """plant as float64 arrays (call inside jax.enable_x64)."""
    return jax.tree.map(lambda a: jnp.asarray(np.asarray(a), dtype=jnp.float64), plant)


def _axis_motion(plant: Plant, speed, acceleration):
    """Axis velocity and acceleration (n, n_axes) of actuator speed and acceleration (NaN as 0)."""
    velocity = np.asarray(forward_kinematics(plant.kinematics, np.nan_to_num(speed)))
    acceleration = np.asarray(forward_kinematics(plant.kinematics, np.nan_to_num(acceleration)))
    return velocity, acceleration


def filtered_currents(plant: Plant, velocity, acceleration, kernel):
    """Model currents (n, k) as the samples see them: the acceleration is already filtered by
    kernel (the second difference of position is), the measured current is filtered alike, and
    so is the friction here, evaluated at each sample's own speed and then filtered along time.
    Friction at a filtered speed is not filtered friction: at every reversal the two differ, and
    a fit read the difference as Coulomb and viscous terms. Exact for a model linear in the
    acceleration (the rigid machine of inverse_model: inertia times acceleration plus friction
    and gravity at the speed), which is what lets a long kernel filter the belts' resonance out."""
    friction = required_currents(plant, velocity, jnp.zeros_like(acceleration))
    inertial = required_currents(plant, velocity, acceleration) - friction
    filtered = jax.vmap(lambda column: jnp.convolve(column, kernel, mode="same"), in_axes=1, out_axes=1)(friction)
    return inertial + filtered


def predict(plant: Plant, samples: JobSamples) -> np.ndarray:
    """Model currents (n, k) at the samples' motion (filtered_currents), float64."""
    velocity, acceleration = _axis_motion(plant, samples.speed, samples.acceleration)
    with jax.enable_x64(True):
        wide = _float64(plant)
        return np.array(_filtered_currents(wide, velocity, acceleration, jnp.asarray(samples.kernel)))


_filtered_currents = jax.jit(filtered_currents)


def usable(samples: JobSamples, min_speed_rad_s: float) -> np.ndarray:
    """(n, k): finite motion and current, the motor turning, and every speed the filtered
    friction takes known (no gap within the kernel)."""
    finite = np.isfinite(samples.speed) & np.isfinite(samples.acceleration) & np.isfinite(samples.current)
    known = np.isfinite(samples.speed).all(axis=1).astype(float)
    width = len(samples.kernel)
    whole = np.convolve(known, np.ones(width), mode="same") > width - 0.5
    return finite & whole[:, None] & (np.abs(np.nan_to_num(samples.speed)) > min_speed_rad_s)


def fit_job(prior: Plant, actuator_names, axis_names, samples: JobSamples, settings: FitSettings = FitSettings(),
            prior_std: dict[str, float] | None = None) -> JobFit:
    """Refit prior's refittable parameters from samples. prior_std: standard deviations of the
    prior's values (a previous fit's) for the prior terms; else prior_relative_std of each value."""
    problems = settings.problems()
    if problems:
        raise ValueError("; ".join(problems))
    mask = usable(samples, settings.min_speed_rad_s)
    blocks = block_index(samples.time_s, settings.block_s)
    held_out = (blocks % settings.holdout_every) == settings.holdout_every // 2
    train = mask & ~held_out[:, None]
    test = mask & held_out[:, None]
    if train.sum() < 10 or test.sum() < 10:
        raise NotIdentifiable(f"too few moving samples: {int(train.sum())} to fit, {int(test.sum())} held out "
                              f"(motors turning faster than {settings.min_speed_rad_s} rad/s)")
    weights = (flat_velocity_weights(samples.speed, train, settings.speed_bins) if settings.weighting == "flat_velocity"
               else train.astype(float))
    entries = candidates(prior, actuator_names, axis_names)
    start = np.array([value_of(prior, name, index) for name, _, index in entries])
    scale = np.array([abs(v) if v != 0.0 else FALLBACK_SCALE[term] for v, (_, term, _) in zip(start, entries)])
    velocity, acceleration = _axis_motion(prior, samples.speed, samples.acceleration)
    rows = np.nonzero(train)
    root_w = np.sqrt(weights[rows])
    measured = samples.current[rows]

    with jax.enable_x64(True):
        wide = _float64(prior)
        v64, a64 = jnp.asarray(velocity), jnp.asarray(acceleration)
        kernel = jnp.asarray(samples.kernel)
        sample_of, motor_of = jnp.asarray(rows[0]), jnp.asarray(rows[1])

        def model(x_scaled, active):
            values = jnp.asarray(start).at[active].set(x_scaled * jnp.asarray(scale)[active])
            trial = with_values(wide, entries, values)
            return filtered_currents(trial, v64, a64, kernel)[sample_of, motor_of]

        model = jax.jit(model)
        model_jacobian = jax.jit(jax.jacfwd(model))
        every = np.arange(len(entries))
        full_jac = np.asarray(model_jacobian(jnp.asarray(start / scale), jnp.asarray(every))) * root_w[:, None]
        effect = np.sqrt(np.mean(full_jac ** 2, axis=0))          # A per 100% change, weighted RMS
        touched = np.sum(np.abs(full_jac) > 1e-9 * np.abs(full_jac).max(axis=0), axis=0)   # samples it moves
        excited = (effect >= settings.min_effect_a) & (touched >= settings.min_samples_per_parameter)
        not_excited = [entries[j][0] for j in every if not excited[j]]
        active = [j for j in every if excited[j]]
        degenerate, held_degenerate = [], []
        singular = []
        while active:
            columns = full_jac[:, active]
            unit = columns / np.linalg.norm(columns, axis=0)
            _, singular, vt = np.linalg.svd(unit, full_matrices=False)
            if singular[-1] >= settings.collinearity_limit * singular[0]:
                break
            direction = vt[-1]
            members = [active[i] for i in np.nonzero(np.abs(direction) > 0.2 * np.abs(direction).max())[0]]
            drop = max(members, key=lambda j: (-HOLD_ORDER.index(entries[j][1]), abs(direction[active.index(j)])))
            degenerate.append(" ~ ".join(entries[j][0] for j in members))
            held_degenerate.append(drop)
            active.remove(drop)
        if not active:
            raise NotIdentifiable("the recording identifies no parameter: "
                                  + "; ".join(filter(None, ["not excited: " + ", ".join(not_excited) if not_excited else "",
                                                            "degenerate: " + "; ".join(degenerate) if degenerate else ""])))
        def solve(active):
            """(scaled values, data residual, covariance) of the active parameters."""
            active_index = jnp.asarray(active)
            x0 = start[active] / scale[active]
            sigma_prior = None
            if prior_std or settings.prior_relative_std > 0.0:
                sigma_prior = np.array([(prior_std or {}).get(entries[j][0], settings.prior_relative_std * scale[j])
                                        / scale[j] for j in active])

            def residual(x, noise_std=None):
                r = (np.asarray(model(jnp.asarray(x), active_index)) - measured) * root_w
                if noise_std is not None:
                    r = np.concatenate([r, noise_std * (x - x0) / sigma_prior])
                return r

            def residual_jac(x, noise_std=None):
                jac = np.asarray(model_jacobian(jnp.asarray(x), active_index)) * root_w[:, None]
                if noise_std is not None:
                    jac = np.vstack([jac, np.diag(noise_std / sigma_prior)])
                return jac

            lower = np.zeros(len(active))
            lower[[i for i, j in enumerate(active) if entries[j][1] == "kt_nm_per_a"]] = 1e-3   # I = Q / kt
            result = least_squares(residual, x0, jac=residual_jac, bounds=(lower, np.inf), x_scale="jac")
            if sigma_prior is not None:
                noise = float(np.sqrt(np.mean(result.fun ** 2)))
                result = least_squares(lambda x: residual(x, noise), result.x, jac=lambda x: residual_jac(x, noise),
                                       bounds=(lower, np.inf), x_scale="jac")
            data_residual = residual(result.x)
            jac = residual_jac(result.x)
            hessian = jac.T @ jac
            if sigma_prior is not None:
                noise = float(np.sqrt(np.mean(data_residual ** 2)))
                hessian = hessian + np.diag((1.0 / sigma_prior) ** 2) * noise ** 2
            clusters = block_index(samples.time_s[rows[0]], settings.cov_block_s)
            return result.x, data_residual, _covariance(hessian, jac, data_residual, clusters, len(active))

        weak = []
        while True:
            x, data_residual, covariance = solve(active)
            relative = np.sqrt(np.diag(covariance)) / np.maximum(np.abs(x), 1.0)   # scaled units: 1 = the scale
            worst = int(np.argmax(relative))
            if relative[worst] <= settings.max_relative_std or len(active) == 1:
                break
            weak.append(entries[active[worst]][0])
            active.pop(worst)
    values = start.copy()
    values[active] = x * scale[active]
    std = np.sqrt(np.diag(covariance)) * scale[active]
    fitted_plant = plant_with(prior, entries, values)
    before = current_error(predict(prior, samples), samples.current, test)
    after = current_error(predict(fitted_plant, samples), samples.current, test)
    fitted = {entries[j][0]: (float(values[j]), float(s)) for j, s in zip(active, std)}
    held = {entries[j][0]: float(start[j]) for j in every if j not in active}
    plan_error = {} if samples.plan is None else dict(zip(actuator_names, plan_errors(
        fitted_plant, samples.plan, settings.min_speed_rad_s, settings.min_plan_error_samples)))
    return JobFit(fitted_plant, prior, fitted, held, degenerate, not_excited, weak, before, after,
                  float(np.sqrt(np.mean((data_residual / root_w) ** 2))),
                  int(train.sum()), samples.source, samples.clock, [float(s) for s in singular],
                  float(singular[0] / singular[-1]) if len(singular) else float("nan"), samples.current_source,
                  plan_error)


def _covariance(hessian, jac, residual, clusters, n_params) -> np.ndarray:
    """max(classic, time-block robust) covariance of the scaled parameters, per diagonal entry
    (the off-diagonals of the classic one, the diagonal raised where the robust one is larger)."""
    inverse = np.linalg.pinv(hessian)
    dof = max(len(residual) - n_params, 1)
    classic = inverse * float(residual @ residual) / dof
    scores = jac * residual[:, None]
    groups = np.unique(clusters)
    sums = np.stack([scores[clusters == g].sum(axis=0) for g in groups])
    correction = len(groups) / max(len(groups) - 1, 1)
    robust = inverse @ (sums.T @ sums) @ inverse * correction
    raise_by = np.sqrt(np.maximum(np.diag(robust), np.diag(classic)) / np.maximum(np.diag(classic), 1e-300))
    return classic * np.outer(raise_by, raise_by)
