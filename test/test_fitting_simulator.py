"""The characterisation chain on the in-process simulated machine, through the CLI
(`characterise ... --simulate`): R/L, then the flywheel motor test using that R, then a chirp on
x using the fitted motor. A 2e-5 kg m^2 flywheel (4 rotors) keeps the program short (13 s simulated). The simulator's true
machine differs from the nominal one (kt 8% low,
friction 30% high, R 5% high): each fit must find the truth, not the nominal.

Tolerances, and why:
- R 1%, L 2%: the record is the driver's own ramp and steps; only 5 mA of sensor noise on
  1 kHz samples limits the fit (synthetic records recover R to 0.1%).
- kt 3.5%: the fit recovers kt to 1% on synthetic data, but the simulated winding itself makes
  less torque per sampled amp at speed (the PWM holds its voltage in the stator while the rotor
  turns, so the tick's mean q current is below the sampled one): even the simulator's true
  current and angle give kt 2% low on a run-up at 0.4 A.
- kd, Coulomb 15%: both are tiny (kd w is 8 mN m at 150 rad/s) and take kt's error with them
  through the terminal speeds (kt I = Fc + kd w).
- ke 2% below 30% of the no-load speed, where the commutation lag is small; over all speeds the
  fitted ke is the seed's effective one, lag included, within 8% of the winding's.
- axis friction 10%: the chirp fit is within 2% given the true kt; it scales with kt's error.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from machine_models import kinematics
from machine_models.config import load_machine
from model_fitting import characterise
from model_fitting.fit_recording import read_recording

PRINTER = load_machine("corexy_printer")
TRUE = {"R": PRINTER.true_motors.resistance_ohm[0], "L": PRINTER.true_motors.inductance_h[0],
        "kt": PRINTER.true_motors.kt_nm_per_a[0], "kd": PRINTER.true_motors.kd_nm_s_per_rad[0],
        "coulomb": PRINTER.true_motors.coulomb_friction_nm[0], "ke": PRINTER.true_motors.ke_v_s_per_rad[0]}


def run(arguments) -> dict:
    assert characterise.main(arguments) == 0
    out = arguments[arguments.index("--out") + 1]
    with open(f"{out}/results.json", encoding="utf-8") as stream:
        return json.load(stream)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("characterise")
    rl = run(["rl", "--simulate", "--motor", "a", "--out", str(base / "rl")])
    motor = run(["motor", "--simulate", "--motor", "a", "--flywheel-inertia", "2e-5",
                 "--rl-fit", str(base / "rl" / "results.json"), "--out", str(base / "motor")])
    chirp = run(["chirp", "--simulate", "--axis", "x", "--amplitude", "0.01", "--start-hz", "1", "--end-hz", "8",
                 "--duration", "6", "--motor-fit", f"{base / 'motor' / 'results.json'}:a,b",
                 "--out", str(base / "chirp")])
    return {"base": base, "rl": rl, "motor": motor, "chirp": chirp}


def relative(value, reference) -> float:
    return abs(value / reference - 1.0)


def test_rl_fit_finds_the_warm_winding_and_agrees_with_the_driver(runs):
    rl = runs["rl"]
    assert relative(rl["fitted"]["resistance_ohm"], TRUE["R"]) < 0.01
    assert relative(rl["fitted"]["resistance_ohm"], rl["nominal"]["resistance_ohm"]) > 0.03
    assert relative(rl["fitted"]["inductance_h"], TRUE["L"]) < 0.02
    assert abs(rl["host_vs_driver"]["resistance_relative"]) < 0.01
    assert abs(rl["host_vs_driver"]["inductance_relative"]) < 0.02
    assert rl["errors"]["rms_current_residual_a"] < 0.02


def test_motor_fit_finds_the_weak_motor_not_its_datasheet(runs):
    motor = runs["motor"]
    fitted = motor["fitted"]
    assert relative(fitted["kt_nm_per_a"], TRUE["kt"]) < 0.035
    assert relative(fitted["kt_nm_per_a"], motor["nominal"]["kt_nm_per_a"]) > 0.05
    assert relative(fitted["kd_nm_s_per_rad"], TRUE["kd"]) < 0.15
    assert relative(fitted["coulomb_friction_nm"], TRUE["coulomb"]) < 0.15
    assert relative(fitted["ke_low_speed_v_s_per_rad"], TRUE["ke"]) < 0.02
    assert relative(fitted["ke_v_s_per_rad"], TRUE["ke"]) < 0.08
    assert motor["used"]["resistance_from"] == "R/L fit"
    assert motor["errors"]["kt_kd_rms_current_residual_a"] < 0.02


def test_chirp_fit_finds_the_stiffer_axis_with_the_fitted_motor(runs):
    chirp = runs["chirp"]
    true_coulomb, true_viscous = PRINTER.true_axes.coulomb_friction_n[0], PRINTER.true_axes.viscous_friction_n_s_per_m[0]
    assert relative(chirp["fitted"]["coulomb_friction_n"], true_coulomb) < 0.10
    assert relative(chirp["fitted"]["viscous_friction_n_s_per_m"], true_viscous) < 0.10
    assert chirp["fitted"]["coulomb_friction_n"] > 1.15 * chirp["nominal"]["coulomb_friction_n"]
    assert chirp["motors_fitted"] == ["a", "b"] and chirp["motor_fits_used"] == ["a", "b"]
    assert chirp["errors"]["rms_current_residual_a"] < chirp["errors"]["rms_current_residual_start_a"]


def test_chirp_recording_starts_and_ends_at_rest_inside_the_workspace(runs):
    recording = read_recording(runs["base"] / "chirp" / "bag")
    positions = np.stack([recording.series[name].obsv_position for name in ("a", "b")], axis=1)
    full = np.zeros((len(positions), 4))
    full[:, :2] = positions
    axes = np.asarray(kinematics.forward_kinematics(PRINTER.kinematic_params, full))
    tolerance = 1e-3   # 1 mm: tracking error and encoder resolution
    assert np.all(axes[:, :2] >= PRINTER.workspace_min_m[:2] - tolerance)
    assert np.all(axes[:, :2] <= PRINTER.workspace_max_m[:2] + tolerance)
    for name in ("a", "b"):
        position = recording.series[name].obsv_position
        # still over the first and last 50 ms: within 5 mrad, 25 um of belt
        assert np.ptp(position[:50]) < 5e-3 and np.ptp(position[-50:]) < 5e-3
        assert np.ptp(position) > 1.0
    assert recording.stream is not None and recording.stream[2] == list(PRINTER.actuator_names)


def test_every_run_leaves_its_recording_results_and_figure(runs):
    for kind in ("rl", "motor", "chirp"):
        folder = runs["base"] / kind
        assert (folder / "bag" / "metadata.yaml").is_file()
        assert (folder / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert runs[kind]["kind"] == kind and "true" in runs[kind]


def test_refused_parameters_exit_2_and_say_why(tmp_path, capsys):
    code = characterise.main(["chirp", "--simulate", "--axis", "x", "--amplitude", "0.3", "--start-hz", "1",
                              "--end-hz", "8", "--duration", "6", "--out", str(tmp_path / "c")])
    assert code == 2
    assert "outside the workspace" in capsys.readouterr().err
    assert not (tmp_path / "c" / "bag").exists()
    assert characterise.main(["motor", "--simulate", "--motor", "a", "--flywheel-inertia", "-1",
                              "--out", str(tmp_path / "m")]) == 2


def _motor_positions(machine, axes) -> dict[str, float]:
    actuators = np.asarray(kinematics.inverse_kinematics(machine.kinematic_params, np.asarray(axes)), dtype=float)
    return dict(zip(machine.actuator_names, actuators.tolist()))


def test_a_motor_reading_a_hair_outside_a_workspace_edge_starts_the_chirp_at_the_edge():
    axes = np.array(PRINTER.start_position_m, dtype=float)
    axes[0] = 0.5 * (PRINTER.workspace_min_m[0] + PRINTER.workspace_max_m[0])
    axes[1] = PRINTER.workspace_min_m[1] - 7.3e-9    # as a simulated motor at rest read it in CI
    start = characterise.start_from_positions(PRINTER, _motor_positions(PRINTER, axes))
    assert start[1] == PRINTER.workspace_min_m[1]
    assert start[0] == pytest.approx(axes[0], abs=1e-12)
    chirp = characterise.chirp_test(PRINTER, "x", 0.01, 1.0, 8.0, 6.0, start_m=start)
    assert chirp.axis_positions[:, 1].min() >= PRINTER.workspace_min_m[1]


def test_a_motor_standing_well_outside_the_workspace_is_refused_not_moved_inside():
    axes = np.array(PRINTER.start_position_m, dtype=float)
    axes[1] = PRINTER.workspace_min_m[1] - 1e-3
    start = characterise.start_from_positions(PRINTER, _motor_positions(PRINTER, axes))
    assert start[1] == pytest.approx(axes[1], abs=1e-12)
    with pytest.raises(characterise.RoutineError, match="axis y would span"):
        characterise.chirp_test(PRINTER, "x", 0.01, 1.0, 8.0, 6.0, start_m=start)
