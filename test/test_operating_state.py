"""The CRTK operating state stand-in without ROS: reported on change only, its JSON text."""
import json

import pytest

from corneal_cut_sim.operating_state import DISABLED, ENABLED, FAULT, OperatingState, parse


def test_reported_on_change_only():
    s = OperatingState()
    assert s.set(DISABLED)            # the first call always reports
    assert not s.set(DISABLED)
    assert s.set(DISABLED, busy=True)
    assert not s.set(DISABLED)        # busy kept when not given
    assert s.is_busy
    assert s.set(ENABLED, busy=False) and s.set(FAULT) and s.set(ENABLED)
    with pytest.raises(ValueError, match="PAUSED"):
        s.set("PAUSED")


def test_json_round_trip_and_bad_text():
    s = OperatingState()
    s.set(FAULT, busy=False)
    assert parse(s.json()) == {"state": "FAULT", "is_homed": True, "is_busy": False}
    assert json.loads(s.json())["state"] == "FAULT"
    for bad in ('{"state": "ON", "is_homed": true, "is_busy": false}', '[1]',
                '{"state": "ENABLED", "is_homed": true, "is_busy": "no"}'):
        with pytest.raises(ValueError):
            parse(bad)
