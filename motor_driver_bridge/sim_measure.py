"""MEASURE_RL of the simulated driver (docs/driver-protocol.md section 8.4), step by step.

The procedure is a generator of Steps (a d-axis voltage held for some position ticks); the
firmware applies each, runs the simulator and sends back the telemetry of those ticks, which
decides the next step. The d axis of a rotor at rest carries no torque, so this measures the
winding the way the firmware would with one phase powered; the simulated motor's two phases are
the same winding model, so each requested phase is one more run of the same measurement.

R: a voltage ramp at max_voltage_v per second until the current reaches target_current_a, held
50 ms, R = mean voltage / mean current. L: +-step_voltage_v alternating, one position period
each. The firmware's steps are one control period (Ts << L/R), where L = V Ts / |dI|; the
simulator's command resolution is one position period, comparable to L/R, so the exact
first-order step response is used instead: with the R just measured, each step gives
i' - s V/R = e (i - s V/R), e = exp(-R Ts / L), fitted by least squares over all steps.
"""
from __future__ import annotations

import math
from typing import Generator, NamedTuple

import numpy as np

from motor_driver_bridge.protocol import MeasureResult, MeasureRL, MeasureStatus, Phase

RAMP_TICKS = 10
HOLD_S = 0.05


class Step(NamedTuple):
    voltage_v: float
    ticks: int


class Measurement:
    """One MEASURE_RL request in progress; step is what to apply next (None when finished)."""

    def __init__(self, request: MeasureRL, seq: int, current_limit_a: float, period_s: float):
        self.seq = seq
        self.request = request
        self.result: MeasureResult | None = None
        self._measured = {}
        self._steps = self._procedure(current_limit_a, period_s)
        self.step: Step | None = next(self._steps)

    def take(self, rows: np.ndarray) -> None:
        """The telemetry records of the ticks the last step ran."""
        try:
            self.step = self._steps.send(rows)
        except StopIteration as finished:
            self.step = None
            self.result = finished.value

    def abort(self) -> MeasureResult:
        """HALT, DISABLE or a fault: the phases measured so far, status ABORTED."""
        self._steps.close()
        self.step = None
        self.result = self._outcome(MeasureStatus.ABORTED)
        return self.result

    def _procedure(self, limit_a: float, period_s: float) -> Generator[Step, np.ndarray, MeasureResult]:
        for phase in (Phase.A, Phase.B):
            if not self.request.phases & phase:
                continue
            outcome = yield from self._phase(limit_a, period_s)
            if isinstance(outcome, MeasureStatus):
                return self._outcome(outcome)
            self._measured[phase] = outcome
        return self._outcome(MeasureStatus.OK)

    def _phase(self, limit_a: float, period_s: float):
        request = self.request
        voltage, rows = 0.0, None
        ramp = request.max_voltage_v * RAMP_TICKS * period_s
        while rows is None or abs(rows["cur_d"][-1]) < request.target_current_a:
            if voltage >= request.max_voltage_v:
                return MeasureStatus.NO_CURRENT
            voltage = min(voltage + ramp, request.max_voltage_v)
            rows = yield Step(voltage, RAMP_TICKS)
            if over_limit(rows, limit_a):
                return MeasureStatus.OVER_CURRENT
        rows = yield Step(voltage, max(1, round(HOLD_S / period_s)))
        if over_limit(rows, limit_a):
            return MeasureStatus.OVER_CURRENT
        resistance = float(np.mean(rows["vcc_d"]) / np.mean(rows["cur_d"]))
        signs, currents = [], []
        for k in range(2 * request.step_cycles):
            sign = 1.0 if k % 2 == 0 else -1.0
            rows = yield Step(sign * request.step_voltage_v, 1)
            signs.append(sign)
            currents.append(float(rows["cur_d"][0]))
            if over_limit(rows, limit_a):
                return MeasureStatus.OVER_CURRENT
        rows = yield Step(0.0, 1)              # reads the current after the last step
        currents.append(float(rows["cur_d"][0]))
        inductance = inductance_from_steps(np.array(currents), np.array(signs),
                                           request.step_voltage_v, resistance, period_s)
        if not (math.isfinite(resistance) and resistance > 0 and math.isfinite(inductance) and inductance > 0):
            return MeasureStatus.OUT_OF_RANGE
        return resistance, inductance

    def _outcome(self, status: MeasureStatus) -> MeasureResult:
        a = self._measured.get(Phase.A, (0.0, 0.0))
        b = self._measured.get(Phase.B, (0.0, 0.0))
        phases = sum(int(p) for p in self._measured)
        return MeasureResult(status, phases, a[0], b[0], a[1], b[1])


def over_limit(rows: np.ndarray, limit_a: float) -> bool:
    return bool(np.any(np.hypot(rows["cur_d"], rows["cur_q"]) > limit_a))


def inductance_from_steps(currents: np.ndarray, signs: np.ndarray, step_v: float, resistance: float,
                          period_s: float) -> float:
    """L from the currents before and after each +-step_v step (first-order, exact); nan when
    the decay factor is not in (0, 1)."""
    target = signs * step_v / resistance
    before, after = currents[:-1] - target, currents[1:] - target
    decay = float(np.dot(before, after) / np.dot(before, before))
    if not 0.0 < decay < 1.0:
        return math.nan
    return -resistance * period_s / math.log(decay)
