"""G-code interpreter: the modal state machine turning words into straight moves (m, m/s).

Supported: G0 (rapid: feed inf), G1, G2/G3 (I/J/K centre or R radius, R < 0 the long arc, full
circles, with no axis words too, P turns, helices; linearised by arcs.py), G4 dwell, G17/G18/G19,
G20/G21, G90/G91, G90.1/G91.1, G93/G94, G92 (with E), G92.1/G92.2, G54-G59.3 with G10 L2/L20
and G53 (offsets.py), G28/G30 with G28.1/G30.1 (LinuxCNC files), canned cycles G73 G81 G82 G83
G85 G89 with G98/G99 and L repeats (cycles.py), G5/G5.1 splines (splines.py), G33/G33.1 at the
nominal spindle feed (spindle.py), M70-M73 (LinuxCNC files),
cutter radius compensation G40/G41/G42/G41.1/G42.1 in G17/G18 (cutter_comp.py), firmware retraction
G10/G11 (RepRap files, lengths and speeds from the machine), M82/M83, F (modal, program units
per minute), E (the 4th column, metres of filament), N line numbers and `*` checksums (words.py),
modal motion (a line of axis words continues the last motion mode). docs/gcode.md has the table.

Policy:
- Coordinates: machine = WCS origin + G92 offset + unit * program value. They change offsets
  only, so moves stay contiguous in machine coordinates; a G92 E0 resets the E count, not the
  extruder. E is relative under M83 or G91 (as Klipper), absolute otherwise.
- Ignored (accepted, counted, no effect): M201/M203/M204/M205, because the machine's limits
  come from its configuration and models; G61/G61.1/G64 (the planner's junction deviation
  blends corners); G43 Hn/G49 (tool length 0).
- Skipped (counted): M-codes that do not move (temperatures, fans, M3/M5 spindle, M6, M73
  progress, ...), S and T words, G96/G97, and G29 under homing="start".
- Unknown codes: the machine's policy (machine.gcode.unknown_codes, per-code overrides):
  "error" refuses them; "warn" skips the line holding one, counts it and keeps its first place.
- Stops: M400 comes to rest; G4 comes to rest and waits (P in ms and S in s for the RepRap
  flavour, P in s for LinuxCNC). M0/M1/M600/M601 are pause points: a stop row, listed in
  `pauses` (line, code) for the job status. Each is a stop row (see moves.py).
- M2/M30 end the program; a second `%` line does too. Nothing after them is read.
- Homing in RepRap files: G28/G29 are refused by default, since the home position is not
  known here. With homing="start", G28 is a rapid to the machine's start position on the named
  axes (all of x, y, z when none) followed by a stop, clearing their G92 offsets (as Klipper);
  G29 is skipped. In LinuxCNC files G28/G30 go to their stored positions (the machine's start
  position until G28.1/G30.1 stores another), through the point the axis words give.
- Refused with a located error: probing, G95, NURBS, lathe
  codes; A/B/C/U/V/W axes; M-codes that move on their own (M125, M701, ...).
- Any error refuses the whole job; the line holding it does nothing, parsing goes on so that
  every error is found. A move outside the work volume is an error but the program's position
  still advances to its end, so each real problem is reported once (no cascade).

Speed: a `G0`/`G1` line in the slicer's canonical form (upper case, single spaces, X Y Z E F in
that order) is matched by one compiled regex and applied directly (`_fast`); anything unusual
falls back to the general path, which alone reports errors, so both agree by construction.
RS274NGC programs with parameters and O-words run through ngc_program.py, which hands each
evaluated line to `run_words`.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from typing import Iterable, Iterator


from motion_planner.ingest import codes
from motion_planner.ingest.arcs import (CENTRE_WORDS, MAX_SEGMENTS, OFF_PLANE_WORD, PLANES, Arc,
                                        ArcError, centre_from_radius, check_radii)
from motion_planner.ingest.buffer import INF, MoveBuffer
from motion_planner.ingest.cutter_comp import CompError, CutterComp
from motion_planner.ingest.cycles import CYCLES, CycleError, hole_moves
from motion_planner.ingest.spindle import (RIGID_TAP, SYNCHRONISED, Spindle, SpindleError,
                                           return_scale, tap_moves)
from motion_planner.ingest.errors import ErrorLog, GcodeError
from motion_planner.ingest.machine_view import MachineView
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.offsets import Coordinates
from motion_planner.ingest.options import IngestOptions
from motion_planner.ingest.source import MAX_LINE, TOO_LONG, too_long_message
from motion_planner.ingest.splines import cubic_points, quadratic_points
from motion_planner.ingest.words import CONTROL, Tokenizer, Word

# Possessive quantifiers: no backtracking. A number that is empty or malformed ("", ".", "1.2.")
# fails float() and goes to the general path, as does anything of 10 digits or more (> 1e9).
_NUM = r"(-?\d{0,9}+(?:\.\d*+)?+)"
FAST = re.compile(rf"G([01])(?: X{_NUM})?+(?: Y{_NUM})?+(?: Z{_NUM})?+(?: E{_NUM})?+(?: F{_NUM})?+"
                  r"[ \t]*+(?:;[ -~]*+)?$")
# An M-code alone on its line with printable parameters holding no '*' (checksum) and no G.
FAST_M = re.compile(r"M(\d{1,4}+(?:\.\d)?+)(?:[ \t][ -)+-FH-fh-~]*+)?$")
AXES = "XYZE"
CLAIM_AXES = ("offset", "home", "probe", "g10")   # non-modal codes whose axis words are not a move
BAD_LETTERS = {letter: f"axis {letter} is unsupported (x, y, z and e only)" for letter in "ABCUVW"}
SPLINES = (5, 51)


class Block:
    """One line's words, sorted: G-codes by modal group, M-codes, and the other words."""
    __slots__ = ("g", "m", "p", "warned", "refused")

    def __init__(self):
        self.g: dict[str, tuple[int, object, Word]] = {}
        self.m: list[tuple[int, Word]] = []
        self.p: dict[str, Word] = {}
        self.warned = False   # holds a code the policy says to skip with a warning
        self.refused = 0      # codes refused with an error (the rest of the line still runs)

    def group_value(self, group: str):
        entry = self.g.get(group)
        return None if entry is None else entry[1]

    def has_code(self, key: int) -> bool:
        return any(entry[0] == key for entry in self.g.values())

    def axis_words(self) -> list[Word]:
        return [self.p[a] for a in AXES if a in self.p]


class GcodeInterpreter:
    def __init__(self, view: MachineView, options: IngestOptions, flavor: str, log: ErrorLog):
        self.view, self.options, self.log = view, options, log
        self.has_e, self.lower, self.upper = view.has_e, view.lower, view.upper
        self.reprap = flavor == "reprap"
        self.share_line = codes.M_SHARE_LINE if self.reprap else codes.M_SHARE_LINE_LINUXCNC
        self.policy = view.gcode
        self.tokenizer = Tokenizer(log, codes.m_owns_rest(flavor))
        self.buffer = MoveBuffer(view.start, options.batch_size, options.current_scale, options.didt_scale)
        self.append = self.buffer.rows.append
        self.pos = list(view.start)
        self.coordinates = Coordinates(view.start)
        self.offset = self.coordinates.offset
        self.inverse_time = False
        self.line_feed: float | None = None   # G93: this line's F (inverse time, 1/min)
        self.retract_mode = 98
        self.cycle_words: dict[str, float] = {}   # sticky R, Z, Q, P of canned cycles, program units
        self.last_cubic: tuple[float, float] | None = None   # the last G5's P, Q (m)
        self.selected_tool, self.tool = 0, 0   # T, and what M6 (or M61 Q) put in the spindle: #5400
        self.retracted = False
        self.comp: CutterComp | None = None    # G41/G42 on (cutter_comp.py)
        self.spindle = Spindle()               # S and M3/M4/M5, for G33/G33.1 (spindle.py)
        self.synchronised_warned: set[str] = set()   # G33, G33.1 once warned about
        self.saved_modes: tuple | None = None     # M70
        self.autosave: tuple | None = None        # M73: the state a subroutine's return restores
        self.pauses: list[tuple[int, str]] = []   # (line, code) of M0/M1/M600/M601
        self.feed_overrides: list[tuple[int, float]] = []   # (line, factor) of M220 in RepRap files
        self.saved_feed_override = 1.0   # M220 B saves the factor in force, M220 R restores it
        self.warned: Counter = Counter()
        self.warnings: list[GcodeError] = []      # the first place of each code warned about
        self.outside_count = 0
        self.first_outside: GcodeError | None = None
        self.unit = codes.MM_M
        self.absolute = True
        self.e_absolute = True
        self.arc_centre_absolute = False
        self.plane = 17
        self.motion: int | None = None
        self.feed: float | None = None   # program units per minute
        self.feed_m_s = 0.0
        self.ended = False
        self.percent_seen = False
        self.line_count = 0
        self.ignored: Counter = Counter()
        self.skipped: Counter = Counter()

    # --- driver ----------------------------------------------------------------------------
    def batches(self, lines: Iterable[str], strict: bool) -> Iterator[MoveBatch]:
        """MoveBatch of batch_size moves as the lines are read; strict raises JobError before
        handing out anything once an error is logged."""
        fast, fast_m, general, buffer = FAST.match, FAST_M.match, self.line, self.buffer
        rows, size, control = buffer.rows, buffer.batch_size, CONTROL.search
        for lineno, text in enumerate(lines, 1):
            self.line_count = lineno
            first = text[:1]
            if first == "G":
                match = fast(text)
                if match is not None and self._fast(match, lineno):
                    if len(rows) >= size:
                        yield from self.ready(strict)
                    continue
            elif first == "M":
                match = fast_m(text)
                if match is not None and self._fast_m(match):
                    continue
            elif (first == ";" or first == "\n") and control(text) is None:
                continue
            general(text, lineno)
            if buffer.full():
                yield from self.ready(strict)
            if self.ended:
                break
        yield from self.finish(strict)

    def finish(self, strict: bool) -> Iterator[MoveBatch]:
        """What is left at the end of the job (strict: raises JobError first if any error)."""
        self._comp_off(self.line_count)   # the program's end turns compensation off (LinuxCNC)
        yield from self.ready(strict)
        if strict:
            self.log.raise_if_any()
        rest = self.buffer.rest()
        if rest is not None:
            yield rest

    def ready(self, strict: bool) -> Iterator[MoveBatch]:
        """The full batches the buffer holds."""
        while self.buffer.full():
            batch = self.buffer.take()
            if batch is None:
                return
            if strict:
                self.log.raise_if_any()
            yield batch

    def _fast(self, match: re.Match, lineno: int) -> bool:
        """Apply a canonical G0/G1 line; False (nothing changed) sends it to the general path."""
        if self.inverse_time or self.comp is not None:
            return False
        code, xs, ys, zs, es, fs = match.groups()
        p, unit = self.pos, self.unit
        base = self.offset if self.absolute else p
        try:
            feed = float(fs) if fs is not None else self.feed
            x = p[0] if xs is None else base[0] + float(xs) * unit
            y = p[1] if ys is None else base[1] + float(ys) * unit
            z = p[2] if zs is None else base[2] + float(zs) * unit
            if es is None:
                e = p[3]
            elif self.has_e:
                e = (self.offset[3] if self.absolute and self.e_absolute else p[3]) + float(es) * unit
            else:
                return False
        except ValueError:
            return False
        if feed is not None and feed <= 0.0 or code == "1" and feed is None:
            return False
        low, high = self.lower, self.upper
        if low is not None and not (low[0] <= x <= high[0] and low[1] <= y <= high[1]
                                    and low[2] <= z <= high[2]):
            return False
        if fs is not None:
            self.feed = feed
            self.feed_m_s = feed * unit / 60.0
        rapid = code == "0"
        self.motion = 0 if rapid else 1
        if x != p[0] or y != p[1] or z != p[2] or e != p[3]:
            self.append((x, y, z, e, INF if rapid else self.feed_m_s, 0.0, lineno, 1.0 if rapid else 0.0))
            self.pos = [x, y, z, e]
        return True

    def _fast_m(self, match: re.Match) -> bool:
        """Count an M-code line that only skips or ignores; False sends it to the general path."""
        key = codes.code_key(float(match.group(1)))
        # M61 Q (LinuxCNC) sets the tool in the spindle: the general path runs it
        if key in self.share_line or key in codes.M_PAUSE or key in codes.M_MODAL_STATE or key in codes.UNSUPPORTED_M or (
                self.reprap and (key in codes.UNSUPPORTED_M_REPRAP or key == codes.M_FEED_OVERRIDE)):
            return False
        self._count_m(key)
        return True

    def _count_m(self, key: int) -> None:
        counter = self.ignored if key in codes.M_LIMITS else self.skipped
        counter[codes.code_name("M", key)] += 1

    # --- general path ----------------------------------------------------------------------
    def line(self, text: str, lineno: int) -> None:
        if text is TOO_LONG:
            self.log.add(lineno, MAX_LINE, "", too_long_message())
            return
        text = text.rstrip("\n")
        stripped = text.strip(" \t")
        if not stripped:
            return
        if stripped == "%":
            self.ended = self.percent_seen
            self.percent_seen = True
            return
        if stripped[0] == "/":
            self.log.add(lineno, text.index("/") + 1, "/", "block delete ('/') is unsupported")
            return
        words = self.tokenizer.words(text, lineno)
        if words:
            self.run_words(words, lineno)

    def run_words(self, words: list[Word], lineno: int) -> None:
        """One line's words (values known), through the modal machine."""
        block = self._block(words, lineno)
        if block is None or block.warned:
            return
        if block.refused:
            # The refused codes are reported; the rest of the line runs, its errors muted, so
            # that the position goes on as the program meant it (no cascade of bogus errors).
            self.log.muted = True
            try:
                if self._check_words(block, lineno):
                    self._execute(block, lineno)
            finally:
                self.log.muted = False
        elif self._check_words(block, lineno):
            self._execute(block, lineno)

    def _error(self, lineno: int, word: Word, message: str) -> None:
        self.log.add(lineno, word.column, word.text, message)

    def _block(self, words: list[Word], lineno: int) -> Block | None:
        errors_before = self.log.seen
        block = Block()
        for index, word in enumerate(words):
            letter = word.letter
            if letter == "N":
                if word.value is None:
                    self._error(lineno, word, "N without a number")
                elif index:
                    self._error(lineno, word, "N (line number) must begin the line")
            elif letter in "GM":
                self._add_code(block, word, lineno)
            elif letter in block.p:
                self._error(lineno, word, f"{letter} word repeated ({block.p[letter].text} and {word.text})")
            else:
                block.p[letter] = word
        return block if self.log.seen - errors_before == block.refused else None

    def _add_code(self, block: Block, word: Word, lineno: int) -> None:
        if word.value is None:
            self._error(lineno, word, f"{word.letter} without a number")
            return
        key = codes.code_key(word.value)
        if word.letter == "M":
            self._add_m(block, key, word, lineno)
            return
        entry = codes.G_CODES.get(key)
        reason = codes.UNSUPPORTED_G.get(key) or (self.reprap and codes.UNSUPPORTED_G_REPRAP.get(key))
        if entry is None or reason or (key in codes.REPRAP_ONLY_G and not self.reprap):
            self._refuse(block, word, key, reason or None, lineno)
        elif self.reprap and key in codes.HOMING_REFUSED and self.options.homing == "error":
            self._error(lineno, word, codes.HOMING_REFUSED[key])
        elif entry[0] in block.g:
            self._error(lineno, word, f"{block.g[entry[0]][2].text} and {word.text} are in one modal group")
        else:
            block.g[entry[0]] = (key, entry[1], word)

    def _add_m(self, block: Block, key: int | None, word: Word, lineno: int) -> None:
        reason = key is not None and (codes.UNSUPPORTED_M.get(key)
                                      or (self.reprap and codes.UNSUPPORTED_M_REPRAP.get(key)))
        if key is None or reason:
            self._refuse(block, word, key, reason or None, lineno)
        else:
            block.m.append((key, word))

    def _refuse(self, block: Block, word: Word, key: int | None, reason: str | None, lineno: int) -> None:
        """A code the ingest does not run: an error, or a warning when the machine's policy (or
        its per-code override) says so; reason None: the code is unknown."""
        name = codes.code_name(word.letter, key) if key is not None else word.text.upper()
        default = self.policy.unknown_codes if reason is None else "error"
        if self.policy.code_policy.get(name, default) == "warn":
            block.warned = True
            if not self.warned[name]:
                self.warnings.append(GcodeError(self.log.file, lineno, word.column, word.text,
                                                f"{name} skipped with its line: " + (reason or "unknown code")))
            self.warned[name] += 1
        else:
            self._error(lineno, word, reason or f"unknown {'G' if word.letter == 'G' else 'M'}-code {word.text}")
            block.refused += 1

    # --- which words are used by what ------------------------------------------------------
    def _check_words(self, block: Block, lineno: int) -> bool:
        errors_before = self.log.seen
        non_modal = block.group_value("non_modal")
        for letter, word in block.p.items():
            if letter in BAD_LETTERS and not self._home_flag(letter, word, non_modal):
                self._error(lineno, word, BAD_LETTERS[letter])
            elif word.value is None and not (letter in "XYZ" and non_modal == "home") \
                    and not self._home_flag(letter, word, non_modal):
                self._error(lineno, word, f"{letter} word without a number")
        if "E" in block.p and not self.view.has_e:
            self._error(lineno, block.p["E"], f"E word on a machine without an e axis ({self.view.name})")
        if self.log.seen != errors_before:
            return False
        motion = self._check_motion(block, non_modal, lineno)
        self._check_parameters(block, non_modal, motion, lineno)
        return self.log.seen == errors_before

    def _home_flag(self, letter: str, word: Word, non_modal) -> bool:
        """Prusa's `G28 W` (home without the mesh bed levelling): a flag, not the W axis."""
        return letter == "W" and word.value is None and non_modal == "home" and self.reprap

    def _check_motion(self, block: Block, non_modal, lineno: int) -> int | None:
        """The motion this line makes (None: none), logging axis words nothing can use."""
        axis_words = block.axis_words()
        claimed = non_modal in CLAIM_AXES
        explicit = block.g.get("motion")
        if claimed and explicit and axis_words:
            self._error(lineno, explicit[2], f"{explicit[2].text} and {block.g['non_modal'][2].text} "
                                            "both claim the axis words")
        if non_modal == "home" and "E" in block.p:
            self._error(lineno, block.p["E"], "G28 homes x, y and z; E cannot be homed")
        if claimed:
            return None
        if not axis_words:
            if explicit and explicit[1] in (2, 3):
                if any(letter in block.p for letter in CENTRE_WORDS[self.plane]) and "R" not in block.p:
                    return explicit[1]   # a full circle: I/J/K and no end point (LinuxCNC)
                self._error(lineno, explicit[2], f"{explicit[2].text} without axis words (its end point)")
            elif explicit and explicit[1] in SYNCHRONISED:
                self._error(lineno, explicit[2], f"{explicit[2].text} needs at least one axis word")
            return None
        motion = explicit[1] if explicit else self.motion
        if motion is None:
            first = min(axis_words, key=lambda w: w.column)
            self._error(lineno, first, "axis words without a motion mode (G0, G1, G2 or G3)")
        if non_modal == "machine" and motion not in (0, 1):
            self._error(lineno, block.g["non_modal"][2], "G53 works with G0 or G1 only")
        return motion

    def _check_parameters(self, block: Block, non_modal, motion, lineno: int) -> None:
        explicit = block.group_value("motion")
        arc = motion in (2, 3) or explicit in (2, 3)
        cycle = motion in CYCLES or explicit in CYCLES
        spline = motion in SPLINES or explicit in SPLINES
        cubic = motion == 5 or explicit == 5
        g10, g64 = non_modal == "g10", block.has_code(640)
        synchronised = motion in SYNCHRONISED or explicit in SYNCHRONISED
        tap = motion == RIGID_TAP or explicit == RIGID_TAP
        users = {"I": arc or spline or tap, "J": arc or spline, "K": arc or synchronised, "R": arc or cycle or g10,
                 "P": arc or non_modal == "dwell" or g64 or g10 or cycle or cubic,
                 "Q": g64 or cycle or cubic or any(key == 610 for key, _ in block.m),   # M61 Q: tool number
                 "H": block.has_code(430), "L": g10 or cycle or block.has_code(411) or block.has_code(421),
                 "D": any(block.has_code(key) for key in (410, 420, 411, 421))}
        for letter, used in users.items():
            if letter in block.p and not used:
                self._error(lineno, block.p[letter], f"{letter} word with nothing on the line to use it")
        if motion in SYNCHRONISED:   # LinuxCNC: K on every such line, F never
            name = "G33.1" if tap else "G33"
            if "K" not in block.p:
                where = block.g["motion"][2] if "motion" in block.g else block.axis_words()[0]
                self._error(lineno, where, f"{name} needs K (distance per spindle revolution)")
            if "F" in block.p:
                self._error(lineno, block.p["F"], f"F with {name}: the feed follows from K and the spindle speed S")
        if non_modal == "dwell" and not self.reprap and "P" not in block.p:
            self._error(lineno, block.g["non_modal"][2], "G4 needs P (seconds)")
        if non_modal == "offset" and not block.axis_words():
            self._error(lineno, block.g["non_modal"][2], "G92 needs at least one axis word")
        if (block.has_code(411) or block.has_code(421)) and "L" in block.p:
            self._error(lineno, block.p["L"], "lathe tool orientation (L on G41.1/G42.1) is unsupported: "
                                              "this is a mill")
        distance = block.group_value("distance")
        if non_modal == "machine" and not (self.absolute if distance is None else distance):
            self._error(lineno, block.g["non_modal"][2], "G53 needs G90 (absolute distance)")

    # --- execution, in LinuxCNC's order ----------------------------------------------------
    def _execute(self, block: Block, lineno: int) -> None:
        errors_before = self.log.seen
        self._set_modes(block, lineno)
        if self.log.seen != errors_before:
            return
        self._count_words(block, lineno)
        non_modal = block.group_value("non_modal")
        if non_modal == "dwell":
            self._dwell(block, lineno)
        elif non_modal == "offset":
            self._set_offset(block)
        elif non_modal == "clear_offset":
            self.coordinates.clear_g92()
        elif non_modal == "home":
            self._home(block, lineno)
        elif non_modal == "store":
            self.coordinates.stored[block.g["non_modal"][0] // 10] = list(self.pos[:3])
        elif non_modal == "g10":
            self._g10(block, lineno)
        elif non_modal == "unretract":
            self._firmware_retract(False, block.g["non_modal"][2], lineno)
        elif non_modal == "probe":
            self.skipped["G29"] += 1
        self.offset = self.coordinates.offset
        explicit = block.g.get("motion")
        if explicit:
            if explicit[1] != self.motion:
                self.cycle_words = {}   # R, Z, Q, P stay only while the same cycle goes on
            self.motion = explicit[1]
        if non_modal not in CLAIM_AXES and (block.axis_words() or self._full_circle(block)):
            self._move(block, lineno)
        self._stops(block, lineno)

    def _full_circle(self, block: Block) -> bool:
        explicit = block.group_value("motion")
        return explicit in (2, 3) and any(letter in block.p for letter in CENTRE_WORDS[self.plane])

    def _set_modes(self, block: Block, lineno: int) -> None:
        mode = block.g.get("feed_mode")
        if mode is not None:
            self.inverse_time = mode[1]
        self._set_feed(block, lineno)
        if "S" in block.p and not self.reprap:
            self.spindle.set_speed(block.p["S"].value)
        for key, word in block.m:
            if key in codes.M_E_MODE:
                self.e_absolute = codes.M_E_MODE[key]
            elif key in (30, 40, 50) and not self.reprap:
                self.spindle.set_direction(key)
            elif key in codes.M_MODAL_STATE and not self.reprap:
                self._modal_state(key, word, lineno)
            elif key == codes.M_FEED_OVERRIDE and self.reprap:
                self._feed_override(word, lineno)
        for group, (key, value, word) in block.g.items():
            if group == "plane":
                if self.comp is not None and value != self.plane:
                    self._error(lineno, word, f"{word.text}: the plane cannot change while cutter "
                                              "compensation is on (G40 first)")
                    continue
                self.plane = value
            elif group == "units":
                if self.comp is not None and value != self.unit:
                    self._error(lineno, word, f"{word.text}: units cannot change while cutter "
                                              "compensation is on (G40 first)")
                    continue
                self.unit = value
            elif group == "distance":
                self.absolute = value
            elif group == "arc_distance":
                self.arc_centre_absolute = value
            elif group == "coordinates":
                self.coordinates.select(value)
            elif group == "retract":
                self.retract_mode = value
            elif group in codes.IGNORED_GROUPS:
                self.ignored[codes.code_name("G", key)] += 1
            elif group in codes.SKIPPED_GROUPS:
                self.skipped[codes.code_name("G", key)] += 1
        if self.feed is not None:
            self.feed_m_s = self.feed * self.unit / 60.0
        if "cutter" in block.g:
            self._set_cutter(block, lineno)

    def _set_feed(self, block: Block, lineno: int) -> None:
        feed = block.p.get("F")
        self.line_feed = None
        if feed is None:
            return
        if feed.value <= 0:
            self._error(lineno, feed, f"feed {feed.text} must be > 0")
        elif self.inverse_time:
            self.line_feed = feed.value
        else:
            self.feed = feed.value

    # --- cutter radius compensation (cutter_comp.py) -----------------------------------------
    def _set_cutter(self, block: Block, lineno: int) -> None:
        key, value, word = block.g["cutter"]
        if value is None:
            self._comp_off(lineno)
            return
        side, dynamic = value
        if self.comp is not None:
            self._error(lineno, word, f"{word.text}: cutter compensation is already on (G40 first)")
        elif self.plane == 19:   # LinuxCNC: NCE_RADIUS_COMP_ONLY_IN_XY_OR_XZ
            self._error(lineno, word, f"{word.text}: cutter compensation works in the G17 (XY) or G18 (XZ) "
                                      "plane only, not G19 (as LinuxCNC)")
        else:
            diameter = self._comp_diameter(block, word, dynamic, lineno)
            if diameter is not None:
                self.buffer.settle()
                self.comp = CutterComp(side, diameter / 2, self.pos, self.plane)

    def _comp_diameter(self, block: Block, word: Word, dynamic: bool, lineno: int) -> float | None:
        """G41.1/G42.1: D is the diameter (program units); G41/G42: D is a tool number, the tool in
        the spindle without it (tool 0, no tool: diameter 0, as LinuxCNC)."""
        d = block.p.get("D")
        if dynamic:
            if d is None or d.value < 0:
                self._error(lineno, d or word, f"{word.text} needs D, the tool diameter (>= 0)")
                return None
            return d.value * self.unit
        tool = self.tool if d is None else d.value
        if tool != int(tool) or tool < 0:
            self._error(lineno, d, f"{word.text} D{tool:g}: D is a tool number, a whole number >= 0")
            return None
        if tool == 0:
            return 0.0
        table = self.policy.tool_diameters_m
        if int(tool) not in table:
            self._error(lineno, d or word, f"{word.text}: tool {int(tool)} is not in the tool table "
                                           f"(machine.gcode.tool_table of {self.view.name or 'no machine'})")
            return None
        return table[int(tool)]

    def _comp_off(self, lineno: int) -> None:
        """G40: the held move ends at its offset end; the program goes on from the tool's point."""
        if self.comp is None:
            return
        self.buffer.settle()
        comp, self.comp = self.comp, None
        try:
            self._emit(comp.finish(), lineno)
        except CompError as error:
            self.log.add(lineno, 1, "G40", str(error))
        self.pos = comp.position()

    def _comp_call(self, word: Word, lineno: int, make) -> bool:
        """Run one compensated move; False (logged) when compensation cannot make it."""
        try:
            outputs = make()
        except CompError as error:
            self._error(lineno, word, str(error))
            self.comp = None   # the job is refused; the rest runs uncompensated (no cascade)
            return False
        self.buffer.settle()
        self._emit(outputs, lineno)
        return True

    def _emit(self, outputs: list, lineno: int) -> None:
        """The compensated path's rows, in order, each checked against the work volume."""
        rows = []
        for output in outputs:
            kind = output[0]
            if kind == "row":
                rows.append(output[1])
            elif kind == "line":
                _, point, feed, rapid, line = output
                rows.append((point[0], point[1], point[2], point[3], feed, 0.0, line, float(rapid)))
            else:
                _, arc, feed, rapid, line = output
                count = arc.segment_count(self.options.chordal_tolerance_m)
                for points in arc.chunks(count, self.buffer.batch_size):
                    rows.extend((x, y, z, e, feed, 0.0, line, float(rapid)) for x, y, z, e in points.tolist())
        for row in rows:   # one error per compensated step, at the first point outside
            axis = self.view.outside(row[0], row[1], row[2])
            if axis >= 0:
                self._outside_error(row, axis, Word("XYZ"[axis], None, 1, "XYZ"[axis]), int(row[6]))
                break
        self.buffer.rows.extend(rows)

    def modes(self) -> tuple:
        """The modal state M70 saves and M72 restores (LinuxCNC's list, where it applies here)."""
        return (self.unit, self.absolute, self.e_absolute, self.arc_centre_absolute, self.plane,
                self.feed, self.coordinates.index, self.inverse_time, self.retract_mode)

    def restore_modes(self, state: tuple) -> None:
        (self.unit, self.absolute, self.e_absolute, self.arc_centre_absolute, self.plane,
         self.feed, index, self.inverse_time, self.retract_mode) = state
        self.coordinates.select(index)
        self.offset = self.coordinates.offset

    def _modal_state(self, key: int, word: Word, lineno: int) -> None:
        if key == 700:
            self.saved_modes = self.modes()
        elif key == 710:
            self.saved_modes = None
        elif key == 720:
            if self.saved_modes is None:
                self._error(lineno, word, "M72 without a state saved by M70 (or after M71)")
            else:
                self.restore_modes(self.saved_modes)
        else:
            self.autosave = self.modes()   # ngc_program.py restores it when the subroutine returns

    def _feed_override(self, word: Word, lineno: int) -> None:
        """M220 S<percent> sets the job's feed override from here on (Marlin: B saves it, R
        restores it; no argument only reports it, as firmware does). The planners apply it as
        they apply the operator's ~/set_feed_override: 0-200 %, within every limit."""
        current = self.feed_overrides[-1][1] if self.feed_overrides else 1.0
        argument = word.rest.upper().replace(" ", "")
        if argument in ("", "B"):
            self.saved_feed_override = current
            if argument == "":
                self.skipped["M220"] += 1
            return
        if argument == "R":
            self.feed_overrides.append((lineno, self.saved_feed_override))
            return
        match = re.fullmatch(r"S([+-]?(?:\d+\.?\d*|\.\d+))", argument)
        if match is None:
            self._error(lineno, word, f"M220 takes S<percent>, B or R, got {word.rest!r}")
            return
        percent = float(match.group(1))
        if not 0.0 <= percent <= codes.MAX_FEED_OVERRIDE_PERCENT:
            self._error(lineno, word, f"M220 S{percent:g}: the feed override is 0 to "
                                      f"{codes.MAX_FEED_OVERRIDE_PERCENT:g} percent")
            return
        self.feed_overrides.append((lineno, percent / 100.0))

    def _count_words(self, block: Block, lineno: int) -> None:
        if "T" in block.p:
            self.selected_tool = int(block.p["T"].value)
        for key, word in block.m:
            if key in (60, 610) and self.comp is not None:
                self._error(lineno, word, f"{word.text}: the tool (its radius) cannot change while cutter "
                                          "compensation is on (G40 first)")
            elif key == 60:
                self.tool = self.selected_tool
            elif key == 610 and "Q" in block.p:
                self.tool = int(block.p["Q"].value)
            if key in codes.M_MODAL_STATE and not self.reprap:
                continue
            if key not in codes.M_PAUSE and key not in codes.M_STOP and key not in codes.M_END \
                    and key not in codes.M_E_MODE and not (key == codes.M_FEED_OVERRIDE and self.reprap):
                self._count_m(key)
        dwell_s = self.reprap and block.group_value("non_modal") == "dwell"
        for letter in ("S", "T"):
            if letter in block.p and not (letter == "S" and dwell_s):
                self.skipped[letter] += 1

    def _dwell(self, block: Block, lineno: int) -> None:
        p, s = block.p.get("P"), block.p.get("S")
        if self.reprap and p is not None and s is not None:
            self._error(lineno, s, "G4 takes P (ms) or S (s), not both")
            return
        word = p if p is not None else s if self.reprap else None
        seconds = 0.0 if word is None else word.value * (0.001 if self.reprap and word is p else 1.0)
        if seconds < 0:
            self._error(lineno, word, f"dwell {word.text} must be >= 0")
            return
        self._stop(seconds, lineno)

    def _set_offset(self, block: Block) -> None:
        for axis, letter in enumerate(AXES):
            word = block.p.get(letter)
            if word is not None:
                self.coordinates.set_g92(axis, self.pos[axis], word.value * self.unit)

    def _home(self, block: Block, lineno: int) -> None:
        word = block.g["non_modal"][2]
        if self.comp is not None:
            self._error(lineno, word, f"{word.text} cannot run with cutter compensation on (G40 first)")
            return
        if self.reprap:
            axes = [axis for axis, letter in enumerate("XYZ") if letter in block.p] or [0, 1, 2]
            target = list(self.pos)
            for axis in axes:
                target[axis] = self.view.start[axis]
                self.coordinates.g92[axis] = 0.0
            self.coordinates.update()
            self._linear(target, True, block, word, lineno)
            self._stop(0.0, lineno)
            return
        stored = self.coordinates.stored[block.g["non_modal"][0] // 10]
        axes = [axis for axis, letter in enumerate("XYZ") if letter in block.p]
        if axes:   # through the point the axis words give, then those axes home
            self._linear(self._target(block), True, block, word, lineno)
        target = list(self.pos)
        for axis in axes or (0, 1, 2):
            target[axis] = stored[axis]
        self._linear(target, True, block, word, lineno)

    def _g10(self, block: Block, lineno: int) -> None:
        word = block.g["non_modal"][2]
        if self.reprap:
            if block.p.keys() & set("PLRSXYZ"):
                self._error(lineno, word, "G10 with P/L/S/axis words sets tool offsets or temperatures "
                                          "(RepRapFirmware): unsupported; G10 alone is firmware retraction")
            else:
                self._firmware_retract(True, word, lineno)
            return
        level, system = block.p.get("L"), block.p.get("P")
        if level is None or level.value not in (2, 20):
            self._error(lineno, level or word, "G10 sets work offsets with L2 or L20 "
                                               "(tool table edits L1/L10/L11 are unsupported)")
            return
        index = self.coordinates.index if system is None or system.value == 0 else system.value - 1
        if index != int(index) or not 0 <= index < 9:
            self._error(lineno, system, f"G10 P{system.value:g}: the system is P0 (current) or P1..P9")
            return
        if "R" in block.p and block.p["R"].value != 0:
            self._error(lineno, block.p["R"], "rotated coordinate systems (G10 R) are unsupported")
            return
        for axis, letter in enumerate("XYZ"):
            if letter in block.p:
                value = block.p[letter].value * self.unit
                if level.value == 2:
                    self.coordinates.set_origin(int(index), axis, value)
                else:
                    self.coordinates.set_origin_here(int(index), axis, self.pos[axis], value)

    def _firmware_retract(self, retract: bool, word: Word, lineno: int) -> None:
        """G10/G11 in a RepRap file: move E by the machine's retraction, once each way."""
        settings = self.policy
        if not self.view.has_e or settings.retract_length_m <= 0:
            self._error(lineno, word, f"firmware retraction ({word.text}) needs an e axis and "
                                      f"machine.gcode.retract_length_m > 0 ({self.view.name or 'no machine'})")
            return
        if retract == self.retracted:
            return   # firmware ignores a second G10 (or a G11 with nothing retracted)
        self.buffer.settle()
        self.retracted = retract
        length = settings.retract_length_m if retract else -(settings.retract_length_m
                                                             + settings.unretract_extra_length_m)
        speed = settings.retract_speed_m_s if retract else settings.unretract_speed_m_s
        p = self.pos
        self.pos = [p[0], p[1], p[2], p[3] - length]
        self.append((p[0], p[1], p[2], p[3] - length, speed, 0.0, lineno, 0.0))

    def _stops(self, block: Block, lineno: int) -> None:
        for key, word in block.m:
            if key in codes.M_PAUSE:
                self.pauses.append((lineno, codes.code_name("M", key)))
                self._stop(0.0, lineno)
            elif key in codes.M_STOP:
                self._stop(0.0, lineno)
            elif key in codes.M_END:
                self.ended = True

    def _stop(self, dwell: float, lineno: int) -> None:
        """A stop row: zero length, come to rest, wait dwell s (moves.py)."""
        self.buffer.settle()   # an arc earlier on this line comes first
        p = self.pos
        if self.comp is not None:   # it waits with the held move, at its end
            self._emit(self.comp.hold(p, INF, dwell, lineno, False), lineno)
            return
        self.append((p[0], p[1], p[2], p[3], INF, dwell, lineno, 0.0))

    # --- motion ----------------------------------------------------------------------------
    def _move(self, block: Block, lineno: int) -> None:
        explicit = block.g.get("motion")
        axis_words = block.axis_words()
        word = explicit[2] if explicit else min(axis_words, key=lambda w: w.column)
        if self.comp is not None and (self.motion in CYCLES or self.motion in SPLINES
                                      or self.motion in SYNCHRONISED
                                      or block.group_value("non_modal") == "machine"):
            what = ("canned cycles" if self.motion in CYCLES else "splines (G5, G5.1)"
                    if self.motion in SPLINES else "G33 and G33.1" if self.motion in SYNCHRONISED
                    else "G53")
            self._error(lineno, word, f"{what} cannot run with cutter compensation on (G40 first)")
            if self.motion != RIGID_TAP:   # G33.1 ends where it started
                self._advance(self._target(block), lineno)
            return
        if self.motion in CYCLES:
            self._cycle(block, word, lineno)
            return
        if self.motion in SPLINES:
            self._spline(block, word, lineno)
            return
        if self.motion in SYNCHRONISED:
            self._synchronised(block, word, lineno)
            return
        target = self._target(block, block.group_value("non_modal") == "machine")
        if self.motion in (0, 1):
            self._linear(target, self.motion == 0, block, word, lineno)
        else:
            self._arc(target, self.motion == 2, block, word, lineno)

    def _target(self, block: Block, machine: bool = False) -> list[float]:
        target = list(self.pos)
        for axis, letter in enumerate(AXES):
            word = block.p.get(letter)
            if word is None:
                continue
            absolute = self.absolute and (axis < 3 or self.e_absolute)
            base = (0.0, 0.0, 0.0, self.offset[3]) if machine else self.offset if absolute else self.pos
            target[axis] = base[axis] + word.value * self.unit
        return target

    def _feed_for(self, word: Word, lineno: int, length: float) -> float | None:
        """The feed of a G1/G2/G3 move of this length (m/s), None (logged) when there is none."""
        if self.inverse_time:
            if self.line_feed is None:
                self._error(lineno, word, f"{word.text} in inverse time (G93) needs F on its line")
                return None
            return length * self.line_feed / 60.0 if length > 0 else INF
        if self.feed is None:
            self._error(lineno, word, f"{word.text} with no feed rate: set F before the first G1/G2/G3")
            return None
        return self.feed_m_s

    def _linear(self, target: list[float], rapid: bool, block: Block, word: Word, lineno: int) -> None:
        if rapid:
            feed = INF
        else:
            delta = [t - p for t, p in zip(target, self.pos)]
            length = math.hypot(*delta[:3]) or abs(delta[3])
            feed = self._feed_for(word, lineno, length)
            if feed is None:
                return
        if self.comp is not None:
            self._comp_linear(target, feed, rapid, word, lineno)
            return
        axis = self.view.outside(target[0], target[1], target[2])
        if axis >= 0:
            self._outside_error(target, axis, block.p.get("XYZ"[axis], word), lineno)
        if target != self.pos:
            self.append((target[0], target[1], target[2], target[3], feed, 0.0, lineno, float(rapid)))
            self.pos = target

    def _comp_linear(self, target: list[float], feed: float, rapid: bool, word: Word, lineno: int) -> None:
        start, comp = self.pos, self.comp
        if comp.in_plane(start, target):
            self._comp_call(word, lineno, lambda: comp.line(start, target, feed, rapid, lineno))
        elif target != start:   # along the plane's normal (and e) only: it waits with the held move
            self._comp_call(word, lineno, lambda: comp.hold(target, feed, 0.0, lineno, rapid))
        self.pos = target   # the programmed point, even after an error (no cascade)

    def _outside_error(self, point, axis: int, word: Word, lineno: int) -> None:
        low, high = self.view.lower[axis], self.view.upper[axis]
        self.outside_count += 1
        before = len(self.log.errors)
        self._error(lineno, word, f"outside the work volume of {self.view.name}: "
                                  f"{'xyz'[axis]} = {point[axis]:.6g} m, not in [{low:.6g}, {high:.6g}] m")
        if self.first_outside is None and len(self.log.errors) > before:
            self.first_outside = self.log.errors[-1]

    def _cycle(self, block: Block, word: Word, lineno: int) -> None:
        """One canned-cycle line: L holes (LinuxCNC: G91 steps the plane position each time)."""
        if self.inverse_time:
            self._error(lineno, word, "canned cycles cannot run in inverse time (G93)")
            return
        if self.feed is None:
            self._error(lineno, word, f"{word.text} with no feed rate: set F before the first cycle")
            return
        sticky = self.cycle_words
        for letter in "RQP":
            if letter in block.p:
                sticky[letter] = block.p[letter].value
        a1, a2, normal = PLANES[self.plane]
        normal_letter = "XYZ"[normal]
        if normal_letter in block.p:
            sticky["Z"] = block.p[normal_letter].value
        missing = [letter for letter in ("R", "Z") if letter not in sticky]
        if missing:
            self._error(lineno, word, f"{word.text} needs {' and '.join(missing)} (R level and bottom "
                                      f"{normal_letter}), on this line or an earlier one of the cycle")
            return
        repeats = block.p.get("L")
        count = 1 if repeats is None else repeats.value
        if count != int(count) or count < 0:
            self._error(lineno, repeats, f"L{count:g}: repeats are a whole number >= 0")
            return
        self._holes(block, word, lineno, int(count), (a1, a2, normal), sticky)

    def _holes(self, block: Block, word: Word, lineno: int, count: int, axes, sticky) -> None:
        a1, a2, normal = axes
        unit, start = self.unit, self.pos[normal]
        if self.absolute:
            r = self.offset[normal] + sticky["R"] * unit
            bottom = self.offset[normal] + sticky["Z"] * unit
        else:   # G91: R from where the cycle starts, the bottom from R
            r = start + sticky["R"] * unit
            bottom = r + sticky["Z"] * unit
        clear = r if self.retract_mode == 99 else max(start, r)
        if self.pos[normal] < r:   # LinuxCNC's preliminary move up to R
            self._to(self._with(normal, r), True, block, word, lineno)
        for _ in range(count):
            hole = []
            for axis in (a1, a2):
                letter = "XYZ"[axis]
                if letter not in block.p:
                    hole.append(self.pos[axis])
                elif self.absolute:
                    hole.append(self.offset[axis] + block.p[letter].value * unit)
                else:
                    hole.append(self.pos[axis] + block.p[letter].value * unit)
            try:
                moves = hole_moves(self.motion, self.pos, tuple(hole), axes, r, bottom, clear,
                                   sticky.get("Q", 0.0) * unit, sticky.get("P", 0.0))
            except CycleError as error:
                self._error(lineno, word, str(error))
                return
            for point, rapid, wait in moves:
                self._to(point, rapid, block, word, lineno)
                if wait:
                    self._stop(wait, lineno)

    def _spline(self, block: Block, word: Word, lineno: int) -> None:
        """G5/G5.1 in the XY plane (splines.py); the feed is the modal one."""
        if self.plane != 17 or self.inverse_time or self.feed is None:
            reason = ("splines (G5, G5.1) work in the G17 plane only" if self.plane != 17 else
                      "splines cannot run in inverse time (G93)" if self.inverse_time else
                      f"{word.text} with no feed rate: set F first")
            self._error(lineno, word, reason)
            return
        target = self._target(block)
        unit, start, end = self.unit, self.pos[:2], target[:2]
        i, j = (block.p[l].value * unit if l in block.p else None for l in "IJ")
        if self.motion == 51:
            if i is None and j is None:
                self._error(lineno, word, "G5.1 needs I and/or J (the control point from the start)")
                return
            points = quadratic_points(start, (start[0] + (i or 0.0), start[1] + (j or 0.0)), end,
                                      self.options.chordal_tolerance_m)
        else:
            if "P" not in block.p or "Q" not in block.p:
                self._error(lineno, word, "G5 needs P and Q (the second control point from the end)")
                return
            if i is None and j is None:
                if self.last_cubic is None:
                    self._error(lineno, word, "the first G5 of a series needs I and J")
                    return
                i, j = -self.last_cubic[0], -self.last_cubic[1]
            p, q = block.p["P"].value * unit, block.p["Q"].value * unit
            points = cubic_points(start, (start[0] + (i or 0.0), start[1] + (j or 0.0)),
                                  (end[0] + p, end[1] + q), end, self.options.chordal_tolerance_m)
            self.last_cubic = (p, q)
        (z0, e0), count = self.pos[2:], len(points)
        for k, (x, y) in enumerate(points.tolist(), 1):   # z and e follow the parameter
            fraction = k / count
            point = target if k == count else [x, y, z0 + (target[2] - z0) * fraction,
                                               e0 + (target[3] - e0) * fraction]
            self._to(point, False, block, word, lineno)

    def _synchronised(self, block: Block, word: Word, lineno: int) -> None:
        """G33 (a feed move) or G33.1 (in, rest, out, rest) at the nominal feed S * K (spindle.py)."""
        name = "G33.1" if self.motion == RIGID_TAP else "G33"
        target = self._target(block)
        try:
            if self.inverse_time:
                # The feed follows from K and S, which inverse time cannot express (LinuxCNC's
                # G93 asks for F on every feed move, and G33 forbids F).
                raise SpindleError(f"{name} cannot run in inverse time (G93): set G94")
            feed = self.spindle.feed_m_s(name, block.p["K"].value * self.unit)
        except SpindleError as error:
            self._error(lineno, word, str(error))
            if self.motion != RIGID_TAP:
                self._advance(target, lineno)
            return
        self._warn_synchronised(name, word, lineno, feed)
        if self.motion != RIGID_TAP:
            self._feed_to(target, feed, word, lineno)
            return
        i_word = block.p["I"].value if "I" in block.p else None
        for point, move_feed in tap_moves(self.pos, target, feed, return_scale(i_word)):
            self._feed_to(point, move_feed, word, lineno)
            self._stop(0.0, lineno)   # at rest while the spindle stops and reverses

    def _warn_synchronised(self, name: str, word: Word, lineno: int, feed: float) -> None:
        """The first G33 and G33.1 of a job: a warning in the check summary, naming the line."""
        if name in self.synchronised_warned or self.log.muted:
            return
        self.synchronised_warned.add(name)
        moves = "feed moves in and out" if name == "G33.1" else "a feed move"
        where = self.log.context() if self.log.context is not None else ""
        self.warnings.append(GcodeError(
            self.log.file, lineno, word.column, word.text,
            f"{name} (spindle-synchronised) runs as {moves} at the nominal spindle speed, "
            f"S{self.spindle.speed_rpm:g} rpm: {feed * 60000.0:.6g} mm/min; with no spindle encoder "
            f"the planner cannot slave to the real spindle{where}"))

    def _feed_to(self, point, feed: float, word: Word, lineno: int) -> None:
        axis = self.view.outside(point[0], point[1], point[2])
        if axis >= 0:
            self._outside_error(point, axis, word, lineno)
        if list(point) != self.pos:
            self.append((point[0], point[1], point[2], point[3], feed, 0.0, lineno, 0.0))
            self.pos = list(point)

    def _with(self, axis: int, value: float) -> list[float]:
        point = list(self.pos)
        point[axis] = value
        return point

    def _to(self, point, rapid: bool, block: Block, word: Word, lineno: int) -> None:
        """A move of a cycle: the feed is the modal one."""
        axis = self.view.outside(point[0], point[1], point[2])
        if axis >= 0:
            self._outside_error(point, axis, word, lineno)
        if list(point) != self.pos:
            self.append((point[0], point[1], point[2], point[3], INF if rapid else self.feed_m_s,
                         0.0, lineno, float(rapid)))
            self.pos = list(point)

    def _arc(self, target: list[float], clockwise: bool, block: Block, word: Word, lineno: int) -> None:
        if not self.inverse_time and self._feed_for(word, lineno, 0.0) is None:
            self._advance(target, lineno)
            return
        if not self._arc_words(block, word, lineno):
            return
        turns = self._turns(block, lineno)
        if turns is None:
            return
        located = block.p.get("R") or next((block.p[l] for l in CENTRE_WORDS[self.plane] if l in block.p), word)
        try:
            arc = Arc(tuple(self.pos), tuple(target), self.plane, self._centre(block, target, clockwise),
                      clockwise, turns)
            if "R" not in block.p:
                check_radii(*arc.radii(), self.unit)
            count = arc.segment_count(self.options.chordal_tolerance_m)
            if count > MAX_SEGMENTS:
                raise ArcError(f"arc needs {count} segments at this tolerance (at most {MAX_SEGMENTS})")
        except ArcError as error:
            self._error(lineno, located, str(error))
            self._advance(target, lineno)
            return
        feed = self._feed_for(word, lineno, arc.length())
        if feed is None:
            self._advance(target, lineno)
            return
        if self.comp is not None:
            comp = self.comp
            self._comp_call(located, lineno, lambda: comp.arc(arc, feed, lineno))
            self.pos = target
            return
        self.buffer.pending = self._arc_rows(arc, count, feed, word, lineno)
        self.pos = target

    def _advance(self, target: list[float], lineno: int) -> None:
        """After a refused move: the program's position goes on where the program meant it to be,
        so later moves are judged as written (the job is refused anyway)."""
        if target != self.pos:
            self.buffer.settle()
            self.append((target[0], target[1], target[2], target[3], INF, 0.0, lineno, 1.0))
            self.pos = target

    def _arc_words(self, block: Block, word: Word, lineno: int) -> bool:
        off_plane = OFF_PLANE_WORD[self.plane]
        centre = [block.p[l] for l in CENTRE_WORDS[self.plane] if l in block.p]
        if off_plane in block.p:
            self._error(lineno, block.p[off_plane], f"{off_plane} word is not in the G{self.plane} plane")
        elif "R" in block.p and centre:
            self._error(lineno, block.p["R"], "R and I/J/K on one arc: give one of them")
        elif "R" not in block.p and not centre:
            self._error(lineno, word, "arc without a centre (I, J, K) or a radius (R)")
        else:
            return True
        return False

    def _turns(self, block: Block, lineno: int) -> int | None:
        word = block.p.get("P")
        if word is None:
            return 1
        if word.value < 1 or word.value != int(word.value):
            self._error(lineno, word, f"arc turns {word.text} must be a whole number >= 1")
            return None
        return int(word.value)

    def _centre(self, block: Block, target: list[float], clockwise: bool) -> tuple[float, float]:
        a1, a2, _ = PLANES[self.plane]
        if "R" in block.p:
            return centre_from_radius((self.pos[a1], self.pos[a2]), (target[a1], target[a2]),
                                      block.p["R"].value * self.unit, clockwise)
        base = self.offset if self.arc_centre_absolute else self.pos
        first, second = (block.p.get(letter) for letter in CENTRE_WORDS[self.plane])
        return (base[a1] + (first.value * self.unit if first else 0.0),
                base[a2] + (second.value * self.unit if second else 0.0))

    def _arc_rows(self, arc: Arc, count: int, feed: float, word: Word, lineno: int) -> Iterator[list]:
        """The arc's rows in chunks, drawn by the buffer; the work volume is checked per chunk."""
        reported = False
        for points in arc.chunks(count, self.buffer.batch_size):
            outside = self.view.outside_rows(points)
            if len(outside) and not reported:
                point = points[outside[0]]
                self._outside_error(point, self.view.outside(*point[:3]), word, lineno)
                reported = True
            yield [(x, y, z, e, feed, 0.0, lineno, 0.0) for x, y, z, e in points.tolist()]
