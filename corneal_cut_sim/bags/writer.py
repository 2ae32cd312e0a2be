"""`make-bags`: rosbag2 bags of commanded insertions, written with `rosbags` (no rclpy).

Each bag holds `/keratome/measured_cp` (geometry_msgs/msg/PoseStamped, frame `eye`, the blade
tip) and `/clock` (rosgraph_msgs/msg/Clock), one of each per sample, the clock first; the bag
timestamp of both is the pose stamp. The scenario (every InsertionConfig field, SI) and the
trajectory parameters are stored in the bag's metadata `custom_data` as YAML, so a replay can
compare with `simulate` on the same scenario. Bags are written to a temporary folder next to
the target and renamed into place: an interrupted run leaves no half bag under the real name.

Layout as ``ros2 bag record`` leaves it (so ``ros2 bag reindex`` finds the files): one data file
``<bag>_0.mcap`` / ``<bag>_0.db3`` (``.zstd`` appended in file compression), metadata version 9
with ``ros_distro: jazzy`` and each topic's ``offered_qos_profiles`` from the interface table.
"""
import dataclasses
import functools
import os
import re
import shutil
import tempfile
from pathlib import Path

import yaml

from corneal_cut_sim.bags import qos
from corneal_cut_sim.bags.errors import BagError
from corneal_cut_sim.bags.trajectory import DEFAULT_START_NS, commanded_insertion
from corneal_cut_sim.config import plain
from corneal_cut_sim.interface import CLOCK, POSE

POSE_TOPIC, POSE_TYPE = POSE.name, POSE.type
CLOCK_TOPIC, CLOCK_TYPE = CLOCK.name, CLOCK.type
#: custom_data keys in the bag metadata
SCENARIO_KEY = "corneal_cut_sim.scenario"
TRAJECTORY_KEY = "corneal_cut_sim.trajectory"
STORAGES = ("mcap", "sqlite3")
#: zstd compression of a bag: none, the whole data file, or each message
COMPRESSIONS = ("none", "file", "message")
#: the ROS distribution written into the metadata
ROS_DISTRO = "jazzy"


@functools.lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy message types of rosbags."""
    from rosbags.typesys import Stores, get_typestore
    return get_typestore(Stores.ROS2_JAZZY)


def storage_plugin(storage):
    from rosbags.rosbag2 import StoragePlugin
    try:
        return {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    except KeyError:
        raise BagError(f"storage must be one of {STORAGES}, got {storage!r}") from None


def stamp(ns):
    """builtin_interfaces/msg/Time of an integer nanosecond stamp."""
    ts = typestore()
    ns = int(ns)
    return ts.types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                   nanosec=ns % 1_000_000_000)


def stamp_ns(t):
    """Integer ns of a builtin_interfaces/msg/Time (rosbags or rclpy object)."""
    return int(t.sec) * 1_000_000_000 + int(t.nanosec)


def pose_cdr(ns, tip, quaternion, frame_id="eye"):
    """Serialized PoseStamped (CDR bytes) of a tip position (3,) m and quaternion (x, y, z, w)."""
    ts = typestore()
    t = ts.types
    msg = t[POSE_TYPE](
        header=t["std_msgs/msg/Header"](stamp=stamp(ns), frame_id=frame_id),
        pose=t["geometry_msgs/msg/Pose"](
            position=t["geometry_msgs/msg/Point"](x=float(tip[0]), y=float(tip[1]), z=float(tip[2])),
            orientation=t["geometry_msgs/msg/Quaternion"](
                x=float(quaternion[0]), y=float(quaternion[1]), z=float(quaternion[2]),
                w=float(quaternion[3]))))
    return bytes(ts.serialize_cdr(msg, POSE_TYPE))


def clock_cdr(ns):
    ts = typestore()
    return bytes(ts.serialize_cdr(ts.types[CLOCK_TYPE](clock=stamp(ns)), CLOCK_TYPE))


def _set_distro(metadata_text):
    """The metadata YAML (as rosbags writes it) with ``ros_distro`` set to :data:`ROS_DISTRO`."""
    text, n = re.subn(r"^(\s*ros_distro:) .*$", rf"\1 {ROS_DISTRO}", metadata_text, count=1,
                      flags=re.M)
    if n != 1:
        raise BagError("the bag metadata written by rosbags has no ros_distro line")
    return text


class AtomicBag:
    """A rosbags Writer on a temporary folder next to `path`, renamed to `path` on success and
    removed on failure. Refuses an existing `path`. Use as a context manager; it gives the open
    rosbags Writer (add connections with :func:`add_topic`). compression: one of
    :data:`COMPRESSIONS` (zstd)."""

    def __init__(self, path, storage="mcap", compression="none"):
        from rosbags.rosbag2 import CompressionFormat, CompressionMode, Writer
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"{self.path} exists already; remove it or choose another name")
        parent = self.path.parent
        if not parent.is_dir():
            raise BagError(f"cannot write {self.path}: folder {parent} does not exist")
        if compression not in COMPRESSIONS:
            raise BagError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self._tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{self.path.name}-", dir=parent))
        # rosbags names the data file after its folder: write <bag>_0/<bag>_0.mcap, then
        # rename the folder to <bag>
        self._dir = self._tmp / f"{self.path.name}_0"
        self.writer = Writer(self._dir, version=9, storage_plugin=storage_plugin(storage))
        if compression != "none":
            self.writer.set_compression(CompressionMode[compression.upper()],
                                        CompressionFormat.ZSTD)

    def __enter__(self):
        self.writer.open()
        # the copy of the metadata inside the data file carries the distribution too
        store = self.writer.storage
        close = store.close
        store.close = lambda version, metadata: close(version, _set_distro(metadata))
        return self.writer

    def __exit__(self, exc_type, exc, tb):
        try:
            if exc_type is None:
                self.writer.close()
                meta = self._dir / "metadata.yaml"
                meta.write_text(_set_distro(meta.read_text()))
                os.replace(self._dir, self.path)
            else:
                self.writer.abort()
        finally:
            shutil.rmtree(self._tmp, ignore_errors=True)
        return False


def add_topic(writer, topic, msgtype):
    """A connection of an open rosbags Writer for `topic`, offering the QoS of the interface
    table (none stored for a topic the table has no QoS for)."""
    return writer.add_connection(topic, msgtype, typestore=typestore(),
                                 offered_qos_profiles=qos.offered(topic))


def scenario_yaml(cfg):
    """The InsertionConfig as YAML (SI units) in the format of `simulate --config`."""
    return yaml.safe_dump(plain(cfg), sort_keys=True)


def write_insertion_bag(path, cfg, rate_hz=1000.0, storage="mcap", retract_m_s=None,
                        start_ns=DEFAULT_START_NS, frame_id="eye", compression="none"):
    """Write one bag of `cfg`'s commanded insertion (see :func:`commanded_insertion`).
    Returns (path, Trajectory)."""
    traj = commanded_insertion(cfg, rate_hz=rate_hz, retract_m_s=retract_m_s)
    stamps = traj.stamps_ns(start_ns)
    info = {"rate_hz": float(rate_hz), "retract_m_s": float(retract_m_s or cfg.velocity_m_s),
            "start_ns": int(start_ns), "frame_id": frame_id, "samples": int(len(stamps)),
            "samples_as_simulate": int(traj.n_simulate),
            "phase_end_s": {k: float(v) for k, v in traj.phase_end_s.items()}}
    with AtomicBag(path, storage, compression) as w:
        clock = add_topic(w, CLOCK_TOPIC, CLOCK_TYPE)
        pose = add_topic(w, POSE_TOPIC, POSE_TYPE)
        w.set_custom_data(SCENARIO_KEY, scenario_yaml(cfg))
        w.set_custom_data(TRAJECTORY_KEY, yaml.safe_dump(info, sort_keys=True))
        for ns, tip in zip(stamps, traj.tip_m):
            w.write(clock, int(ns), clock_cdr(ns))
            w.write(pose, int(ns), pose_cdr(ns, tip, traj.quaternion, frame_id))
    return Path(path), traj


def bag_name(velocity_m_s):
    """insertion_2mm_s for 2e-3 m/s (insertion_1.5mm_s for 1.5e-3)."""
    return f"insertion_{velocity_m_s * 1e3:g}mm_s"


def make_bags(out_dir, cfg, velocities_m_s=(1e-3, 2e-3), rate_hz=1000.0, storage="mcap",
              retract_m_s=None, start_ns=DEFAULT_START_NS, compression="none"):
    """One bag per velocity under out_dir (created if needed), named by :func:`bag_name`.
    Returns the list of bag paths. Nothing is overwritten: an existing bag is an error, raised
    before any bag is written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / bag_name(v) for v in velocities_m_s]
    for p in paths:
        if p.exists():
            raise BagError(f"{p} exists already; remove it or choose another --out")
    written = []
    for v, p in zip(velocities_m_s, paths):
        write_insertion_bag(p, dataclasses.replace(cfg, velocity_m_s=float(v)), rate_hz=rate_hz,
                            storage=storage, retract_m_s=retract_m_s, start_ns=start_ns,
                            compression=compression)
        written.append(p)
    return written
