"""`motion-control models` entry point: the limits table and the PNG plots."""
import os

from machine_models.cli import main_models

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def test_plot_writes_torque_speed_envelope_and_direction_pngs(tmp_path, capsys):
    assert main_models(["plot", "--machine", "corexy_printer", "--out", str(tmp_path)]) == 0
    names = sorted(os.listdir(tmp_path))
    assert names == ["corexy_printer_directions.png", "corexy_printer_envelopes.png",
                     "corexy_printer_torque_speed.png"]
    for name in names:
        with open(tmp_path / name, "rb") as stream:
            assert stream.read(8) == PNG_SIGNATURE
    assert capsys.readouterr().out.count(".png") == 3


def test_limits_prints_a_row_per_axis_and_yaml_lines(capsys):
    assert main_models(["limits", "--machine", "cartesian_mill", "--margin", "0.7", "--area"]) == 0
    out = capsys.readouterr().out
    assert "within 70% of available" in out and "largest box area" in out
    assert [line.split()[0] for line in out.splitlines()[2:5]] == ["x", "y", "z"]
    assert "max_velocity_m_s: [" in out and "max_accel_m_s2: [" in out


def test_unknown_machine_is_an_error_with_exit_code_2(capsys):
    assert main_models(["limits", "--machine", "no_such_machine"]) == 2
    assert "no_such_machine" in capsys.readouterr().err
