"""Reading a bag for replay: every message into memory first, so that a missing topic, a message
of the wrong type or an unreadable file is reported (as :class:`BagError`, naming the bag and
the problem) before anything is started or written; a crashed recording is recovered
(:mod:`~corneal_cut_sim.bags.contents`) with a warning saying what was recovered."""
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from corneal_cut_sim.bags.contents import read_topic
from corneal_cut_sim.bags.errors import BagError
from corneal_cut_sim.bags.writer import (POSE_TOPIC, POSE_TYPE, SCENARIO_KEY, TRAJECTORY_KEY,
                                         stamp_ns, typestore)


@dataclass
class PoseBag:
    """The poses of a bag, in bag order. log_ns (n,) int64: bag (receive) timestamps, which drive
    /clock in a replay; stamp_ns (n,) int64: header stamps; cdr: the serialized messages as
    recorded; tip_m (n, 3); quaternion (n, 4) (x, y, z, w); frame_ids; storage: 'mcap' or
    'sqlite3'; custom: the bag's metadata custom_data (make-bags stores the scenario there);
    topics {name: type}; qos {topic: [interface Qos]} as offered when recorded; notes: what was
    rebuilt or recovered reading it (empty for an intact bag)."""

    path: Path
    storage: str
    log_ns: np.ndarray
    stamp_ns: np.ndarray
    cdr: list
    tip_m: np.ndarray
    quaternion: np.ndarray
    frame_ids: list
    custom: dict = field(default_factory=dict)
    topics: dict = field(default_factory=dict)
    qos: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)

    def __len__(self):
        return len(self.cdr)

    def scenario(self):
        """The make-bags scenario (dict of InsertionConfig fields, SI) or None."""
        text = self.custom.get(SCENARIO_KEY)
        return yaml.safe_load(text) if text else None

    def trajectory_info(self):
        text = self.custom.get(TRAJECTORY_KEY)
        return yaml.safe_load(text) if text else None


def _warn(text):
    print(f"warning: {text}", file=sys.stderr)


def read_pose_bag(path, topic=POSE_TOPIC, log=None):
    """:class:`PoseBag` of `topic` in the bag at `path` (a rosbag2 folder, or a bare .mcap /
    .db3 file; the forms of :mod:`~corneal_cut_sim.bags.contents`, crashed recordings included).
    What had to be rebuilt or recovered is passed to log (default: a warning line on stderr),
    one line each, and kept in PoseBag.notes. Raises BagError for a missing bag, a bag without
    the topic, a message type other than PoseStamped on it, or a file of which nothing can be
    read."""
    log = log or _warn
    path = Path(path)
    got = read_topic(path, topic)
    topics = {name: types[0] for name, types in got.types.items()}
    if topic not in got.types:
        raise BagError(f"bag {path} has no topic {topic}; its topics: "
                       f"{sorted(topics) or 'none'}")
    wrong = [t for t in got.types[topic] if t != POSE_TYPE]
    if wrong:
        raise BagError(f"bag {path}: topic {topic} holds {', '.join(wrong)}, "
                       f"expected {POSE_TYPE}")
    for note in got.notes:
        log(note)
    raw = [(ns, data) for _type, ns, data in got.messages]
    storage, custom = got.storage, got.custom
    if not raw:
        raise BagError(f"bag {path} has no messages on {topic}")
    ts = typestore()
    log_stamps, stamps, tips, quats, frames = [], [], [], [], []
    for k, (log_ns, data) in enumerate(raw):
        try:
            msg = ts.deserialize_cdr(data, POSE_TYPE)
        except Exception as exc:  # noqa: BLE001
            raise BagError(f"bag {path}: message {k} on {topic} is not a valid {POSE_TYPE}: "
                           f"{type(exc).__name__}: {exc}") from exc
        p, q = msg.pose.position, msg.pose.orientation
        log_stamps.append(log_ns)
        stamps.append(stamp_ns(msg.header.stamp))
        tips.append((p.x, p.y, p.z))
        quats.append((q.x, q.y, q.z, q.w))
        frames.append(msg.header.frame_id)
    return PoseBag(path, storage or "mcap", np.array(log_stamps, dtype=np.int64),
                   np.array(stamps, dtype=np.int64), [d for _t, d in raw], np.array(tips),
                   np.array(quats), frames, custom, topics, got.qos, list(got.notes))
