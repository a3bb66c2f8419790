"""The optimizing solver's settings, validated where they are read.

Two kinds: `iterations` and `saturation` shape the compiled program (changing them compiles
anew); every other value reaches the compiled solver as an argument (SolverKnobs), so tuning
them, like swapping the model, never recompiles.
"""
from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

from machine_models.motor import SATURATIONS


class SolverKnobs(NamedTuple):
    """The numeric settings as the jitted solver takes them (a pytree of scalars)."""
    learning_rate: float
    dt_min_s: float
    dt_max_s: float
    current_weight: float
    didt_weight: float
    violation_blend: float
    bound_width_a: float
    didt_interval_s: float


@dataclasses.dataclass(frozen=True)
class SolverSettings:
    iterations: int = 20             # Adam steps per solve, all inside one jax.lax.scan (from the reference, 20 settle within the limits)
    learning_rate: float = 0.01      # Adam step in the logit of v / speed_limit
    dt_min_s: float = 1e-5           # soft band for a step's duration (seed 5.6.1.1)
    dt_max_s: float = 2.0
    current_weight: float = 1000.0   # cost of a mean current violation of one current limit, per unit time cost
    didt_weight: float = 100.0       # the same for dI/dt, normalised by the standstill V / L
    violation_blend: float = 0.002   # softplus blend width of a violation, in units of the normaliser
    bound_width_a: float = 0.02      # softplus corner width of the smooth dq current bounds (A)
    didt_interval_s: float = 0.001   # dI/dt is differenced over this much time: the setpoint interval the drivers see
    saturation: str = "softplus"     # softplus | tanh (the seed's eq. 5.6 form)
    violation_tolerance: float = 0.02   # health: required within (1 + this) x margin x scale x available
    convergence_tolerance: float = 1e-3  # health: relative cost change over the last tenth of the steps

    def __post_init__(self):
        positive = ("learning_rate", "dt_min_s", "dt_max_s", "violation_blend", "bound_width_a",
                    "didt_interval_s", "violation_tolerance", "convergence_tolerance")
        for key in positive:
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ValueError(f"solver.{key} must be a finite number > 0, got {value!r}")
        for key in ("current_weight", "didt_weight"):
            value = getattr(self, key)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"solver.{key} must be a finite number >= 0, got {value!r}")
        if not isinstance(self.iterations, int) or isinstance(self.iterations, bool) or self.iterations < 1:
            raise ValueError(f"solver.iterations must be an integer >= 1, got {self.iterations!r}")
        if self.dt_max_s <= self.dt_min_s:
            raise ValueError(f"solver.dt_max_s must exceed solver.dt_min_s ({self.dt_min_s}), got {self.dt_max_s}")
        if self.saturation not in SATURATIONS:
            raise ValueError(f"solver.saturation must be one of {SATURATIONS}, got {self.saturation!r}")

    @classmethod
    def from_parameters(cls, parameters: dict, prefix: str = "solver."):
        """Settings from flat `prefix + name` parameters (a node's or a YAML file's); unknown
        keys under the prefix are refused by name, missing ones keep their defaults."""
        names = {field.name for field in dataclasses.fields(cls)}
        given = {key[len(prefix):]: value for key, value in parameters.items() if key.startswith(prefix)}
        unknown = sorted(set(given) - names)
        if unknown:
            raise ValueError(f"unknown solver parameter(s): {', '.join(prefix + name for name in unknown)}")
        return cls(**given)

    def knobs(self) -> SolverKnobs:
        return SolverKnobs(*(float(getattr(self, name)) for name in SolverKnobs._fields))
