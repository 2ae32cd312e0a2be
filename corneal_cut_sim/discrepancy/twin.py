"""Twin experiments: measured runs made by the model itself, one effect switched on at a
magnitude drawn from a realistic range, with the paper's sensor noise (0.01 N RMS at 200 Hz)
and a small random offset per run. The test suite and ``bench --discrepancy`` share them."""

from corneal_cut_sim.discrepancy.catalog import candidate, overrides_for
from corneal_cut_sim.discrepancy.inputs import Run
from corneal_cut_sim.scenario.sensor import first_order_lag

NOISE_N = 0.01
OFFSET_N = 5e-3
VELOCITIES_M_S = (1e-3, 2e-3)
#: hidden effect -> (InsertionConfig field or None, low, high, unit): the magnitude range drawn
#: from; 'drift' is outside the catalog (a slow sensor drift, N/s). The Prony fraction g (of the
#: small-strain shear modulus, tau = catalog.PRONY_TAU_S) relaxes g / (1 + g) = 20-38 % of a
#: small-strain stress: the tens of per cent that corneal strips lose within seconds
HIDDEN = {"load_cell_lag": ("load_cell_tau_s", 0.01, 0.04, "s"),
          "toughness_rate": ("material.toughness_rate_exponent", 0.1, 0.25, "-"),
          "friction": ("friction", 0.1, 0.3, "-"),
          "viscoelastic": ("material.prony_g", 0.25, 0.6, "-"),
          "drift": (None, 0.005, 0.01, "N/s")}


def twin_runs(sim, iop_pa, rng, hidden=None, velocities_m_s=VELOCITIES_M_S, magnitude=None):
    """(runs, noise-free forces [(n,) N], hidden magnitude or None) of a twin experiment:
    `hidden` a key of :data:`HIDDEN` or None (nothing hidden). sim: a residuals.Simulator
    (the FE runs of the hidden effect are cached there; a lag or a drift needs none).
    magnitude: the hidden magnitude (its unit in HIDDEN); None draws it from its range."""
    true = None
    fe = {}
    if hidden is not None:
        key, lo, hi, _unit = HIDDEN[hidden]
        true = float(rng.uniform(lo, hi)) if magnitude is None else float(magnitude)
        if key is not None and key != "load_cell_tau_s":
            fe = overrides_for(sim.base, {candidate(hidden).param: true})
    runs, truths = [], []
    sim.prefetch([(v, iop_pa, fe) for v in velocities_m_s])
    for v in velocities_m_s:
        tr = sim.trace(v, iop_pa, fe)
        f = tr.axial_force_n.copy()
        if hidden == "load_cell_lag":
            f = first_order_lag(tr.time_s, f, true)
        elif hidden == "drift":
            f = f + true * tr.time_s
        f = f + rng.uniform(-OFFSET_N, OFFSET_N)
        truths.append(f)
        runs.append(Run(f"v{v * 1e3:g}mm_s", "twin", v, iop_pa, tr.time_s.copy(),
                        tr.insertion_m.copy(), f + rng.normal(0.0, NOISE_N, f.size)))
    return runs, truths, true
