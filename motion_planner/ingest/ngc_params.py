"""RS274NGC parameters: numbered #1..#5602, named local #<x> and global #<_x>.

Numbered parameters default to 0. #1..#30 are a subroutine's arguments: a call saves them and
the return restores them, as LinuxCNC. Named parameters without a leading underscore belong to
the subroutine (or the main program) that set them; reading one never set is an error, as is
setting a read-only one. Parameters that mirror the machine state (G28/G30 positions, G92 and
work offsets, the current WCS, tool, position) are read from and written to the interpreter
through `linked` (MachineParameters below), so they always agree with what moves.
"""
from __future__ import annotations

from motion_planner.ingest.codes import MM_M
from motion_planner.ingest.ngc_expr import NgcValueError

MAX_NUMBERED = 5602
ARGUMENTS = 30


class Parameters:
    def __init__(self, linked):
        self.numbered: dict[int, float] = {}
        self.globals: dict[str, float] = {}
        self.scopes: list[dict[str, float]] = [{}]
        self.linked = linked   # read(n) -> float | None, write(n, v) -> bool, named(name) -> float | None

    @staticmethod
    def index(value: float) -> int:
        number = round(value)
        if abs(value - number) > 1e-6 or not 1 <= number <= MAX_NUMBERED:
            raise NgcValueError(f"parameter number #{value:g} is not a whole number in 1..{MAX_NUMBERED}")
        return number

    def read(self, value: float) -> float:
        number = self.index(value)
        linked = self.linked.read(number)
        return linked if linked is not None else self.numbered.get(number, 0.0)

    def named(self, name: str) -> float:
        if name.startswith("_"):
            if name in self.globals:
                return self.globals[name]
            predefined = self.linked.named(name)
            if predefined is not None:
                return predefined
        elif name in self.scopes[-1]:
            return self.scopes[-1][name]
        raise NgcValueError(f"named parameter #<{name}> is not defined")

    def exists(self, name: str) -> bool:
        try:
            self.named(name)
        except NgcValueError:
            return False
        return True

    def write(self, reference: tuple, value: float) -> None:
        kind, key = reference
        if kind == "named":
            if key.startswith("_"):
                if self.linked.named(key) is not None:
                    raise NgcValueError(f"#<{key}> is read-only")
                self.globals[key] = value
            else:
                self.scopes[-1][key] = value
            return
        number = self.index(key)
        if not self.linked.write(number, value):
            self.numbered[number] = value

    def enter(self, arguments: list[float]) -> list[float]:
        """A subroutine call: a new local scope, #1..#30 saved then set; returns the saved ones."""
        saved = [self.numbered.get(n, 0.0) for n in range(1, ARGUMENTS + 1)]
        for n in range(1, ARGUMENTS + 1):
            self.numbered[n] = arguments[n - 1] if n <= len(arguments) else 0.0
        self.scopes.append({})
        return saved

    def leave(self, saved: list[float]) -> None:
        self.scopes.pop()
        for n, value in enumerate(saved, 1):
            self.numbered[n] = value


class MachineParameters:
    """Numbered and predefined named parameters that mirror the interpreter. Offsets and the
    position are in program units; the G28/G30 positions in mm, as LinuxCNC keeps them in the
    machine's native units (a metric machine's, here)."""

    def __init__(self, interpreter):
        self.interpreter = interpreter

    def _mirror(self, number: int):
        """(table, index, metres per parameter unit) of a mirrored xyz parameter, or None."""
        if number < 5161:
            return None
        c, unit = self.interpreter.coordinates, self.interpreter.unit
        for base, table, scale in ((5161, c.stored[28], MM_M), (5181, c.stored[30], MM_M), (5211, c.g92, unit)):
            if base <= number <= base + 2:
                return table, number - base, scale
        if 5221 <= number < 5221 + 20 * 9:
            system, axis = divmod(number - 5221, 20)
            if axis < 3:
                return c.wcs[system], axis, unit
        return None

    def read(self, number: int) -> float | None:
        if number < 5161:
            return None
        it = self.interpreter
        if number == 5220:
            return float(it.coordinates.index + 1)
        if number == 5400:
            return float(it.tool)
        if 5420 <= number <= 5422:
            axis = number - 5420
            return (it.pos[axis] - it.offset[axis]) / it.unit
        mirror = self._mirror(number)
        if mirror is None:
            return None
        table, index, scale = mirror
        return table[index] / scale

    def write(self, number: int, value: float) -> bool:
        if number in (5220, 5400) or 5420 <= number <= 5428:
            raise NgcValueError(f"#{number} is read-only")
        mirror = self._mirror(number)
        if mirror is None:
            return False
        table, index, scale = mirror
        table[index] = value * scale
        self.interpreter.coordinates.update()
        self.interpreter.offset = self.interpreter.coordinates.offset
        return True

    def named(self, name: str) -> float | None:
        it = self.interpreter
        if name in ("_x", "_y", "_z"):
            axis = "xyz".index(name[1])
            return (it.pos[axis] - it.offset[axis]) / it.unit
        flags = {"_metric": it.unit == 0.001, "_imperial": it.unit != 0.001,
                 "_absolute": it.absolute, "_incremental": not it.absolute,
                 "_inverse_time": it.inverse_time, "_units_per_minute": not it.inverse_time}
        if name in flags:
            return float(flags[name])
        if name == "_feed":
            return float(it.feed or 0.0)
        if name == "_coord_system":
            return float((540, 550, 560, 570, 580, 590, 591, 592, 593)[it.coordinates.index])
        return None
