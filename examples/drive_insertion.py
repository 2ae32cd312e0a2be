"""Drive the cutting node over one straight keratome insertion and plot the force it returns.

Start the node first (same ROS_DOMAIN_ID), then run this script:

    python -m corneal_cut_sim node --ros-args -p mode:=exact    # or: cutting_node ...
    python examples/drive_insertion.py --travel-mm 4 --speed-mm-s 2 --out force.png

The blade starts 0.2 mm outside the cornea at the default entry point (msg_docs/eye_frame.md)
and moves along its own +x axis at constant speed. The poses are stamped at a fixed rate; the
node (mode exact) steps its model from stamp to stamp, so the wall clock does not matter. The next pose is
sent once the wrench of the previous one has arrived: none is lost however slow the model is.
"""
import argparse
import csv
import sys
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, WrenchStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy
from scipy.spatial.transform import Rotation

from corneal_cut_sim.scenario.insertion import InsertionConfig, insertion_start_pose


def spin_until(node, done, timeout_s, what):
    """Spin the node until done() is true; exit with a message after timeout_s."""
    deadline = time.monotonic() + timeout_s
    while not done():
        if time.monotonic() > deadline:
            sys.exit(f"error: {what} within {timeout_s:g} s")
        rclpy.spin_once(node, timeout_sec=0.1)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--travel-mm", type=float, default=4.0, help="insertion past the surface (mm)")
    p.add_argument("--speed-mm-s", type=float, default=2.0, help="blade speed (mm/s)")
    p.add_argument("--rate-hz", type=float, default=200.0, help="pose rate (Hz)")
    p.add_argument("--out", default="force_vs_insertion.png", help="PNG of the force curve")
    p.add_argument("--csv", help="also write the samples (stamp, insertion, axial force) here")
    p.add_argument("--timeout-s", type=float, default=120.0, help="longest wait for the node")
    args = p.parse_args(argv)

    cfg = InsertionConfig()  # the node's default eye and entry point
    tip0, axis, rotation = insertion_start_pose(cfg)  # eye frame, m; outside the tissue
    qx, qy, qz, qw = (float(v) for v in Rotation.from_matrix(rotation).as_quat())
    path_m = cfg.approach_m + args.travel_mm * 1e-3  # approach, then insertion
    n = int(round(path_m / (args.speed_mm_s * 1e-3) * args.rate_hz)) + 1

    rclpy.init()
    node = rclpy.create_node("drive_insertion")
    wrenches = {}  # stamp (ns) -> WrenchStamped
    sub = node.create_subscription(
        WrenchStamped, "/keratome/tissue_cf",
        lambda m: wrenches.setdefault(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m),
        QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
    pub = node.create_publisher(PoseStamped, "/keratome/measured_cp", 100)  # reliable
    rows = []  # (stamp ns, insertion m, axial force N)
    try:
        print("waiting for the cutting node ...", flush=True)
        spin_until(node, lambda: pub.get_subscription_count() and sub.get_publisher_count(),
                   args.timeout_s, "no cutting node found")
        t0_ns = node.get_clock().now().nanoseconds
        for k in range(n):
            s = min(k / args.rate_hz * args.speed_mm_s * 1e-3, path_m)  # distance moved (m)
            msg = PoseStamped()
            msg.header.frame_id = "eye"
            stamp = t0_ns + k * int(round(1e9 / args.rate_hz))
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, 10**9)
            pos = msg.pose.position
            pos.x, pos.y, pos.z = (float(v) for v in tip0 + s * axis)
            o = msg.pose.orientation
            o.x, o.y, o.z, o.w = qx, qy, qz, qw
            pub.publish(msg)
            spin_until(node, lambda: stamp in wrenches, args.timeout_s,
                       f"no wrench for pose {k} (rejected? see /diagnostics)")
            f = wrenches[stamp].wrench.force
            axial = -float(np.dot([f.x, f.y, f.z], axis))  # positive resists insertion
            rows.append((stamp, s - cfg.approach_m, axial))
            if k % 50 == 0 or k == n - 1:
                print(f"pose {k + 1}/{n}: insertion {rows[-1][1] * 1e3:6.3f} mm, "
                      f"axial force {axial:.4f} N", flush=True)
    finally:
        node.destroy_node()
        rclpy.shutdown()

    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            csv.writer(fh).writerows([("stamp_ns", "insertion_m", "axial_force_n"), *rows])
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    x, force = np.array([r[1] for r in rows]) * 1e3, np.array([r[2] for r in rows])
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(x, force)
    ax.set(xlabel="insertion past the surface (mm)", ylabel="axial force on the blade (N)",
           title=f"cutting node, {args.speed_mm_s:g} mm/s, {args.rate_hz:g} Hz poses")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(args.out, dpi=120)
    i = int(np.argmax(force))
    print(f"{n} poses, {len(rows)} wrenches; largest force {force[i]:.4f} N at {x[i]:.3f} mm; "
          f"wrote {args.out}")


if __name__ == "__main__":
    main()
