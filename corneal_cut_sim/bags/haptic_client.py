"""`bench --haptic` over DDS: the node as its own process in mode teleop, fed a 1 kHz insertion
by this process with wall-clock stamps (each pose where the hand is at its stamp); latency =
wrench arrival - stamp (both wall clock). Unanswered poses are counted (the node's diagnostics
name a rejection's reason)."""
import os
import subprocess
import sys
import threading
import time

from corneal_cut_sim.haptic.bench import CpuMeter, RATE_HZ, insertion_poses, pace, percentiles_ms
from corneal_cut_sim.haptic.placement import realtime_priority


def over_dds(cfg, seconds, progress, start_timeout_s=180.0):
    """The node as its own process (teleop), fed at 1 kHz with wall-clock stamps."""
    import rclpy
    from geometry_msgs.msg import PoseStamped, WrenchStamped
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from corneal_cut_sim import interface
    tips, _, quat = insertion_poses(cfg, seconds)
    start, step = tips[0], (tips[1] - tips[0]) * RATE_HZ   # m, m/s
    cmd = [sys.executable, "-m", "corneal_cut_sim.node", "--ros-args", "-r",
           "__node:=cutting_node_bench_haptic", "-p", "marker_rate_hz:=0.0", "-p", "mode:=teleop"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env=dict(os.environ))
    # the client stands for a haptic master: real-time priority where granted (its executor
    # thread, started below, inherits it), normal scheduling again afterwards
    rt = realtime_priority(10)
    ctx = Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("bench_haptic_client", context=ctx)
    got = {}

    def on_wrench(msg):
        t = time.time_ns()
        got[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = t
    node.create_subscription(WrenchStamped, interface.WRENCH.name, on_wrench, 1000)
    pub = node.create_publisher(PoseStamped, interface.POSE.name, 1000)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    spin = threading.Thread(target=ex.spin, daemon=True)
    spin.start()
    rep = {}
    try:
        with progress.stage("bench --haptic: starting the node process"):
            t_end = time.monotonic() + start_timeout_s
            while not (pub.get_subscription_count() and node.count_publishers(
                    interface.WRENCH.name)) and time.monotonic() < t_end and proc.poll() is None:
                time.sleep(0.05)
            time.sleep(1.0)   # the node's model is built before it subscribes; settle
        if proc.poll() is not None or not pub.get_subscription_count():
            return {"error": "the node process did not come up"}
        n = len(tips)
        sent = []
        bar = progress.bar(n, "bench --haptic: 1 kHz over DDS", unit="pose")
        cpu = CpuMeter().start()
        t0 = time.perf_counter()
        for k in range(n):
            pace(t0 + k / RATE_HZ)
            m = PoseStamped()
            m.header.frame_id = "eye"
            stamp = time.time_ns()
            if k == 0:
                stamp0 = stamp
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(stamp, 1_000_000_000)
            p, o = m.pose.position, m.pose.orientation
            # the hand at its stamp: a late publish is a later pose, never a jump (too_fast)
            p.x, p.y, p.z = (float(v) for v in start + step * ((stamp - stamp0) * 1e-9))
            o.x, o.y, o.z, o.w = (float(v) for v in quat)
            pub.publish(m)
            sent.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            if k % 100 == 0:
                bar.update(100 if k else 1)
        cpu_pct = cpu.stop()
        t_end, seen = time.monotonic() + 10.0, -1
        while len(got) != seen and time.monotonic() < t_end:   # stragglers
            seen = len(got)
            time.sleep(0.5)
        bar.close()
        lat = [(got[s] - s) * 1e-9 for s in sent if s in got]
        p50, p99, pmax = percentiles_ms(lat)
        rep = {"poses": n, "answered": len(lat), "unanswered": n - len(lat),
               "latency_p50_ms": p50, "latency_p99_ms": p99, "latency_max_ms": pmax,
               "cpu_percent_per_core": cpu_pct, "latency_s": lat, "client_sched_fifo": rt}
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        if rt:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return rep
