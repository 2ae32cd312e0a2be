"""The base parameters and the catalog of candidate effects, each a switchable term of the
model (FE or sensor) whose parameter at 0 means absent.

A parameter is addressed by its dotted InsertionConfig field (SI). `kind` says how a change of
it reaches the prediction: 'fe' needs new FE runs (finite differences); 'toughness' is a law of
the cutting toughness that, in a constant-speed run at one IOP, is exactly a change of G_c by
:func:`toughness_factor` (the FE's G_c response serves it); 'lag' is the load cell's own
dynamics (scenario.sensor, applied to the simulated force without a new run). The per-run
force offsets (a tare error, not part of the model) are added by the fit.
"""
from dataclasses import dataclass, replace

from corneal_cut_sim.scenario.iop_law import iop_factors
from corneal_cut_sim.scenario.rate_law import toughness_factor as speed_factor
from corneal_cut_sim.units import mmhg_to_pa


@dataclass(frozen=True)
class Param:
    """name: report name; key: dotted InsertionConfig field (None for an offset); kind: 'fe',
    'lag' or 'offset'; step: finite-difference step (in the field's unit, relative to its
    value if relative); lower: smallest allowed value (field's unit); unit: for the report;
    additive: the catalog value is added to the config's value (0 = the config as it is)."""

    name: str
    key: str
    kind: str
    step: float
    unit: str
    relative: bool = False
    lower: float = -float("inf")
    additive: bool = False


#: refitted first, so that a plain parameter error is never named as an effect
BASE = (Param("cutting_toughness_j_m2", "material.cutting_toughness_j_m2", "fe", 0.05, "J/m^2",
              relative=True, lower=0.0),
        Param("failure_stress_pa", "material.failure_stress_pa", "fe", 0.05, "Pa",
              relative=True, lower=0.0))


@dataclass(frozen=True)
class Candidate:
    """A catalog entry: name, its one parameter and what it is."""

    name: str
    param: Param
    description: str


CATALOG = (
    Candidate("load_cell_lag", Param("load_cell_tau_s", "load_cell_tau_s", "lag", 0.005, "s",
                                     lower=0.0),
              "first-order load cell dynamics, time constant tau (scenario.sensor)"),
    Candidate("toughness_rate", Param("toughness_rate_exponent",
                                      "material.toughness_rate_exponent", "toughness", 0.1, "-",
                                      lower=-1.0),
              "cutting toughness G_c (v / v0)^m, v0 = material.toughness_reference_speed_m_s "
              "(scenario.rate_law)"),
    Candidate("friction", Param("friction", "friction", "fe", 0.1, "-", lower=0.0),
              "Coulomb friction on the blade's faces, coefficient mu (fe.kernels)"),
    Candidate("iop_sensitivity", Param("iop_exponent_toughness_extra",
                                       "material.iop_exponent_toughness", "toughness", 0.5, "-",
                                       additive=True),
              "cutting toughness scaling with IOP, G_c (P / P0)^dk beyond the model's "
              "(scenario.iop_law)"),
)
NAMES = tuple(c.name for c in CATALOG)
#: answers that are not catalog names
NONE, UNEXPLAINED = "none", "unexplained"


def candidate(name):
    """The catalog entry called name (KeyError lists the names)."""
    for c in CATALOG:
        if c.name == name:
            return c
    raise KeyError(f"no candidate {name!r}; catalog: {list(NAMES)}")


def config_value(cfg, key):
    """The value of dotted field key of an InsertionConfig."""
    obj = cfg
    for part in key.split("."):
        obj = getattr(obj, part)
    return float(obj)


def overrides_for(cfg, values):
    """{dotted field: SI value} that set the parameters `values` ({Param: catalog value}) on
    cfg: an additive parameter adds to the config's value; an IOP exponent without a reference
    pressure gets P0 = 15 mmHg."""
    out = {}
    for p, v in values.items():
        if p.key is None:
            continue
        out[p.key] = config_value(cfg, p.key) + v if p.additive else v
        if p.key.startswith("material.iop_exponent") and not cfg.material.iop_reference_pa > 0:
            out["material.iop_reference_pa"] = mmhg_to_pa(15.0)
    return out


def toughness_factor(cfg, param, value, velocity_m_s, iop_pa):
    """G_c(this run) / G_c(cfg's model) (-) of a 'toughness' parameter at its catalog value, in
    a run at velocity_m_s (m/s) and iop_pa (Pa): the ratio of the laws of scenario.rate_law
    and scenario.iop_law at the new and at the config's value."""
    mat = cfg.material
    if param.key == "material.toughness_rate_exponent":
        new = speed_factor(replace(mat, toughness_rate_exponent=value), velocity_m_s)
        return new / speed_factor(mat, velocity_m_s)
    if param.key == "material.iop_exponent_toughness":
        p0 = mat.iop_reference_pa if mat.iop_reference_pa > 0 else mmhg_to_pa(15.0)
        extra = replace(mat, iop_reference_pa=p0, iop_exponent_toughness=value,
                        iop_exponent_strength=0.0)
        return iop_factors(extra, iop_pa)[0]
    raise KeyError(f"{param.name} is not a law of the cutting toughness")
