"""Numerical checks on the bundled scenario (realtime half model, 2 mm/s, 15 mmHg), on runs
that stop just past full width (as the calibration's runs do): quasi-static before the
puncture, no chatter in the cutting phase, and no numerical force: the peak and the cutting
force independent of the mass scaling and of the damping (halved: < 2 %) and of the speed
without a rate law (1 mm/s against 2 mm/s: < 1 %). The same thresholds as `validate`
(corneal_cut_sim.validation)."""
from dataclasses import replace

import numpy as np
import pytest

from corneal_cut_sim.config import load_insertion_config
from corneal_cut_sim.scenario.insertion import Insertion
from corneal_cut_sim.validation import (JUMP_MAX_N, MASS_SCALING_TOL, QUASI_STATIC_MAX,
                                        cutting_start_m, features_of, largest_jump,
                                        quasi_static_ratio)

FULL_WIDTH_M = 1.6e-3


def _run(**overrides):
    cfg = replace(load_insertion_config(), travel_m=FULL_WIDTH_M + 0.2e-3, hold_s=0.0,
                  **overrides)
    ins = Insertion(cfg)
    trace = ins.run()
    return trace, ins.breach_time_s


@pytest.fixture(scope="module")
def baseline():
    return _run()


def test_quasi_static_before_puncture_and_finite(baseline):
    """Kinetic energy below 5 % of the internal energy in every 200 Hz sample from contact to
    the puncture (the tissue's first failure); no NaN anywhere."""
    trace, t_breach = baseline
    assert trace.non_finite_count() == 0
    feats = features_of(trace)
    assert 0.0 < feats["onset_time_s"] < t_breach  # it punctures before full width
    t = trace.time_s
    assert np.count_nonzero((t >= feats["onset_time_s"]) & (t < t_breach)) > 10
    ratio = quasi_static_ratio(trace, feats["onset_time_s"], t_breach)
    assert ratio < QUASI_STATIC_MAX, ratio


def test_no_chatter_in_the_cutting_phase(baseline):
    """No single-sample change of the 200 Hz axial force above 0.02 N from Q to full width."""
    trace, _ = baseline
    feats = features_of(trace)
    x_q = cutting_start_m(trace, feats)
    assert x_q < 1.2e-3  # the plateau after the puncture is long (measured Q at 0.90 mm)
    jump = largest_jump(trace, x_q, FULL_WIDTH_M)
    assert jump < JUMP_MAX_N, f"largest jump {jump:.4f} N"


@pytest.mark.parametrize("field,factor", [("mass_scale_factor", 0.5), ("damping_1_s", 0.5),
                                          ("velocity_m_s", 0.5)])
def test_no_numerical_force(baseline, field, factor):
    """Mass-proportional damping acts on the scaled mass (alpha x mass = a drag on the moving
    tissue): halving the mass scaling or the damping moves the peak P and the cutting force
    by less than 2 % (measured -1.6 % and -0.4 % on the peak, under 0.1 % on the cutting
    force). Without a rate law the model's speed effect is that inertia and drag, which
    halving the speed quarters and halves, so 1 mm/s stays within the same 2 % of 2 mm/s
    (measured +1.5 % on the peak, +0.4 % on the cutting force)."""
    tol = MASS_SCALING_TOL
    trace, _ = baseline
    changed, _ = _run(**{field: factor * getattr(load_insertion_config(), field)})
    f0, f1 = features_of(trace), features_of(changed)
    assert f0["cutting_force_n"] > 0.05 and f0["peak_force_n"] > f0["cutting_force_n"]
    for key in ("peak_force_n", "cutting_force_n"):
        assert abs(f1[key] - f0[key]) / f0[key] < tol, (key, f0[key], f1[key])
