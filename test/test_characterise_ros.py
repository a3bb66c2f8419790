"""`motion-control characterise chirp` end to end over ROS: sim_machine and the driver bridges of
a and b as node processes, the runner as a process of its own that streams the chirp on
/planner/setpoints, records the bridges' MotorState and fits the recording.

The chirp is short (3 s) to keep the real-time run light; it is fitted with the simulator's
true motor (a results file like a motor test's), so that what is checked is the chain from
ROS to fit: the friction found through the bridges must be the true one, as on the in-process
simulator (where the same chirp fits within a few percent), and not the nominal one.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from machine_models.config import load_machine
from model_fitting.fit_recording import read_recording
from model_fitting.recording_io import SETPOINTS_TOPIC
from recording.reader import BagReader
from ros_helpers import GRAPH_WATCHDOG, fresh_domain_id, run_module, start_node, stop_process

SIM = "motor_driver_bridge.sim_machine_node"
BRIDGE = "motor_driver_bridge.driver_bridge_node"
RUNNER = "model_fitting.characterise"
MACHINE = load_machine("corexy_printer")
RUN_TIMEOUT_S = 300.0   # bounds a hang only: start-up, bridges connecting, a 5 s real-time chirp


def true_motor_results(path) -> str:
    """A motor-test results file holding the simulator's true motor a."""
    motors = MACHINE.true_motors
    fitted = {key: float(getattr(motors, key)[0]) for key in
              ("kt_nm_per_a", "kd_nm_s_per_rad", "coulomb_friction_nm", "ke_v_s_per_rad")}
    path.write_text(json.dumps({"kind": "motor", "motor": "a", "fitted": fitted}))
    return str(path)


@pytest.fixture(scope="module")
def chirp_run(tmp_path_factory):
    base = tmp_path_factory.mktemp("characterise_ros")
    domain = fresh_domain_id()
    port_dir = str(base / "sim")
    # only a and b have bridges: the machine starts once those two are enabled
    processes = [start_node(SIM, {"port_dir": port_dir, "start_when_enabled": "a,b"}, domain, base / "sim.log")]
    processes += [start_node(BRIDGE, {"motor": motor, "mode": "sim", "sim_port_dir": port_dir, **GRAPH_WATCHDOG},
                             domain, base / f"{motor}.log") for motor in ("a", "b")]
    try:
        done = run_module(RUNNER, ["chirp", "--axis", "x", "--amplitude", "0.01", "--start-hz", "1", "--end-hz", "6",
                                   "--duration", "3", "--sim-truth", "--motor-fit",
                                   f"{true_motor_results(base / 'motor.json')}:a,b", "--out", str(base / "chirp")],
                          domain, timeout_s=RUN_TIMEOUT_S)
    finally:
        codes = [stop_process(process) for process in reversed(processes)]
    return base, done, codes


def test_the_runner_streams_records_and_fits_the_chirp(chirp_run):
    base, done, codes = chirp_run
    assert done.returncode == 0, done.stdout + done.stderr
    assert codes == [0, 0, 0]
    results = json.loads((base / "chirp" / "results.json").read_text())
    true_axes = MACHINE.true_axes
    assert results["fitted"]["coulomb_friction_n"] == pytest.approx(true_axes.coulomb_friction_n[0], rel=0.10)
    assert results["fitted"]["viscous_friction_n_s_per_m"] == pytest.approx(true_axes.viscous_friction_n_s_per_m[0],
                                                                            rel=0.20)
    assert results["fitted"]["coulomb_friction_n"] > 1.15 * results["nominal"]["coulomb_friction_n"]
    assert results["errors"]["rms_current_residual_a"] < results["errors"]["rms_current_residual_start_a"]
    assert (base / "chirp" / "fit.png").read_bytes()[:4] == b"\x89PNG"


def test_the_recording_holds_the_stream_and_both_motors_from_rest_to_rest(chirp_run):
    base, done, _ = chirp_run
    assert done.returncode == 0, done.stdout + done.stderr
    with BagReader(base / "chirp" / "bag") as reader:
        chunks = [message.message for message in reader.messages([SETPOINTS_TOPIC])]
    assert [chunk.sequence for chunk in chunks] == list(range(len(chunks))) and chunks[-1].end_of_job
    recording = read_recording(base / "chirp" / "bag")
    assert recording.record["kind"] == "chirp" and recording.record["parameters"]["axis"] == "x"
    for motor in ("a", "b"):
        series = recording.series[motor]
        assert np.ptp(series.obsv_position[:50]) < 5e-3 and np.ptp(series.obsv_position[-50:]) < 5e-3
        assert np.ptp(series.maxl_position) > 1.0
