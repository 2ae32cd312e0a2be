"""`replay`: publish a bag's keratome poses through the cutting node over real DDS and record
what it answers.

    bag --(read all, check)--> harness --/clock, /keratome/measured_cp--> node (use_sim_time)
    OUT_BAG <--(rosbags, atomic)-- harness <--/keratome/tissue_cf, /cornea/markers, /diagnostics--

* The whole bag is read and checked first (:func:`~corneal_cut_sim.bags.reading.read_pose_bag`):
  a missing pose topic or a damaged file stops the replay before the node is started.
* The node runs as a separate process by default (``python -m corneal_cut_sim.node --ros-args
  -p use_sim_time:=true -p mode:=exact``: one FE-exact wrench per pose, in order; inheriting
  ROS_DOMAIN_ID etc.), or in this process (`in_process`).
* /clock is published from the bag timestamps just before each pose (the bag's own /clock topic
  is not replayed). Only the pose topic is replayed.
* Real-time mode (`rate`): pose k goes out at wall time (t_k - t_0) / rate; poses the node cannot
  take in time are queued or refused by the node's own rule (its diagnostics count them).
  Fast mode: pose k goes out once the wrench of pose k-1 has arrived, or the node's diagnostics
  counted one more rejected pose, so nothing is lost however slow the machine is.
* After the last pose the harness keeps /clock running past the bag's end (no more poses) until
  every pose is answered (a wrench, or a rejection counted in the node's diagnostics, which
  run on simulated time), then `flush_s` more, so the final markers and diagnostics come out.
* Recorded messages are kept in memory as received (serialized CDR) and written at the end into
  OUT_BAG through a temporary folder renamed into place. Bag timestamps are the simulated clock
  when the message arrived. If the node dies or stops answering, what was recorded is still
  written, with ``partial`` in the bag's custom_data and in the summary, and the replay fails.
* The `replay` command prints a summary with the PQRST features of the axial force (over the
  insertion and hold) and draws the force curve into ``OUT_BAG/force_curve.png``.
* Progress on a terminal (:mod:`corneal_cut_sim.progress`): a spinner while the node starts (it
  builds the pressurised eye, minutes on a first run), then a bar of the poses.

rclpy is imported here only (the rest of :mod:`corneal_cut_sim.bags` runs without ROS).
"""
import math
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from corneal_cut_sim import outputs, progress
from corneal_cut_sim.bags.errors import BagError, ReplayError
from corneal_cut_sim.bags.reading import read_pose_bag
from corneal_cut_sim.bags.summary import (DIAGNOSTICS_TOPIC, MARKERS_TOPIC, RECORDED_TYPES,
                                          WRENCH_TOPIC,
                                          ReplayResult, Wrench, diagnostic_values, rejected_total)
from corneal_cut_sim.bags.writer import CLOCK_TOPIC, POSE_TOPIC, SCENARIO_KEY, AtomicBag, add_topic
from corneal_cut_sim.interface import MEASURED_CF, PHYSICS, node_arguments, parameter_values

#: custom_data key of an output bag that holds only part of the replay
PARTIAL_KEY = "corneal_cut_sim.partial"
#: the force curve's figure, written into the output bag's folder
FORCE_CURVE_PNG = "force_curve.png"


#: the replayed node's own settings: the bag's clock, and one FE-exact wrench per pose in order
#: (mode exact; the node's default, teleop, answers from a local model), before node_args
REPLAY_NODE_ARGS = ("-p", "use_sim_time:=true", "-p", "mode:=exact")


def default_node_command(node_args=()):
    """The node as a separate process, on this interpreter, with simulated time, exact mode."""
    return [sys.executable, "-m", "corneal_cut_sim.node", "--ros-args", *REPLAY_NODE_ARGS,
            *node_args]


def scenario_node_args(scenario):
    """Node arguments (``-p name:=value`` ...) that give the node the physics of `scenario` (an
    InsertionConfig, or its dict as make-bags stores it): every parameter of
    :data:`corneal_cut_sim.interface.PHYSICS` (IOP, mesh, material, geometry, keratome, mass
    scaling, damping, contact, friction), in the node's units; a field the scenario lacks is
    left unset (the node's config files supply it)."""
    return node_arguments(parameter_values(scenario))


def bag_scenario_node_args(bag, log=None):
    """:func:`scenario_node_args` of the scenario make-bags stored in `bag` (a PoseBag); says
    through log which physics fields it lacks. BagError if it holds no scenario."""
    scenario = bag.scenario()
    if not isinstance(scenario, dict):
        raise BagError(f"bag {bag.path} holds no scenario (custom_data {SCENARIO_KEY!r}): it "
                       "was not made by make-bags")
    try:
        args = scenario_node_args(scenario)
    except (TypeError, ValueError) as exc:
        raise BagError(f"bag {bag.path}: its stored scenario is malformed: {exc}") from exc
    missing = sorted(set(PHYSICS) - set(parameter_values(scenario)))
    if missing and log:
        log(f"replay: the bag's scenario lacks {', '.join(missing)}: the node takes them from "
            "its config files")
    return args


class _Recorder:
    """The harness's rclpy node: publishes /clock and poses, records the node's answers."""

    def __init__(self, context, pose_topic):
        import rclpy
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from rosgraph_msgs.msg import Clock
        from geometry_msgs.msg import PoseStamped
        self._rclpy = rclpy
        self.node = rclpy.create_node("bag_replay", context=context,
                                      start_parameter_services=False)
        self.clock_pub = self.node.create_publisher(
            Clock, CLOCK_TOPIC, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.pose_pub = self.node.create_publisher(
            PoseStamped, pose_topic,
            QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE))
        self.cond = threading.Condition()
        self.clock_ns = 0
        self.messages = []          # (topic, log_ns, data)
        self.wrenches = []          # Wrench, arrival order
        self.wrench_wall = {}       # stamp_ns -> monotonic arrival (first)
        self.diagnostics = []       # (wrenches so far, values)
        self.rejected = 0
        self.last_answer = time.monotonic()  # last wrench or newly counted rejection
        self._subs = {}
        self._clock_type = Clock

    # -- subscriptions matched to the node's publishers ---------------------------------------
    def try_subscribe(self):
        """Subscribe to every recorded topic whose publisher has been discovered, with its
        reliability and durability. True once the wrench topic is subscribed."""
        from rclpy.qos import HistoryPolicy, QoSProfile
        for topic, type_name in RECORDED_TYPES.items():
            if topic in self._subs:
                continue
            infos = self.node.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            offered = infos[0].qos_profile
            qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10000,
                             reliability=offered.reliability, durability=offered.durability)
            msg_type = _msg_class(type_name)
            self._subs[topic] = self.node.create_subscription(
                msg_type, topic, lambda data, t=topic: self._on_message(t, data), qos, raw=True)
        return WRENCH_TOPIC in self._subs

    def _on_message(self, topic, data):
        now = time.monotonic()
        with self.cond:
            self.messages.append((topic, self.clock_ns, bytes(data)))
            if topic == WRENCH_TOPIC:
                w = Wrench.from_cdr(data)
                self.wrenches.append(w)
                self.wrench_wall.setdefault(w.stamp_ns, now)
                self.last_answer = now
            elif topic == DIAGNOSTICS_TOPIC:
                try:
                    values = diagnostic_values(data)
                except Exception:  # noqa: BLE001 - recorded anyway; not for the summary
                    values = {}
                self.diagnostics.append((len(self.wrenches), values))
                total = rejected_total(values)
                if total > self.rejected:
                    self.rejected = total
                    self.last_answer = now
            self.cond.notify_all()

    # -- publishing -------------------------------------------------------------------------
    def publish_clock(self, ns):
        from builtin_interfaces.msg import Time
        msg = self._clock_type()
        msg.clock = Time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)
        with self.cond:
            self.clock_ns = int(ns)
        self.clock_pub.publish(msg)

    def publish_pose(self, data):
        self.pose_pub.publish(data)  # serialized PoseStamped, as recorded


def _msg_class(type_name):
    pkg, _, name = type_name.split("/")
    module = __import__(f"{pkg}.msg", fromlist=[name])
    return getattr(module, name)


class _NodeProcess:
    """The node as a child process; its output goes to a log file."""

    def __init__(self, command):
        fd, self.log_path = tempfile.mkstemp(prefix="cutting_node-", suffix=".log")
        self._log = os.fdopen(fd, "w")
        self.command = list(command)
        self.proc = subprocess.Popen(self.command, stdout=self._log, stderr=subprocess.STDOUT,
                                     env=dict(os.environ), start_new_session=True)

    def alive(self):
        return self.proc.poll() is None

    def log_tail(self, n=30):
        try:
            return "\n".join(Path(self.log_path).read_text(errors="replace").splitlines()[-n:])
        except OSError:
            return ""

    def describe_exit(self):
        return f"the node exited with code {self.proc.returncode}; {self.log_note()}"

    def log_note(self):
        """One line: where the node's log is kept and its last line (the error, mostly)."""
        tail = self.log_tail(1).strip()
        return f"its log is {self.log_path}" + (f", ending: {tail}" if tail else "")

    def stop(self, keep_log=False):
        if self.alive():
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.terminate()
                try:
                    self.proc.wait(timeout=5)
                except subprocess.TimeoutExpired:
                    self.proc.kill()
                    self.proc.wait()
        self._log.close()
        if not keep_log:
            try:
                os.unlink(self.log_path)
            except OSError:
                pass


class _InProcessNode:
    """The node in this process, spun by its own executor thread."""

    def __init__(self, context, node_args=()):
        from rclpy.executors import SingleThreadedExecutor
        from corneal_cut_sim import node as node_module
        args = ["--ros-args", *REPLAY_NODE_ARGS, *node_args]
        make = getattr(node_module, "make_node", None)
        if make is not None:
            self.node = make(context=context, cli_args=args)
        else:
            self.node = node_module.CuttingNode(context=context, cli_args=args)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.error = None
        self.thread = threading.Thread(target=self._spin, name="cutting_node", daemon=True)
        self.thread.start()
        self.log_path = None

    def _spin(self):
        try:
            self.executor.spin()
        except Exception as exc:  # noqa: BLE001 - reported by alive() / describe_exit()
            if self.node.context.ok():
                self.error = exc

    def alive(self):
        return self.thread.is_alive() and self.error is None

    def describe_exit(self):
        return f"the in-process node stopped: {self.error!r}"

    def log_note(self):
        return "its log is on this process's stderr"

    def stop(self, keep_log=False):
        self.executor.shutdown(timeout_sec=5)
        self.thread.join(timeout=10)
        try:
            self.node.destroy_node()
        except Exception:  # noqa: BLE001
            pass


def replay(bag_path, out_path, rate=1.0, fast=False, in_process=False, storage=None,
           node_args=(), node_command=None, timeout_s=120.0, start_timeout_s=180.0,
           flush_s=1.1, pose_topic=POSE_TOPIC, log=None, bag_scenario=False):
    """Replay `bag_path` through the node and record its answer into `out_path`.
    Returns a :class:`ReplayResult`. Raises BagError for a bag that cannot be read and
    OutputPathError for an output that cannot be written or exists (both before anything
    runs), ReplayError if the node does not come up, dies, or answers nothing for timeout_s
    (after writing what was recorded)."""
    log = log or (lambda text: print(text, file=sys.stderr))
    if not fast and not (math.isfinite(rate) and rate > 0):
        raise BagError(f"--rate must be positive, got {rate!r}")
    bag = read_pose_bag(bag_path, topic=pose_topic, log=lambda text: log(f"warning: {text}"))
    if bag_scenario:
        node_args = bag_scenario_node_args(bag, log) + list(node_args)
    out_path = outputs.claim_file(out_path, "--out")
    storage = storage or bag.storage

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    context = rclpy.Context()
    rclpy.init(context=context)
    rec = executor = spinner = node = None
    result = ReplayResult(bag, "fast" if fast else f"real-time x{rate:g}")
    failure = None
    finished = False
    try:
        rec = _Recorder(context, pose_topic)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(rec.node)
        spinner = threading.Thread(target=executor.spin, name="bag_replay", daemon=True)
        spinner.start()
        if in_process:
            node = _InProcessNode(context, node_args)
        else:
            node = _NodeProcess(node_command or default_node_command(node_args))
        where = "in process" if in_process else "separate process"
        log(f"replay: waiting for the node ({where})")
        with progress.stage("replay: the node builds the pressurised eye"):
            _wait_for_node(rec, node, pose_topic, start_timeout_s)
        rec.publish_clock(int(bag.log_ns[0]))
        time.sleep(0.2)  # the node's clock subscription takes the first /clock
        bar = progress.bar(len(bag), "replay: poses answered" if fast else "replay: poses sent",
                           unit="pose")
        try:
            if fast:
                _send_fast(rec, node, bag, result, timeout_s, bar.update)
            else:
                _send_real_time(rec, node, bag, result, rate, bar.update)
            bar.close()
            with progress.stage("replay: waiting for the node's last answers"):
                _drain(rec, node, bag, timeout_s, flush_s)
            if not fast:
                with rec.cond:
                    arrivals = dict(rec.wrench_wall)
                result.latency_s = [arrivals[s] - t for s, t in result.sent_at.items()
                                    if s in arrivals]
                last = max((arrivals[s] for s in result.sent_at if s in arrivals),
                           default=time.monotonic())
                result.wall_s = last - result.t_start
        except ReplayError as exc:
            failure = exc
        finally:
            bar.close()
        finished = True
    finally:
        if node is not None:
            node.stop(keep_log=failure is not None or not finished)
        if executor is not None:
            executor.shutdown(timeout_sec=5)
        if spinner is not None:
            spinner.join(timeout=10)
        try:
            rclpy.shutdown(context=context)
        except Exception:  # noqa: BLE001 - already shut down
            pass
    with rec.cond:
        messages = list(rec.messages)
        result.wrenches = list(rec.wrenches)
        result.diagnostics = list(rec.diagnostics)
    result.markers = [(t, d) for topic, t, d in messages if topic == MARKERS_TOPIC]
    if failure is not None:
        result.partial = str(failure).splitlines()[0]
    result.counts = _write_output(out_path, storage, messages, bag, result.partial)
    result.out_path = out_path
    if failure is not None:
        raise ReplayError(f"{failure} (what was recorded is in {out_path})") from failure
    return result


def _wait_for_node(rec, node, pose_topic, timeout_s):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not node.alive():
            raise ReplayError(f"the node did not start: {node.describe_exit()}")
        ready = rec.try_subscribe()
        if ready and rec.pose_pub.get_subscription_count() > 0 and rec.node.count_subscribers(
                CLOCK_TOPIC) > 0:
            # give the remaining publishers (markers, diagnostics) a moment to be discovered
            t_extra = time.monotonic() + 1.0
            while time.monotonic() < t_extra and len(rec._subs) < len(RECORDED_TYPES):
                time.sleep(0.05)
                rec.try_subscribe()
            time.sleep(0.3)  # let the matched subscriptions settle
            return
        time.sleep(0.05)
    raise ReplayError(f"the node did not subscribe to {pose_topic} and publish {WRENCH_TOPIC} "
                      f"within {timeout_s:g} s; {node.log_note()}")


def _check_alive(node, rec, waited_from, timeout_s, what):
    if not node.alive():
        raise ReplayError(f"while {what}: {node.describe_exit()}")
    if time.monotonic() - max(waited_from, rec.last_answer) > timeout_s:
        raise ReplayError(f"the node answered nothing for {timeout_s:g} s while {what}")


def _send_fast(rec, node, bag, result, timeout_s, done=lambda: None):
    """Pose k once pose k-1 is answered. A pose without a wrench after `patience` (10 x the
    slowest answer so far, at least 1 s) may have been rejected (the node's sim-time diagnostics
    only tell later): the next pose goes out then; the node's FIFO keeps the order. done():
    called once per pose answered or given up on (progress)."""
    t_start = time.monotonic()
    with rec.cond:
        rec.last_answer = t_start
    slowest = 0.0
    for k in range(len(bag)):
        stamp = int(bag.stamp_ns[k])
        with rec.cond:
            rejected_before = rec.rejected
        rec.publish_clock(int(bag.log_ns[k]))
        sent = time.monotonic()
        rec.publish_pose(bag.cdr[k])
        patience = max(1.0, 10.0 * slowest)
        with rec.cond:
            while stamp not in rec.wrench_wall and rec.rejected == rejected_before:
                if time.monotonic() - sent > patience:
                    break
                rec.cond.wait(timeout=0.1)
                _check_alive(node, rec, t_start, timeout_s, f"waiting for the answer to pose {k}")
            if stamp in rec.wrench_wall:
                result.latency_s.append(rec.wrench_wall[stamp] - sent)
                slowest = max(slowest, rec.wrench_wall[stamp] - sent)
        done()
    result.wall_s = time.monotonic() - t_start


def _send_real_time(rec, node, bag, result, rate, done=lambda: None):
    """Pose k at wall time (t_k - t_0) / rate after the first; done() after each (progress)."""
    t0_ns = int(bag.log_ns[0])
    t_start = time.monotonic()
    result.sent_at = {}
    for k in range(len(bag)):
        due = t_start + (int(bag.log_ns[k]) - t0_ns) * 1e-9 / rate
        while True:
            left = due - time.monotonic()
            if left <= 0:
                break
            if left > 0.0015:
                time.sleep(min(left - 0.001, 0.01))
        if k % 200 == 0 and not node.alive():
            raise ReplayError(f"while sending pose {k}: {node.describe_exit()}")
        rec.publish_clock(int(bag.log_ns[k]))
        result.sent_at[int(bag.stamp_ns[k])] = time.monotonic()
        rec.publish_pose(bag.cdr[k])
        done()
    result.t_start = t_start


def _drain(rec, node, bag, timeout_s, flush_s, step_ns=50_000_000):
    """Wait until every pose is answered (a wrench with its stamp, or counted rejected by the
    node's diagnostics), running /clock on past the last pose so that the node's sim-time
    timers (diagnostics, markers) still fire; then flush_s more of simulated time."""
    stamps = {int(s) for s in bag.stamp_ns}
    t = int(bag.log_ns[-1])
    waited_from = time.monotonic()
    done_at = None
    while True:
        with rec.cond:
            answered = len(stamps.intersection(rec.wrench_wall)) + rec.rejected
        if done_at is None and answered >= len(bag):
            done_at = t
        if done_at is not None and t - done_at >= flush_s * 1e9:
            break
        if done_at is None:
            _check_alive(node, rec, waited_from, timeout_s,
                         f"waiting for the node to answer the last poses ({answered} of "
                         f"{len(bag)} answered)")
        t += step_ns
        rec.publish_clock(t)
        time.sleep(0.02)
    time.sleep(0.2)  # the last timer callbacks' messages


def _write_output(out_path, storage, messages, bag, partial):
    """Write the recorded messages (topic, log_ns, data) into out_path; {topic: count}."""
    counts = {t: 0 for t in RECORDED_TYPES}
    try:
        with AtomicBag(out_path, storage) as w:
            conns = {t: add_topic(w, t, name) for t, name in RECORDED_TYPES.items()}
            w.set_custom_data("corneal_cut_sim.replay_of", str(bag.path))
            if partial:
                w.set_custom_data(PARTIAL_KEY, partial)
            for topic, log_ns, data in sorted(messages, key=lambda m: m[1]):
                w.write(conns[topic], int(log_ns), data)
                counts[topic] += 1
    except OSError as exc:
        raise BagError(f"cannot write {out_path}: {exc}") from exc
    return counts


def _iop_pa(args, bag):
    """The IOP the node ran with (for the recording's annotation): the scenario of `bag` (the
    replayed PoseBag) with --bag-scenario, then any ``iop_mmhg:=`` among --node-arg, else the
    node's default."""
    from corneal_cut_sim.units import mmhg_to_pa
    iop = None
    if getattr(args, "bag_scenario", False):
        try:
            iop = float(bag.scenario()["iop_pa"])
        except Exception:  # noqa: BLE001 - only the annotation
            iop = None
    for a in getattr(args, "node_arg", []) or []:
        if a.startswith("iop_mmhg:="):
            try:
                iop = mmhg_to_pa(float(a.split(":=", 1)[1]))
            except ValueError:
                pass
    if iop is None:
        from corneal_cut_sim.node import PARAMETERS
        iop = mmhg_to_pa(PARAMETERS["iop_mmhg"][0])
    return iop


def _plot(args, result):
    """OUT/force_curve.png (OUT, the output bag's folder): the axial force over the insertion
    and hold against insertion and time, PQRST points marked, with the paper's values for the
    bag's scenario (its velocity, the node's IOP) where the bag has one. OutputPathError if it
    cannot be written (the bag and the CSV are written already)."""
    from corneal_cut_sim.figures import plot_run
    from corneal_cut_sim.paper import paper_reference
    trace = result.insertion_trace()
    if len(trace) < 2:
        print("  no force curve to plot (fewer than 2 wrenches matched a pose)")
        return
    scen = result.bag.scenario() or {}
    ref = (paper_reference(float(scen["velocity_m_s"]), _iop_pa(args, result.bag))
           if "velocity_m_s" in scen else None)
    path = Path(args.out) / FORCE_CURVE_PNG
    with outputs.writing(path):
        plot_run(trace, path, title=f"replay of {args.bag} ({result.mode} mode)", reference=ref)
    print(f"  wrote {path}")


def _record(args, result):
    """--rerun / --spawn: the recording of the replay (after the bag and the CSV are written).
    Raises RecordingError if it could not be made."""
    from corneal_cut_sim.bags.to_rerun import read_measured, record_replay
    from corneal_cut_sim.recording import finish_recording, recorder_from_args
    rec = recorder_from_args(args, title=f"replay of {args.bag}",
                             iop_pa=_iop_pa(args, result.bag))
    try:
        measured = read_measured(args.bag)
    except Exception as exc:  # noqa: BLE001 - the bag was read once already; report, go on
        print(f"warning: cannot read {MEASURED_CF.name} from {args.bag}: {exc}",
              file=sys.stderr)
        measured = []
    try:
        record_replay(rec, result, result.markers, measured)
    except Exception as exc:  # noqa: BLE001 - a bad marker message: the outputs are written
        rec.error = rec.error or f"cannot build the rerun recording: {type(exc).__name__}: {exc}"
    finish_recording(rec)


def main(args):
    """The `replay` subcommand (args from :mod:`corneal_cut_sim.bags.commands`). Raises
    BagError, OutputPathError or RecordingError before the node starts, ReplayError if the node
    fails (the output bag holds what was recorded), RecordingError last if the recording fails
    (the bag and the CSV are written)."""
    from corneal_cut_sim.recording import RecordingError, claim_cli_output, import_rerun
    from corneal_cut_sim.scenario.trace import write_csv
    recording = bool(getattr(args, "rerun", None) or getattr(args, "spawn", False))
    if recording:  # rerun missing or a bad rate: say so before anything runs
        import_rerun()
        if not args.rerun_mesh_hz > 0:
            raise RecordingError(f"--rerun-mesh-hz must be positive, got {args.rerun_mesh_hz}")
    if args.csv:
        outputs.claim_file(args.csv, "--csv")
    claim_cli_output(args)
    try:
        result = replay(args.bag, args.out, rate=args.rate, fast=args.fast,
                        in_process=args.in_process, storage=args.storage,
                        node_args=args.node_arg, timeout_s=args.timeout_s,
                        bag_scenario=args.bag_scenario)
    except ReplayError as exc:
        if not recording:
            raise
        raise ReplayError(f"{exc}; no rerun recording was written (the replay did not "
                          "finish)") from exc
    print(result.summary())
    if args.csv:
        with outputs.writing(args.csv):
            write_csv(args.csv, result.trace())
        print(f"  wrote {args.csv}")
    _plot(args, result)
    if recording:  # last: a failed recording loses neither the bag nor the CSV
        _record(args, result)
    return 0
