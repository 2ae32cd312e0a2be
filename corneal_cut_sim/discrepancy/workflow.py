"""One discrepancy analysis end to end: runs in, report folder out."""
import time

from corneal_cut_sim.discrepancy import report
from corneal_cut_sim.discrepancy.inputs import check_runs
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


def run_to_folder(runs, cfg, out_dir, log=None):
    """analyse, then write the report into out_dir. Returns the report dict."""
    t0 = time.perf_counter()
    problem, result = analyse(runs, cfg, log=log)
    return report.write(out_dir, problem, result, time.perf_counter() - t0)
