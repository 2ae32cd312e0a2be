"""One discrepancy analysis end to end: runs (force curves) or reported features in, report
folder out."""
import time

from corneal_cut_sim.discrepancy import feature_fit, report
from corneal_cut_sim.discrepancy.errors import DiscrepancyInputError
from corneal_cut_sim.discrepancy.inputs import check_features, check_runs
from corneal_cut_sim.discrepancy.residuals import Simulator
from corneal_cut_sim.discrepancy.screen import Problem, decide


def analyse(runs, cfg, sim=None, log=None):
    """(problem, result) of the runs (inputs.Run list) against the model cfg (an
    InsertionConfig; its velocity and IOP are replaced by each run's). sim: a shared
    residuals.Simulator (its cache reused), default a new one."""
    check_runs(runs)
    sim = sim or Simulator(cfg, progress=log)
    problem = Problem(runs, sim, cfg, log=log)
    return problem, decide(problem)


def run_to_folder(runs, cfg, out_dir, log=None, executor=None):
    """analyse, then write the report into out_dir. Returns the report dict. executor: the
    sweep executor of the independent FE runs (finite differences, checks)."""
    t0 = time.perf_counter()
    problem, result = analyse(runs, cfg, sim=Simulator(cfg, progress=log, executor=executor),
                              log=log)
    return report.write(out_dir, problem, result, time.perf_counter() - t0)


def analyse_features(features, cfg, sim=None, log=None):
    """(problem, result) of reported features (inputs.Feature list) against the model cfg:
    feature_fit's nonlinear refit, screen and acceptance."""
    check_features(features)
    sim = sim or Simulator(cfg, progress=log)
    problem = feature_fit.FeatureProblem(features, sim, cfg, log=log)
    return problem, feature_fit.decide(problem)


def features_to_folder(features, cfg, out_dir, log=None, executor=None):
    """analyse_features, then write the report into out_dir. Returns the report dict.
    executor: as in :func:`run_to_folder`."""
    t0 = time.perf_counter()
    problem, result = analyse_features(
        features, cfg, sim=Simulator(cfg, progress=log, executor=executor), log=log)
    return report.write_features(out_dir, problem, result, time.perf_counter() - t0)


def check_one_kind(runs, features):
    """DiscrepancyInputError if curves and features are mixed, or neither is given: a curve
    fit weighs every sample by the noise of its run, a feature fit each feature by its
    reported uncertainty, and the two have no common noise model."""
    if runs and features:
        raise DiscrepancyInputError(
            "force curves (--run) and reported features (--features, --paper) are not analysed "
            "together: the curve fit weighs samples by each run's noise, the feature fit "
            "features by their reported uncertainty; give one kind (extract the curves' "
            "features into the table to combine them)")
    if not runs and not features:
        raise DiscrepancyInputError("nothing to analyse: give --run FILE:VELOCITY_MM_S:IOP_MMHG"
                                    ", --features TABLE or --paper")
