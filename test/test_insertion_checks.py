"""The issue's numerical checks on the default scenario (realtime half model, 2 mm/s, 15 mmHg),
on runs that stop just past full width (as the calibration's runs do): quasi-static before the
puncture, no chatter in the cutting phase, the cutting force independent of the mass scaling.
The same thresholds as `validate` (corneal_cut_sim.validation)."""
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
    assert x_q < 1.0e-3  # the cutting phase is most of the curve
    jump = largest_jump(trace, x_q, FULL_WIDTH_M)
    assert jump < JUMP_MAX_N, f"largest jump {jump:.4f} N"


def test_cutting_force_independent_of_mass_scaling(baseline):
    """Halving the mass-scaling factor changes the cutting force by less than 2 %."""
    trace, _ = baseline
    base_cfg = load_insertion_config()
    halved, _ = _run(mass_scale_factor=0.5 * base_cfg.mass_scale_factor)
    f0 = features_of(trace)["cutting_force_n"]
    f1 = features_of(halved)["cutting_force_n"]
    assert f0 > 0.05
    assert abs(f1 - f0) / f0 < MASS_SCALING_TOL, (f0, f1)
