"""model_fitter: refits the planner's model from the machine's ordinary work (docs/refitting.md).

Subscribes /motors/<m>/state for every actuator of the machine (MotorState, best effort) and
/planner/setpoints (SetpointChunk), keeps a sliding window of them (window_s of host time),
and refits (model_fitting.refit, the same code `motion-control fit` runs on a bag) every
refit_period_s once the window holds min_moving_samples of moving motor samples, and on
request: service /model_fitter/refit (std_srvs/Trigger). A refit runs in a worker thread, never
on the executor (a fit takes tens of seconds; telemetry keeps arriving meanwhile), so the
service answers at once (success: a refit started, its number in the message) and every
refit's outcome goes out, latched, on /model_fitter/outcome (DiagnosticStatus: OK published,
WARN not; values refit, published, version, the held-out errors).
An accepted refit (model_fitting.refit_guard) is published on /model/params (ModelParams,
reliable, transient local) with a version above every one seen there, and, with output_dir
set, written as machine YAML plus report to <output_dir>/model-v<version>/. The next refit
starts from it (its prior). A rejected one is logged with the reasons and dropped.

Works the same fed live, by bag_replay or by `ros2 bag play`: it reads only the topics, in
their recorded types, and keys its window on the messages' header stamps, not its own clock.
"""
from __future__ import annotations

import threading

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from motion_control_msgs.msg import ModelParams, MotorState, SetpointChunk
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger

from machine_models.config import load_machine, machine_path, machine_problem
from machine_models.inverse_model import plant_from_machine
from motion_control.ros import qos
from motion_control.ros.model_messages import fitted_model_message
from motion_control.ros.parameters import ParamSpec, above, at_least, declare, non_empty, one_of, within
from motion_control.ros.spin import run
from model_fitting.job_fit import FitSettings, NotIdentifiable, usable
from model_fitting.job_samples import MOTION_SOURCES
from model_fitting.refit import Messages, refit, samples_of
from model_fitting.refit_guard import judge
from model_fitting.refit_output import write_refit

SPECS = [
    ParamSpec("machine", "corexy_printer", "machine name or YAML path", non_empty, True),
    ParamSpec("window_s", 60.0, "sliding window of operation fitted, s of host time", above(0.0)),
    ParamSpec("min_moving_samples", 3000, "minimum excitation: moving motor samples the window must hold",
              at_least(10)),
    ParamSpec("refit_period_s", 10.0, "cadence of automatic refits, s (0: only on request)", at_least(0.0)),
    ParamSpec("motion_source", "encoder", "motion the current is paired with: " + ", ".join(MOTION_SOURCES),
              one_of(*MOTION_SOURCES)),
    ParamSpec("min_speed_rad_s", FitSettings.min_speed_rad_s, "motor samples slower than this are not fitted, rad/s",
              above(0.0)),
    ParamSpec("prior_relative_std", 0.0, "> 0: the current model enters the fit as a prior, +- this fraction",
              within(0.0, 10.0)),
    ParamSpec("min_improvement", 0.0, "fraction by which the held-out RMS error must drop to publish",
              within(0.0, 0.99)),
    ParamSpec("max_relative_std", 0.5, "largest standard deviation of a fitted value, as a fraction of it",
              above(0.0)),
    ParamSpec("output_dir", "", "where accepted models are written (model-v<version>/); empty: not written"),
]
TELEMETRY_DEPTH = 200     # MotorState batches queued per motor (best effort): 4 s at 50 Hz


def _check(values: dict) -> str | None:
    return machine_problem(values["machine"])


class ModelFitterNode(Node):
    def __init__(self):
        super().__init__("model_fitter")
        self.values = declare(self, SPECS, extra_check=_check)
        self.machine = load_machine(self.values["machine"])
        with open(machine_path(self.values["machine"]), encoding="utf-8") as handle:
            self.machine_yaml = handle.read()
        self.nominal = plant_from_machine(self.machine)
        self.prior, self.prior_std = self.nominal, None
        self.latest_version = 0
        self.lock = threading.Lock()
        self.busy = threading.Lock()           # held by the refit under way (its worker thread)
        self.refits = 0                         # refits started: the number in each outcome
        self.messages = Messages({}, [])
        self.last_errors: dict[str, float] = {}   # the last fit's held-out errors, A
        self.newest_ns = 0
        telemetry = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=TELEMETRY_DEPTH,
                               reliability=ReliabilityPolicy.BEST_EFFORT)
        for motor in self.machine.actuator_names:
            self.create_subscription(MotorState, f"/motors/{motor}/state",
                                     lambda message, m=motor: self._on_state(m, message), telemetry)
        # Best effort, like the telemetry: a fitter must never hold up the planner's reliable
        # stream to the bridges (a lost chunk is a gap in the fitted grid, nothing worse).
        self.create_subscription(SetpointChunk, "/planner/setpoints", self._on_setpoints, telemetry)
        self.create_subscription(ModelParams, "/model/params", self._on_model, qos.LATCHED)
        self.publisher = self.create_publisher(ModelParams, "/model/params", qos.LATCHED)
        self.outcome_publisher = self.create_publisher(DiagnosticStatus, "/model_fitter/outcome", qos.LATCHED)
        self.create_service(Trigger, "/model_fitter/refit", self._on_refit)
        if self.values["refit_period_s"] > 0.0:
            self.create_timer(self.values["refit_period_s"], self._on_timer)

    # ---- the window -------------------------------------------------------------------------

    def _on_state(self, motor: str, message: MotorState) -> None:
        stamp = message.header.stamp.sec * 10**9 + message.header.stamp.nanosec
        with self.lock:
            self.messages.add_state(motor, stamp, message)
            self.newest_ns = max(self.newest_ns, stamp)
            self._trim()

    def _on_setpoints(self, message: SetpointChunk) -> None:
        try:
            with self.lock:
                self.messages.add_chunk(message)
        except ValueError as error:
            self.get_logger().warning(f"setpoint chunk ignored: {error}")

    def _on_model(self, message: ModelParams) -> None:
        self.latest_version = max(self.latest_version, int(message.version))

    def _trim(self) -> None:
        """Drop what fell out of the window: the oldest few entries, in place (this runs for every
        batch, 50 per motor per second: no list is rebuilt)."""
        oldest = self.newest_ns - int(self.values["window_s"] * 1e9)
        for batches in self.messages.states.values():
            _drop_older(batches, oldest, lambda batch: batch[0])
        _drop_older(self.messages.chunks, oldest, lambda chunk: chunk.start_ns)

    def _snapshot(self) -> Messages:
        with self.lock:
            return Messages({m: list(b) for m, b in self.messages.states.items()}, list(self.messages.chunks))

    # ---- refits -----------------------------------------------------------------------------

    def _on_timer(self) -> None:
        self.start_refit()

    def _on_refit(self, request, response):
        response.success, response.message = self.start_refit()
        return response

    def start_refit(self) -> tuple[bool, str]:
        """Start a refit of the window in a worker thread: (started, what happened)."""
        if not self.busy.acquire(blocking=False):
            return False, "a refit is running already"
        self.refits += 1
        number = self.refits
        threading.Thread(target=self._refit_worker, args=(number,), name=f"refit_{number}", daemon=True).start()
        return True, f"refit {number} started; its outcome follows on /model_fitter/outcome"

    def _refit_worker(self, number: int) -> None:
        """The worker thread's refit (self.busy is held for it, released here)."""
        try:
            try:
                outcome = self._refit(self._snapshot())
            except Exception as error:  # a fit bug is an outcome to report, not a silent dead thread
                outcome = (False, f"refit failed: {type(error).__name__}: {error}")
        finally:
            self.busy.release()
        self.get_logger().info(f"refit {number}: {outcome[1]}")
        self._publish_outcome(number, *outcome)

    def _publish_outcome(self, number: int, published: bool, message: str) -> None:
        status = DiagnosticStatus(level=DiagnosticStatus.OK if published else DiagnosticStatus.WARN,
                                  name=self.get_name(), message=message)
        values = {"refit": number, "published": str(published).lower(), "version": self.latest_version}
        values.update(self.last_errors)
        status.values = [KeyValue(key=key, value=str(value)) for key, value in values.items()]
        self.outcome_publisher.publish(status)

    def _refit(self, messages: Messages) -> tuple[bool, str]:
        values = self.values
        self.last_errors = {}
        settings = FitSettings(min_speed_rad_s=values["min_speed_rad_s"], prior_relative_std=values["prior_relative_std"],
                               max_relative_std=values["max_relative_std"])
        try:
            samples = samples_of(self.machine, messages, values["motion_source"])
        except ValueError as error:
            return False, f"no refit: {error}"
        moving = int(usable(samples, settings.min_speed_rad_s).sum())
        if moving < values["min_moving_samples"]:
            return False, f"no refit: {moving} moving samples in the window, below min_moving_samples {values['min_moving_samples']}"
        try:
            fit, samples = refit(self.machine, self.prior, messages, values["motion_source"], settings, self.prior_std)
        except (NotIdentifiable, ValueError) as error:
            return False, f"no refit: {error}"
        verdict = judge(fit, self.nominal, self.machine.actuator_names, self.machine.axis_names,
                        values["min_improvement"], values["max_relative_std"])
        self.last_errors = {"before_rms_a": fit.before.rms_a, "after_rms_a": fit.after.rms_a,
                            "before_mae_a": fit.before.mae_a, "after_mae_a": fit.after.mae_a}
        errors = (f"held-out RMS {fit.before.rms_a:.4f} -> {fit.after.rms_a:.4f} A, "
                  f"MAE {fit.before.mae_a:.4f} -> {fit.after.mae_a:.4f} A")
        if not verdict.accepted:
            return False, f"refit rejected ({errors}): " + "; ".join(verdict.reasons)
        version = self.latest_version + 1
        origin = f"model_fitter window of {samples.time_s[-1] - samples.time_s[0]:.1f} s ({fit.source} motion)"
        message = fitted_model_message(self.machine, fit, version, origin)
        message.header.stamp = self.get_clock().now().to_msg()
        self.publisher.publish(message)
        self.latest_version = version
        self.prior = fit.plant
        self.prior_std = {name: std for name, (_, std) in fit.fitted.items()}
        if values["output_dir"]:
            write_refit(f"{values['output_dir']}/model-v{version}", fit, samples, self.machine_yaml, origin,
                        self.machine.actuator_names, settings.block_s, settings.holdout_every,
                        settings.min_speed_rad_s)
        return True, f"published model version {version} ({errors}; fitted {', '.join(fit.fitted)})"


def _drop_older(entries: list, oldest_ns: int, stamp_of) -> None:
    """Remove the leading entries stamped before oldest_ns (entries arrive in stamp order)."""
    count = 0
    while count < len(entries) and stamp_of(entries[count]) < oldest_ns:
        count += 1
    if count:
        del entries[:count]


def main(args=None) -> int:
    return run(ModelFitterNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
