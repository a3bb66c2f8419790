"""An RS274NGC program with parameters and O-word control flow, run line by line.

The program is held whole (such programs are small; plain files stream through gcode.py
without it). Each executed line is either plain G-code, handed to the interpreter as text, or
an RS274NGC line (ngc_line.py): its words are evaluated with the parameters as they were before
the line, handed to the interpreter as numbers, and then the line's parameter settings are
made, as the standard says. O-words:

    oN sub / endsub [v] / return [v]   a subroutine: #1..#30 its arguments, its own local
                                       #<names>; the value goes to #<_value>
    oN call [a] [b] ...                call it (defined anywhere in the file, or in its own
                                       file N.ngc: see below)
    oN while [c] / endwhile            loop while c
    oN do / oN while [c]               loop at least once
    oN repeat [n] / endrepeat          loop n times
    oN if / elseif [c] / else / endif
    oN break / continue                leave / restart the loop labelled N

A subroutine the file does not define is looked for, as LinuxCNC does, in a file of its name
(lower case, o<Probe> -> probe.ngc) holding `oN sub ... oN endsub`: in the program's folder, then
in the machine's subroutine folders (machine.gcode.subroutine_path, LinuxCNC's SUBROUTINE_PATH).
Its lines are appended to the program's, run only through calls; an error on one of them names
that file and its line (ErrorLog.place) and the call site, while the moves it makes carry the line
of the main program's call that ran them (what a display of the running line should show).

A runaway program is stopped after IngestOptions.max_executed_lines lines, with the error at
the line where the limit struck and the loop it was in. An error on a line run inside a
subroutine or a loop says so: the call site and the loop's pass.
"""
from __future__ import annotations

import math
import os
import re
from dataclasses import dataclass
from typing import Iterator

from motion_planner.ingest.errors import ErrorLog
from motion_planner.ingest.moves import MoveBatch
from motion_planner.ingest.ngc_expr import NgcValueError
from motion_planner.ingest.ngc_line import NgcLine, NgcLineError, OWord, parse_line
from motion_planner.ingest.ngc_params import MachineParameters, Parameters
from motion_planner.ingest.source import read_lines
from motion_planner.ingest.words import MAX_NUMBER, Word

O_LINE = re.compile(r"^[ \t]*(?:[nN][ \t]*[\d.]+[ \t]*)?[oO][ \t]*(\d+|<[^>]*>)[ \t]*([a-zA-Z]+)")
SPECIAL = re.compile(r"[#\[@^]|\([ \t]*(?:print|debug|msg)[ \t]*,", re.IGNORECASE)
MAX_CALL_DEPTH = 100
MAX_MESSAGES = 1000


def needs_program(lines) -> bool:
    """Does any line use parameters, expressions, polar words or O-words?"""
    return any(SPECIAL.search(line) or O_LINE.match(line) for line in lines)


def o_label(text: str) -> str:
    """o0100 -> '100', o<My Sub> -> '<mysub>' (LinuxCNC drops blanks and case)."""
    if text[0] == "<":
        return re.sub(r"[ \t]", "", text).lower()
    return str(int(text))


@dataclass
class Frame:
    label: str
    return_to: int
    called_from: str   # "line 12", or "probe.ngc:4" for a call in a subroutine file
    saved: list
    loop_depth: int
    autosave: tuple | None = None


@dataclass
class Loop:
    label: str
    kind: str          # while, do, repeat
    start: int         # index of its opening line
    passes: int = 1
    remaining: int = 0  # repeat


class NgcProgram:
    def __init__(self, interpreter, log: ErrorLog, lines: list[str], max_executed_lines: int,
                 folders: tuple[str, ...] = ()):
        self.interpreter, self.log, self.lines = interpreter, log, lines
        self.main_count = len(lines)   # the program's own lines; subroutine files' come after
        self.folders = folders         # where subroutine files are looked for, in order
        self.files: list[tuple[int, str]] = []   # (first index, path) of each subroutine file read
        self.searched: set[str] = set()
        self.params = Parameters(MachineParameters(interpreter))
        self.params.globals.update({"_value": 0.0, "_value_returned": 0.0})
        self.max_executed = max_executed_lines
        self.parsed: dict[int, NgcLine | None] = {}
        self.plain = [not SPECIAL.search(text) and not O_LINE.match(text) for text in lines]
        self.labels: dict[str, list[tuple[int, str]]] = {}
        self.subs: dict[str, tuple[int, int]] = {}
        self.frames: list[Frame] = []
        self.loops: list[Loop] = []
        self.messages: list[tuple[int, str, str]] = []   # (line, kind, text): (print,) (debug,) (msg,)
        self.executed = 0
        self._index_owords(0)

    # --- the file's O-word structure -------------------------------------------------------
    def _index_owords(self, first: int) -> None:
        open_subs: dict[str, int] = {}
        for index in range(first, len(self.lines)):
            match = O_LINE.match(self.lines[index])
            if match is None:
                continue
            label, keyword = o_label(match.group(1)), match.group(2).lower()
            self.labels.setdefault(label, []).append((index, keyword))
            if keyword == "sub":
                open_subs[label] = index
            elif keyword == "endsub" and label in open_subs:
                self.subs.setdefault(label, (open_subs.pop(label), index))

    def _next(self, label: str, keywords: tuple[str, ...], after: int) -> int | None:
        return next((index for index, keyword in self.labels.get(label, ())
                     if index > after and keyword in keywords), None)

    # --- driver ----------------------------------------------------------------------------
    def batches(self, strict: bool) -> Iterator[MoveBatch]:
        interpreter = self.interpreter
        self.log.context = self._context
        index = 0
        buffer, step = interpreter.buffer, self._step
        # a subroutine file's lines run only inside a call
        while 0 <= index < (len(self.lines) if self.frames else self.main_count) and not interpreter.ended:
            self.executed += 1
            self.log.place = self._place(index)
            if self.executed > self.max_executed:
                self._runaway(index)
                break
            interpreter.line_count = self._row_line(index)
            index = step(index)
            if buffer.full():
                yield from interpreter.ready(strict)
        self.log.context = self.log.place = None
        if not interpreter.ended:
            interpreter.line_count = self.main_count
        yield from interpreter.finish(strict)

    def _runaway(self, index: int) -> None:
        loop = f" in the loop o{self.loops[-1].label} {self.loops[-1].kind} at line " \
               f"{self.loops[-1].start + 1}" if self.loops else ""
        self.log.add(index + 1, 1, self.lines[index].strip()[:40],
                     f"more than {self.max_executed} lines executed{loop}: a runaway program? "
                     "(IngestOptions.max_executed_lines raises the limit)")

    def _context(self) -> str:
        """Innermost first: the loops' passes and the calls that led to the current line."""
        parts, frames = [], list(self.frames)
        for depth in range(len(self.loops) - 1, -1, -1):
            while frames and frames[-1].loop_depth > depth:
                frame = frames.pop()
                parts.append(f"in o{frame.label} called from {frame.called_from}")
            loop = self.loops[depth]
            parts.append(f"pass {loop.passes} of o{loop.label} {loop.kind} at {self._where(loop.start)}")
        parts += [f"in o{frame.label} called from {frame.called_from}" for frame in reversed(frames)]
        return f" ({'; '.join(parts)})" if parts else ""

    # --- where a line is -------------------------------------------------------------------
    def _place(self, index: int) -> tuple[str, int] | None:
        """(path, line) of a subroutine file's line; None for the program's own."""
        if index < self.main_count:
            return None
        first, path = next((first, path) for first, path in reversed(self.files) if first <= index)
        return path, index - first + 1

    def _where(self, index: int) -> str:
        place = self._place(index)
        return f"line {index + 1}" if place is None else f"{os.path.basename(place[0])}:{place[1]}"

    def _row_line(self, index: int) -> int:
        """The program line a line's moves carry: its own, or the main program's call that ran it."""
        return index + 1 if index < self.main_count else self.frames[0].return_to

    def _step(self, index: int) -> int:
        lineno = self._row_line(index)
        if self.plain[index]:
            self.interpreter.line(self.lines[index], lineno)
            self._autosave()
            return index + 1
        line = self._parse(index)
        if line is None:
            return index + 1
        if line.oword is not None:
            return self._control(line.oword, index)
        self._run(line, lineno)
        return index + 1

    def _parse(self, index: int) -> NgcLine | None:
        """The line's parts, parsed once; None (logged the first time) when it does not read."""
        if index not in self.parsed:
            text = self.lines[index].rstrip("\n")
            try:
                self.parsed[index] = parse_line(text)
            except NgcLineError as error:
                self.parsed[index] = None
                self.log.add(index + 1, error.column, error.word, str(error))
        return self.parsed[index]

    def _value(self, value, lineno: int, column: int, text: str) -> float | None:
        try:
            result = value(self.params)
        except NgcValueError as error:
            self.log.add(lineno, column, text, str(error))
            return None
        if not (math.isfinite(result) and abs(result) <= MAX_NUMBER):
            self.log.add(lineno, column, text, f"value out of range (|value| <= {MAX_NUMBER:g}): {result:g}")
            return None
        return result

    def _run(self, line: NgcLine, lineno: int) -> None:
        """Words evaluated with the old parameters, executed, then the settings made."""
        words = []
        for word in line.words:
            value = self._value(word.value, lineno, word.column, word.text)
            if value is None:
                return
            words.append(Word(word.letter, value, word.column, word.text))
        settings = []
        for reference, value, column, text in line.settings:
            resolved = self._reference(reference, lineno, column, text)
            number = self._value(value, lineno, column, text)
            if resolved is None or number is None:
                return
            settings.append((resolved, number, column, text))
        for kind, message, column in line.messages:
            if len(self.messages) < MAX_MESSAGES:
                self.messages.append((lineno, kind, self._substitute(message)))
        words = self._polar(words, lineno)
        if words is None:
            return
        if words:
            self.interpreter.run_words(words, lineno)
            self._autosave()
        for reference, number, column, text in settings:
            try:
                self.params.write(reference, number)
            except NgcValueError as error:
                self.log.add(lineno, column, text, str(error))

    def _reference(self, reference: tuple, lineno: int, column: int, text: str) -> tuple | None:
        kind, key = reference
        if kind == "named":
            return reference
        number = self._value(key, lineno, column, text)
        return None if number is None else ("number", number)

    def _substitute(self, message: str) -> str:
        def value(match):
            try:
                name = match.group(1)
                number = self.params.named(name.lower()) if name else self.params.read(float(match.group(2)))
            except NgcValueError:
                return match.group()
            return f"{number:.6f}"
        return re.sub(r"#(?:<([^>]*)>|(\d+))", value, message)

    def _polar(self, words: list[Word], lineno: int) -> list[Word] | None:
        """`@` radius and `^` angle (degrees) -> X and Y words, as LinuxCNC: about the program
        origin; a missing one keeps the current point's; under G91 both add to the current
        point's radius and angle."""
        polar = {w.letter: w for w in words if w.letter in "@^"}
        if not polar:
            return words
        first = min(polar.values(), key=lambda w: w.column)
        if any(w.letter in "XY" for w in words):
            self.log.add(lineno, first.column, first.text, "polar words (@ ^) and X/Y on one line")
            return None
        it = self.interpreter
        x, y = ((it.pos[axis] - it.offset[axis]) / it.unit for axis in (0, 1))
        radius, angle = math.hypot(x, y), math.degrees(math.atan2(y, x))
        absolute = it.absolute   # as this line's own G90/G91 leaves it
        for word in words:
            if word.letter == "G" and word.value in (90.0, 91.0):
                absolute = word.value == 90.0
        if not absolute and radius == 0.0:
            self.log.add(lineno, first.column, first.text, "an incremental polar move cannot start at the "
                                                           "XY origin (its angle is undefined)")
            return None
        given_radius = polar["@"].value if "@" in polar else None
        given_angle = polar["^"].value if "^" in polar else None
        if absolute:
            radius = radius if given_radius is None else given_radius
            angle = angle if given_angle is None else given_angle
        else:
            radius += given_radius or 0.0
            angle += given_angle or 0.0
        new_x, new_y = radius * math.cos(math.radians(angle)), radius * math.sin(math.radians(angle))
        if not absolute:
            new_x, new_y = new_x - x, new_y - y
        rest = [w for w in words if w.letter not in "@^"]
        return rest + [Word("X", new_x, first.column, first.text), Word("Y", new_y, first.column, first.text)]

    def _autosave(self) -> None:
        """M73 in a subroutine: its return restores the modal state as it was."""
        if self.interpreter.autosave is not None:
            if self.frames:
                self.frames[-1].autosave = self.interpreter.autosave
            self.interpreter.autosave = None

    # --- O-words ---------------------------------------------------------------------------
    def _error(self, index: int, oword: OWord, message: str) -> int:
        self.log.add(index + 1, oword.column, oword.text, message)
        return index + 1

    def _condition(self, oword: OWord, index: int) -> float | None:
        return self._value(oword.arguments[0], index + 1, oword.column, oword.text)

    def _control(self, oword: OWord, index: int) -> int:
        handler = getattr(self, "_o_" + oword.keyword)
        return handler(oword, index)

    def _o_sub(self, oword: OWord, index: int) -> int:
        """Met in the flow of the program: a definition, skipped."""
        span = self.subs.get(oword.label)
        if span is None or span[0] != index:
            end = self._next(oword.label, ("endsub",), index)
            if end is None:
                return self._error(index, oword, f"o{oword.label} sub without its o{oword.label} endsub")
            return end + 1
        return span[1] + 1

    def _o_endsub(self, oword: OWord, index: int) -> int:
        return self._o_return(oword, index)

    def _o_return(self, oword: OWord, index: int) -> int:
        if not self.frames:
            return self._error(index, oword, f"o{oword.label} {oword.keyword} outside a subroutine")
        frame = self.frames[-1]
        if oword.arguments:
            value = self._condition(oword, index)
            if value is None:
                value = 0.0
            self.params.globals["_value"] = value
            self.params.globals["_value_returned"] = 1.0
        self.frames.pop()
        self.params.leave(frame.saved)
        del self.loops[frame.loop_depth:]
        if frame.autosave is not None:
            self.interpreter.restore_modes(frame.autosave)
        return frame.return_to

    def _o_call(self, oword: OWord, index: int) -> int:
        span = self.subs.get(oword.label) or self._load(oword, index)
        if span is None:
            return index + 1
        if len(self.frames) >= MAX_CALL_DEPTH:
            return self._error(index, oword, f"calls nested deeper than {MAX_CALL_DEPTH} (runaway recursion?)")
        arguments = []
        for argument in oword.arguments:
            value = self._value(argument, index + 1, oword.column, oword.text)
            if value is None:
                return index + 1
            arguments.append(value)
        if len(arguments) > 30:
            return self._error(index, oword, f"{len(arguments)} arguments: a call takes at most 30")
        saved = self.params.enter(arguments)
        self.params.globals["_value_returned"] = 0.0
        self.frames.append(Frame(oword.label, index + 1, self._where(index), saved, len(self.loops)))
        return span[0] + 1

    def _load(self, oword: OWord, index: int) -> tuple[int, int] | None:
        """The subroutine from its own file, read once (LinuxCNC's find_ngc_file); None, logged,
        when no folder has it or the file does not define it."""
        name = oword.label.strip("<>") + ".ngc"
        path = next((os.path.join(folder, name) for folder in self.folders
                     if os.path.isfile(os.path.join(folder, name))), None)
        if path is None:
            where = ", ".join(self.folders) or "no folder"
            self._error(index, oword, f"subroutine o{oword.label} is not defined in this file, and no "
                                      f"file {name} is in {where} (machine.gcode.subroutine_path)")
            return None
        if path not in self.searched:
            self.searched.add(path)
            try:
                lines = list(read_lines(path))
            except OSError as error:
                self._error(index, oword, f"cannot read {path}: {error.strerror}")
                return None
            self.files.append((len(self.lines), path))
            first = len(self.lines)
            self.lines.extend(lines)
            self.plain.extend(not SPECIAL.search(text) and not O_LINE.match(text) for text in lines)
            self._index_owords(first)
        span = self.subs.get(oword.label)
        if span is None:
            self._error(index, oword, f"{path} does not define the subroutine "
                                      f"(o{oword.label} sub ... o{oword.label} endsub)")
        return span

    def _innermost(self, label: str) -> Loop | None:
        floor = self.frames[-1].loop_depth if self.frames else 0
        for depth in range(len(self.loops) - 1, floor - 1, -1):
            if self.loops[depth].label == label:
                del self.loops[depth + 1:]
                return self.loops[depth]
        return None

    def _o_do(self, oword: OWord, index: int) -> int:
        top = self.loops[-1] if self.loops else None
        if top is not None and top.start == index:
            top.passes += 1
        else:
            self.loops.append(Loop(oword.label, "do", index))
        return index + 1

    def _o_while(self, oword: OWord, index: int) -> int:
        top = self.loops[-1] if self.loops else None
        closing_do = top is not None and top.kind == "do" and top.label == oword.label
        value = self._condition(oword, index)
        if closing_do:
            if value:
                top.passes += 1
                return top.start + 1
            self.loops.pop()
            return index + 1
        end = self._next(oword.label, ("endwhile",), index)
        if end is None:
            return self._error(index, oword, f"o{oword.label} while without its o{oword.label} endwhile")
        here = top is not None and top.kind == "while" and top.start == index
        if value:
            if here:
                top.passes += 1
            else:
                self.loops.append(Loop(oword.label, "while", index))
            return index + 1
        if here:
            self.loops.pop()
        return end + 1

    def _o_endwhile(self, oword: OWord, index: int) -> int:
        top = self.loops[-1] if self.loops else None
        if top is None or top.kind != "while" or top.label != oword.label:
            return self._error(index, oword, f"o{oword.label} endwhile without its o{oword.label} while")
        return top.start

    def _o_repeat(self, oword: OWord, index: int) -> int:
        end = self._next(oword.label, ("endrepeat",), index)
        if end is None:
            return self._error(index, oword, f"o{oword.label} repeat without its o{oword.label} endrepeat")
        count = self._condition(oword, index)
        if count is None or count < 1:
            return end + 1
        self.loops.append(Loop(oword.label, "repeat", index, remaining=int(count)))
        return index + 1

    def _o_endrepeat(self, oword: OWord, index: int) -> int:
        top = self.loops[-1] if self.loops else None
        if top is None or top.kind != "repeat" or top.label != oword.label:
            return self._error(index, oword, f"o{oword.label} endrepeat without its o{oword.label} repeat")
        top.remaining -= 1
        if top.remaining > 0:
            top.passes += 1
            return top.start + 1
        self.loops.pop()
        return index + 1

    def _o_if(self, oword: OWord, index: int) -> int:
        while True:
            value = self._condition(oword, index)
            if value is None or value:
                return index + 1
            branch = self._next(oword.label, ("elseif", "else", "endif"), index)
            if branch is None:
                return self._error(index, oword, f"o{oword.label} if without its o{oword.label} endif")
            line = self._parse(branch)
            if line is None or line.oword is None or line.oword.keyword != "elseif":
                return branch + 1
            oword, index = line.oword, branch

    def _o_elseif(self, oword: OWord, index: int) -> int:
        """Reached from a branch that ran: the rest of the if is skipped."""
        return self._o_else(oword, index)

    def _o_else(self, oword: OWord, index: int) -> int:
        end = self._next(oword.label, ("endif",), index)
        if end is None:
            return self._error(index, oword, f"o{oword.label} {oword.keyword} without its o{oword.label} endif")
        return end + 1

    def _o_endif(self, oword: OWord, index: int) -> int:
        return index + 1

    def _o_break(self, oword: OWord, index: int) -> int:
        loop = self._innermost(oword.label)
        if loop is None:
            return self._error(index, oword, f"o{oword.label} break outside a loop labelled o{oword.label}")
        self.loops.pop()
        closing = {"while": "endwhile", "do": "while", "repeat": "endrepeat"}[loop.kind]
        end = self._next(oword.label, (closing,), index)
        return len(self.lines) if end is None else end + 1

    def _o_continue(self, oword: OWord, index: int) -> int:
        loop = self._innermost(oword.label)
        if loop is None:
            return self._error(index, oword, f"o{oword.label} continue outside a loop labelled o{oword.label}")
        if loop.kind == "while":
            return loop.start
        closing = "while" if loop.kind == "do" else "endrepeat"
        end = self._next(oword.label, (closing,), index)
        return len(self.lines) if end is None else end
