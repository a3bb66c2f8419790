"""What the ingest needs of a MachineConfig: start point, e axis, work volume, G-code dialect."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from machine_models.config import GcodeSettings

SLACK_M = 1e-9  # mm/inch to m conversion rounding must not push an edge point outside


@dataclass(frozen=True)
class MachineView:
    name: str
    start: tuple[float, float, float, float]   # x, y, z, e in m
    has_e: bool
    lower: tuple[float, float, float] | None   # work volume with SLACK_M, None: unbounded
    upper: tuple[float, float, float] | None
    gcode: GcodeSettings = field(default_factory=GcodeSettings)

    def outside(self, x: float, y: float, z: float) -> int:
        """Index of the first axis out of the work volume, -1 when inside."""
        if self.lower is None:
            return -1
        for axis, value in enumerate((x, y, z)):
            if not self.lower[axis] <= value <= self.upper[axis]:
                return axis
        return -1

    def outside_rows(self, points: np.ndarray) -> np.ndarray:
        """Row indices of (n, >=3) points outside the work volume."""
        if self.lower is None or len(points) == 0:
            return np.zeros(0, np.int64)
        xyz = points[:, :3]
        bad = np.any((xyz < self.lower) | (xyz > self.upper), axis=1)
        return np.flatnonzero(bad)


FREE = MachineView("", (0.0, 0.0, 0.0, 0.0), True, None, None)


def view_of(machine) -> MachineView:
    """A MachineConfig's view; FREE (origin start, e allowed, no volume) when machine is None."""
    if machine is None:
        return FREE
    names = tuple(machine.axis_names)
    position = np.asarray(machine.start_position_m, dtype=float)
    start = [float(position[i]) for i in range(3)]
    start.append(float(position[names.index("e")]) if "e" in names else 0.0)
    lower = tuple(float(v) - SLACK_M for v in machine.workspace_min_m)
    upper = tuple(float(v) + SLACK_M for v in machine.workspace_max_m)
    return MachineView(machine.name, tuple(start), "e" in names, lower, upper, machine.gcode)
