"""PQRST feature extraction on synthetic curves with known features."""
import numpy as np
import pytest

from corneal_cut_sim.analysis.features import extract_pqrst


def synthetic(v=2e-3, peak=0.25, drop=0.123, plateau=None, r_ins=1.6e-3, noise=0.0, seed=0):
    """Piecewise curve at 200 Hz: approach, rise to P at 0.8 mm, drop to Q over 0.05 mm, flat
    plateau (mean = Q force) to R, linear fall to 0 over 0.8 mm, then zero."""
    t = np.arange(0.0, 3.0, 1 / 200)
    x = v * t - 0.5e-3  # contact at t = 0.25 s
    fq = peak * (1 - drop)
    plateau = fq if plateau is None else plateau
    xp, xq, xr, xs = 0.8e-3, 0.85e-3, r_ins, r_ins + 0.8e-3
    f = np.interp(x, [0.0, xp, xq, xq + 1e-9, xr, xs], [0.0, peak, fq, plateau, plateau, 0.0],
                  left=0.0, right=0.0)
    f = f + noise * np.random.default_rng(seed).standard_normal(t.size) * (f > 0)
    return t, x, f


def test_exact_features_of_a_clean_curve():
    t, x, f = synthetic()
    r = extract_pqrst(t, x, f)
    assert r.has_pqrst
    assert abs(r.peak_force_n - 0.25) < 2e-3
    assert abs(r.drop_fraction - 0.123) < 0.01
    assert abs(r.plateau_force_n - 0.25 * 0.877) < 2e-3
    assert abs(r.r_insertion_m - 1.6e-3) < 0.05e-3
    assert abs(r.onset_insertion_m - 0.0) < 0.05e-3  # 5 mN threshold on a 0.31 N/mm rise
    assert r.peak_time_s < r.q_time_s < r.r_time_s < r.s_time_s <= r.t_time_s


@pytest.mark.parametrize("drop", [0.123, 0.191])
def test_drop_recovered_with_noise(drop):
    """With 3 mN noise (the paper's repeatability is 6-14 mN RMS) the drop is within 3 points."""
    t, x, f = synthetic(drop=drop, noise=3e-3)
    r = extract_pqrst(t, x, f)
    assert r.has_pqrst
    assert abs(r.drop_fraction - drop) < 0.03
    assert abs(r.plateau_force_n - 0.25 * (1 - drop)) < 5e-3


def test_no_puncture_means_no_pqrst():
    t = np.linspace(0, 2, 400)
    x = 1e-3 * t
    f = 0.2 * np.sin(np.pi * t / 2)  # a single hump: rise and fall, no drop-and-plateau
    r = extract_pqrst(t, x, f)
    assert not r.has_pqrst and np.isnan(r.drop_fraction)


def test_bad_input():
    with pytest.raises(ValueError, match="NaN"):
        extract_pqrst([0, 1], [0, 1], [0, np.nan])
    with pytest.raises(ValueError, match="equal length"):
        extract_pqrst([0, 1], [0], [0, 1])
