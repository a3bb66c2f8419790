"""The current margin to plan with, following the model's certainty (issue 7, section 3).

model_margin (0.8 by default) keeps 20% of every driver's current in reserve because the model
may be wrong. A refit says how wrong it is: the held-out current-prediction error. Rules (the
planners' parameter margin_rule):

- fixed: the configured margin, whatever the fit says (what the planners did before refits);
- model_error: 1 - k sigma / I_limit, sigma the held-out RMS error of the current prediction,
  k the planners' margin_sigmas (3 by default) and I_limit the smallest driver current limit
  of the machine: a current the plan puts at margin x I_limit is then within the limit unless
  the model is off by more than k sigma there.
  Clipped to [MIN_MARGIN, MAX_MARGIN]: below 0.5 a model is too poor to plan with (refit it,
  plan with the fixed margin); above 0.95 the unmodelled (position-loop corrections, cogging,
  current ripple) is larger than any fit error says, and the drivers' own limit sits there.
  Without a fit error (a nominal model: NaN) model_error falls back to the fixed margin.

A pure function: the planners call it with what ModelParams carries (fit_error_a, the held-out
RMS) and their configured margin.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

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


def current_margin(rule: str, fixed_margin: float, current_limit_a: float, error_rms_a: float = math.nan,
                   sigmas: float = DEFAULT_SIGMAS) -> Margin:
    """The margin to plan with under rule; ValueError names a bad argument."""
    if rule_problem(rule):
        raise ValueError(f"margin rule {rule_problem(rule)}")
    if not 0.0 < fixed_margin <= 1.0:
        raise ValueError(f"fixed margin must be in (0, 1], got {fixed_margin}")
    if not current_limit_a > 0.0:
        raise ValueError(f"current limit must be > 0 A, got {current_limit_a}")
    if not sigmas > 0.0:
        raise ValueError(f"sigmas must be > 0, got {sigmas}")
    if rule == "fixed":
        return Margin(fixed_margin, rule, f"fixed {fixed_margin:g}")
    if not math.isfinite(error_rms_a):
        return Margin(fixed_margin, "fixed", f"model_error without a fit error: fixed {fixed_margin:g}")
    if error_rms_a < 0.0:
        raise ValueError(f"current error must be >= 0 A, got {error_rms_a}")
    raw = 1.0 - sigmas * error_rms_a / current_limit_a
    value = min(MAX_MARGIN, max(MIN_MARGIN, raw))
    clipped = "" if value == raw else f", clipped to [{MIN_MARGIN}, {MAX_MARGIN}]"
    return Margin(value, rule, f"1 - {sigmas:g} x {error_rms_a:.4f} A / {current_limit_a:g} A = {raw:.3f}{clipped}")
