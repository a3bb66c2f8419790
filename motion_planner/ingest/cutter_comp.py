"""Cutter radius compensation (G41/G42) in the G17 (XY) or G18 (ZX) plane, as LinuxCNC computes it.

LinuxCNC's documentation (docs/src/gcode/tool-compensation.adoc, g-code.adoc G40-G42.1) is the
reference. The tool centre runs at the tool radius r to the left (G41, side +1) or right (G42,
side -1) of the programmed path. Each move is held back until the next one is known, since its
end depends on the corner it makes with the next:
- a convex corner (the tool outside the turn) is joined with an arc of radius r around the
  programmed corner point;
- a concave corner is cut where the two offset paths intersect (nearest the corner); when they
  do not meet, or meeting there would run a straight move backwards, the tool cannot reach the
  corner without gouging, and the program is refused (LinuxCNC's tests).
The entry move (the first move in the plane after G41/G42) ends at its programmed end offset
by r: a line square to its direction, an arc along its radius (LinuxCNC's convert_straight_comp1
and convert_arc_comp1); it is refused when it is not longer than r. G40 ends the move held back
at its offset end; the next move goes from there to the programmed point. Moves along the
plane's normal only (Z in G17, Y in G18) and stops wait with the held move and happen at its
(final) end.

Points are machine metres. Inside, a point is (first, second, normal, e) of the plane (arcs.py's
PLANES: G17 x, y, z; G18 z, x, y), so "left" is left seen from the normal's positive end in both
planes, as LinuxCNC's comp_get_current swaps the axes; a segment's programmed geometry is the first
two, the normal coordinate and e end with it. LinuxCNC refuses compensation in G19
(NCE_RADIUS_COMP_ONLY_IN_XY_OR_XZ), and so does gcode.py, though nothing here depends on the plane.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

from motion_planner.ingest.arcs import PLANES, Arc

EPS_M = 1e-9   # points closer than this coincide (well under any machine's resolution)
CORNER_TOLERANCE = 0.05   # rad: a turn this small is no corner (LinuxCNC TOLERANCE_CONCAVE_CORNER)


class CompError(ValueError):
    """A move cutter compensation cannot make; the message says why."""


def _unit(dx: float, dy: float) -> tuple[float, float]:
    length = math.hypot(dx, dy)
    return dx / length, dy / length


def _left(t: tuple[float, float]) -> tuple[float, float]:
    return -t[1], t[0]


def _progress(centre, start, point, clockwise: bool) -> float:
    """Angle (rad, in [0, 2 pi)) turned from start to point about centre in the arc's sense."""
    a = math.atan2(start[1] - centre[1], start[0] - centre[0])
    b = math.atan2(point[1] - centre[1], point[0] - centre[0])
    return ((a - b) if clockwise else (b - a)) % (2 * math.pi)


@dataclass
class Segment:
    """One move's offset path: a line (centre None) or an arc about centre of radius radius."""
    start: tuple[float, float]        # where the tool begins it (resolved)
    end: tuple[float, float]          # its offset end before the next corner is known
    corner: tuple[float, float]       # the programmed end point
    tangent_end: tuple[float, float]  # unit direction of the programmed path at its end
    end_ze: tuple[float, float]
    feed: float
    rapid: bool
    line: int
    centre: tuple[float, float] | None = None
    radius: float = 0.0
    clockwise: bool = False
    turns: int = 1
    direction: tuple[float, float] | None = None   # a line's programmed unit direction
    forward: tuple[float, float] | None = None     # the direction it must not reverse (below)
    followers: list = field(default_factory=list)   # rows (z, e, feed, dwell, line, rapid) held

    def sweep_to(self, point) -> float:
        return _progress(self.centre, self.start, point, self.clockwise)

    def total_sweep(self) -> float:
        sweep = self.sweep_to(self.end)
        if sweep <= 1e-12:
            sweep = 2 * math.pi
        return sweep + 2 * math.pi * (self.turns - 1)


class CutterComp:
    """The compensation of one G41/G42 .. G40 stretch; outputs are ("line", end, feed, rapid,
    line) and ("arc", Arc, feed, rapid, line) and ("row", row) for held rows."""

    def __init__(self, side: int, radius: float, tool, plane: int = 17):
        self.side, self.radius, self.plane = side, radius, plane
        self.axes = PLANES[plane]
        u, v, w, e = self._inward(tool)
        self.tool = (u, v)   # where the tool is (before anything held), in the plane
        self.tool_ze = (w, e)   # its normal coordinate and e
        self.held: Segment | None = None

    # --- machine points <-> plane points --------------------------------------------------
    def _inward(self, point) -> tuple[float, float, float, float]:
        first, second, normal = self.axes
        return point[first], point[second], point[normal], point[3]

    def _outward(self, u: float, v: float, w: float, e: float) -> tuple[float, float, float, float]:
        xyz = [0.0, 0.0, 0.0]
        for axis, value in zip(self.axes, (u, v, w)):
            xyz[axis] = value
        return xyz[0], xyz[1], xyz[2], e

    def position(self) -> list[float]:
        """Where the tool is (x, y, z, e)."""
        return list(self._outward(*self.tool, *self.tool_ze))

    def in_plane(self, start, end) -> bool:
        """Does a move from start to end (x, y, z, e) move in the plane?"""
        first, second, _ = self.axes
        return end[first] != start[first] or end[second] != start[second]

    def offset(self, point, tangent) -> tuple[float, float]:
        n = _left(tangent)
        s = self.side * self.radius
        return point[0] + s * n[0], point[1] + s * n[1]

    # --- moves ----------------------------------------------------------------------------
    def line(self, start, end, feed: float, rapid: bool, lineno: int) -> list:
        """A programmed straight move from start to end (x, y, z, e); it must move in the plane."""
        start, end = self._inward(start), self._inward(end)
        t = _unit(end[0] - start[0], end[1] - start[1])
        if self.held is None:
            return self._entry(end, feed, rapid, lineno)
        s = self.offset(start, t)
        new = Segment(s, self.offset(end, t), (end[0], end[1]), t, (end[2], end[3]), feed, rapid,
                      lineno, direction=t)
        return self._join(new)

    def arc(self, arc: Arc, feed: float, lineno: int) -> list:
        """A programmed arc in the compensation's plane."""
        cx, cy = arc.centre
        r_start, r_end = arc.radii()
        start, end = self._inward(arc.start), self._inward(arc.end)
        # the left of a counter-clockwise arc is its centre's side
        inward = -self.side * self.radius if arc.clockwise else self.side * self.radius
        if inward > 0 and min(r_start, r_end) - inward <= EPS_M:
            raise CompError(f"arc radius {min(r_start, r_end):.6g} m is not larger than the tool radius "
                            f"{self.radius:.6g} m on the inside of the arc")
        if self.held is None:
            return self._entry_arc(arc, end, feed, lineno, inward > 0)
        t_start, t_end = self._arc_tangent(arc, start), self._arc_tangent(arc, end)
        new = Segment(self.offset(start, t_start), self.offset(end, t_end),
                      (end[0], end[1]), t_end, (end[2], end[3]), feed, False, lineno,
                      centre=(cx, cy), radius=r_end - inward, clockwise=arc.clockwise, turns=arc.turns)
        return self._join(new)

    def hold(self, point, feed: float, dwell: float, lineno: int, rapid: bool) -> list:
        """A move to point (x, y, z, e) along the plane's normal (and e) only, or a stop: it
        happens where the held move ends."""
        _, _, w, e = self._inward(point)
        if self.held is None:
            self.tool_ze = (w, e)
            return [("row", (*self._outward(*self.tool, w, e), feed, dwell, lineno, float(rapid)))]
        self.held.followers.append((w, e, feed, dwell, lineno, float(rapid)))
        return []

    def finish(self) -> list:
        """G40 (or the program's end): the held move ends at its offset end."""
        out = self._release(self.held.end) if self.held is not None else []
        self.held = None
        return out

    # --- geometry -------------------------------------------------------------------------
    @staticmethod
    def _arc_tangent(arc: Arc, point) -> tuple[float, float]:
        u = _unit(point[0] - arc.centre[0], point[1] - arc.centre[1])
        return (u[1], -u[0]) if arc.clockwise else (-u[1], u[0])

    def _entry(self, end, feed, rapid, lineno) -> list:
        """The first straight move: from the tool to the programmed end offset by r square to the
        move's direction (LinuxCNC's convert_straight_comp1)."""
        sx, sy = self.tool
        distance = math.hypot(end[0] - sx, end[1] - sy)
        if distance <= self.radius:
            raise CompError(f"cutter compensation entry move ({distance:.6g} m) is not longer than "
                            f"the tool radius ({self.radius:.6g} m)")
        t = _unit(end[0] - sx, end[1] - sy)
        point = self.offset(end, t)
        # LinuxCNC records the offset direction as this move's direction of motion: a concave
        # corner after it may pull its end back only while that stays ahead of the start.
        normal = _left(t)
        self.held = Segment(self.tool, point, (end[0], end[1]), t, (end[2], end[3]), feed, rapid, lineno,
                            direction=t, forward=(self.side * normal[0], self.side * normal[1]))
        return []

    def _entry_arc(self, arc: Arc, end, feed: float, lineno: int, inside: bool) -> list:
        """The first move an arc (LinuxCNC's convert_arc_comp1): the tool ends r from the programmed
        end along its radius (towards the centre when it runs inside), on an arc from where it is
        whose centre lies on that radius line, equally far from both ends."""
        sx, sy = self.tool
        (cx, cy), (px, py) = arc.centre, end[:2]
        if math.hypot(px - sx, py - sy) <= self.radius:
            raise CompError(f"cutter compensation entry arc ({math.hypot(px - sx, py - sy):.6g} m to its "
                            f"end) is not longer than the tool radius ({self.radius:.6g} m)")
        outward = _unit(px - cx, py - cy)
        toward = -self.radius if inside else self.radius
        ex, ey = px + toward * outward[0], py + toward * outward[1]
        axis = _unit(cx - ex, cy - ey) if math.hypot(cx - ex, cy - ey) > EPS_M else (-outward[0], -outward[1])
        chord = math.hypot(sx - ex, sy - ey)
        cosine = ((sx - ex) * axis[0] + (sy - ey) * axis[1]) / chord if chord > EPS_M else 0.0
        if abs(cosine) < 1e-9:
            raise CompError(f"the tool radius ({self.radius:.6g} m) is not less than the entry arc's radius")
        reach = chord / 2 / cosine
        centre = (ex + reach * axis[0], ey + reach * axis[1])
        self.held = Segment(self.tool, (ex, ey), (px, py), self._arc_tangent(arc, arc.end),
                            (end[2], end[3]), feed, False, lineno, centre=centre, radius=abs(reach),
                            clockwise=arc.clockwise, turns=arc.turns)
        return []

    def _join(self, new: Segment) -> list:
        held = self.held
        t1, t2 = held.tangent_end, self._start_tangent(new)
        # how far the path turns away from the tool's side (rad, in (-pi, pi]): > 0 convex
        convex_turn = -self.side * math.atan2(t1[0] * t2[1] - t1[1] * t2[0], t1[0] * t2[0] + t1[1] * t2[1])
        if self._concave(convex_turn, held, new):
            point = self._intersection(held, new)
            out = self._release(point)
            new.start = point
        elif convex_turn > CORNER_TOLERANCE and self.radius > 0:
            out = self._release(held.end)
            out.append(self._corner_arc(held, new))
        else:   # nearly tangent: the next move starts where the tool is (LinuxCNC)
            out = self._release(held.end)
            new.start = held.end
        self.held = new
        return out

    def _concave(self, convex_turn: float, held: Segment, new: Segment) -> bool:
        """LinuxCNC's corner test: concave beyond the tolerance; a near reversal is convex (the
        tool goes round) except where the tool runs outside an arc (the "h" shape: it stays on
        that side)."""
        if abs(convex_turn) >= math.pi - CORNER_TOLERANCE:
            arc = new if new.centre is not None else held if held.centre is not None else None
            return arc is not None and not self._inside(arc)
        return convex_turn < -CORNER_TOLERANCE

    def _inside(self, arc: Segment) -> bool:
        return (self.side > 0) != arc.clockwise   # G41 on a counter-clockwise arc, G42 clockwise

    @staticmethod
    def _start_tangent(segment: Segment) -> tuple[float, float]:
        if segment.centre is None:
            return segment.direction
        u = _unit(segment.start[0] - segment.centre[0], segment.start[1] - segment.centre[1])
        return (u[1], -u[0]) if segment.clockwise else (-u[1], u[0])

    def _corner_arc(self, held: Segment, new: Segment):
        """The arc about the programmed corner joining a convex corner (clockwise for G41); before
        a rapid, a straight traverse, there being no rapid arc (LinuxCNC)."""
        z, e = self.tool_ze
        if new.rapid:
            return ("line", self._outward(*new.start, z, e), new.feed, True, new.line)
        arc = Arc(self._outward(*held.end, z, e), self._outward(*new.start, z, e), self.plane, held.corner,
                  self.side > 0, 1)
        return ("arc", arc, new.feed, new.rapid, new.line)

    def _intersection(self, held: Segment, new: Segment) -> tuple[float, float]:
        """Where the offset paths of a concave corner cross, nearest the corner; refused when it is
        not on both moves (the tool cannot reach the corner without gouging)."""
        points = _crossings(held, new)
        corner = held.corner
        if points:
            point = min(points, key=lambda p: math.hypot(p[0] - corner[0], p[1] - corner[1]))
            if self._reachable(held, point):
                return point
        raise CompError(f"gouging: the tool (radius {self.radius:.6g} m) cannot reach the concave corner "
                        f"at {self._corner_text(corner)} between the moves of lines "
                        f"{held.line} and {new.line}")

    def _corner_text(self, corner) -> str:
        first, second, _ = self.axes
        return f"{'xyz'[first]} = {corner[0]:.6g} m, {'xyz'[second]} = {corner[1]:.6g} m"

    @staticmethod
    def _reachable(held: Segment, point) -> bool:
        """May the held move end at point instead of its offset end? Not when that runs it
        backwards (LinuxCNC's test when it moves a queued end point)."""
        if held.centre is None:
            d = held.forward or held.direction
            return (point[0] - held.start[0]) * d[0] + (point[1] - held.start[1]) * d[1] > -EPS_M
        turned = held.sweep_to(point)
        return turned >= 2 * math.pi - 1e-9 or turned <= held.total_sweep() + 1e-9

    def _release(self, end) -> list:
        """Hand out the held move ending at end, then what waited for it."""
        held = self.held
        if held is None:
            return []
        z, e = held.end_ze
        point = self._outward(end[0], end[1], z, e)
        if held.centre is None and not self._reachable(held, end):
            raise CompError(f"gouging: the move of line {held.line} is too short for the tool (radius "
                            f"{self.radius:.6g} m): between its corners it would run backwards")
        if held.centre is None:
            out = [("line", point, held.feed, held.rapid, held.line)]
        else:
            start = self._outward(*held.start, *self.tool_ze)
            out = [("arc", Arc(start, point, self.plane, held.centre, held.clockwise, held.turns), held.feed,
                    False, held.line)]
        self.tool, self.tool_ze = (end[0], end[1]), (z, e)
        for fz, fe, feed, dwell, lineno, rapid in held.followers:
            out.append(("row", (*self._outward(end[0], end[1], fz, fe), feed, dwell, lineno, rapid)))
            self.tool_ze = (fz, fe)
        return out


def _crossings(a: Segment, b: Segment) -> list[tuple[float, float]]:
    """Where the held move a's offset path (a line: through its end along the programmed
    direction, as LinuxCNC) meets the next move b's."""
    if a.centre is None and b.centre is None:
        return _line_line(a.end, a.direction, b.start, b.direction)
    if a.centre is None:
        return _line_circle(a.end, a.direction, b.centre, b.radius)
    if b.centre is None:
        return _line_circle(b.start, b.direction, a.centre, a.radius)
    return _circle_circle(a.centre, a.radius, b.centre, b.radius)


def _line_line(p, d, q, e) -> list:
    cross = d[0] * e[1] - d[1] * e[0]
    if abs(cross) < 1e-12:
        return []
    s = ((q[0] - p[0]) * e[1] - (q[1] - p[1]) * e[0]) / cross
    return [(p[0] + s * d[0], p[1] + s * d[1])]


def _line_circle(p, d, c, r) -> list:
    fx, fy = p[0] - c[0], p[1] - c[1]
    b = fx * d[0] + fy * d[1]
    disc = b * b - (fx * fx + fy * fy - r * r)
    if disc < 0:
        return []
    root = math.sqrt(disc)
    return [(p[0] + s * d[0], p[1] + s * d[1]) for s in (-b - root, -b + root)]


def _circle_circle(c1, r1, c2, r2) -> list:
    dx, dy = c2[0] - c1[0], c2[1] - c1[1]
    d = math.hypot(dx, dy)
    if d < 1e-15 or d > r1 + r2 or d < abs(r1 - r2):
        return []
    a = (r1 * r1 - r2 * r2 + d * d) / (2 * d)
    h = math.sqrt(max(0.0, r1 * r1 - a * a))
    mx, my = c1[0] + a * dx / d, c1[1] + a * dy / d
    return [(mx - h * dy / d, my + h * dx / d), (mx + h * dy / d, my - h * dx / d)]
