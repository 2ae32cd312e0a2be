"""The diagnostic statuses without ROS: each level of the input rate, stamps, input, solver and
output statuses, and its recovery (times are passed in)."""
import math

import pytest

from corneal_cut_sim.node_checks import REASONS
from corneal_cut_sim.node_diagnostics import (ERROR, OK, STALE, WARN, FrequencyStatus,
                                              StampStatus, WindowCounts, statuses)


def events(freq, n):
    for _ in range(n):
        freq.event()


def test_frequency_status_levels_and_recovery():
    """Expected 100 Hz +- 10 %, window of 2 reports 1 s apart."""
    f = FrequencyStatus(100.0, 100.0, 0.1, window_size=2, now_s=0.0)
    events(f, 100)
    st = f.run(1.0)   # 100 events over the 1 s since the start
    assert (st.level, st.message) == (OK, "Desired frequency met")
    v = dict(st.values)
    assert v["rate_hz"] == pytest.approx(100.0) and v["rate_target_hz"] == 100.0
    events(f, 80)
    st = f.run(2.0)   # 180 events in the 2 s window: 90 Hz, at the tolerance's edge: met
    assert st.level == OK and dict(st.values)["rate_hz"] == pytest.approx(90.0)
    events(f, 60)
    st = f.run(3.0)   # 140 events in [1, 3] s: 70 Hz < 90 Hz
    assert (st.level, st.message) == (WARN, "Frequency too low.")
    events(f, 300)
    st = f.run(4.0)   # 360 events in [2, 4] s: 180 Hz > 110 Hz
    assert (st.level, st.message) == (WARN, "Frequency too high.")
    f.run(5.0)
    st = f.run(6.0)   # nothing in [4, 6] s: the poses stopped
    assert (st.level, st.message) == (STALE, "No events recorded.")
    assert dict(st.values)["rate_events_total"] == 540
    events(f, 100)
    f.run(7.0)
    events(f, 100)
    assert f.run(8.0).level == OK  # 200 in [6, 8] s: back at 100 Hz, recovered


def test_frequency_status_recovers_to_ok_at_the_target():
    f = FrequencyStatus(50.0, 50.0, 0.1, window_size=1, now_s=0.0)
    assert f.run(1.0).level == STALE
    events(f, 50)
    assert f.run(2.0).level == OK


def test_frequency_without_expectation_is_ok_at_any_rate():
    f = FrequencyStatus(0.0, math.inf, 0.1, window_size=1, now_s=0.0)
    events(f, 3)
    st = f.run(10.0)
    assert st.level == OK and dict(st.values)["rate_hz"] == pytest.approx(0.3)
    assert "rate_min_acceptable_hz" in dict(st.values)


def test_stamp_status_levels_and_recovery():
    s = StampStatus(-1.0, 5.0)
    s.tick(99.0, 100.0)
    s.tick(99.5, 100.0)
    st = s.run()
    assert (st.level, st.message) == (OK, "Timestamps are reasonable.")
    v = dict(st.values)
    assert v["stamp_delay_min_s"] == pytest.approx(0.5) and v["stamp_delay_max_s"] == 1.0
    s.tick(90.0, 100.0)  # 10 s old
    st = s.run()
    assert (st.level, st.message) == (ERROR, "Timestamps too far in past seen.")
    s.tick(102.0, 100.0)  # 2 s in the future
    assert s.run().message == "Timestamps too far in future seen."
    s.tick(0.0, 100.0)
    assert s.run().message == "Zero timestamp seen."
    st = s.run()  # no pose since: stale
    assert (st.level, st.message) == (STALE, "No data since last update.")
    v = dict(st.values)
    assert (v["stamp_late_reports"], v["stamp_early_reports"], v["stamp_zero_reports"]) == \
        (1, 1, 1)
    s.tick(100.0, 100.0)
    assert s.run().level == OK  # recovered


def figures(**kw):
    """The node's figures as statuses() reads them: one window with 10 poses, all accepted."""
    d = {"poses_received": 10, "window_poses_received": 10, "foreign_type_publishers": 0,
         "configured": True, "last_error": "", "model_time_s": 0.01, "mode": "exact",
         "operating_state": "ENABLED", "window_wrenches_published": 10, "wrenches_published": 10}
    d.update({f"window.rejected.{r}": 0 for r in REASONS})
    d.update(kw)
    return d


def test_input_warns_for_the_window_of_a_rejection_only():
    inp = statuses(figures(**{"window.rejected.too_fast": 2}), REASONS, 1.0)[0]
    assert inp.level == WARN and "2 of 10 pose(s) rejected" in inp.message
    assert "too_fast: 2" in inp.message
    inp = statuses(figures(), REASONS, 1.0)[0]  # the next window: recovered
    assert (inp.level, inp.message) == (OK, "10 pose(s) in the last 1 s, none rejected")
    inp = statuses(figures(foreign_type_publishers=1), REASONS, 1.0)[0]
    assert inp.level == WARN and "foreign-type" in inp.message


def test_input_stale_when_the_poses_stop():
    inp = statuses(figures(window_poses_received=0), REASONS, 2.0)[0]
    assert (inp.level, inp.message) == (STALE, "no pose in the last 2 s")
    inp = statuses(figures(window_poses_received=0, poses_received=0), REASONS, 2.0)[0]
    assert (inp.level, inp.message) == (STALE, "no pose received yet")


def test_solver_and_output_levels():
    _, sol, out = statuses(figures(), REASONS, 1.0)
    assert sol.level == OK and out.level == OK and "10 wrench" in out.message
    _, sol, _ = statuses(figures(last_error="blew up"), REASONS, 1.0)
    assert (sol.level, sol.message) == (ERROR, "blew up")
    _, sol, out = statuses(figures(configured=False, operating_state="DISABLED"), REASONS, 1.0)
    assert sol.level == STALE and (out.level, out.message) == (OK, "disabled: no output")
    _, _, out = statuses(figures(state="FAULT", fault_reason="stale_input"), REASONS, 1.0)
    assert out.level == WARN and "stale_input" in out.message
    _, _, out = statuses(figures(state="FAULT", fault_reason="solver_error"), REASONS, 1.0)
    assert out.level == ERROR
    _, _, out = statuses(figures(state="OK"), REASONS, 1.0)
    assert out.level == OK  # recovered


def test_window_counts_are_taken_once():
    w = WindowCounts()
    w.add("received")
    w.add("rejected.too_fast", 3)
    assert w.take() == {"received": 1, "rejected.too_fast": 3}
    assert w.take() == {}
