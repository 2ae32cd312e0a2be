"""A rerun recording of a replay, built from what the harness received over DDS (no session,
no ROS): the wrench stream of ``/keratome/tissue_cf`` (its trace, as in the replay's CSV), the
surface, cut and blade of the ``/cornea/markers`` TRIANGLE_LIST markers, and the bag's measured
force ``/keratome/measured_cf`` where it has one. Everything on ``sim_time`` = header stamp
minus the stamp of the bag's first pose (the CSV's time column); see
:mod:`corneal_cut_sim.recording`.
"""
import numpy as np

from corneal_cut_sim.bags.summary import RECORDED_TYPES, MARKERS_TOPIC
from corneal_cut_sim.bags.writer import stamp_ns, typestore
from corneal_cut_sim.interface import MEASURED_CF

MEASURED_TOPIC, MEASURED_TYPE = MEASURED_CF.name, MEASURED_CF.type
TRIANGLE_LIST = 11
ADD = 0


def marker_list(data):
    """(stamp ns, [(ns, corners (3 nt, 3), colors (3 nt, 4) or None)]) of a serialized
    MarkerArray; stamp None for one without an ADDed TRIANGLE_LIST (a DELETEALL)."""
    m = typestore().deserialize_cdr(data, RECORDED_TYPES[MARKERS_TOPIC])
    out, stamp = [], None
    for mk in m.markers:
        if mk.type != TRIANGLE_LIST or mk.action != ADD:
            continue
        stamp = stamp_ns(mk.header.stamp) if stamp is None else stamp
        corners = np.array([(p.x, p.y, p.z) for p in mk.points], float).reshape(-1, 3)
        cols = (np.array([(c.r, c.g, c.b, c.a) for c in mk.colors], float).reshape(-1, 4)
                if len(mk.colors) else None)
        out.append((mk.ns, corners, cols))
    return stamp, out


def read_measured(path):
    """[(stamp ns, force (3,) N)] of the bag's /keratome/measured_cf, [] if it has none."""
    from rosbags.rosbag2 import Reader
    with Reader(path) as reader:
        conns = [c for c in reader.connections
                 if c.topic == MEASURED_TOPIC and c.msgtype == MEASURED_TYPE]
        if not conns:
            return []
        ts = typestore()
        out = []
        for _c, _t, data in reader.messages(connections=conns):
            m = ts.deserialize_cdr(data, MEASURED_TYPE)
            f = m.wrench.force
            out.append((stamp_ns(m.header.stamp), np.array([f.x, f.y, f.z])))
    return out


def record_replay(rec, result, markers=(), measured=()):
    """Log a replay into rec (a :class:`~corneal_cut_sim.recording.Recorder`): result, a
    ReplayResult (its trace: one force sample per matched wrench, the CSV's rows); markers:
    serialized MarkerArrays as received [(log ns, data)]; measured: [(stamp ns, force (3,))],
    its axial force -F . axis with the replay's insertion axis (the convention of the
    simulated force). Returns the number of force samples logged."""
    t0 = int(result.bag.stamp_ns[0])
    trace = result.trace()
    apex = 0.0
    frames = []
    for _log_ns, data in markers:
        stamp, ml = marker_list(data)
        if stamp is not None:
            frames.append(((stamp - t0) * 1e-9, ml))
    frames.sort(key=lambda f: f[0])
    for _t, ml in frames[:1]:
        for ns, corners, _c in ml:
            if ns == "cornea_surface" and len(corners):
                apex = float(corners[:, 2].max())
    rec.setup_static(apex_z=apex)
    for t, ml in frames:
        rec.log_markers(t, ml)
    for s in trace:
        rec.log_wrench(s.time_s, s.wrench, s.axial_force_n, s.energy_ratio, s.deleted_elements)
    if len(measured):
        _origin, axis, _offset = result.insertion_frame()
        for s, f in sorted(measured, key=lambda m: m[0]):
            rec.log_measured((s - t0) * 1e-9, -float(np.asarray(f) @ axis))
    return len(trace)
