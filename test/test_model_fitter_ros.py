"""model_fitter fed by bag_replay (a synthetic job's recording, made with the shared models):
asked to refit, it publishes a ModelParams with a rising version, the fitted values with their
standard deviations and the held-out errors, latched, and writes the model and its report."""

import pytest
from motion_control_msgs.msg import ModelParams
from std_srvs.srv import Trigger

from motion_control.ros import qos
from refit_fixtures import write_synthetic_bag
from ros_helpers import WAIT_S, RosNode, fresh_domain_id, start_node, stop_process

FITTER = "model_fitting.model_fitter_node"
REPLAY = "recording.bag_replay_node"


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("fitter") / "bag"
    write_synthetic_bag(path, duration_s=6.0)
    return path


def test_model_fitter_publishes_a_model_from_replayed_data(synthetic_bag, tmp_path):
    domain = fresh_domain_id()
    out = tmp_path / "models"
    fitter = start_node(FITTER, {"machine": "corexy_printer", "refit_period_s": 0.0, "min_moving_samples": 1000,
                                 "output_dir": str(out)}, domain, tmp_path / "fitter.log")
    replay = None
    try:
        with RosNode(domain, "fitter_client") as ros:
            models = []
            ros.node.create_subscription(ModelParams, "/model/params", models.append, qos.LATCHED)
            client = ros.node.create_client(Trigger, "/model_fitter/refit")
            ros.spin_until(lambda: client.service_is_ready(), "the refit service")
            replay = start_node(REPLAY, {"bag": str(synthetic_bag), "rate": 2.0, "start_delay_s": 5.0}, domain, tmp_path / "replay.log")
            ros.spin_until(lambda: replay.poll() is not None, "the replay to finish", WAIT_S * 2)
            assert replay.returncode == 0
            future = client.call_async(Trigger.Request())
            ros.spin_until(future.done, "the refit", WAIT_S * 4)
            assert future.result().success, future.result().message
            ros.spin_until(lambda: models, "a published model")
    finally:
        if replay is not None:
            stop_process(replay)
        stop_process(fitter)
    model = models[-1]
    assert model.version == 1 and model.origin.startswith("fitted: model_fitter window")
    assert "motors.a.kt_nm_per_a" in model.fitted_parameters
    kt = model.motors[0].kt_nm_per_a
    assert abs(kt / 0.1564 - 1.0) < 0.02 and 0.0 < model.motors[0].kt_nm_per_a_std < 0.01
    assert model.motors[0].ke_v_s_per_rad == pytest.approx(0.17)    # ke stays from characterisation (here: nominal)
    assert model.fit_error_a < model.prior_error_a and model.samples_used > 1000
    assert (out / "model-v1" / "machine.yaml").is_file() and (out / "model-v1" / "current.png").is_file()
