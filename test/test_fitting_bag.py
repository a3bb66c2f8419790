"""`motion-control fit` on a recording of a synthetic job made with the shared models: the bag
path (MotorState batches with their clock offset, SetpointChunks, the stored machine)."""
import json

import pytest

from model_fitting.fit_command import main as fit_main
from refit_fixtures import write_synthetic_bag


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("refit") / "bag"
    write_synthetic_bag(path, duration_s=6.0)
    return path


def test_fit_command_prints_params_uncertainty_and_errors(synthetic_bag, tmp_path, capsys):
    out = tmp_path / "fit"
    assert fit_main([str(synthetic_bag), "--out", str(out), "--json"]) == 0
    results = json.loads(capsys.readouterr().out)
    assert results["accepted"] and results["clock"] == "scheduled"
    assert set(results["uncertainty"]) <= set(results["params"])
    for when in ("before", "after"):
        assert set(results["current_error_a"][when]) >= {"mae", "rms"}
    assert results["current_error_a"]["after"]["rms"] < results["current_error_a"]["before"]["rms"]
    kt = results["params"]["motors.a.kt_nm_per_a"]
    assert abs(kt / results["truth"]["motors.a.kt_nm_per_a"] - 1.0) < 0.02
    for name in ("machine.yaml", "refit.json", "current.png", "torque_speed.png"):
        assert (out / name).is_file()


def test_fit_command_refuses_what_is_not_a_bag(tmp_path, capsys):
    assert fit_main([str(tmp_path), "--machine", "corexy_printer"]) == 2
    assert "no metadata.yaml" in capsys.readouterr().err
