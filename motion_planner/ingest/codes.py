"""The G- and M-codes the ingest knows, keyed by tenths (G90.1 -> 901, M204 -> 2040).

G-codes map to (modal group, value); a code in UNSUPPORTED_G (or, in RepRap files,
UNSUPPORTED_G_REPRAP) is refused with its reason, and any other unknown one goes to the
machine's unknown-code policy (gcode.py). M-codes not listed are skipped (they do not move the
machine) and counted.
"""
from __future__ import annotations

INCH_M = 0.0254
MM_M = 0.001

G_CODES = {
    0: ("motion", 0), 10: ("motion", 1), 20: ("motion", 2), 30: ("motion", 3), 800: ("motion", None),
    **{key * 10: ("motion", key) for key in (73, 81, 82, 83, 85, 89)},   # canned cycles (cycles.py)
    330: ("motion", 33), 331: ("motion", 331),                            # G33, G33.1 (spindle.py)
    50: ("motion", 5), 51: ("motion", 51),                                 # splines (splines.py)
    170: ("plane", 17), 180: ("plane", 18), 190: ("plane", 19),
    200: ("units", INCH_M), 210: ("units", MM_M),
    900: ("distance", True), 910: ("distance", False),
    901: ("arc_distance", True), 911: ("arc_distance", False),
    930: ("feed_mode", True), 940: ("feed_mode", False),
    400: ("cutter", None),   # cutter_comp.py: (side, D is the diameter)
    410: ("cutter", (1, False)), 420: ("cutter", (-1, False)),
    411: ("cutter", (1, True)), 421: ("cutter", (-1, True)),
    430: ("tool_length", None), 490: ("tool_length", None),
    **{key: ("coordinates", index) for index, key in enumerate((540, 550, 560, 570, 580, 590, 591, 592, 593))},
    610: ("path", None), 611: ("path", None), 640: ("path", None),
    960: ("spindle_mode", None), 970: ("spindle_mode", None),
    980: ("retract", 98), 990: ("retract", 99),
    40: ("non_modal", "dwell"), 920: ("non_modal", "offset"),
    921: ("non_modal", "clear_offset"), 922: ("non_modal", "clear_offset"),
    280: ("non_modal", "home"), 300: ("non_modal", "home"),
    281: ("non_modal", "store"), 301: ("non_modal", "store"),
    100: ("non_modal", "g10"), 110: ("non_modal", "unretract"),
    530: ("non_modal", "machine"),
    290: ("non_modal", "probe"),
}
# Accepted codes that change nothing here, counted in the check summary ("ignored"):
# tool length (no tool table: length 0), path blending (the planner's junction deviation
# blends).
IGNORED_GROUPS = ("tool_length", "path")
SKIPPED_GROUPS = ("spindle_mode",)

UNSUPPORTED_G = {
    52: "NURBS (G5.2) are unsupported",
    70: "lathe diameter mode (G7) is unsupported", 80: "lathe radius mode (G8) is unsupported",
    **{key: "probing (G38) is unsupported" for key in (382, 383, 384, 385)},
    740: "left-hand tapping (G74) is unsupported", 760: "lathe threading (G76) is unsupported",
    840: "tapping (G84) is unsupported", 841: "tapping (G84.1) is unsupported",
    860: "boring with spindle stop (G86) is unsupported", 870: "back boring (G87) is unsupported",
    880: "boring with manual retract (G88) is unsupported",
    700: "lathe finishing cycle (G70) is unsupported", 710: "lathe roughing cycle (G71) is unsupported",
    720: "lathe roughing cycle (G72) is unsupported",
    950: "feed per revolution (G95) is unsupported",
    431: "dynamic tool length offset (G43.1) is unsupported",
    432: "tool length offset from a table (G43.2) is unsupported",
    171: "the UV plane (G17.1) is unsupported", 181: "the WU plane (G18.1) is unsupported",
    191: "the VW plane (G19.1) is unsupported",
    923: "restoring G92 offsets (G92.3) is unsupported",
}
REPRAP_ONLY_G = {110}   # G11 (firmware unretract) is not LinuxCNC's
# RepRap firmware gives some codes other meanings than LinuxCNC's.
UNSUPPORTED_G_REPRAP = {
    300: "G30 (a single Z probe in RepRap firmware) ends at an unknown height: unsupported",
    301: "G30.1 is not a RepRap code", 281: "G28.1 is not a RepRap code",
    530: "G53 (machine coordinates) is unsupported in RepRap files",
    **{key: "work coordinate systems other than G54 are unsupported in RepRap files"
       for key in (550, 560, 570, 580, 590, 591, 592, 593)},
    **{key * 10: "canned cycles are unsupported in RepRap files" for key in (73, 81, 82, 83, 85, 89)},
    930: "inverse-time feed (G93) is unsupported in RepRap files",
    **{key: "cutter radius compensation is unsupported in RepRap files" for key in (410, 420, 411, 421)},
    330: "G33 (delta calibration in Marlin) probes: unsupported in RepRap files",
    331: "G33.1 is not a RepRap code",
    50: "splines (G5) are unsupported in RepRap files", 51: "splines (G5.1) are unsupported in RepRap files",
}
HOMING_REFUSED = {
    280: "G28 (home) is refused: the home position is not known here; homing='start' "
         "(check --homing start) takes it as a rapid to the machine's start position",
    290: "G29 (bed probing) is refused; homing='start' (check --homing start) skips it",
}

M_STOP = {4000}                  # M400: come to rest
M_FEED_OVERRIDE = 2200           # M220 S<percent> (Marlin, Klipper; RepRap files): the job's feed override
MAX_FEED_OVERRIDE_PERCENT = 200.0   # the planners' range, as ~/set_feed_override's
M_PAUSE = {0, 10, 6000, 6010}    # M0, M1, M600 (filament change), M601: pause points
M_MODAL_STATE = {700, 710, 720, 730}   # LinuxCNC M70-M73 (M73 is progress in RepRap files)
M_END = {20, 300}                # M2, M30
M_E_MODE = {820: True, 830: False}
M_LIMITS = {2010, 2030, 2040, 2050}   # M201/M203/M204/M205: ignored, the machine's own limits rule
# LinuxCNC-style M-codes that share a line with other words; every other M-code takes the
# rest of its line as its parameters (RepRap style: M104 S200, M117 text, M862.3 P "MINI").
M_SHARE_LINE = {0, 10, 20, 300, 600, 30, 40, 50, 60, 70, 80, 90, 480, 490, 820, 830, 4000}
M_SHARE_LINE_LINUXCNC = M_SHARE_LINE | M_MODAL_STATE | {610}   # M61 Q: the tool number
UNSUPPORTED_M = {
    600: "pallet change (M60) is unsupported",
    1250: "parking (M125) moves the head: unsupported",
    7010: "filament load (M701) moves the extruder: unsupported",
    7020: "filament unload (M702) moves the extruder: unsupported",
    4010: "probe deploy (M401) may move: unsupported", 4020: "probe stow (M402) may move: unsupported",
    980: "subprogram calls (M98) are unsupported", 990: "subprogram return (M99) is unsupported",
    240: "starting another file (M24) is unsupported", 320: "starting another file (M32) is unsupported",
    280: "writing to SD (M28): the lines after it would not run; unsupported",
    8080: "repeat markers (M808) are unsupported",
    **{key: "G-code macros (M810-M819) are unsupported" for key in range(8100, 8200, 10)},
    2900: "babystepping (M290) moves Z: unsupported",
    2060: "home offsets (M206) shift coordinates: unsupported",
    4280: "home offsets (M428) shift coordinates: unsupported",
}


def code_key(value: float) -> int | None:
    """G/M number -> tenths key; None for negative or finer-than-tenths numbers."""
    key = round(value * 10)
    if value < 0 or abs(value * 10 - key) > 1e-6:
        return None
    return key


def code_name(letter: str, key: int) -> str:
    whole, tenth = divmod(key, 10)
    return f"{letter}{whole}.{tenth}" if tenth else f"{letter}{whole}"


def m_owns_rest(flavor: str):
    """The tokenizer's test: does this M-code take the rest of its line as parameters?"""
    share = M_SHARE_LINE_LINUXCNC if flavor == "linuxcnc" else M_SHARE_LINE

    def owns_rest(value: float) -> bool:
        key = code_key(value)
        return key is not None and key not in share
    return owns_rest
# RepRap firmware gives some LinuxCNC M-codes a moving meaning.
UNSUPPORTED_M_REPRAP = {480: "probe repeatability test (M48) moves the machine: unsupported"}
