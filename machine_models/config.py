"""Machine configuration: read a machine YAML (ros__parameters form) and validate every value.

The same validation serves files (load_machine) and ROS parameters (machine_from_parameters),
so a node refuses exactly what the CLI refuses, with the same reason.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np
import yaml

from machine_models import kinematic_matrix
from machine_models.params import AxisParams, KinematicParams, MotorParams
from machine_models.tool_table import UNIT_M, ToolTableError, read_tool_table

PREFIX = "machine."


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names the key and the reason."""


LIMIT_SOURCES = ("config", "models")


@dataclass(frozen=True)
class Limits:
    """Trapezoid-planner limits: per axis, per actuator (0 = none) and for corners.

    source "models": max_velocity_m_s and max_accel_m_s2 are derived from the motor and axis
    models so that required current stays within model_margin of what is available."""
    source: str
    model_margin: float
    max_velocity_m_s: np.ndarray
    max_accel_m_s2: np.ndarray
    actuator_max_velocity_rad_s: np.ndarray
    actuator_max_accel_rad_s2: np.ndarray
    rapid_velocity_m_s: float
    junction_deviation_m: float
    square_corner_velocity_m_s: float
    blend_tolerance_m: float      # optimizing planner: most a corner blend may leave the corner (G64 P)
    optimizer_horizon_m: float    # optimizing planner: path per receding horizon (seed 5.6.2)


CODE_POLICIES = ("error", "warn")


@dataclass(frozen=True)
class GcodeSettings:
    """How the G-code ingest treats this machine's dialect (machine.gcode.*, all optional).

    unknown_codes: "error" refuses a G/M-code the ingest does not know (a mill's default), "warn"
    counts and reports it and goes on (a printer's, as Klipper); code_policy overrides it per
    code ({"M1002": "warn"}). Firmware retraction (G10/G11 on a printer) moves E by
    retract_length_m at retract_speed_m_s, and back by the same plus unretract_extra_length_m at
    unretract_speed_m_s; 0 length: G10/G11 are refused. subroutine_path: the folders (given
    relative to the machine config) searched, after the program's own, for name.ngc when a
    program calls o<name> it does not define (LinuxCNC's SUBROUTINE_PATH)."""
    unknown_codes: str = "error"
    code_policy: Mapping[str, str] = field(default_factory=dict)
    retract_length_m: float = 0.0
    retract_speed_m_s: float = 0.0
    unretract_extra_length_m: float = 0.0
    unretract_speed_m_s: float = 0.0
    tool_diameters_m: Mapping[int, float] = field(default_factory=dict)   # tool_table.py
    subroutine_path: tuple[str, ...] = ()


@dataclass(frozen=True)
class MachineConfig:
    name: str
    kinematics: str
    axis_names: tuple[str, ...]
    actuator_names: tuple[str, ...]
    rads_per_m: np.ndarray
    kinematic_params: KinematicParams
    workspace_min_m: np.ndarray   # x, y, z
    workspace_max_m: np.ndarray
    start_position_m: np.ndarray  # one per axis
    limits: Limits
    motors: MotorParams
    axes: AxisParams
    true_motors: MotorParams
    true_axes: AxisParams
    demo_job: str = ""            # the built-in job of `motion-control run` (a motion_planner/data file)
    source: str = ""
    parameters: Mapping[str, Any] = field(default_factory=dict, repr=False)
    # actuators gravity would move unpowered: their drivers hold on a fault until released
    gravity_loaded: tuple[str, ...] = ()
    brakes: tuple[str, ...] = ()          # actuators with a power-off brake
    # actuators whose drivers share the machine's fault line (protocol 1.4): one that faults
    # stops the others; machine.fault_line, every actuator when absent
    fault_line: tuple[str, ...] = ()
    gcode: GcodeSettings = field(default_factory=GcodeSettings)

    @property
    def n_axes(self) -> int:
        return len(self.axis_names)

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_names)


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML mapping -> {'machine.limits.max_accel_m_s2': [...], ...} (ROS parameter names)."""
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = value
    return flat


def read_parameters_file(path: str) -> dict[str, Any]:
    """All ros__parameters of a params file, flattened, merged over every node section."""
    with open(path, encoding="utf-8") as stream:
        return parameters_from_yaml(stream.read(), path)


def parameters_from_yaml(text: str, path: str = "<text>") -> dict[str, Any]:
    """The flattened ros__parameters of a params file's text (e.g. one stored in a recording)."""
    try:
        document = yaml.safe_load(text) or {}
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not YAML: {error}") from None
    if not isinstance(document, Mapping):
        raise ConfigError(f"{path}: not a ros__parameters YAML file")
    merged: dict[str, Any] = {}
    for section in document.values():
        if isinstance(section, Mapping) and isinstance(section.get("ros__parameters"), Mapping):
            merged.update(flatten(section["ros__parameters"]))
    if not merged:
        raise ConfigError(f"{path}: no ros__parameters section")
    return merged


def machine_path(name_or_path: str) -> str:
    """A machine given by file path, or by name from config/machines/."""
    if os.path.isfile(name_or_path):
        return name_or_path
    from motion_control.paths import config_dir  # late: keeps machine_models free of the CLI
    candidate = os.path.join(config_dir(), "machines", f"{name_or_path}.yaml")
    if os.path.isfile(candidate):
        return candidate
    known = sorted(f[:-5] for f in os.listdir(os.path.join(config_dir(), "machines")) if f.endswith(".yaml"))
    raise ConfigError(f"machine {name_or_path!r}: no such file or machine name (known: {', '.join(known)})")


def load_machine(name_or_path: str) -> MachineConfig:
    path = machine_path(name_or_path)
    return machine_from_parameters(read_parameters_file(path), source=path)


def machine_problem(name_or_path: str) -> str | None:
    """Why a `machine` parameter cannot be used (the loader's reason), None when it loads."""
    try:
        load_machine(name_or_path)
    except (ConfigError, OSError) as error:
        return f"machine: {error}"
    return None


def machine_from_yaml(text: str, source: str = "<text>") -> MachineConfig:
    """A machine from the text of its YAML file, e.g. the copy a recording holds."""
    return machine_from_parameters(parameters_from_yaml(text, source), source=source)


class _Reader:
    """Klipper-style typed getters: every value is checked where it is read."""

    def __init__(self, parameters: Mapping[str, Any]):
        self.parameters = parameters

    def raw(self, key: str) -> Any:
        name = PREFIX + key
        if name not in self.parameters:
            raise ConfigError(f"{name}: missing")
        return self.parameters[name]

    def string(self, key: str, choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key)
        if not isinstance(value, str) or not value:
            raise ConfigError(f"{PREFIX}{key}: must be a non-empty string, got {value!r}")
        if choices and value not in choices:
            raise ConfigError(f"{PREFIX}{key}: must be one of {', '.join(choices)}, got {value!r}")
        return value

    def names(self, key: str) -> tuple[str, ...]:
        value = self.raw(key)
        if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) and v for v in value):
            raise ConfigError(f"{PREFIX}{key}: must be a list of names, got {value!r}")
        if len(set(value)) != len(value):
            raise ConfigError(f"{PREFIX}{key}: names must be unique, got {list(value)}")
        return tuple(value)

    def number(self, key: str, minimum: float | None = None, above: float | None = None) -> float:
        return float(self._check(key, self.raw(key), minimum, above))

    def numbers(self, key: str, length: int, minimum: float | None = None,
                above: float | None = None) -> np.ndarray:
        value = self.raw(key)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{PREFIX}{key}: must be a list of {length} numbers, got {value!r}")
        if len(value) != length:
            raise ConfigError(f"{PREFIX}{key}: must hold {length} values, got {len(value)}")
        return np.array([self._check(f"{key}[{i}]", v, minimum, above) for i, v in enumerate(value)])

    @staticmethod
    def _check(key: str, value: Any, minimum: float | None, above: float | None) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{PREFIX}{key}: must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ConfigError(f"{PREFIX}{key}: must be finite, got {value!r}")
        if minimum is not None and value < minimum:
            raise ConfigError(f"{PREFIX}{key}: must be >= {minimum:g}, got {value!r}")
        if above is not None and value <= above:
            raise ConfigError(f"{PREFIX}{key}: must be > {above:g}, got {value!r}")
        return float(value)


def gravity_loaded_actuators(actuator_names, matrix, axes: AxisParams) -> tuple[str, ...]:
    """The actuators that move an axis with mass under gravity (theta = M x: actuator k moves
    axis j where M[k, j] != 0): unpowered, gravity would move them."""
    loaded_axes = (np.asarray(axes.gravity_m_s2) != 0.0) & (np.asarray(axes.moving_mass_kg) > 0.0)
    moves = np.abs(np.asarray(matrix, dtype=float)) > 0.0
    return tuple(name for name, row in zip(actuator_names, moves) if np.any(row & loaded_axes))


def _gravity_loaded(read: _Reader, actuator_names, matrix, axes: AxisParams) -> tuple[str, ...]:
    """machine.gravity_loaded_actuators if given (names, [] for none), else derived from the
    nominal axes' gravity through the kinematics."""
    return _optional_actuators(read, "gravity_loaded_actuators", actuator_names,
                               gravity_loaded_actuators(actuator_names, matrix, axes))


def _optional_actuators(read: _Reader, key: str, actuator_names, default: tuple[str, ...]) -> tuple[str, ...]:
    """machine.<key>: a list of actuator names ([] for none), default when absent."""
    if PREFIX + key not in read.parameters:
        return default
    value = read.raw(key)
    if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{PREFIX}{key}: must be a list of actuator names, got {value!r}")
    unknown = sorted(set(value) - set(actuator_names))
    if unknown:
        raise ConfigError(f"{PREFIX}{key}: {', '.join(unknown)} not in actuator_names {list(actuator_names)}")
    return tuple(value)


def _motors(read: _Reader, section: str, n: int) -> MotorParams:
    def get(key, **bounds):
        return read.numbers(f"{section}.{key}", n, **bounds)
    return MotorParams(
        resistance_ohm=get("resistance_ohm", above=0.0),
        inductance_h=get("inductance_h", above=0.0),
        pole_pairs=get("pole_pairs", minimum=1.0),
        ke_v_s_per_rad=get("ke_v_s_per_rad", above=0.0),
        kt_nm_per_a=get("kt_nm_per_a", above=0.0),
        kd_nm_s_per_rad=get("kd_nm_s_per_rad", minimum=0.0),
        coulomb_friction_nm=get("coulomb_friction_nm", minimum=0.0),
        rotor_inertia_kg_m2=get("rotor_inertia_kg_m2", above=0.0),
        supply_voltage_v=get("supply_voltage_v", above=0.0),
        current_limit_a=get("current_limit_a", above=0.0),
    )


def _axes(read: _Reader, section: str, n: int) -> AxisParams:
    def get(key, **bounds):
        return read.numbers(f"{section}.{key}", n, **bounds)
    return AxisParams(
        moving_mass_kg=get("moving_mass_kg", minimum=0.0),
        coulomb_friction_n=get("coulomb_friction_n", minimum=0.0),
        viscous_friction_n_s_per_m=get("viscous_friction_n_s_per_m", minimum=0.0),
        gravity_m_s2=get("gravity_m_s2"),
    )


@dataclass(frozen=True)
class _ModelView:
    """What the model-derived limits depend on: the nominal models and the kinematics."""
    motors: MotorParams
    axes: AxisParams
    kinematic_params: KinematicParams
    name: str = ""

    @property
    def n_axes(self) -> int:
        return self.kinematic_params.matrix.shape[1]


def _demo_job(parameters: Mapping[str, Any]) -> str:
    """machine.demo_job (optional): a file name in motion_planner/data, no folders."""
    value = parameters.get(PREFIX + "demo_job", "")
    if not isinstance(value, str) or os.path.basename(value) != value or value.startswith("."):
        raise ConfigError(f"{PREFIX}demo_job: must be a file name in motion_planner/data, got {value!r}")
    return value


def machine_from_parameters(parameters: Mapping[str, Any], source: str = "") -> MachineConfig:
    """Validate flattened `machine.*` parameters into a MachineConfig (raises ConfigError)."""
    read = _Reader(parameters)
    kind = read.string("kinematics", kinematic_matrix.KINDS)
    axis_names = read.names("axis_names")
    actuator_names = read.names("actuator_names")
    if tuple(axis_names[:3]) != ("x", "y", "z"):
        raise ConfigError(f"{PREFIX}axis_names: must start with x, y, z, got {list(axis_names)}")
    n_axes, n_act = len(axis_names), len(actuator_names)
    rads_per_m = read.numbers("rads_per_m", n_act)
    if np.any(rads_per_m == 0.0):
        raise ConfigError(f"{PREFIX}rads_per_m: must be non-zero, got {rads_per_m.tolist()}")
    matrix_values = read.raw("kinematics_matrix") if kind == "linear" else None
    try:
        matrix = kinematic_matrix.build_matrix(kind, rads_per_m, n_axes, matrix_values)
    except ValueError as error:
        raise ConfigError(f"{PREFIX}kinematics: {error}") from None

    workspace_min = read.numbers("workspace_min_m", 3)
    workspace_max = read.numbers("workspace_max_m", 3)
    if np.any(workspace_max <= workspace_min):
        raise ConfigError(f"{PREFIX}workspace_max_m: must exceed workspace_min_m on every axis")
    start = read.numbers("start_position_m", n_axes)

    limits_source = read.string("limits.source", LIMIT_SOURCES)
    margin = read.number("limits.model_margin", above=0.0) if limits_source == "models" else 1.0
    if margin > 1.0:
        raise ConfigError(f"{PREFIX}limits.model_margin: must be <= 1, got {margin!r}")
    motors, axes = _motors(read, "motors", n_act), _axes(read, "axes", n_axes)
    if limits_source == "config":
        max_velocity = read.numbers("limits.max_velocity_m_s", n_axes, above=0.0)
        max_accel = read.numbers("limits.max_accel_m_s2", n_axes, above=0.0)
    else:
        from machine_models.model_limits import model_limits  # late: JAX work, cached
        max_velocity, max_accel = model_limits(_ModelView(motors, axes, KinematicParams(matrix)), margin)
    limits = Limits(
        source=limits_source, model_margin=margin,
        max_velocity_m_s=max_velocity,
        max_accel_m_s2=max_accel,
        actuator_max_velocity_rad_s=read.numbers("limits.actuator_max_velocity_rad_s", n_act, minimum=0.0),
        actuator_max_accel_rad_s2=read.numbers("limits.actuator_max_accel_rad_s2", n_act, minimum=0.0),
        rapid_velocity_m_s=read.number("limits.rapid_velocity_m_s", above=0.0),
        junction_deviation_m=read.number("limits.junction_deviation_m", minimum=0.0),
        square_corner_velocity_m_s=read.number("limits.square_corner_velocity_m_s", minimum=0.0),
        blend_tolerance_m=read.number("limits.blend_tolerance_m", above=0.0),
        optimizer_horizon_m=read.number("limits.optimizer_horizon_m", above=0.0),
    )
    return MachineConfig(
        gravity_loaded=_gravity_loaded(read, actuator_names, matrix, axes),
        brakes=_optional_actuators(read, "brakes", actuator_names, ()),
        fault_line=_optional_actuators(read, "fault_line", actuator_names, tuple(actuator_names)),
        name=read.string("name"), kinematics=kind, axis_names=axis_names,
        actuator_names=actuator_names, rads_per_m=rads_per_m,
        kinematic_params=KinematicParams(matrix=matrix),
        workspace_min_m=workspace_min, workspace_max_m=workspace_max, start_position_m=start,
        limits=limits,
        motors=motors, axes=axes,
        true_motors=_motors(read, "true_motors", n_act), true_axes=_axes(read, "true_axes", n_axes),
        demo_job=_demo_job(parameters),
        source=source,
        parameters={k: v for k, v in parameters.items() if k.startswith(PREFIX)},
        gcode=_gcode_settings(read, source),
    )


def _tool_table(read: "_Reader", given, source: str) -> dict[int, float]:
    """machine.gcode.tool_table: a file relative to the machine config's folder (tool_table.py)."""
    units = read.string("gcode.tool_table_units", tuple(UNIT_M)) if given("tool_table_units") else "mm"
    if not given("tool_table"):
        return {}
    name = read.string("gcode.tool_table")
    path = os.path.join(os.path.dirname(source) if os.path.isfile(source) else "", name)
    try:
        return read_tool_table(path, units)
    except OSError as error:
        raise ConfigError(f"{PREFIX}gcode.tool_table: cannot read {path}: {error.strerror}") from None
    except ToolTableError as error:
        raise ConfigError(f"{PREFIX}gcode.tool_table: {error}") from None


def _subroutine_path(read: "_Reader", given, source: str) -> tuple[str, ...]:
    """machine.gcode.subroutine_path: a list of existing folders, relative to the config's folder."""
    if not given("subroutine_path"):
        return ()
    key = PREFIX + "gcode.subroutine_path"
    value = read.raw("gcode.subroutine_path")
    if not isinstance(value, (list, tuple)) or not all(isinstance(d, str) and d for d in value):
        raise ConfigError(f"{key}: must be a list of folder names, got {value!r}")
    base = os.path.dirname(source) if os.path.isfile(source) else ""
    folders = tuple(os.path.join(base, folder) for folder in value)
    for folder in folders:
        if not os.path.isdir(folder):
            raise ConfigError(f"{key}: {folder} is not a folder")
    return folders


def _gcode_settings(read: "_Reader", source: str) -> GcodeSettings:
    def given(key):
        return PREFIX + "gcode." + key in read.parameters

    unknown = read.string("gcode.unknown_codes", CODE_POLICIES) if given("unknown_codes") else "error"
    policy_prefix = PREFIX + "gcode.code_policy."
    policy = {}
    for name in sorted(k for k in read.parameters if k.startswith(policy_prefix)):
        code = name[len(policy_prefix):].upper()
        if not (len(code) > 1 and code[0] in "GM" and code[1:].replace(".", "", 1).isdigit()):
            raise ConfigError(f"{name}: not a G- or M-code name like M1002 or G29.2")
        policy[code] = read.string(name[len(PREFIX):], CODE_POLICIES)

    def length(key):
        return read.number("gcode." + key, minimum=0.0) if given(key) else 0.0

    settings = GcodeSettings(
        unknown_codes=unknown, code_policy=policy,
        retract_length_m=length("retract_length_m"), retract_speed_m_s=length("retract_speed_m_s"),
        unretract_extra_length_m=length("unretract_extra_length_m"),
        unretract_speed_m_s=length("unretract_speed_m_s"),
        tool_diameters_m=_tool_table(read, given, source),
        subroutine_path=_subroutine_path(read, given, source))
    if settings.retract_length_m > 0 and not (settings.retract_speed_m_s > 0 and settings.unretract_speed_m_s > 0):
        raise ConfigError(f"{PREFIX}gcode.retract_speed_m_s: with retract_length_m > 0, retract_speed_m_s "
                          "and unretract_speed_m_s must be > 0")
    return settings
