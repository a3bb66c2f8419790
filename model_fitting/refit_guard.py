"""The guard between a refit and the planners: a model is published only if it is plausible
and predicts the held-out current better than the model it would replace.

Plausibility, against the machine's configured (nominal) model, not the prior, so that a run
of refits cannot walk away from the datasheet step by step:
- kt within [KT_RANGE] x nominal: a motor 50% off its datasheet is a wiring or config error,
  not something to plan with;
- friction terms (motor kd and Coulomb, axis Coulomb and viscous) >= 0 and at most
  FRICTION_FACTOR x nominal (or FRICTION_FACTOR x the fallback scale where nominal is 0):
  more is a mechanical fault to fix, not a model;
- every fitted value finite, with a standard deviation at most max_relative_std of it (or
  of the parameter's scale where it is near 0).
Improvement: held-out RMS after <= (1 - min_improvement) x before.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from machine_models.inverse_model import Plant
from model_fitting.job_fit import FALLBACK_SCALE, JobFit, term_of

KT_RANGE = (0.5, 1.5)
FRICTION_FACTOR = 5.0


@dataclass(frozen=True)
class Verdict:
    accepted: bool
    reasons: tuple[str, ...]        # why not (empty when accepted)


def nominal_value(nominal: Plant, name: str, actuator_names, axis_names) -> float:
    group, member, term = name.split(".")
    if group == "motors":
        return float(np.asarray(getattr(nominal.motors, term))[list(actuator_names).index(member)])
    return float(np.asarray(getattr(nominal.axes, term))[list(axis_names).index(member)])


def judge(fit: JobFit, nominal: Plant, actuator_names, axis_names, min_improvement: float = 0.0,
          max_relative_std: float = 0.5) -> Verdict:
    reasons = []
    for name, (value, std) in fit.fitted.items():
        term = term_of(name)
        reference = nominal_value(nominal, name, actuator_names, axis_names)
        scale = abs(reference) or FALLBACK_SCALE[term]
        if not (np.isfinite(value) and np.isfinite(std)):
            reasons.append(f"{name}: not finite ({value}, std {std})")
            continue
        if term == "kt_nm_per_a":
            low, high = KT_RANGE[0] * reference, KT_RANGE[1] * reference
        else:
            low, high = 0.0, FRICTION_FACTOR * scale
        if not low <= value <= high:
            reasons.append(f"{name}: {value:.6g} outside the plausible [{low:.6g}, {high:.6g}]")
        if std > max_relative_std * max(abs(value), scale):
            reasons.append(f"{name}: std {std:.3g} exceeds {max_relative_std:g} of {max(abs(value), scale):.3g}")
    if not fit.after.rms_a <= (1.0 - min_improvement) * fit.before.rms_a:
        reasons.append(f"held-out RMS current error {fit.after.rms_a:.4f} A is not below "
                       f"{1.0 - min_improvement:g} x {fit.before.rms_a:.4f} A of the model it would replace")
    return Verdict(not reasons, tuple(reasons))
