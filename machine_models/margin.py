"""The current margin to plan with, following the model's certainty (issue 7, section 3).

model_margin (0.8 by default) keeps 20% of every driver's current in reserve because the plan's
current prediction may be wrong. A refit says how wrong it is as the drivers run a plan: per
motor, the RMS of the current the position loop asked for against what the model predicts from
the setpoints (ModelParams.plan_error_a, model_fitting.job_fit.plan_errors). Rules (the
planners' parameter margin_rule):

- fixed: the configured margin, whatever the fit says (what the planners did before refits);
- model_error: min over motors of 1 - k sigma_m / I_limit_m, sigma_m that motor's plan error,
  k the planners' margin_sigmas (3 by default) and I_limit_m its driver's current limit: a
  current the plan puts at margin x I_limit then stays within the limit unless the loop needs
  more than k sigma beyond the prediction there.
  Clipped to [MIN_MARGIN, MAX_MARGIN]: below 0.5 a model is too poor to plan with (refit it,
  plan with the fixed margin); above 0.95 the drivers' own limit sits too close.
  Without a plan error for every motor (a nominal model, or a motor that hardly moved in the
  recording) the rule keeps the fixed margin: nothing vouches for that motor.

Why not the fit's held-out error (ModelParams.fit_error_a): it is the error of the *filtered*
measured current (the fit's kernel removes the position loop's ringing to see the rigid model),
0.004 A on the simulated printer, and 3 sigma of it put the margin at the clip, 0.95, where
pass 2 of `make run` met the current limit more often than pass 1 (62 samples against 44;
docs/refitting.md). The
loop's corrections on top of the plan are what the reserve is for, and only the raw request sees
them (0.12 A RMS on the printer's a and b).

A pure function: the planners call it with what ModelParams carries and their configured margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

RULES = ("fixed", "model_error")
MIN_MARGIN = 0.5
MAX_MARGIN = 0.95
DEFAULT_SIGMAS = 3.0


@dataclass(frozen=True)
class Margin:
    value: float                    # fraction of the drivers' current to plan with
    rule: str                       # the rule that produced it
    reason: str                     # one line: how


def rule_problem(rule: str) -> str | None:
    """Why rule is not a margin rule, or None."""
    return None if rule in RULES else f"must be one of {', '.join(RULES)}, got {rule!r}"


def current_margin(rule: str, fixed_margin: float, current_limits_a: Sequence[float],
                   plan_errors_a: Sequence[float] = (), names: Sequence[str] = (),
                   sigmas: float = DEFAULT_SIGMAS) -> Margin:
    """The margin to plan with under rule, from each motor's current limit and plan error (RMS, A;
    empty or NaN where unknown); names label the motors in the reason. ValueError names a bad
    argument."""
    if rule_problem(rule):
        raise ValueError(f"margin rule {rule_problem(rule)}")
    if not 0.0 < fixed_margin <= 1.0:
        raise ValueError(f"fixed margin must be in (0, 1], got {fixed_margin}")
    limits = [float(limit) for limit in current_limits_a]
    if not limits or not all(limit > 0.0 for limit in limits):
        raise ValueError(f"current limits must be > 0 A, got {limits}")
    if not sigmas > 0.0:
        raise ValueError(f"sigmas must be > 0, got {sigmas}")
    if rule == "fixed":
        return Margin(fixed_margin, rule, f"fixed {fixed_margin:g}")
    names = list(names) or [str(k) for k in range(len(limits))]
    errors = [float(error) for error in plan_errors_a]
    if len(errors) != len(limits):
        return Margin(fixed_margin, "fixed", f"model_error without a plan error: fixed {fixed_margin:g}")
    unknown = [name for name, error in zip(names, errors) if not math.isfinite(error)]
    if unknown:
        return Margin(fixed_margin, "fixed", f"model_error without a plan error for {', '.join(unknown)}: "
                                             f"fixed {fixed_margin:g}")
    if any(error < 0.0 for error in errors):
        raise ValueError(f"plan errors must be >= 0 A, got {errors}")
    raws = [1.0 - sigmas * error / limit for error, limit in zip(errors, limits)]
    worst = min(range(len(raws)), key=raws.__getitem__)
    raw = raws[worst]
    value = min(MAX_MARGIN, max(MIN_MARGIN, raw))
    clipped = "" if value == raw else f", clipped to [{MIN_MARGIN}, {MAX_MARGIN}]"
    return Margin(value, rule, f"1 - {sigmas:g} x {errors[worst]:.4f} A / {limits[worst]:g} A "
                               f"(motor {names[worst]}) = {raw:.3f}{clipped}")
