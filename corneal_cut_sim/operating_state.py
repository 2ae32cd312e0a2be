"""The CRTK operating state of the cutting node, ROS-free, and its std_msgs stand-in.

crtk_msgs/OperatingState has the fields ``state`` (DISABLED, ENABLED, PAUSED, FAULT),
``is_homed`` and ``is_busy``; without crtk_msgs the node publishes the same fields as one JSON
object in a std_msgs/String (msg_docs/keratome_operating_state.md):
``{"state": "ENABLED", "is_homed": true, "is_busy": false}``. A simulation needs no homing:
``is_homed`` is always true.
"""
import json

DISABLED, ENABLED, FAULT = "DISABLED", "ENABLED", "FAULT"
#: the states this node takes (CRTK's PAUSED is never used)
STATES = (DISABLED, ENABLED, FAULT)


class OperatingState:
    """The current state; :meth:`set` says whether it changed (publish then). Not
    thread-safe: the caller serialises set-and-publish."""

    def __init__(self):
        self.state, self.is_busy, self.is_homed = DISABLED, False, True
        self._sent = None

    def set(self, state, busy=None):
        """Take ``state`` (one of :data:`STATES`) and, unless None, ``busy``; True if the
        fields differ from those last reported (the first call always reports)."""
        if state not in STATES:
            raise ValueError(f"operating state must be one of {STATES}, got {state!r}")
        self.state = state
        if busy is not None:
            self.is_busy = bool(busy)
        now = self.fields()
        changed, self._sent = now != self._sent, now
        return changed

    def fields(self):
        return {"state": self.state, "is_homed": self.is_homed, "is_busy": self.is_busy}

    def json(self):
        """The std_msgs/String stand-in's text."""
        return json.dumps(self.fields())


def parse(text):
    """The fields of a stand-in message's text (dict); ValueError if it is not one."""
    d = json.loads(text)
    if not isinstance(d, dict) or d.get("state") not in STATES \
            or not isinstance(d.get("is_busy"), bool) or not isinstance(d.get("is_homed"), bool):
        raise ValueError(f"not an operating state: {text!r}")
    return d
