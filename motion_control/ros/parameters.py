"""Declared, validated node parameters.

Each node lists ParamSpecs. The validators run on the values given at start-up (--ros-args -p,
--params-file) and on every later set; a bad value is refused with the reason, and at start-up
the node exits with that reason instead of running with a default the user did not ask for.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult

Validator = Callable[[Any], str | None]  # returns the reason a value is refused, or None


@dataclass(frozen=True)
class ParamSpec:
    name: str
    default: Any
    description: str
    validate: Validator | None = None
    read_only: bool = False


def above(limit: float) -> Validator:
    def check(value):
        if not _finite_number(value) or value <= limit:
            return f"must be a finite number > {limit:g}, got {value!r}"
        return None
    return check


def at_least(limit: float) -> Validator:
    def check(value):
        if not _finite_number(value) or value < limit:
            return f"must be a finite number >= {limit:g}, got {value!r}"
        return None
    return check


def within(low: float, high: float) -> Validator:
    def check(value):
        if not _finite_number(value) or not low <= value <= high:
            return f"must be in [{low:g}, {high:g}], got {value!r}"
        return None
    return check


def one_of(*choices: str) -> Validator:
    def check(value):
        return None if value in choices else f"must be one of {', '.join(choices)}, got {value!r}"
    return check


def non_empty(value) -> str | None:
    return None if isinstance(value, str) and value.strip() else "must not be empty"


def _finite_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class ParameterError(RuntimeError):
    """A start-up parameter was refused; the message names it and says why."""


def declare(node, specs: Iterable[ParamSpec], extra_check: Callable[[dict], str | None] | None = None) -> dict:
    """Declare specs on node with descriptors and validation; return {name: value}.

    extra_check sees the whole would-be parameter set (for checks across parameters, e.g. loading
    a machine file) and returns a reason to refuse, or None.
    """
    specs = list(specs)
    by_name = {spec.name: spec for spec in specs}
    values: dict[str, Any] = {}

    def on_set(parameters):
        proposed = dict(values)
        for parameter in parameters:
            spec = by_name.get(parameter.name)
            if spec is None:
                continue
            value = parameter.value
            if isinstance(spec.default, float) and isinstance(value, int) and not isinstance(value, bool):
                value = float(value)  # `lead_s:=1` means 1.0; refusing it would only annoy
            if isinstance(spec.default, float) and not isinstance(value, float):
                return SetParametersResult(successful=False,
                                           reason=f"{parameter.name}: must be a number, got {value!r}")
            reason = spec.validate(value) if spec.validate else None
            if reason:
                return SetParametersResult(successful=False, reason=f"{parameter.name}: {reason}")
            proposed[parameter.name] = value
        if extra_check and len(proposed) == len(specs):
            reason = extra_check(proposed)
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        values.update(proposed)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)
    from rclpy.exceptions import InvalidParameterValueException
    for spec in specs:
        # Floats are dynamically typed so that an integer literal is accepted (and checked above).
        descriptor = ParameterDescriptor(description=spec.description, read_only=spec.read_only,
                                         dynamic_typing=isinstance(spec.default, float))
        try:
            node.declare_parameter(spec.name, spec.default, descriptor)
        except InvalidParameterValueException as error:
            raise ParameterError(_refusal_reason(error, spec.name)) from None
    return values


def _refusal_reason(error: Exception, name: str) -> str:
    text = str(error.args[0]) if error.args else str(error)
    marker = "Reason: "
    return text[text.index(marker) + len(marker):] if marker in text else f"{name}: {text}"
