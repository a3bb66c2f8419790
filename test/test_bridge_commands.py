"""The bridge's characterisation commands on the simulated machine (the rig: bridge_rig.py): direct
current and the driver's R/L self-measurement, and the way back to position control after both."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bridge_rig import MACHINE, WAIT_S, line, machine, move  # noqa: F401 (fixtures)
from motor_driver_bridge.bridge import CHARACTERISING, READY, BridgeSettings, DriverBridge
from motor_driver_bridge.driver_config import DriverTuning, configure_for
from motor_driver_bridge.link import LinkError
from motor_driver_bridge.protocol import MeasureStatus, Phase, Result, State


def test_the_measurement_finds_the_simulated_winding_and_the_bridge_sets_up_again(machine, line):
    proxy, connect = line
    driver = connect()
    result = driver.bridge.measure_rl(1.0, 6.0)
    driver.poll_until(result.done, "the measurement")
    measured = result.result()
    assert measured.status == MeasureStatus.OK and measured.phases == Phase.A | Phase.B
    true = MACHINE.true_motors
    for resistance in (measured.resistance_a_ohm, measured.resistance_b_ohm):
        assert resistance == pytest.approx(float(true.resistance_ohm[0]), rel=0.02)   # the true R, not the nominal
    for inductance in (measured.inductance_a_h, measured.inductance_b_h):
        assert inductance == pytest.approx(float(true.inductance_h[0]), rel=0.05)
    driver.poll_until(lambda: driver.bridge.state == READY, "position control again")
    with machine.lock:
        assert machine.driver("a").state == State.IDLE


def test_direct_current_turns_the_motor_then_it_is_disabled_and_set_up_again(machine, line):
    proxy, connect = line
    driver = connect()
    ack = driver.bridge.command_current(0.4, 0.3).result(WAIT_S)
    assert ack.result == Result.OK and ack.state == State.CURRENT
    assert driver.bridge.state == CHARACTERISING
    driver.poll_until(lambda: driver.bridge.state == READY, "position control again")
    samples = driver.samples()
    commanded = samples[samples["cur_cmd"] == np.float32(0.4)]
    assert len(commanded) == pytest.approx(300, abs=1)        # 1 kHz samples of the 0.3 s command
    # the current follows until the back-EMF of the light, fast CoreXY diagonal eats the supply
    assert np.allclose(commanded["cur_q"][10:20], 0.4, atol=0.05)
    assert np.max(commanded["obsv_velocity"]) > 50.0
    states = [s.state for s in driver.bridge.statuses]
    assert states.index(State.CURRENT) < states.index(State.DISABLED) < len(states) - 1   # then enabled again
    assert driver.faults() == []


def test_characterisation_is_refused_while_a_job_streams(machine, line):
    proxy, connect = line
    driver = connect()
    columns = move(seconds=0.5)
    refused = []

    def try_current(k):
        if k == 3:
            with pytest.raises(LinkError, match="no job streaming"):
                driver.bridge.command_current(0.4, 0.1)
            refused.append(k)

    driver.stream(columns, during=try_current)
    assert refused == [3]
    driver.poll_until(lambda: driver.bridge.stream is None, "the end of the stream")
    assert driver.faults() == []


def test_the_bridge_configures_the_decoupling_its_tuning_asks_for(machine, line):
    _, connect = line
    index = machine.sim.driver_index("a")
    connect(configure_for(MACHINE, "a", DriverTuning(decoupling=False)))
    assert machine.sim.settings[index].decoupling is False


def test_a_1_0_driver_is_not_configured_with_control_flags_it_would_ignore():
    from machine_models.config import machine_from_parameters
    unwired = machine_from_parameters({**MACHINE.parameters, "machine.fault_line": []})
    sent = []
    link = SimpleNamespace(version=SimpleNamespace(protocol_minor=0), configure=sent.append)
    bridge = DriverBridge(BridgeSettings("a"), configure_for(unwired, "a", DriverTuning(decoupling=False)), lambda: None)
    bridge.link = link
    with pytest.raises(LinkError, match="need protocol 1.1"):
        bridge._send_configure()
    assert sent == []
    bridge.configure = configure_for(unwired, "a")          # flags 0: what a 1.0 driver does anyway
    bridge._send_configure()
    link.version.protocol_minor = 1
    bridge.configure = configure_for(unwired, "a", DriverTuning(decoupling=False))
    bridge._send_configure()
    assert [c.control_flags for c in sent] == [0, 1]
    link.version.protocol_minor = 3                          # the machine's fault line needs 1.4
    bridge.configure = configure_for(MACHINE, "a")
    with pytest.raises(LinkError, match="FAULT_LINE needs protocol 1.4"):
        bridge._send_configure()
