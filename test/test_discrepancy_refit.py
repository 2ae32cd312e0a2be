"""The globalised refit (screen.Problem.refine) on a stand-in of the FE simulator whose
response is as awkward as the FE's: the failure stress A moves a sharp puncture (peak force
and its place both scale with A, then an instant drop to the plateau), so the chi^2 is not
quadratic in A and the finite differences at the centre point the wrong way. Each case costs
well under a second."""
import numpy as np
import pytest

from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy.catalog import BASE
from corneal_cut_sim.discrepancy.inputs import Run
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.screen import CHORD_STEPS, Problem
from corneal_cut_sim.scenario.trace import Trace

A0 = 72.04e6
#: the puncture's drop to the plateau takes this much insertion (m)
DROP_M = 0.1e-3


class Puncture:
    """Simulator stand-in: trace(v, p, overrides) of a quadratic rise to the peak
    0.3 N (A / A0)^0.7 at 0.6 mm (A / A0), a linear drop over DROP_M, then the plateau
    G_c t 2.
    Records the A of every run."""

    def __init__(self, cfg):
        self.real = Simulator(cfg)
        self.base = self.real.base
        self.runs, self.cache, self.seen = 0, {}, []

    def prefetch(self, requests):
        """Nothing to make ahead: a closed-form curve is made when asked for."""

    def trace(self, velocity_m_s, iop_pa, overrides=None):
        cfg = self.real.config(velocity_m_s, iop_pa, overrides)
        mat = cfg.material
        key = (velocity_m_s, mat.cutting_toughness_j_m2, mat.failure_stress_pa)
        if key not in self.cache:
            self.runs += 1
            self.seen.append(mat.failure_stress_pa)
            t = np.arange(int(round(cfg.move_s * cfg.sample_rate_hz)) + 1) / cfg.sample_rate_hz
            x = velocity_m_s * t - cfg.approach_m
            s = mat.failure_stress_pa / A0
            xp = 0.6e-3 * s
            f = np.where(x < 0, 0.0, 0.3 * s ** 0.7 * (np.clip(x, 0, None) / xp) ** 2)
            plateau = mat.cutting_toughness_j_m2 * cfg.geometry.thickness_m * 2
            fall = 0.3 * s ** 0.7 + (plateau - 0.3 * s ** 0.7) * (x - xp) / DROP_M
            f = np.where(x > xp, np.maximum(fall, plateau), f)
            cols = Trace.zeros(len(t)).to_columns()
            cols[:, 0], cols[:, 1], cols[:, 8] = t, x, f
            self.cache[key] = Trace.from_columns(cols)
        return self.cache[key]


@pytest.fixture(scope="module")
def cfg():
    return build_config(overrides={"mesh": "realtime", "half": True})


def _problem(cfg, a_true, gc_true, seed):
    sim = Puncture(cfg)
    rng = np.random.default_rng(seed)
    runs = []
    for v in (1e-3, 2e-3):
        tr = sim.trace(v, cfg.iop_pa, {"material.failure_stress_pa": a_true,
                                       "material.cutting_toughness_j_m2": gc_true})
        f = tr.axial_force_n + rng.normal(0.0, 0.01, len(tr)) + 0.003
        runs.append(Run(f"v{v * 1e3:g}", "stand-in", v, cfg.iop_pa, tr.time_s.copy(),
                        tr.insertion_m.copy(), f))
    return Problem(runs, sim, cfg, candidates=[]), sim


@pytest.mark.parametrize("a_true,seed", [(78e6, 1), (66e6, 2), (81e6, 3)])
def test_refine_keeps_only_falling_steps_and_reaches_the_truth(cfg, a_true, seed):
    gc_true = 1.1 * cfg.material.cutting_toughness_j_m2
    problem, sim = _problem(cfg, a_true, gc_true, seed)
    checks = []
    real_checked = problem.checked

    def checked(fit):
        checks.append(real_checked(fit)["chi2"])
        return fit.checked
    problem.checked = checked
    one_shot = problem.fit(list(BASE))  # the linear model at the config, trusted as it is
    best = problem.refine(list(BASE))
    gc, a = BASE
    # the refit is the best point it evaluated on the (stand-in) FE ...
    assert best.checked["chi2"] == pytest.approx(min(checks))
    # ... at the truth: the noise gives chi^2 / N about 1
    assert best.checked["chi2"] / best.n < 1.1
    assert abs(best.values[a] / a_true - 1) < 0.01
    assert abs(best.values[gc] / gc_true - 1) < 0.01
    assert abs(one_shot.values[a] / a_true - 1) > 2 * abs(best.values[a] / a_true - 1)
    # the centre is left at the refit, and a refit from there moves less than a chord step
    assert problem.moved(problem.fit(list(BASE))) <= CHORD_STEPS
    assert sim.runs <= 2 * 12  # FE runs: two conditions, a handful of checks


def test_refine_from_the_truth_keeps_it(cfg):
    """Started at the truth, the refit does not walk away (its first step is refused or
    tiny), and it still reports every free parameter and its stderr."""
    problem, _sim = _problem(cfg, A0, cfg.material.cutting_toughness_j_m2, 4)
    best = problem.refine(list(BASE))
    gc, a = BASE
    assert abs(best.values[a] / A0 - 1) < 0.01
    assert set(best.stderr) == {gc, a} and all(s > 0 for s in best.stderr.values())
