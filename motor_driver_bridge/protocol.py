"""Messages of the host/driver protocol: byte layouts, encoding and decoding.

docs/driver-protocol.md is the specification; every layout here is little-endian and packed.
A payload is a 6-byte header (type, flags, seq, ack) followed by the message body; framing.py
adds the CRC and the COBS framing. Nothing here touches a port or a clock.
"""
from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, field, fields
from enum import IntEnum, IntFlag
from typing import ClassVar, NamedTuple

import numpy as np

from machine_models.loop_tuning import current_loop_gains
from motor_driver_bridge import framing

PROTOCOL_MAJOR = 1
PROTOCOL_MINOR = 4              # 1.1: CONFIGURE's control_flags; 1.2: stops (sections 7.6, 8.5, 9.2);
                                # 1.3: TELEMETRY records end with cur_q_avg; 1.4: the fault line

HEADER = struct.Struct("<BBHH")  # type, flags, seq, ack
assert HEADER.size == framing.HEADER_SIZE


class MsgType(IntEnum):
    # host -> driver, every one sequenced and acknowledged
    GET_VERSION = 0x01
    CONFIGURE = 0x02
    ENABLE = 0x03
    DISABLE = 0x04
    SETPOINTS = 0x05
    CURRENT = 0x06
    SET_TELEMETRY = 0x07
    HALT = 0x08
    HEARTBEAT = 0x09
    MEASURE_RL = 0x0A
    CLEAR_FAULTS = 0x0B
    ESTOP = 0x0C            # protocol 1.2: hold where the rotor is at once, latch EMERGENCY_STOP
    # driver -> host, never acknowledged
    ACK = 0x81
    VERSION = 0x82
    TELEMETRY = 0x83
    STATUS = 0x84
    MEASURE_RESULT = 0x85


HOST_TO_DRIVER = frozenset(t for t in MsgType if t < 0x80)
DRIVER_TO_HOST = frozenset(t for t in MsgType if t >= 0x80)


class HeaderFlag(IntFlag):
    RETRANSMIT = 0x01   # host: this frame repeats an earlier one with the same seq


class Result(IntEnum):
    OK = 0
    DUPLICATE = 1        # already executed; nothing done again (a success)
    BAD_LENGTH = 16
    UNKNOWN_TYPE = 17
    BAD_VALUE = 18       # Ack.detail: byte offset of the offending field in the body
    WRONG_STATE = 19
    NOT_CONFIGURED = 20
    FAULT_ACTIVE = 21
    SETPOINT_GAP = 22    # block starts after Ack.next_sample; not stored
    BUFFER_FULL = 23
    LATE = 24            # the block's first new sample is already due
    BAD_TIMING = 25      # start time or interval disagrees with the stream
    BUSY = 26            # a measurement is running
    TOO_LATE_TO_REPLACE = 27   # 1.2: a REPLACE block starts at or before the sample executing now


SUCCESS = frozenset({Result.OK, Result.DUPLICATE})
RETRYABLE = frozenset({Result.SETPOINT_GAP, Result.BUFFER_FULL})


class State(IntEnum):
    DISABLED = 0    # bridges off
    IDLE = 1        # enabled, holding a position target
    STREAMING = 2   # following a setpoint stream
    CURRENT = 3     # direct current command
    STOPPING = 4    # HALT: decelerating to rest, then IDLE
    HOLDING = 5     # fault reaction: holding position, then DISABLED
    MEASURING = 6   # R/L self-measurement


class Fault(IntFlag):
    WATCHDOG_TIMEOUT = 1 << 0
    OVER_CURRENT = 1 << 1
    ENCODER_ERROR = 1 << 2
    UNDER_VOLTAGE = 1 << 3
    OVER_VOLTAGE = 1 << 4
    SETPOINT_GAP = 1 << 5
    CRC_BURST = 1 << 6
    NOT_CONFIGURED = 1 << 7
    EMERGENCY_STOP = 1 << 8    # protocol 1.2: ESTOP received; cleared only by CLEAR_FAULTS
    FAULT_LINE = 1 << 9        # protocol 1.4: another driver pulled the machine's fault line while this one moved


# Hardware faults disable the bridges at once; communication faults hold position first.
DISABLE_AT_ONCE = (Fault.OVER_CURRENT | Fault.ENCODER_ERROR | Fault.UNDER_VOLTAGE
                   | Fault.OVER_VOLTAGE)
HOLD_THEN_DISABLE = (Fault.WATCHDOG_TIMEOUT | Fault.SETPOINT_GAP | Fault.CRC_BURST
                     | Fault.EMERGENCY_STOP | Fault.FAULT_LINE)
# A driver wired to the fault line (ControlFlag.FAULT_LINE) pulls it while it has one of its own
# faults: every fault but the line's own, so the line never holds itself.
PULLS_FAULT_LINE = (DISABLE_AT_ONCE | HOLD_THEN_DISABLE) & ~Fault.FAULT_LINE


# CRC burst: this many rejected frames within one fixed window of driver time is a fault.
CRC_BURST_LIMIT = 16
CRC_BURST_WINDOW_US = 1_000_000
# The driver's duplicate window; the host never has a retransmittable frame older than this.
SEQ_WINDOW = 32


# The supply window a host configures around the nominal supply (CONFIGURE supply_min_v and
# supply_max_v): brown-out below half of it; a 24 V rail above 30 V is a fault.
SUPPLY_MIN_FRACTION = 0.5
SUPPLY_MAX_FRACTION = 1.25


class StatusReason(IntEnum):
    PERIODIC = 0
    STATE_CHANGE = 1
    FAULT = 2
    STREAM_END = 3


class LoopMode(IntEnum):
    POSITION = 0    # position PID -> current
    VELOCITY = 1    # velocity PI -> current


class Phase(IntFlag):
    A = 1
    B = 2


class MeasureStatus(IntEnum):
    OK = 0
    NO_CURRENT = 1      # max voltage reached before the target current: open phase?
    OVER_CURRENT = 2
    ABORTED = 3         # HALT, DISABLE or a fault during the measurement
    OUT_OF_RANGE = 4    # result implausible (negative or non-finite)


class ProtocolError(ValueError):
    """A payload that cannot be decoded; reason is one of framing.REJECT_REASONS."""

    def __init__(self, reason: str, text: str):
        super().__init__(f"{reason}: {text}")
        self.reason = reason


# ---- field declarations: the struct code of each field lives in its metadata ------------------

def u8(**options):
    return field(metadata={"fmt": "B"}, **options)


def u16():
    return field(metadata={"fmt": "H"})


def u32():
    return field(metadata={"fmt": "I"})


def u64():
    return field(metadata={"fmt": "Q"})


def f32():
    return field(metadata={"fmt": "f"})


def text(size):
    return field(metadata={"fmt": f"{size}s"})


REGISTRY: dict[int, type] = {}


class Message:
    """Base of all messages. Two messages are equal when they encode to the same body."""
    TYPE: ClassVar[MsgType]

    def __eq__(self, other):
        return type(self) is type(other) and self.body() == other.body()

    __hash__ = None

    def problem(self) -> str | None:
        """Name of the first field the driver rejects as BAD_VALUE; None when all are valid."""
        return None


class FixedMessage(Message):
    """A message whose body is one struct, built from the fields' metadata by @fixed."""
    LAYOUT: ClassVar[struct.Struct]

    def body(self) -> bytes:
        try:
            return self.LAYOUT.pack(*self._pack_values())
        except (struct.error, OverflowError) as error:
            raise ValueError(f"{type(self).__name__}: {error}") from error

    def _pack_values(self) -> list:
        return [getattr(self, f.name) for f in fields(self)]

    @classmethod
    def parse(cls, body: bytes) -> Message:
        check_length(cls, body, cls.LAYOUT.size)
        return cls(*cls.LAYOUT.unpack(body))

    @classmethod
    def offset_of(cls, name: str) -> int:
        """Byte offset of a field in the body (the detail of a BAD_VALUE nack)."""
        codes = []
        for f in fields(cls):
            if f.name == name:
                return struct.calcsize("<" + "".join(codes))
            codes.append(f.metadata["fmt"])
        raise KeyError(name)


def fixed(msg_type: MsgType, pad: int = 0):
    """Class decorator: frozen dataclass, struct layout from field metadata, registration."""
    def wrap(cls):
        cls = dataclass(frozen=True, eq=False)(cls)
        cls.TYPE = msg_type
        codes = "".join(f.metadata["fmt"] for f in fields(cls))
        cls.LAYOUT = struct.Struct("<" + codes + "x" * pad)
        REGISTRY[msg_type] = cls
        return cls
    return wrap


def register(cls):
    REGISTRY[cls.TYPE] = cls
    return cls


def check_length(cls, body: bytes, expected: int) -> None:
    if len(body) != expected:
        raise ProtocolError(framing.BAD_LENGTH,
                            f"{cls.__name__} body is {len(body)} bytes, expected {expected}")


def first_bad(checks: dict[str, bool]) -> str | None:
    """Name of the first field whose check failed, None when all passed."""
    return next((name for name, ok in checks.items() if not ok), None)


# ---- host -> driver ----------------------------------------------------------------------------

@fixed(MsgType.GET_VERSION)
class GetVersion(FixedMessage):
    """Starts a session: the driver resets its duplicate window, then replies ACK and VERSION."""


class ControlFlag(IntFlag):
    """Bits of CONFIGURE's control_flags (protocol 1.1; a 1.0 driver ignores the byte). 0 keeps
    the 1.0 behaviour."""
    NO_DECOUPLING = 0x01   # current PI without the d-q decoupling and back-EMF feedforward
    HOLD_ON_FAULT = 0x02   # 1.2: a holding fault holds until CLEAR_FAULTS or DISABLE (gravity axes)
    BRAKE = 0x04           # 1.2: the motor has a power-off brake: it holds the rotor while DISABLED
    FAULT_LINE = 0x08      # 1.4: wired to the machine's shared fault line (section 9.4)


@fixed(MsgType.CONFIGURE, pad=1)
class Configure(FixedMessage):
    resistance_ohm: float = f32()          # phase resistance
    inductance_h: float = f32()            # phase inductance
    current_bandwidth_hz: float = f32()    # current-loop bandwidth
    current_kp: float = f32()              # V/A; 0 with current_ki 0: derived from R, L, bandwidth
    current_ki: float = f32()              # V/(A s)
    position_kp: float = f32()             # A/rad
    position_ki: float = f32()             # A/(rad s)
    position_kd: float = f32()             # A/(rad/s)
    velocity_kp: float = f32()             # A/(rad/s)
    velocity_ki: float = f32()             # A/rad
    current_limit_a: float = f32()
    supply_nominal_v: float = f32()
    supply_min_v: float = f32()            # below: UNDER_VOLTAGE
    supply_max_v: float = f32()            # above: OVER_VOLTAGE
    halt_decel_rad_s2: float = f32()       # deceleration of HALT
    setpoint_interval_us: int = u32()      # every SETPOINTS block must use this interval
    telemetry_interval_us: int = u32()     # 0: telemetry off
    watchdog_timeout_ms: int = u16()       # no valid frame for this long while enabled: fault
    hold_time_ms: int = u16()              # fault reaction: hold this long, then disable
    loop_mode: int = u8()                  # LoopMode
    telemetry_batch: int = u8()            # samples per TELEMETRY frame, 1..MAX_TELEMETRY
    control_flags: int = u8(default=0)     # ControlFlag bits; the others reserved, 0

    @property
    def hold_on_fault(self) -> bool:
        """A holding fault never disables the driver by itself (protocol 1.2)."""
        return bool(self.control_flags & ControlFlag.HOLD_ON_FAULT)

    @property
    def has_brake(self) -> bool:
        """The driver engages its brake whenever it is DISABLED (protocol 1.2)."""
        return bool(self.control_flags & ControlFlag.BRAKE)

    @property
    def on_fault_line(self) -> bool:
        """The driver pulls the machine's fault line on its own faults and holds when another
        driver pulls it while this one moves (protocol 1.4)."""
        return bool(self.control_flags & ControlFlag.FAULT_LINE)

    @property
    def decoupling(self) -> bool:
        """The current PI feeds forward -w_e L i_q*, w_e L i_d* + ke w (the default)."""
        return not self.control_flags & ControlFlag.NO_DECOUPLING

    def problem(self) -> str | None:
        """Name of the first invalid field (the driver nacks BAD_VALUE), None when valid."""
        finite = {f.name: math.isfinite(getattr(self, f.name))
                  for f in fields(self) if f.metadata["fmt"] == "f"}
        return first_bad(finite) or first_bad({
            "resistance_ohm": self.resistance_ohm > 0,
            "inductance_h": self.inductance_h > 0,
            "current_bandwidth_hz": self.current_bandwidth_hz > 0,
            "current_limit_a": self.current_limit_a > 0,
            "supply_min_v": 0 <= self.supply_min_v < self.supply_max_v,
            "supply_nominal_v": self.supply_min_v <= self.supply_nominal_v <= self.supply_max_v,
            "halt_decel_rad_s2": self.halt_decel_rad_s2 > 0,
            "setpoint_interval_us": self.setpoint_interval_us > 0,
            "watchdog_timeout_ms": self.watchdog_timeout_ms > 0,
            "loop_mode": self.loop_mode in set(LoopMode),
            "telemetry_batch": 1 <= self.telemetry_batch <= MAX_TELEMETRY,
        })

    def current_gains(self) -> tuple[float, float]:
        """(kp, ki) the current PI uses: as sent, or derived when both are 0."""
        if self.current_kp == 0 and self.current_ki == 0:
            return current_loop_gains(self, self.current_bandwidth_hz)     # it has R and L
        return self.current_kp, self.current_ki


def configure_unsupported(config: Configure, protocol_minor: int) -> str | None:
    """Why a driver of protocol 1.protocol_minor would not do what config asks (it ignores the
    fields of later minor versions), None when it would."""
    if config.control_flags and protocol_minor < 1:
        return (f"CONFIGURE control_flags {config.control_flags:#04x} need protocol 1.1; "
                f"the driver speaks 1.{protocol_minor} and would ignore them")
    if config.control_flags & (ControlFlag.HOLD_ON_FAULT | ControlFlag.BRAKE) and protocol_minor < 2:
        return (f"CONFIGURE control_flags HOLD_ON_FAULT and BRAKE need protocol 1.2; the driver speaks "
                f"1.{protocol_minor} and would disable a gravity-loaded axis after its hold time")
    if config.control_flags & ControlFlag.FAULT_LINE and protocol_minor < 4:
        return (f"CONFIGURE control_flags FAULT_LINE needs protocol 1.4; the driver speaks 1.{protocol_minor} "
                f"and would neither pull the machine's fault line nor stop when another driver does")
    return None


@fixed(MsgType.ENABLE)
class Enable(FixedMessage):
    """DISABLED -> IDLE: bridges on, holding the present position."""


@fixed(MsgType.DISABLE)
class Disable(FixedMessage):
    """Any state -> DISABLED: bridges off, stream dropped. Faults stay latched."""


@fixed(MsgType.CURRENT)
class CurrentCommand(FixedMessage):
    """Characterisation: hold these current targets for duration_us, then 0 A (still CURRENT)."""
    iq_a: float = f32()
    id_a: float = f32()
    duration_us: int = u32()

    def problem(self) -> str | None:
        return first_bad({"iq_a": math.isfinite(self.iq_a), "id_a": math.isfinite(self.id_a),
                          "duration_us": self.duration_us > 0})


@fixed(MsgType.SET_TELEMETRY, pad=3)
class SetTelemetry(FixedMessage):
    interval_us: int = u32()    # 0: off
    batch: int = u8()           # samples per TELEMETRY frame, 1..MAX_TELEMETRY

    def problem(self) -> str | None:
        return first_bad({"batch": 1 <= self.batch <= MAX_TELEMETRY})


@fixed(MsgType.HALT)
class Halt(FixedMessage):
    """Controlled stop: drop the stream, decelerate at halt_decel_rad_s2, then IDLE."""


@fixed(MsgType.ESTOP)
class EmergencyStop(FixedMessage):
    """Protocol 1.2: drop the stream and hold the rotor where it is now with the full current
    (no ramp); latches EMERGENCY_STOP, so nothing moves again before CLEAR_FAULTS."""


@fixed(MsgType.HEARTBEAT)
class Heartbeat(FixedMessage):
    """Keeps the watchdog fed; its ACK gives the host liveness, latency and the driver clock."""


@fixed(MsgType.MEASURE_RL, pad=1)
class MeasureRL(FixedMessage):
    """From DISABLED: R from a voltage ramp up to target_current_a, L from +-step_voltage_v
    steps, phase by phase; then MEASURE_RESULT, back in DISABLED."""
    target_current_a: float = f32()
    max_voltage_v: float = f32()
    step_voltage_v: float = f32()
    step_cycles: int = u16()
    phases: int = u8()          # Phase bits

    def problem(self) -> str | None:
        return first_bad({
            "target_current_a": self.target_current_a > 0,
            "max_voltage_v": self.max_voltage_v > 0,
            "step_voltage_v": self.step_voltage_v > 0,
            "step_cycles": self.step_cycles > 0,
            "phases": 0 < self.phases <= int(Phase.A | Phase.B),
        })


@fixed(MsgType.CLEAR_FAULTS)
class ClearFaults(FixedMessage):
    """Clears the latched faults whose cause is gone; FAULT_ACTIVE if any cause persists."""


SETPOINT_HEAD = struct.Struct("<IQIBBxx")  # start_index, start_time_us, interval_us, count, flags
SETPOINT_DTYPE = np.dtype([("position", "<f8"), ("velocity", "<f4"), ("acceleration", "<f4")])
MAX_SETPOINTS = (framing.MAX_PAYLOAD - HEADER.size - SETPOINT_HEAD.size) // SETPOINT_DTYPE.itemsize
END_OF_STREAM = 0x01
REPLACE = 0x02          # 1.2: the block replaces every held sample from start_index on


@register
@dataclass(frozen=True, eq=False)
class SetpointBlock(Message):
    """Consecutive samples of one stream; sample k is due at start_time_us + k * interval_us.

    Positions are float64: unwrapped positions reach thousands of rad, where a float32 step
    (0.5 mrad at 4096 rad) is coarser than the 14-bit encoder (0.38 mrad).
    """
    TYPE: ClassVar[MsgType] = MsgType.SETPOINTS
    start_index: int            # stream sample index of the first sample
    start_time_us: int          # driver time when the first sample is due
    interval_us: int
    positions: np.ndarray       # rad, float64
    velocities: np.ndarray      # rad/s, float32
    accelerations: np.ndarray   # rad/s^2, float32
    end_of_stream: bool = False  # the last sample ends the stream; the driver holds it
    replace: bool = False        # protocol 1.2: drop the held samples from start_index, take these

    def __post_init__(self):
        columns = {"positions": np.float64, "velocities": np.float32, "accelerations": np.float32}
        for name, dtype in columns.items():
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=dtype).ravel())
        if not len(self.positions) == len(self.velocities) == len(self.accelerations):
            raise ValueError("positions, velocities and accelerations differ in length")
        if len(self.positions) > MAX_SETPOINTS:
            raise ValueError(f"{len(self.positions)} samples exceed {MAX_SETPOINTS} per block")

    @property
    def count(self) -> int:
        return len(self.positions)

    @property
    def end_index(self) -> int:
        """One past the last sample's index."""
        return self.start_index + self.count

    def time_of(self, index: int) -> int:
        """Driver time (us) when the sample with this stream index is due."""
        return self.start_time_us + (index - self.start_index) * self.interval_us

    def body(self) -> bytes:
        records = np.empty(self.count, SETPOINT_DTYPE)
        records["position"] = self.positions
        records["velocity"] = self.velocities
        records["acceleration"] = self.accelerations
        flags = (END_OF_STREAM if self.end_of_stream else 0) | (REPLACE if self.replace else 0)
        try:
            head = SETPOINT_HEAD.pack(self.start_index, self.start_time_us, self.interval_us,
                                      self.count, flags)
        except struct.error as error:
            raise ValueError(f"SetpointBlock: {error}") from error
        return head + records.tobytes()

    @classmethod
    def parse(cls, body: bytes) -> SetpointBlock:
        if len(body) < SETPOINT_HEAD.size:
            check_length(cls, body, SETPOINT_HEAD.size)
        start, time_us, interval, count, flags = SETPOINT_HEAD.unpack_from(body)
        check_length(cls, body, SETPOINT_HEAD.size + count * SETPOINT_DTYPE.itemsize)
        records = np.frombuffer(body, SETPOINT_DTYPE, count, SETPOINT_HEAD.size)
        return cls(start, time_us, interval, records["position"].copy(),
                   records["velocity"].copy(), records["acceleration"].copy(),
                   bool(flags & END_OF_STREAM), bool(flags & REPLACE))

    @classmethod
    def offset_of(cls, name: str) -> int:
        """Byte offset of a field in the body (the detail of a BAD_VALUE nack)."""
        offsets = {"start_index": 0, "start_time_us": 4, "interval_us": 12, "count": 16}
        return offsets.get(name, SETPOINT_HEAD.size)

    def problem(self) -> str | None:
        return first_bad({
            "count": self.count > 0,
            "interval_us": self.interval_us > 0,
            "positions": bool(np.isfinite(self.positions).all()),
            "velocities": bool(np.isfinite(self.velocities).all()),
            "accelerations": bool(np.isfinite(self.accelerations).all()),
        })


# ---- driver -> host ----------------------------------------------------------------------------

@fixed(MsgType.ACK)
class Ack(FixedMessage):
    """Answer to every host frame that passed the CRC; the header's ack field is its seq."""
    result: int = u8()          # Result
    state: int = u8()           # State
    faults: int = u16()         # Fault bits latched now
    next_sample: int = u32()    # first stream index not held: all below it are held or done
    buffer_fill: int = u16()    # samples held, not yet executed
    detail: int = u16()         # BAD_VALUE: field offset; otherwise 0
    driver_time_us: int = u64()  # driver clock when the command was handled


@fixed(MsgType.VERSION)
class Version(FixedMessage):
    protocol_major: int = u8()
    protocol_minor: int = u8()
    firmware_major: int = u8()
    firmware_minor: int = u8()
    firmware_patch: int = u16()
    setpoint_capacity: int = u16()  # samples the setpoint buffer holds
    max_frame: int = u16()          # largest decoded frame (header + body + CRC) it accepts
    encoder_counts: int = u16()     # counts per revolution (16384 for 14 bit)
    control_rate_hz: int = u32()    # current-loop rate
    serial_number: int = u32()
    board: str = text(12)           # ASCII, NUL padded

    def _pack_values(self) -> list:
        values = super()._pack_values()
        values[-1] = self.board.encode("ascii", "replace")
        return values

    @classmethod
    def parse(cls, body: bytes) -> Version:
        check_length(cls, body, cls.LAYOUT.size)
        *numbers, board = cls.LAYOUT.unpack(body)
        return cls(*numbers, board.rstrip(b"\x00").decode("ascii", "replace"))


TELEMETRY_HEAD = struct.Struct("<IB3x")  # first_sample, count
ENCODER_COUNTS = 1 << 14   # encoder_raw counts per revolution: the field is a 14-bit reading (VERSION says so too)
# One bundle of seed table 5.2, the same names as motion_control_msgs/MotorState.
TELEMETRY_DTYPE = np.dtype([
    ("timestamp_us", "<u8"),     # driver time of the sample
    ("encoder_raw", "<u2"),      # 14-bit reading, bits 14-15 zero
    ("maxl_position", "<f8"),    # rad
    ("maxl_velocity", "<f4"),    # rad/s
    ("maxl_accel", "<f4"),       # rad/s^2
    ("maxl_jerk", "<f4"),        # rad/s^3
    ("obsv_position", "<f8"),    # rad, unwrapped
    ("obsv_velocity", "<f4"),    # rad/s
    ("obsv_accel", "<f4"),       # rad/s^2
    ("vcc_rails", "<f4"),        # V
    ("vcc_d", "<f4"),            # V
    ("vcc_q", "<f4"),            # V
    ("cur_cmd", "<f4"),          # A
    ("cur_d", "<f4"),            # A
    ("cur_q", "<f4"),            # A
    ("cur_q_avg", "<f4"),        # A, mean of the current loop's q readings over the position tick
])                               # that starts at the sample (1.3): the current that made its torque
# A 1.2 driver's records lack cur_q_avg; Telemetry.parse reads them with it NaN.
TELEMETRY_1_2_DTYPE = np.dtype(TELEMETRY_DTYPE.descr[:-1])
MAX_TELEMETRY = ((framing.MAX_PAYLOAD - HEADER.size - TELEMETRY_HEAD.size)
                 // TELEMETRY_DTYPE.itemsize)


@register
@dataclass(frozen=True, eq=False)
class Telemetry(Message):
    """A batch of consecutive telemetry samples, oldest first."""
    TYPE: ClassVar[MsgType] = MsgType.TELEMETRY
    first_sample: int           # driver's telemetry sample counter of samples[0]
    samples: np.ndarray         # TELEMETRY_DTYPE records

    def __post_init__(self):
        samples = np.asarray(self.samples)
        if samples.dtype != TELEMETRY_DTYPE:
            raise ValueError("samples must be TELEMETRY_DTYPE records")
        if len(samples) > MAX_TELEMETRY:
            raise ValueError(f"{len(samples)} samples exceed {MAX_TELEMETRY} per batch")
        object.__setattr__(self, "samples", samples.ravel())

    @property
    def count(self) -> int:
        return len(self.samples)

    def body(self) -> bytes:
        try:
            head = TELEMETRY_HEAD.pack(self.first_sample, self.count)
        except struct.error as error:
            raise ValueError(f"Telemetry: {error}") from error
        return head + self.samples.tobytes()

    @classmethod
    def parse(cls, body: bytes) -> Telemetry:
        if len(body) < TELEMETRY_HEAD.size:
            check_length(cls, body, TELEMETRY_HEAD.size)
        first, count = TELEMETRY_HEAD.unpack_from(body)
        if len(body) == TELEMETRY_HEAD.size + count * TELEMETRY_1_2_DTYPE.itemsize and count:
            old = np.frombuffer(body, TELEMETRY_1_2_DTYPE, count, TELEMETRY_HEAD.size)
            samples = np.zeros(count, dtype=TELEMETRY_DTYPE)
            for name in TELEMETRY_1_2_DTYPE.names:
                samples[name] = old[name]
            samples["cur_q_avg"] = np.nan
            return cls(first, samples)
        check_length(cls, body, TELEMETRY_HEAD.size + count * TELEMETRY_DTYPE.itemsize)
        return cls(first, np.frombuffer(body, TELEMETRY_DTYPE, count, TELEMETRY_HEAD.size).copy())


@fixed(MsgType.STATUS)
class Status(FixedMessage):
    """Sent by the driver on every state change, new fault and stream end."""
    driver_time_us: int = u64()
    state: int = u8()           # State
    reason: int = u8()          # StatusReason
    faults: int = u16()         # Fault bits
    next_sample: int = u32()
    buffer_fill: int = u16()
    bad_frames: int = u16()     # frames the driver rejected since boot, wrapping
    vcc_rails_v: float = f32()


@fixed(MsgType.MEASURE_RESULT)
class MeasureResult(FixedMessage):
    """Outcome of MEASURE_RL; the header's ack field is the request's seq."""
    status: int = u8()          # MeasureStatus
    phases: int = u8()          # Phase bits measured
    resistance_a_ohm: float = f32()
    resistance_b_ohm: float = f32()
    inductance_a_h: float = f32()
    inductance_b_h: float = f32()


# ---- payloads ----------------------------------------------------------------------------------

class Frame(NamedTuple):
    """A decoded payload. message is None when the type or length was bad (see problem)."""
    msg_type: int
    flags: int
    seq: int
    ack: int
    message: Message | None
    problem: str | None = None


def pack(message: Message, seq: int, ack: int = 0, flags: int = 0) -> bytes:
    """Header + body of one message (framing.encode_frame adds CRC and COBS)."""
    payload = HEADER.pack(message.TYPE, flags, seq & 0xFFFF, ack & 0xFFFF) + message.body()
    if len(payload) > framing.MAX_PAYLOAD:
        raise ValueError(f"{type(message).__name__} payload exceeds {framing.MAX_PAYLOAD} bytes")
    return payload


def to_wire(message: Message, seq: int, ack: int = 0, flags: int = 0) -> bytes:
    """The bytes to write to the port for one message."""
    return framing.encode_frame(pack(message, seq, ack, flags))


def unpack(payload: bytes, accept=frozenset(MsgType)) -> Frame:
    """Decode a CRC-checked payload; raises ProtocolError (unknown type, bad length)."""
    msg_type, flags, seq, ack = HEADER.unpack_from(payload)
    if msg_type not in accept:
        raise ProtocolError(framing.UNKNOWN_TYPE, f"type 0x{msg_type:02x}")
    message = REGISTRY[msg_type].parse(bytes(payload[HEADER.size:]))
    return Frame(msg_type, flags, seq, ack, message)


class MessageDecoder:
    """Bytes in any chunks -> Frames; every bad frame counted in errors by reason.

    accept is the set of types this end may receive (HOST_TO_DRIVER on the driver,
    DRIVER_TO_HOST on the host), so an echoed frame counts as an unknown type.
    Frames with a good CRC but a bad type or length are returned with message None, so that
    the driver can nack them; the host ignores them.
    """

    def __init__(self, accept=DRIVER_TO_HOST):
        self.accept = frozenset(accept)
        self.errors = Counter()
        self.frames = framing.FrameDecoder(self.errors)

    @property
    def rejected(self) -> int:
        return sum(self.errors.values())

    def feed(self, data: bytes) -> list[Frame]:
        decoded = []
        for payload in self.frames.feed(data):
            try:
                decoded.append(unpack(payload, self.accept))
            except ProtocolError as error:
                self.errors[error.reason] += 1
                msg_type, flags, seq, ack = HEADER.unpack_from(payload)
                decoded.append(Frame(msg_type, flags, seq, ack, None, error.reason))
        return decoded

