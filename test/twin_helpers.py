"""Shared by the twin-experiment modules (test_discrepancy_twin*.py): data made by the model
with one effect switched on at a magnitude drawn from a realistic range, at 1 and 2 mm/s
(15 mmHg), with 0.01 N RMS white noise at 200 Hz and a small random offset per run; the
workflow gets them with the effect switched off and its identity hidden. Each module's
simulator (its FE runs cached) serves all of its cases; the half realtime model. The cases
are split over two modules so that the two test processes of `make test` run them at once."""
import numpy as np

from corneal_cut_sim.config import build_config
from corneal_cut_sim.discrepancy import workflow
from corneal_cut_sim.discrepancy.catalog import candidate
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.twin import twin_runs

#: the random seed of each case's draw and noise
SEEDS = {"load_cell_lag": 100, "toughness_rate": 101, None: 102, "drift": 103,
         "viscoelastic": 104}


def rms(a):
    return float(np.sqrt(np.mean(np.square(a))))


def simulator():
    """(config, Simulator) of the twin experiments: the half realtime model."""
    cfg = build_config(overrides={"mesh": "realtime", "half": True})
    return cfg, Simulator(cfg)


def twin(sim, cfg, hidden):
    """(runs, noise-free forces, hidden magnitude) of the case `hidden`."""
    return twin_runs(sim, cfg.iop_pa, np.random.default_rng(SEEDS[hidden]), hidden)


def analysed(sim, cfg, hidden):
    """(problem, result, noise-free forces, hidden magnitude) of the workflow on the case."""
    runs, truths, true = twin(sim, cfg, hidden)
    problem, result = workflow.analyse(runs, cfg, sim=sim)
    return problem, result, truths, true


def check_named_recovered_and_closed(case, hidden):
    """The right effect is named; its parameter is within its stderr or 15 % of the truth; the
    RMS gap to the noise-free truth shrinks by at least 50 % from the base refit; the held-out
    check improves."""
    problem, result, truths, true = case
    assert result["effect"] == hidden
    p = candidate(hidden).param
    got, sd = result["best_fit"].values[p], result["best_fit"].stderr[p]
    gap_before = rms(np.concatenate([pr - t for pr, t in
                                     zip(result["base"].checked["predictions"], truths)]))
    gap_after = rms(np.concatenate([pr - t for pr, t in
                                    zip(result["best_fit"].checked["predictions"], truths)]))
    print(f"{hidden}: true {true:.4g}, fitted {got:.4g} +- {sd:.2g}; gap {gap_before:.4g} -> "
          f"{gap_after:.4g} N; dBIC {result['dbic']:.1f}, whiteness "
          f"{result['whiteness_base']:.3g} -> {result['whiteness_best']:.3g}")
    assert abs(got - true) <= max(sd, 0.15 * abs(true))
    assert gap_after <= 0.5 * gap_before
    assert result["held_out"]["improves"]


def check_lag_and_rate_not_grouped(result):
    """With both velocities the screen does not group load_cell_lag and toughness_rate."""
    groups = result["indistinguishable"]
    assert not any({"load_cell_lag", "toughness_rate"} <= set(g) for g in groups)
