"""Program coordinates -> machine coordinates: work coordinate systems G54..G59.3, the G92
offset and the stored G28/G30 positions, all in machine metres (x, y, z, e).

machine = wcs[current] + g92 + unit * program value (e: g92 only; no WCS moves filament).
G10 L2 sets a system's origin; G10 L20 sets it so that the current position reads as given;
G92 shifts the program's coordinates on top of the WCS. None of them moves the machine, so
moves stay contiguous in machine coordinates.
"""
from __future__ import annotations

SYSTEMS = ("G54", "G55", "G56", "G57", "G58", "G59", "G59.1", "G59.2", "G59.3")


class Coordinates:
    def __init__(self, home):
        self.wcs = [[0.0, 0.0, 0.0] for _ in SYSTEMS]
        self.index = 0
        self.g92 = [0.0, 0.0, 0.0, 0.0]
        # Where G28/G30 go before G28.1/G30.1 store another position: the machine's start
        # position (LinuxCNC's default, machine zero, may be outside a machine's work volume).
        self.stored = {28: list(home[:3]), 30: list(home[:3])}
        self.offset = [0.0, 0.0, 0.0, 0.0]

    def update(self) -> list[float]:
        origin, g92 = self.wcs[self.index], self.g92
        self.offset = [origin[0] + g92[0], origin[1] + g92[1], origin[2] + g92[2], g92[3]]
        return self.offset

    def select(self, index: int) -> None:
        self.index = index
        self.update()

    def set_g92(self, axis: int, position: float, value_m: float) -> None:
        """G92 on one axis: the current machine position reads as value_m."""
        origin = self.wcs[self.index][axis] if axis < 3 else 0.0
        self.g92[axis] = position - origin - value_m
        self.update()

    def clear_g92(self) -> None:
        self.g92 = [0.0, 0.0, 0.0, 0.0]
        self.update()

    def set_origin(self, system: int, axis: int, value_m: float) -> None:
        """G10 L2 (and parameter writes): a system's origin on one axis, machine metres."""
        self.wcs[system][axis] = value_m
        self.update()

    def set_origin_here(self, system: int, axis: int, position: float, value_m: float) -> None:
        """G10 L20: the system's origin such that position reads as value_m (G92 included)."""
        self.wcs[system][axis] = position - self.g92[axis] - value_m
        self.update()
