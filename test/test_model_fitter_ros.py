"""model_fitter fed by bag_replay (a synthetic job's recording, made with the shared models):
asked to refit, it answers at once (the fit runs in a worker thread, off the executor), reports
the outcome, latched, on /model_fitter/outcome, and publishes a ModelParams with a rising
version, the fitted values with their standard deviations and the held-out errors, latched,
and writes the model and its report. Replayed at 1x or at 4x, the recording gives the
parameters the direct fit of the same recording gives (within their uncertainty)."""

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from motion_control_msgs.msg import ModelParams
from std_srvs.srv import Trigger

from machine_models.config import load_machine
from machine_models.inverse_model import plant_from_machine
from model_fitting.refit import messages_from_bag, refit
from motion_control.ros import qos
from motion_control.ros.model_messages import AXIS_STD_FIELDS, MOTOR_STD_FIELDS
from recording.reader import BagReader
from refit_fixtures import write_synthetic_bag
from ros_helpers import WAIT_S, RosNode, fresh_domain_id, start_node, stop_process

FITTER = "model_fitting.model_fitter_node"
REPLAY = "recording.bag_replay_node"
MACHINE = "corexy_printer"


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("fitter") / "bag"
    write_synthetic_bag(path, duration_s=6.0)
    return path


@pytest.fixture(scope="module")
def direct_fit(synthetic_bag):
    """The same recording fitted directly (`motion-control fit`'s path), from the nominal model."""
    machine = load_machine(MACHINE)
    with BagReader(synthetic_bag) as reader:
        messages = messages_from_bag(reader)
    fit, _ = refit(machine, plant_from_machine(machine), messages)
    return fit


def outcome_values(status: DiagnosticStatus) -> dict:
    return {item.key: item.value for item in status.values}


def replayed_refit(bag, rate: float, tmp_path, output_dir=None):
    """(published model, outcomes, first answer) of a model_fitter fed by bag_replay at rate."""
    domain = fresh_domain_id()
    parameters = {"machine": MACHINE, "refit_period_s": 0.0, "min_moving_samples": 1000}
    if output_dir:
        parameters["output_dir"] = str(output_dir)
    fitter = start_node(FITTER, parameters, domain, tmp_path / f"fitter-{rate:g}.log")
    replay = None
    try:
        with RosNode(domain, "fitter_client") as ros:
            models, outcomes = [], []
            ros.node.create_subscription(ModelParams, "/model/params", models.append, qos.LATCHED)
            ros.node.create_subscription(DiagnosticStatus, "/model_fitter/outcome", outcomes.append, qos.LATCHED)
            client = ros.node.create_client(Trigger, "/model_fitter/refit")
            ros.spin_until(lambda: client.service_is_ready(), "the refit service")
            replay = start_node(REPLAY, {"bag": str(bag), "rate": rate, "start_delay_s": 5.0}, domain,
                                tmp_path / f"replay-{rate:g}.log")
            ros.spin_until(lambda: replay.poll() is not None, "the replay to finish", WAIT_S * 2)
            assert replay.returncode == 0
            future = client.call_async(Trigger.Request())
            ros.spin_until(future.done, "the refit service's answer")
            answer = future.result()
            assert answer.success and "refit 1 started" in answer.message, answer.message
            ros.spin_until(lambda: outcomes, "the refit's outcome", WAIT_S * 4)
            ros.spin_until(lambda: models, "a published model")
    finally:
        if replay is not None:
            stop_process(replay)
        stop_process(fitter)
    return models[-1], outcomes, answer


def test_model_fitter_publishes_a_model_from_replayed_data(synthetic_bag, tmp_path):
    out = tmp_path / "models"
    model, outcomes, _ = replayed_refit(synthetic_bag, 2.0, tmp_path, out)
    values = outcome_values(outcomes[-1])
    assert outcomes[-1].level == DiagnosticStatus.OK and values["published"] == "true"
    assert values["refit"] == "1" and values["version"] == "1"
    assert float(values["after_rms_a"]) < float(values["before_rms_a"])
    assert model.version == 1 and model.origin.startswith("fitted: model_fitter window")
    assert "motors.a.kt_nm_per_a" in model.fitted_parameters
    kt = model.motors[0].kt_nm_per_a
    assert abs(kt / 0.1564 - 1.0) < 0.02 and 0.0 < model.motors[0].kt_nm_per_a_std < 0.01
    assert model.motors[0].ke_v_s_per_rad == pytest.approx(0.17)    # ke stays from characterisation (here: nominal)
    assert model.fit_error_a < model.prior_error_a and model.samples_used > 1000
    assert len(model.plan_error_a) == 4 and all(0.0 <= e < 1.0 for e in model.plan_error_a)   # the margin rules' input
    assert (out / "model-v1" / "machine.yaml").is_file() and (out / "model-v1" / "current.png").is_file()


def fitted_in_message(model: ModelParams) -> dict[str, tuple[float, float]]:
    """name -> (value, std) of every fitted parameter a ModelParams carries."""
    found = {}
    for name in model.fitted_parameters:
        group, member, term = name.split(".")
        entries, names, fields = ((model.motors, model.actuator_names, MOTOR_STD_FIELDS) if group == "motors"
                                  else (model.axes, model.axis_names, AXIS_STD_FIELDS))
        assert term in fields
        entry = entries[list(names).index(member)]
        found[name] = (getattr(entry, term), getattr(entry, f"{term}_std"))
    return found


@pytest.mark.parametrize("rate", [1.0, 4.0])
def test_replay_at_1x_and_4x_fits_what_the_direct_fit_of_the_recording_does(synthetic_bag, direct_fit, rate,
                                                                             tmp_path):
    model, _, _ = replayed_refit(synthetic_bag, rate, tmp_path)
    live = fitted_in_message(model)
    assert set(live) == set(direct_fit.fitted)
    for name, (value, std) in direct_fit.fitted.items():
        assert abs(live[name][0] - value) <= std, (name, live[name], (value, std))
    assert model.fit_error_a == pytest.approx(direct_fit.after.rms_a, rel=0.05)
    assert list(model.plan_error_a) == pytest.approx([direct_fit.plan_error[m].rms_a for m in model.actuator_names],
                                                     rel=0.05)
