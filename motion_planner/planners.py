"""Planners by name, loaded the way Klipper's toolhead loads a kinematics module by name
(klippy/toolhead.py: importlib.import_module('kinematics.' + name), then load_kinematics()).

Each registered module exposes one function, `load_planner(machine, options) -> (planner,
sampler)`, returning a fresh pair for one job that implements motion_planner.setpoint_schedule's
Planner and Sampler. options is a mapping of settings (the node's parameters, or the command
line's): every module reads `sample_interval_s` and the keys of its own, and ignores the rest.
"""
from __future__ import annotations

import importlib
from typing import Mapping

from machine_models.config import MachineConfig

PLANNERS = {
    "trapezoid": "motion_planner.trapezoid",
    "optimizer": "motion_planner.optimizer",
}


class PlannerLoadError(ValueError):
    """The planner name is unknown, or its module cannot be loaded; the message says which."""


def known() -> str:
    return ", ".join(PLANNERS)


def planner_module(name: str):
    """The module registered under name, imported."""
    module_name = PLANNERS.get(name)
    if module_name is None:
        raise PlannerLoadError(f"unknown planner {name!r}; known planners: {known()}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise PlannerLoadError(f"planner {name!r}: cannot import {module_name} ({error}); "
                               f"known planners: {known()}") from error
    if not callable(getattr(module, "load_planner", None)):
        raise PlannerLoadError(f"planner {name!r}: {module_name} has no load_planner(machine, options); "
                               f"known planners: {known()}")
    return module


def load_planner(name: str, machine: MachineConfig, options: Mapping):
    """(planner, sampler) of the planner registered under name, for one job on machine."""
    return planner_module(name).load_planner(machine, options)


def planner_problem(name: str) -> str | None:
    """Why name cannot be loaded, or None: for validating a parameter or an option."""
    try:
        planner_module(name)
    except PlannerLoadError as error:
        return str(error)
    return None
