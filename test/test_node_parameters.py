"""Validated parameters on a real rclpy node (in-process, no DDS traffic needed)."""
import pytest
import rclpy
from rclpy.parameter import Parameter

from motion_control.ros.parameters import ParameterError, ParamSpec, above, declare, one_of

SPECS = [ParamSpec("lead_s", 0.3, "lead", above(0.0)),
         ParamSpec("storage", "mcap", "storage", one_of("mcap", "sqlite3")),
         ParamSpec("count", 4, "count")]


@pytest.fixture
def context():
    context = rclpy.Context()
    rclpy.init(context=context)
    yield context
    rclpy.try_shutdown(context=context)


def make_node(context, overrides):
    return rclpy.create_node("param_test", context=context,
                             parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])


def test_defaults_and_integer_literal_for_a_float(context):
    node = make_node(context, {"lead_s": 2})
    values = declare(node, SPECS)
    assert values == {"lead_s": 2.0, "storage": "mcap", "count": 4}
    node.destroy_node()


def test_bad_start_up_value_is_refused_with_the_reason(context):
    node = make_node(context, {"lead_s": -1.0})
    with pytest.raises(ParameterError, match=r"lead_s: must be a finite number > 0"):
        declare(node, SPECS)
    node.destroy_node()


def test_later_set_is_refused_and_the_old_value_kept(context):
    node = make_node(context, {})
    values = declare(node, SPECS)
    result = node.set_parameters([Parameter("storage", value="tape")])[0]
    assert not result.successful and "must be one of mcap, sqlite3" in result.reason
    result = node.set_parameters([Parameter("lead_s", value="soon")])[0]
    assert not result.successful and "must be a number" in result.reason
    assert values["storage"] == "mcap" and values["lead_s"] == 0.3
    assert node.set_parameters([Parameter("lead_s", value=0.5)])[0].successful
    assert values["lead_s"] == 0.5
    node.destroy_node()


def test_cross_parameter_check_runs_on_the_whole_set(context):
    node = make_node(context, {"count": 1})
    with pytest.raises(ParameterError, match="count too small"):
        declare(node, SPECS, extra_check=lambda v: "count too small" if v["count"] < 2 else None)
    node.destroy_node()


def test_planner_node_parameters_common_and_own():
    """A planner node's parameters: the base's common ones (a subclass may change a default)
    and its planner's own; the cross checks run on the whole set."""
    from motion_planner.planner_node import PlannerNode, check_common
    from motion_planner.trapezoid_planner_node import TrapezoidPlannerNode

    names = [spec.name for spec in TrapezoidPlannerNode.specs()]
    assert names == ["machine", "sample_interval_s", "chunk_duration_s", "lead_s", "replan_period_s",
                     "status_period_s", "stop_time_s", "bridge_deadline_s", "ingest_deadline_s",
                     "halt_latency_s", "start_latency_s", "margin_rule", "margin_sigmas", "buffer_blocks"]

    class TenHertz(PlannerNode):
        node_name, planner_name = "ten_hertz", "trapezoid"
        default_overrides = {"replan_period_s": 0.1}

    values = {spec.name: spec.default for spec in TenHertz.specs()}
    assert values["replan_period_s"] == 0.1 and check_common(values) is None
    values["replan_period_s"] = 0.2
    assert check_common(values) == "replan_period_s: must be at most half of lead_s, or the planner cannot keep the lead"
