"""Trapezoid limits from the models (seed 7.3.1), for machines whose config says
`limits.source: models`: the trapezoid planner then runs on the largest box the motors can
really drive, so comparing it with the optimizing planner is fair.

Deriving them takes a couple of seconds of JAX work, and every node loads the machine, so the
result is cached on disk, keyed by everything it depends on: the nominal model parameters, the
margin, and the source of the physics code itself.
"""
from __future__ import annotations

import hashlib
import json
import os
import pathlib

import numpy as np

_PHYSICS_FILES = ("envelope.py", "inverse_model.py", "motor.py", "friction.py", "kinematics.py")


def cache_dir() -> pathlib.Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return pathlib.Path(base, "motion_control", "model_limits")


def _key(machine, margin: float) -> str:
    digest = hashlib.sha256()
    for name, values in sorted(machine.motors._asdict().items()) + sorted(machine.axes._asdict().items()):
        digest.update(name.encode())
        digest.update(np.asarray(values, float).tobytes())
    digest.update(np.asarray(machine.kinematic_params.matrix, float).tobytes())
    digest.update(repr(float(margin)).encode())
    here = pathlib.Path(__file__).parent
    for name in _PHYSICS_FILES:
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:32]


def model_limits(machine, margin: float) -> tuple[np.ndarray, np.ndarray]:
    """(max_velocity_m_s, max_accel_m_s2) per axis from the nominal models, cached on disk."""
    path = cache_dir() / f"{_key(machine, margin)}.json"
    try:
        cached = json.loads(path.read_text())
        return np.array(cached["max_velocity_m_s"]), np.array(cached["max_accel_m_s2"])
    except (OSError, ValueError, KeyError):
        pass
    from machine_models.envelope import trapezoid_limits_from_models
    velocity, accel = trapezoid_limits_from_models(machine, margin=margin)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f".{os.getpid()}.tmp")
        temporary.write_text(json.dumps({"machine": machine.name, "margin": margin,
                                         "max_velocity_m_s": velocity.tolist(),
                                         "max_accel_m_s2": accel.tolist()}))
        temporary.replace(path)  # atomic: parallel nodes may derive the same limits at once
    except OSError:
        pass  # a read-only home only costs the derivation next time
    return velocity, accel
