"""The interface's :class:`~corneal_cut_sim.interface.Qos` as a bag's ``offered_qos_profiles``
(rosbags ``Qos``) and back, so that bags store the QoS the topic table gives.

Deadline, lifespan and liveliness lease are written as 0 s (the rmw default); history is
KEEP_LAST, liveliness AUTOMATIC.
"""
from corneal_cut_sim.interface import CLOCK, MEASURED_CF, NODE_TOPICS, Qos

#: topic name -> Qos of every topic of the table that has one
TABLE = {t.name: t.qos for t in (*NODE_TOPICS, CLOCK, MEASURED_CF) if t.qos is not None}


def to_rosbags(qos):
    """rosbags ``Qos`` of an interface :class:`Qos`."""
    from rosbags.interfaces import (Qos as RQos, QosDurability, QosHistory, QosLiveliness,
                                    QosReliability, QosTime)
    zero = QosTime(0, 0)
    return RQos(QosHistory.KEEP_LAST, int(qos.depth), QosReliability[qos.reliability.upper()],
                QosDurability[qos.durability.upper()], zero, zero, QosLiveliness.AUTOMATIC, zero,
                False)


def from_rosbags(qos):
    """Interface :class:`Qos` of a rosbags ``Qos`` (its reliability, depth, durability in lower
    case, e.g. 'system_default' for a profile that left them to the rmw)."""
    return Qos(qos.reliability.name.lower(), int(qos.depth), qos.durability.name.lower())


def offered(topic):
    """[rosbags Qos] to store for `topic`: its profile in the interface table, [] if it has none."""
    q = TABLE.get(topic)
    return [] if q is None else [to_rosbags(q)]
