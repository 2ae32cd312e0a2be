"""The cutting node: keratome pose in, tissue wrench and markers out (rclpy, thin).

Topics (CRTK names, remappable; each documented in msg_docs/):

- sub ``/keratome/measured_cp`` geometry_msgs/PoseStamped: blade-tip pose in ``frame_id`` or a
  known frame (:mod:`corneal_cut_sim.frames`: parameters ``frames.<name>.to_eye``, tf2 where
  installed), transformed into ``frame_id``;
- pub ``/keratome/tissue_cf`` geometry_msgs/WrenchStamped: one per accepted pose, same stamp,
  in ``frame_id`` or the tip frame (``wrench_frame``);
- pub ``/cornea/markers`` visualization_msgs/MarkerArray at ``marker_rate_hz`` (latched);
- pub ``/keratome/operating_state`` std_msgs/String: the CRTK state as JSON, on change (latched);
- pub ``/diagnostics`` diagnostic_msgs/DiagnosticArray at ``diagnostics_rate_hz``
  (:mod:`corneal_cut_sim.node_diagnostics`);
- pub ``/tf_static``, ``/tf`` tf2_msgs/TFMessage only where tf2_msgs is installed;
- srv ``~/reset`` std_srvs/Trigger.

Every publisher and the subscription take the ``qos_overrides.<topic>.*`` parameters. Two
node classes share :class:`CuttingCore`: :class:`CuttingNode` (plain, console script
``cutting_node``) and :class:`CuttingLifecycleNode` (managed, ``cutting_lifecycle_node``).

Modes (parameter ``mode``). ``teleop`` (the default, for a haptic master): every accepted
pose is answered at once, in the subscription callback, from the FE's latest local model
(:mod:`corneal_cut_sim.haptic`: F = F0 + K (x - x0), through the output guard: clamp, rate
limit, fade to zero on stale input or a solver fault); the FE runs on its own thread on the
newest pose (latest pose wins), on numba's threads, and the executor thread answers at
SCHED_FIFO where the OS allows (:mod:`corneal_cut_sim.haptic.placement`). ``exact`` (replay,
validation): as follows.

Threading rule (exact). The subscription callback (executor thread) only converts the message, runs
the stateless checks and appends the pose to a FIFO of ``queue_capacity`` poses; a pose that
finds the FIFO full is rejected with reason ``queue_full`` (counted and logged, never dropped
silently). One worker thread takes poses in order, runs the stateful checks (stamp order, speed,
first pose outside the tissue), advances the :class:`CuttingSession` to the pose's stamp and
publishes its wrench: exactly one wrench per accepted pose, in arrival order. The marker and
diagnostics timers never wait for the solver: they use the last state snapshot. ``~/reset``
waits for the pose being stepped (one pose), discards the queued ones (reason ``reset``) and
restores the pressurised state.

The physics is :mod:`corneal_cut_sim.scenario.session`; the checks are
:mod:`corneal_cut_sim.node_checks`; the markers :mod:`corneal_cut_sim.markers`.
"""
import collections
import contextlib
import dataclasses
import json
import math
import sys
import threading
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode, TransitionCallbackReturn
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.qos_overriding_options import QoSOverridingOptions
from std_msgs.msg import Header, String
from std_srvs.srv import Trigger
from visualization_msgs.msg import MarkerArray

from corneal_cut_sim import frames, interface, markers, node_diagnostics, operating_state
from corneal_cut_sim.config import build_config, plain
from corneal_cut_sim.errors import CornealCutSimError, InputError
from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
from corneal_cut_sim.fe.kernels import CK_STEPS
from corneal_cut_sim.haptic import placement
from corneal_cut_sim.node_checks import (REASONS, LatencyWindow, PoseGate, PoseRejected,
                                         PoseSample, stamp_to_ns, wrench_about)

POSE_TOPIC = interface.POSE.name
WRENCH_TOPIC = interface.WRENCH.name
MARKER_TOPIC = interface.MARKERS.name
DIAGNOSTICS_TOPIC = interface.DIAGNOSTICS.name
RESET_SERVICE = interface.RESET.name
STATE_TOPIC = interface.OPERATING_STATE.name
POSE_TYPE = interface.POSE.type


def qos_profile(qos):
    """rclpy QoSProfile of an :class:`interface.Qos` (KEEP_LAST)."""
    return QoSProfile(reliability=ReliabilityPolicy[qos.reliability.upper()],
                      history=HistoryPolicy.KEEP_LAST, depth=qos.depth,
                      durability=DurabilityPolicy[qos.durability.upper()])


def _overridable():
    """The standard qos_overrides.<topic>.<publisher|subscription>.<policy> parameters."""
    return QoSOverridingOptions.with_default_policies()

#: an unchanged tissue state is republished this often (s) instead of at marker_rate_hz
MARKER_KEEPALIVE_S = 1.0
#: teleop: period (s) of the fade the node publishes on stale input (a timer running only then)
FADE_TICK_S = 0.005
#: teleop: the stale-input check runs every stale_timeout_s times this (at most every 20 ms),
#: so that the executor spends its time on the poses
STALE_CHECK_FRACTION = 0.5
#: teleop: while poses wait for the FE, the model figures of /diagnostics (energies, deleted
#: elements; tens of us on the FE's thread) are read after an update at most this often (s);
#: after an update that finds no pose waiting, always
MODEL_STATS_PERIOD_S = 0.02

#: name: (default, description, (min, max) or choices or a constraint in words, read_only), as
#: declared to ROS; from :data:`interface.PARAMETERS`
PARAMETERS = {p.name: (list(p.default) if isinstance(p.default, tuple) else p.default,
                       p.ros_description(), p.ros_bounds(), p.read_only)
              for p in interface.PARAMETERS.values()}


def _descriptor(name, default, description, bounds, read_only):
    d = ParameterDescriptor(name=name, description=description, read_only=read_only)
    if isinstance(bounds, tuple) and len(bounds) == 2 and not isinstance(bounds[0], str):
        if isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=bounds[0], to_value=bounds[1], step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(bounds[0]),
                                                         to_value=float(bounds[1]), step=0.0)]
    elif isinstance(bounds, str):  # a constraint in words
        d.additional_constraints = bounds
    elif bounds:
        d.additional_constraints = "one of: " + ", ".join(bounds)
    return d


def _header(stamp_ns, frame_id):
    h = Header(frame_id=frame_id)
    h.stamp.sec, h.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    return h


@dataclasses.dataclass
class _Snapshot:
    """Tissue state for the markers, copied under the model lock."""

    version: int
    stamp_ns: int
    surface: object
    cut: np.ndarray
    blade: tuple


#: the model figures of the diagnostics while there is no model (not configured)
_NO_MODEL = dict.fromkeys(("model_time_s", "solver_step_s", "kinetic_energy_j",
                           "internal_energy_j", "deleted_elements"), math.nan)


def session_config(params):
    """InsertionConfig from the node parameters (dict name -> value, node units): the config
    files' scenario with the set physics parameters over it (unset ones keep the files'
    value, :func:`interface.config_overrides`), always the whole eye (poses may leave the
    symmetry plane); the scenario file `scenario_file` (if set) between the two."""
    return build_config(params.get("scenario_file") or None,
                        overrides={**interface.config_overrides(params), "half": False})


class CuttingCore:
    """The cutting node's behaviour, on any rclpy node class: :class:`CuttingNode` (a plain
    node, the default executable) and :class:`corneal_cut_sim.lifecycle.CuttingLifecycleNode`
    (managed) mix it in. The stages, in the lifecycle's words: :meth:`_declare` (parameters,
    diagnostics, operating state), :meth:`_configure` (the pressurised eye, the outputs, the FE
    worker), :meth:`_activate` (the pose subscription and output timers), :meth:`_deactivate`,
    :meth:`_cleanup`. ``session``: an already built CuttingSession to drive instead of building
    one from the parameters (tests, replay); the physics parameters are then only reported, not
    applied."""

    def _declare(self):
        self.p = {}
        for name, (default, description, bounds, read_only) in PARAMETERS.items():
            self.declare_parameter(name, default,
                                   _descriptor(name, default, description, bounds, read_only))
            self.p[name] = self.get_parameter(name).value
        for name, prm in interface.PARAMETERS.items():
            prm.resolve(self.p[name])  # InputError outside its bounds or choices
        if not self.p["marker_stress_min_pa"] < self.p["marker_stress_max_pa"]:
            raise InputError("parameter marker_stress_min_pa must be below marker_stress_max_pa")
        self.frame_id = self.p["frame_id"]
        self.frames = self._static_frames()
        self.wrench_frame_id = self.frame_id if self.p["wrench_frame"] == "frame_id" \
            else self.p["tip_frame_id"]
        speed = interface.PARAMETERS["max_blade_speed_mm_s"]
        self.gate = PoseGate(self.frame_id, speed.to_si(self.p["max_blade_speed_mm_s"]),
                             self.p["max_angular_speed_rad_s"], self.p["quaternion_tolerance"],
                             self.p["max_time_gap_s"])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.config = session_config(self.p)
        self.mode = self.p["mode"]
        self.session = self.teleop = self._worker = self.recorder = None
        self.pose_sub = self.wrench_pub = self.marker_pub = self.reset_srv = None
        self._tf_buffer = self._tf_pub = self._tf_static_pub = None
        self._timers = []                        # the output timers of the active state
        self.active = False

        # state shared between the executor thread(s) and the worker
        self._model_lock = threading.Lock()      # held while the session is touched
        self._cv = threading.Condition()         # guards _queue and _stop
        self._queue = collections.deque()
        self._stop = False
        self._stats_lock = threading.Lock()      # guards the counters below
        self.rejected = dict.fromkeys(REASONS, 0)
        self.received = self.accepted = 0
        self._log_state = {}                     # reason -> (last log wall time, suppressed)
        self._latency = LatencyWindow()
        self._latency_shown = (math.nan, math.nan, math.nan)  # p50, p99, max of the last window
        self._step_s = math.nan                  # mean explicit step of the last advance (s)
        self._window = [0.0, 0.0]                # model s advanced, wall s stepping (window)
        self._total = [0.0, 0.0]
        self._version = 0                        # bumps on every state change
        self._state_stamp_ns = None              # stamp of the pose the model is at
        self._model_stats = _NO_MODEL
        self._snapshot_wanted = False
        self._pending = None
        self._published_version, self._published_wall = -1, -math.inf
        self.incompatible_type_events = 0
        self.foreign_publishers = 0
        self.fade_wrenches = 0                   # teleop: published by the guard's timer
        self._steps_seen = None                  # teleop: (solver steps, model time) at the
        #                                          last FE update
        self._stats_read_s = -math.inf           # teleop: monotonic time of that last read
        self.last_error = ""
        now_s = self._now_s()
        rate = self.p["expected_pose_rate_hz"]
        self._rate = node_diagnostics.FrequencyStatus(
            rate, rate if rate > 0 else math.inf, self.p["pose_rate_tolerance"],
            self.p["pose_rate_window"], now_s)
        self._stamp_status = node_diagnostics.StampStatus(self.p["stamp_min_delay_s"],
                                                          self.p["stamp_max_delay_s"])
        self._win = node_diagnostics.WindowCounts()
        self._report_s = now_s                   # node clock at the last diagnostics report

        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC,
                                              qos_profile(interface.DIAGNOSTICS.qos),
                                              qos_overriding_options=_overridable())
        self.create_timer(1.0 / self.p["diagnostics_rate_hz"], self._on_diagnostics_timer)
        self.operating_state = operating_state.OperatingState()
        self._state_lock = threading.Lock()
        self.state_pub = self.create_publisher(String, STATE_TOPIC,
                                               qos_profile(interface.OPERATING_STATE.qos),
                                               qos_overriding_options=_overridable())
        self._update_operating_state()
        self._tf_buffer, self._tf_pub = self._open_tf()

    def _output_publisher(self, msg_type, topic):
        """A publisher of an output (an :class:`interface.Topic`) that only an active node
        sends (the lifecycle node: a lifecycle publisher), with the
        qos_overrides.<topic>.publisher.* parameters."""
        return self.create_publisher(msg_type, topic.name, qos_profile(topic.qos),
                                     qos_overriding_options=_overridable())

    def _configure(self, session=None):
        """Build and pressurise the eye (compiles the kernels on a first run), open the outputs
        and start the FE worker."""
        self._update_operating_state(busy=True)
        self.get_logger().info("scenario: " + json.dumps(
            {"parameters": interface.parameter_values(self.config), "config": plain(self.config)},
            sort_keys=True))
        if session is None:
            from corneal_cut_sim.scenario.insertion import warm_up
            from corneal_cut_sim.scenario.session import CuttingSession
            t0 = time.perf_counter()
            session = CuttingSession(self.config)
            self.get_logger().info(f"pressurised eye built in {time.perf_counter() - t0:.1f} s: "
                                   f"{len(session.mesh.elems)} elements, "
                                   f"IOP {self.p['iop_mmhg']:g} mmHg, mesh {self.p['mesh']}")
            self.get_logger().info(f"warmed up in {warm_up(session, self.config):.1f} s (the "
                                   "default insertion's first cut, then reset)")
        self.session = session
        self.recorder = self._make_recorder()
        self._rec_t0_ns = None
        self.gate.reset()
        self._model_stats = self._read_model_stats()
        self.wrench_pub = self._output_publisher(WrenchStamped, interface.WRENCH)
        self.marker_pub = self._output_publisher(MarkerArray, interface.MARKERS)
        self.reset_srv = self.create_service(Trigger, RESET_SERVICE, self._on_reset)
        self._stop = False
        if self.mode == "teleop":
            self.teleop = self._make_teleop()
            self._how = f"teleop, max force {self.p['max_force_n']:g} N"
        else:
            self._worker = threading.Thread(target=self._run, name="cutting_node_fe",
                                            daemon=True)
            self._worker.start()
            self._how = f"exact, queue {self.p['queue_capacity']} poses"
        self._update_operating_state(busy=False)

    def _activate(self):
        """Subscribe to the poses; start the marker timer (and teleop's stale-input timers)."""
        events = SubscriptionEventCallbacks(incompatible_type=self._on_incompatible_type)
        # best effort (matches reliable and best-effort publishers), deep history for bursts
        try:
            self.pose_sub = self.create_subscription(
                PoseStamped, POSE_TOPIC, self._on_pose, qos_profile(interface.POSE.qos),
                event_callbacks=events, qos_overriding_options=_overridable())
        except Exception:  # an rmw without the incompatible-type event
            self.pose_sub = self.create_subscription(
                PoseStamped, POSE_TOPIC, self._on_pose, qos_profile(interface.POSE.qos),
                qos_overriding_options=_overridable())
        self._marker_timer = None
        if self.p["marker_rate_hz"] > 0:
            self._marker_timer = self.create_timer(1.0 / self.p["marker_rate_hz"],
                                                   self._on_marker_timer)
            self._timers.append(self._marker_timer)
        if self.teleop is not None:
            self._fade_timer = self.create_timer(FADE_TICK_S, self._on_fade_timer)
            self._fade_timer.cancel()   # runs only while a stale-input fade is published
            self._timers += [self._fade_timer, self.create_timer(
                min(0.02, STALE_CHECK_FRACTION * self.p["stale_timeout_s"]),
                self._on_stale_timer)]
        self.active = True
        self._update_operating_state()
        self.get_logger().info(
            f"ready: {self.pose_sub.topic_name} -> {self.wrench_pub.topic_name}, frame "
            f"{self.frame_id!r}, max blade speed {self.p['max_blade_speed_mm_s']:g} mm/s, "
            f"{self._how}")

    def _deactivate(self):
        """No more poses taken, no output; the model state is kept. Exact: waits for the pose
        being stepped; the queued ones are rejected (reason deactivated)."""
        self.active = False
        if self.pose_sub is not None:
            self.destroy_subscription(self.pose_sub)
            self.pose_sub = None
        for t in self._timers:
            self.destroy_timer(t)
        self._timers = []
        if self.teleop is None:  # exact (teleop queues nothing; its FE keeps the lock long)
            with self._model_lock:
                self._drop_queue("deactivated")
        self._update_operating_state()

    def _cleanup(self):
        """Stop the FE worker, close the outputs, free the model."""
        if self.active:
            self._deactivate()
        with self._cv:
            self._stop = True
            self._cv.notify_all()
        if self._worker is not None and self._worker.is_alive():
            self._worker.join(timeout=30.0)
        if self.teleop is not None:
            self.teleop.worker.stop()
        self.close_recording()
        for attr in ("wrench_pub", "marker_pub"):
            pub = getattr(self, attr)
            if pub is not None:
                self.destroy_publisher(pub)
                setattr(self, attr, None)
        if self.reset_srv is not None:
            self.destroy_service(self.reset_srv)
        self.session = self.teleop = self._worker = self.recorder = self.reset_srv = None
        self._model_stats = _NO_MODEL
        self._update_operating_state()

    def _now_s(self):
        return self.get_clock().now().nanoseconds * 1e-9

    # -- CRTK operating state -----------------------------------------------------------
    def _update_operating_state(self, busy=None):
        """Publish the operating state when it changed: ENABLED while active, DISABLED
        otherwise, FAULT on the guard's FAULT (teleop) or a solver error (exact) until
        ~/reset; is_busy while the eye is built and pressurised."""
        fault = self.last_error or (self.teleop is not None
                                    and self.teleop.guard.state == "FAULT")
        if self.active:
            state = operating_state.FAULT if fault else operating_state.ENABLED
        else:
            state = operating_state.DISABLED
        with self._state_lock:  # set and sent in one order from the worker and the executor
            if self.operating_state.set(state, busy=busy) and self.context.ok():
                self.state_pub.publish(String(data=self.operating_state.json()))


    # -- teleop -------------------------------------------------------------------------
    def _make_teleop(self):
        """The TeleopCore: FE worker (started), guard."""
        from corneal_cut_sim.haptic.teleop import make_teleop
        return make_teleop(self.session, self._model_lock, self.gate, self.p,
                           after_update=self._after_update, on_fault=self._on_fe_fault)

    def place_executor_thread(self):
        """Teleop, called on the thread that will spin: SCHED_FIFO priority
        ``executor_priority`` where the OS grants it, for it and for the DDS threads that
        deliver its samples (logged; see :mod:`corneal_cut_sim.haptic.placement`)."""
        prio = self.p["executor_priority"]
        rt = prio > 0 and placement.realtime_priority(prio)
        how = "normal scheduling"
        if rt:
            n_dds = placement.realtime_dds_threads(prio)
            how = f"SCHED_FIFO priority {prio}, and {n_dds} DDS threads"
        self.get_logger().info(f"executor thread: {how}; FE worker on "
                               f"{self.teleop.worker.solver_threads} thread(s)")

    def _after_update(self, model, wrench_tip, acc):
        """Worker thread, model lock held: the state figures after an FE update."""
        steps = int(self.session.solver.clock[CK_STEPS])
        if not acc.first and self._steps_seen is not None and steps > self._steps_seen[0]:
            self._step_s = (self.session.time - self._steps_seen[1]) / (steps - self._steps_seen[0])
        self._steps_seen = (steps, self.session.time)
        self._state_stamp_ns = acc.sample.stamp_ns
        now = time.monotonic()
        if acc.first or not self.teleop.worker.pose_waiting \
                or now - self._stats_read_s >= MODEL_STATS_PERIOD_S:
            self._model_stats, self._stats_read_s = self._read_model_stats(), now
        with self._stats_lock:
            self._version += 1
        if self._snapshot_wanted:
            self._pending = self._snapshot()
            self._snapshot_wanted = False
        if self.recorder is not None:
            self._record(acc.sample.stamp_ns, wrench_tip)

    def _on_fe_fault(self, exc):
        """Worker thread: the FE failed; the output fades to zero, FAULT until ~/reset."""
        self.last_error = (f"{type(exc).__name__}: {exc}; the wrench fades to zero, FAULT "
                           "until ~/reset")
        self.get_logger().error(f"FE model failed: {self.last_error}")
        self.teleop.fault()
        self._update_operating_state()

    def _publish_wrench(self, stamp_ns, w_tip, acc):
        """Publish the wrench (6,) [F, M about the tip] in the eye frame answering the pose
        ``acc``, in wrench_frame about wrench_reference."""
        if self.wrench_frame_id == self.frame_id:
            w = wrench_about(w_tip, acc.tip, self.p["wrench_reference"])
        else:
            w = frames.wrench_in_tip_frame(w_tip, acc.rotation)
        out = WrenchStamped(header=_header(stamp_ns, self.wrench_frame_id))
        f, m = out.wrench.force, out.wrench.torque
        f.x, f.y, f.z, m.x, m.y, m.z = (float(v) for v in w)
        self.wrench_pub.publish(out)
        self._win.add("wrenches")

    # -- frames -------------------------------------------------------------------------
    def _static_frames(self):
        """The FrameTable of the parameters: frames.<id>.to_eye (declared for each such name
        among the parameter overrides) and world_frame_id (through eye_pose_in_world)."""
        pattern = interface.PATTERN_PARAMETERS[frames.FRAME_PARAMETER.format("<name>")]
        overrides = getattr(self, "_parameter_overrides", {})
        values = {}
        for frame, name in sorted(frames.frame_parameter_names(overrides).items()):
            self.declare_parameter(name, list(pattern.default), _descriptor(
                name, pattern.default, pattern.ros_description(), pattern.bounds, True))
            values[frame] = self.get_parameter(name).value
        table = frames.FrameTable.from_parameters(self.frame_id, values)
        world = self.p["world_frame_id"]
        self.eye_in_world = frames.Transform.from_values(self.p["eye_pose_in_world"],
                                                         "parameter eye_pose_in_world")
        if world != self.frame_id and world not in table:
            table.to_target[world] = self.eye_in_world.inverse()
        return table

    def _open_tf(self):
        """(tf2 Buffer or None, TFMessage publisher of /tf or None): tf2_ros and tf2_msgs where
        installed; logs once which path the frames take. Publishes the static world -> eye."""
        static = sorted(f for f in self.frames.to_target if f != self.frame_id)
        try:
            import tf2_ros
        except ImportError:
            buffer = None
            self.get_logger().info(
                f"frames: tf2_ros not installed, static transforms from the parameters only: "
                f"poses in {static} are transformed into {self.frame_id!r}, others rejected")
        else:
            buffer = tf2_ros.Buffer(node=self)
            self._tf_listener = tf2_ros.TransformListener(buffer, self, spin_thread=True)
            self.get_logger().info(
                f"frames: tf2 (lookup timeout {self.p['tf_timeout_s']:g} s) after the static "
                f"transforms of the parameters for {static}")
        try:
            from tf2_msgs.msg import TFMessage
        except ImportError:
            self.get_logger().info(
                f"frames: tf2_msgs not installed: {self.p['world_frame_id']} -> "
                f"{self.frame_id} and {self.frame_id} -> {self.p['tip_frame_id']} are not "
                "broadcast")
            return buffer, None
        static_pub = self.create_publisher(TFMessage, interface.TF_STATIC.name,
                                           qos_profile(interface.TF_STATIC.qos),
                                           qos_overriding_options=_overridable())
        t = self._transform_msg(self.get_clock().now().nanoseconds, self.p["world_frame_id"],
                                self.frame_id, self.eye_in_world)
        static_pub.publish(TFMessage(transforms=[t]))
        self._tf_static_pub = static_pub
        return buffer, self.create_publisher(TFMessage, interface.TF.name,
                                             qos_profile(interface.TF.qos),
                                             qos_overriding_options=_overridable())

    @staticmethod
    def _transform_msg(stamp_ns, parent, child, tf):
        from geometry_msgs.msg import TransformStamped
        t = TransformStamped(header=_header(stamp_ns, parent), child_frame_id=child)
        tr, ro = t.transform.translation, t.transform.rotation
        tr.x, tr.y, tr.z = (float(v) for v in tf.translation)
        ro.x, ro.y, ro.z, ro.w = (float(v) for v in tf.quaternion)
        return t

    def _broadcast_tip(self, acc):
        """frame_id -> tip_frame_id at the accepted pose (where tf2_msgs is installed)."""
        if self._tf_pub is None:
            return
        from tf2_msgs.msg import TFMessage
        q = np.asarray(acc.sample.quaternion, float)
        tf = frames.Transform(acc.tip, q / np.linalg.norm(q))
        self._tf_pub.publish(TFMessage(transforms=[self._transform_msg(
            acc.sample.stamp_ns, self.frame_id, self.p["tip_frame_id"], tf)]))

    def _tf2_lookup(self, sample):
        """Transform from the sample's frame to frame_id through tf2 at its stamp, or None."""
        from rclpy.duration import Duration
        from rclpy.time import Time
        try:
            t = self._tf_buffer.lookup_transform(
                self.frame_id, sample.frame_id, Time(nanoseconds=sample.stamp_ns),
                timeout=Duration(seconds=self.p["tf_timeout_s"]))
        except Exception:  # noqa: BLE001 - tf2's lookup, connectivity, extrapolation errors
            return None
        tr, ro = t.transform.translation, t.transform.rotation
        return frames.Transform(np.array([tr.x, tr.y, tr.z]), np.array([ro.x, ro.y, ro.z, ro.w]))

    def to_node_frame(self, sample):
        """The PoseSample in frame_id: unchanged there, transformed from a known frame (the
        parameters', then tf2's); PoseRejected('wrong_frame') from an unknown one."""
        if sample.frame_id == self.frame_id:
            return sample
        tf = self.frames.lookup(sample.frame_id)
        if tf is None and self._tf_buffer is not None:
            tf = self._tf2_lookup(sample)
        if tf is None:
            via = " or tf2" if self._tf_buffer is not None else ""
            raise PoseRejected("wrong_frame", f"pose frame_id {sample.frame_id!r} is not "
                               f"{self.frame_id!r} and no transform from it is known "
                               f"(parameter {frames.FRAME_PARAMETER.format(sample.frame_id)}"
                               f"{via})")
        p, q = tf.apply_pose(sample.position, sample.quaternion)
        return dataclasses.replace(sample, frame_id=self.frame_id, position=p, quaternion=q)

    def _answer(self, sample):
        """Teleop: answer one pose at once (executor thread)."""
        try:
            acc, w_tip, _ = self.teleop.answer(sample)
        except PoseRejected as rej:
            self._reject(rej, sample.stamp_ns)
            return
        self._publish_wrench(sample.stamp_ns, w_tip, acc)
        self._broadcast_tip(acc)
        latency = (time.perf_counter_ns() - sample.received_ns) * 1e-9
        with self._stats_lock:
            self.accepted += 1
            self._win.add("accepted")
            self._latency.add(latency)

    def _on_stale_timer(self):
        """Teleop: stale input -> FAULT; starts the fade timer when there is a fade to publish."""
        if self._fade_timer.is_canceled() and self._fade_step():
            self._fade_timer.reset()
        self._update_operating_state()

    def _on_fade_timer(self):
        if not self._fade_step():
            self._fade_timer.cancel()

    def _fade_step(self):
        """Publish the next wrench of a fade to zero while no pose comes (stamped now, about
        the last pose's tip); False when there is none."""
        w = self.teleop.tick()
        last = self.gate.last
        if w is None or last is None:
            return False
        self._publish_wrench(self.get_clock().now().nanoseconds, w, last)
        with self._stats_lock:
            self.fade_wrenches += 1
        return True

    # -- rerun (optional) -----------------------------------------------------------------
    def _make_recorder(self):
        """A Recorder when rerun_path or rerun_spawn is set, else None; InputError (exit 2)
        if rerun-sdk is missing."""
        if not (self.p["rerun_path"] or self.p["rerun_spawn"]):
            return None
        from corneal_cut_sim.recording import DEFAULT_MESH_RATE_HZ, Recorder, RecordingError
        try:
            rec = Recorder(self.p["rerun_path"] or None, spawn=self.p["rerun_spawn"],
                           mesh_rate_hz=self.p["marker_rate_hz"] or DEFAULT_MESH_RATE_HZ,
                           title=f"{self.get_name()} (live)")
        except RecordingError as exc:
            raise InputError(f"parameters rerun_path / rerun_spawn: {exc}") from exc
        for w in rec.warnings:
            self.get_logger().warning(w)
        if rec.error:
            self.get_logger().error(rec.error)
        else:
            self.get_logger().info(f"rerun recording to {self.p['rerun_path'] or 'a viewer'}")
        return rec

    def _record(self, stamp_ns, wrench_tip):
        """Log the state after an accepted pose (worker thread, model lock held): scalars every
        pose, meshes at marker_rate_hz (the recorder throttles); sim_time = seconds since the
        first recorded pose. A failure stops the recording, never the node."""
        rec = self.recorder
        if rec is None or not rec.active:
            return
        if self._rec_t0_ns is None:
            self._rec_t0_ns = stamp_ns
        try:
            rec.log_state((stamp_ns - self._rec_t0_ns) * 1e-9, wrench_tip, self.session)
        except Exception as exc:  # noqa: BLE001 - the recording is optional
            rec.error = rec.error or f"rerun recording stopped: {type(exc).__name__}: {exc}"
        if rec.error:
            self.get_logger().error(f"{rec.error}; the node goes on without it")
            rec.close()

    def close_recording(self):
        """Finish the rerun recording (idempotent); its error or None."""
        rec = self.recorder
        if rec is None:
            return None
        was_active = rec.active
        error = rec.close()
        if was_active:
            if error:
                self.get_logger().error(error)
            elif rec.path:
                self.get_logger().info(f"wrote {rec.path}: {rec.samples} samples, "
                                       f"{rec.mesh_frames} mesh frames")
        return error

    # -- parameters ---------------------------------------------------------------------
    def _on_set_parameters(self, params):
        from rcl_interfaces.msg import SetParametersResult
        gate_keys = {"max_blade_speed_mm_s": "max_speed_m_s",
                     "max_angular_speed_rad_s": "max_angular_speed_rad_s",
                     "quaternion_tolerance": "quaternion_tol", "max_time_gap_s": "max_time_gap_s"}
        guard_keys = ("max_force_n", "max_force_step_n", "stale_timeout_s", "output_ramp_s")
        # exact: the worker reads the gate under the model lock; teleop: only this thread does
        # (the FE holds the lock for a whole update, the answers must not wait for it)
        with self._model_lock if self.teleop is None else contextlib.nullcontext():
            for prm in params:
                if prm.name in gate_keys:
                    setattr(self.gate, gate_keys[prm.name],
                            float(interface.PARAMETERS[prm.name].to_si(prm.value)))
                    self.p[prm.name] = prm.value
                elif prm.name == "fe_update_max_poses":
                    self.p[prm.name] = prm.value
                    if self.teleop is not None:
                        self.teleop.worker.max_update_poses = float(prm.value)
                elif prm.name in guard_keys:
                    self.p[prm.name] = prm.value
                    if self.teleop is not None:
                        setattr(self.teleop.guard, prm.name.replace("output_", ""),
                                float(prm.value))
        return SetParametersResult(successful=True)

    # -- input (executor thread) --------------------------------------------------------
    def _on_pose(self, msg):
        received = time.perf_counter_ns()
        with self._stats_lock:
            self.received += 1
        self._win.add("received")
        self._rate.event()
        stamp = None
        try:
            stamp = stamp_to_ns(msg.header.stamp.sec, msg.header.stamp.nanosec)
            self._stamp_status.tick(stamp * 1e-9, self._now_s())
            p, o = msg.pose.position, msg.pose.orientation
            sample = self.to_node_frame(PoseSample(
                stamp, msg.header.frame_id, np.array([p.x, p.y, p.z]),
                np.array([o.x, o.y, o.z, o.w]), received))
            if self.teleop is None:  # teleop: the answer runs every check at once
                self.gate.check_static(sample)
        except PoseRejected as rej:
            self._reject(rej, stamp)
            return
        if self.teleop is not None:
            self._answer(sample)
            return
        with self._cv:
            full = len(self._queue) >= self.p["queue_capacity"]
            if not full:
                self._queue.append(sample)
                self._cv.notify()
        if full:
            self._reject(PoseRejected("queue_full", f"{len(self._queue)} poses already wait for "
                                                    f"the solver (queue_capacity)"), stamp)

    def _on_incompatible_type(self, status):
        with self._stats_lock:
            self.incompatible_type_events = int(status.total_count)
        self.get_logger().warning(
            f"a publisher of another type than {POSE_TYPE} is on {self.pose_sub.topic_name}: "
            "its messages are not received")

    def _reject(self, rej, stamp_ns=None):
        """Count and log (first of each reason at once, then at most once a second)."""
        now = time.monotonic()
        self._win.add("rejected." + rej.reason)
        with self._stats_lock:
            self.rejected[rej.reason] += 1
            last, suppressed = self._log_state.get(rej.reason, (-math.inf, 0))
            emit = now - last >= 1.0
            self._log_state[rej.reason] = (now, 0) if emit else (last, suppressed + 1)
        if emit:
            when = f" at stamp {stamp_ns * 1e-9:.6f} s" if stamp_ns is not None else ""
            more = f" (+{suppressed} more since the last report)" if suppressed else ""
            self.get_logger().warning(f"rejected pose{when} [{rej.reason}]: {rej}{more}")

    # -- worker thread ------------------------------------------------------------------
    def _run(self):
        import numba
        numba.set_num_threads(placement.fe_threads(self.p["solver_threads"]))
        while True:
            with self._cv:
                while not self._queue and not self._stop:
                    self._cv.wait(timeout=0.05)
                    if self._snapshot_wanted and not self._queue:
                        break
                if self._stop:
                    return
            with self._model_lock:
                with self._cv:
                    sample = self._queue.popleft() if self._queue else None
                if sample is not None:
                    self._process(sample)
                if self._snapshot_wanted:
                    self._pending = self._snapshot()
                    self._snapshot_wanted = False

    def _process(self, sample):
        """Check, step and publish one pose (worker thread, model lock held)."""
        s = self.session
        try:
            acc = self.gate.check(sample)
            wall0 = time.perf_counter()
            if acc.first:
                if s.blade_inside(acc.tip, acc.rotation):
                    raise PoseRejected("inside_tissue", "the first pose after a reset puts the "
                                       "blade inside the tissue: it must start outside")
                s.place_blade(acc.tip, acc.rotation)
                w = s.wrench()
            else:
                t_model, steps0 = s.time, s.solver.clock[CK_STEPS]
                w = s.advance_to_pose(acc.t_s, acc.tip, acc.rotation)
                wall = time.perf_counter() - wall0
                steps = s.solver.clock[CK_STEPS] - steps0
                if steps > 0:  # not the last, partial step clipped to the pose's time
                    self._step_s = (s.time - t_model) / steps
                with self._stats_lock:
                    for acc_ in (self._window, self._total):
                        acc_[0] += s.time - t_model
                        acc_[1] += wall
        except PoseRejected as rej:
            self._reject(rej, sample.stamp_ns)
            return
        except FEInputError as exc:  # refused by the library: state untouched
            self._reject(PoseRejected("solver_error", str(exc)), sample.stamp_ns)
            return
        except InstabilityError as exc:
            self.last_error = f"{exc}; the model was reset"
            self.get_logger().error(f"FE model failed: {self.last_error}")
            self._reset_locked()  # first, so that poses counted after the failure are kept
            self._reject(PoseRejected("solver_error", self.last_error), sample.stamp_ns)
            self._update_operating_state()
            return
        self.gate.commit(acc)
        w_tip = w
        self._publish_wrench(sample.stamp_ns, w_tip, acc)
        self._broadcast_tip(acc)
        latency = (time.perf_counter_ns() - sample.received_ns) * 1e-9
        self._state_stamp_ns = sample.stamp_ns
        self._model_stats = self._read_model_stats()
        with self._stats_lock:
            self.accepted += 1
            self._win.add("accepted")
            self._version += 1
            self._latency.add(latency)
        if self.recorder is not None:
            self._record(sample.stamp_ns, w_tip)

    def _read_model_stats(self):
        s = self.session
        e = s.energies()
        return {"model_time_s": s.time, "solver_step_s": self._step_s,
                "kinetic_energy_j": e["kinetic"], "internal_energy_j": e["internal"],
                "deleted_elements": s.deleted_elements}

    def _snapshot(self):
        """Copy the tissue state for the markers (model lock held)."""
        s = self.session
        stamp = self._state_stamp_ns
        if stamp is None:
            stamp = self.get_clock().now().nanoseconds
        return _Snapshot(self._version, stamp, s.surface(), s.cut_triangles(),
                         s.blade_triangles())

    # -- reset --------------------------------------------------------------------------
    def _drop_queue(self, reason):
        """Reject the queued poses with ``reason`` (model lock held); their number."""
        with self._cv:
            dropped, self._queue = len(self._queue), collections.deque()
        if dropped:
            self._win.add("rejected." + reason, dropped)
            with self._stats_lock:
                self.rejected[reason] += dropped
            self.get_logger().warning(f"rejected {dropped} queued pose(s) [{reason}]: "
                                      f"discarded by the {reason.removesuffix('d')}")
        return dropped

    def _reset_locked(self):
        """Restore the pressurised state (model lock held); queued poses are rejected."""
        dropped = self._drop_queue("reset")
        self.session.reset()
        self.gate.reset()
        self._state_reset()
        return dropped

    def _state_reset(self):
        """The published state starts again (model lock held): figures, markers cleared."""
        self._state_stamp_ns = None
        self._model_stats = self._read_model_stats()
        with self._stats_lock:
            self._version += 1
        self._pending = None
        self.marker_pub.publish(markers.delete_all(
            _header(self.get_clock().now().nanoseconds, self.frame_id)))
        self._published_version = -1

    def reset(self):
        """Back to the pressurised initial state; returns the number of discarded queued poses.
        Also clears ``last_error`` (the ERROR level of the diagnostics after a solver failure;
        teleop: the FAULT, the output fades from where it is, no jump)."""
        if self.teleop is not None:
            dropped = self.teleop.reset()
            with self._model_lock:
                self._clear_counts()
                self.last_error = ""
                self._state_reset()
            return dropped
        with self._model_lock:
            self._clear_counts()
            self.last_error = ""
            return self._reset_locked()

    def _clear_counts(self):
        """The totals of the diagnostics start again (model lock held): the poses still queued
        count as received (a reset rejects them next)."""
        with self._cv:
            queued = len(self._queue)
        self._win.take()
        with self._stats_lock:
            self.rejected = dict.fromkeys(REASONS, 0)
            self.received, self.accepted, self.fade_wrenches = queued, 0, 0

    def _on_reset(self, request, response):
        dropped = self.reset()
        self._update_operating_state()
        response.success = True
        response.message = (f"pressurised initial state restored; {dropped} queued pose(s) "
                            "discarded; the next pose is placed as the first")
        self.get_logger().info(response.message)
        return response

    # -- markers ------------------------------------------------------------------------
    def _on_marker_timer(self):
        snap = None
        if self._model_lock.acquire(blocking=False):
            try:
                snap = self._snapshot() if self._version != self._published_version \
                    or time.monotonic() - self._published_wall >= MARKER_KEEPALIVE_S else None
            finally:
                self._model_lock.release()
        else:
            self._snapshot_wanted = True
            snap, self._pending = self._pending, None
        if snap is None:
            return
        if snap.version == self._published_version \
                and time.monotonic() - self._published_wall < MARKER_KEEPALIVE_S:
            return
        self.marker_pub.publish(markers.tissue_markers_cdr(
            snap.stamp_ns, self.frame_id, snap.surface, snap.cut, snap.blade,
            self.p["marker_stress_min_pa"], self.p["marker_stress_max_pa"]))
        self._published_version, self._published_wall = snap.version, time.monotonic()

    # -- diagnostics --------------------------------------------------------------------
    def _count_foreign_publishers(self):
        topic = self.resolve_topic_name(POSE_TOPIC)
        infos = self.get_publishers_info_by_topic(topic)
        n = sum(1 for i in infos if i.topic_type != POSE_TYPE)
        if n > self.foreign_publishers:
            types = sorted({i.topic_type for i in infos if i.topic_type != POSE_TYPE})
            self.get_logger().warning(
                f"{n} publisher(s) of {types} on {topic}: not {POSE_TYPE}, "
                "their messages never reach this node")
        self.foreign_publishers = n
        return n

    def diagnostics(self):
        """The counters and model figures as an ordered dict name -> value (also on
        /diagnostics); ``window*`` keys: the counts since the last call (the reporting window),
        the others since start-up or the last ~/reset."""
        foreign = self._count_foreign_publishers()
        win_counts = self._win.take()
        with self._stats_lock:
            n_lat, *latency = self._latency.take()
            if n_lat:  # a window without wrenches (the last message) keeps the last figures
                self._latency_shown = tuple(latency)
            p50, p99, pmax = self._latency_shown
            win, tot = self._window, self._total
            rtf = win[0] / win[1] if win[1] > 0 else math.nan
            rtf_total = tot[0] / tot[1] if tot[1] > 0 else math.nan
            self._window = [0.0, 0.0]
            rejected = dict(self.rejected)
            received, accepted = self.received, self.accepted
            incompatible = self.incompatible_type_events
        with self._cv:
            queued = len(self._queue)
        ms = self._model_stats
        ie = ms["internal_energy_j"]
        out = collections.OrderedDict([
            ("real_time_factor", rtf), ("real_time_factor_total", rtf_total),
            ("model_time_s", ms["model_time_s"]), ("solver_step_s", ms["solver_step_s"]),
            ("kinetic_to_internal_energy", ms["kinetic_energy_j"] / ie if ie > 0 else math.nan),
            ("kinetic_energy_j", ms["kinetic_energy_j"]), ("internal_energy_j", ie),
            ("deleted_elements", ms["deleted_elements"]),
            ("poses_received", received), ("poses_accepted", accepted),
            ("wrenches_published", accepted), ("queue_length", queued),
            ("queue_capacity", self.p["queue_capacity"]),
            ("rejected_total", sum(rejected.values())),
        ])
        for reason in REASONS:
            out[f"rejected.{reason}"] = rejected[reason]
        out.update([("window_poses_received", win_counts.get("received", 0)),
                    ("window_poses_accepted", win_counts.get("accepted", 0)),
                    ("window_rejected_total", sum(v for k, v in win_counts.items()
                                                  if k.startswith("rejected."))),
                    *((f"window.rejected.{r}", win_counts.get(f"rejected.{r}", 0))
                      for r in REASONS),
                    ("window_wrenches_published", win_counts.get("wrenches", 0))])
        out.update([("latency_poses", n_lat), ("latency_p50_s", p50), ("latency_p99_s", p99),
                    ("latency_max_s", pmax), ("skipped_input_time_s", self.gate.skipped_s),
                    ("foreign_type_publishers", foreign),
                    ("incompatible_type_events", incompatible),
                    ("last_error", self.last_error), ("mode", self.mode),
                    ("configured", self.session is not None),
                    ("operating_state", self.operating_state.state)])
        if self.teleop is not None:
            out.update(self._teleop_diagnostics())
        return out

    def _teleop_diagnostics(self):
        core = self.teleop
        w, g = core.worker, core.guard
        (n, model_s, wall_s), (n_tot, model_tot, wall_tot) = w.take_window()
        now = time.monotonic()
        span = now - getattr(self, "_teleop_diag_wall", now)
        self._teleop_diag_wall = now
        return [("state", g.state), ("fault_reason", g.reason),
                ("fe_updates", w.updates), ("fe_update_rate_hz", n / span if span > 0 else
                                            math.nan),
                ("fe_real_time_factor", model_s / wall_s if wall_s > 0 else math.nan),
                ("fe_real_time_factor_total", model_tot / wall_tot if wall_tot > 0 else
                 math.nan),
                ("poses_superseded", w.superseded), ("local_model_age_s", core.model_age_s()),
                ("clamp_active", g.clamp_active), ("clamped_poses", g.clamped),
                ("rate_limit_active", g.rate_limit_active), ("rate_limited_poses",
                                                             g.rate_limited),
                ("fade_wrenches", self.fade_wrenches),
                ("fe_solver_threads", w.solver_threads)]

    def _on_diagnostics_timer(self):
        self._update_operating_state()
        now_s = self._now_s()
        d = self.diagnostics()
        window_s, self._report_s = now_s - self._report_s, now_s
        inp, solver, output = node_diagnostics.statuses(d, REASONS, window_s)
        arr = DiagnosticArray()
        for st in (inp, self._rate.run(now_s), self._stamp_status.run(), solver, output):
            arr.status.append(DiagnosticStatus(
                level=bytes([st.level]), name=f"{self.get_name()}: {st.name}",
                message=st.message, hardware_id="corneal_cut_sim",
                values=[KeyValue(key=k, value=(f"{v:.6g}" if isinstance(v, float) else str(v)))
                        for k, v in st.values]))
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)

    # -- shutdown -----------------------------------------------------------------------
    def destroy_node(self):
        self._cleanup()
        return super().destroy_node()


class CuttingNode(CuttingCore, Node):
    """The cutting node as a plain rclpy node: configured and active once built. See the
    module docstring and :class:`CuttingCore`."""

    def __init__(self, node_name="cutting_node", *, session=None, **kwargs):
        Node.__init__(self, node_name, **kwargs)
        self._declare()
        self._configure(session)
        self._activate()


class CuttingLifecycleNode(CuttingCore, LifecycleNode):
    """The cutting node as a managed (lifecycle) node, same parameters and topics.
    ``configure`` builds and pressurises the eye (compiling the kernels on a first run, is_busy
    meanwhile) and opens the outputs; ``activate`` subscribes to the poses and enables the
    outputs; ``deactivate`` stops both and keeps the model's state; ``cleanup`` frees it.
    /diagnostics and the operating state are published in every state."""

    def __init__(self, node_name="cutting_node", *, session=None, **kwargs):
        LifecycleNode.__init__(self, node_name, **kwargs)
        self._given_session = session
        self._declare()

    def _output_publisher(self, msg_type, topic):
        return self.create_lifecycle_publisher(msg_type, topic.name, qos_profile(topic.qos),
                                               qos_overriding_options=_overridable())

    def on_configure(self, state):
        try:
            self._configure(self._given_session)
        except CornealCutSimError as exc:
            self.get_logger().error(f"configure failed: {exc}")
            self._cleanup()
            return TransitionCallbackReturn.FAILURE
        if self.teleop is not None and getattr(self, "place_executor", False):
            self.place_executor_thread()  # this callback runs on the executor's thread
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state):
        result = super().on_activate(state)  # the outputs first: no answer is lost
        self._activate()
        return result

    def on_deactivate(self, state):
        self._deactivate()  # the input first: nothing is answered into a disabled output
        return super().on_deactivate(state)

    def on_cleanup(self, state):
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state):
        self._cleanup()
        return TransitionCallbackReturn.SUCCESS


def main(args=None, node_class=None):
    """Console script ``cutting_node``: spin the node until Ctrl-C (``node_class``: default
    :class:`CuttingNode`)."""
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = (node_class or CuttingNode)()
        except (CornealCutSimError, InvalidParameterValueException,
                InvalidParameterTypeException) as exc:
            print(f"cutting_node: error: {exc}", file=sys.stderr)
            return 2
        node.place_executor = True
        if node.teleop is not None:
            node.place_executor_thread()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0


def lifecycle_main(args=None):
    """Console script ``cutting_lifecycle_node``: the managed node, unconfigured until a
    lifecycle manager (or ``ros2 lifecycle set``) configures and activates it."""
    return main(args, CuttingLifecycleNode)


if __name__ == "__main__":
    raise SystemExit(main())
