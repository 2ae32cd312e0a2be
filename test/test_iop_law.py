"""The fitted IOP law: G_c and A x (P / P0)^k at the session's IOP, exactly; a zero exponent is
no law; the node parameters and the config files reach the model's material; validate
--physical-only switches it off. No FE run (the model builder is captured)."""
from dataclasses import replace

import pytest

from corneal_cut_sim import interface as I
from corneal_cut_sim.config import build_config, calibrated_strengths
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.scenario.iop_law import (PHYSICAL_ONLY, has_iop_law, iop_factors,
                                              material_at_iop)
from corneal_cut_sim.units import mmhg_to_pa

P15, P18 = mmhg_to_pa(15.0), mmhg_to_pa(18.0)
LAW = CorneaMaterial(failure_stress_pa=0.5e6, cutting_toughness_j_m2=150.0,
                     iop_reference_pa=P15, iop_exponent_toughness=1.57,
                     iop_exponent_strength=0.8)


def test_scaling_at_18_mmhg_is_the_power_law_exactly():
    m = material_at_iop(LAW, P18)
    assert m.cutting_toughness_j_m2 == 150.0 * (P18 / P15) ** 1.57
    assert m.failure_stress_pa == 0.5e6 * (P18 / P15) ** 0.8
    assert m.cutting_toughness_j_m2 == pytest.approx(150.0 * 1.2 ** 1.57, rel=1e-14)
    assert m.failure_stress_pa == pytest.approx(0.5e6 * 1.2 ** 0.8, rel=1e-14)
    assert m.a_pa == LAW.a_pa and m.cut_spacing_m == LAW.cut_spacing_m  # nothing else
    assert material_at_iop(m, P18) == m  # applied once: the law is cleared
    at15 = material_at_iop(LAW, P15)
    assert (at15.cutting_toughness_j_m2, at15.failure_stress_pa) == (150.0, 0.5e6)


def test_zero_exponent_is_no_law():
    off = replace(LAW, **{k.split(".")[1]: v for k, v in PHYSICAL_ONLY.items()})
    assert not has_iop_law(off) and material_at_iop(off, P18) is off
    assert iop_factors(off, 0.0) == (1.0, 1.0)  # any IOP, 0 included
    only_g = replace(LAW, iop_exponent_strength=0.0)
    m = material_at_iop(only_g, P18)
    assert m.failure_stress_pa == 0.5e6 and m.cutting_toughness_j_m2 > 150.0
    lib = CorneaMaterial()
    assert not has_iop_law(lib) and lib.iop_reference_pa == 0.0


def test_bad_iop_law_is_refused():
    with pytest.raises(FEInputError, match="iop_reference_pa must be > 0"):
        replace(LAW, iop_reference_pa=0.0)
    with pytest.raises(FEInputError, match="iop_exponent_strength must be a finite"):
        replace(LAW, iop_exponent_strength=float("nan"))
    with pytest.raises(FEInputError, match="IOP > 0"):
        material_at_iop(LAW, 0.0)


@pytest.fixture
def built_material(monkeypatch):
    """The material CuttingSession hands to build_model (captured; no model is built)."""
    import corneal_cut_sim.scenario.session as session
    got = []

    class Built(Exception):
        pass

    def capture(mesh, material, loads, **kw):
        got.append(material)
        raise Built

    monkeypatch.setattr(session, "build_model", capture)

    def build(cfg):
        with pytest.raises(Built):
            session.CuttingSession(cfg)
        return got.pop()
    return build


def test_node_parameters_reach_the_model_material(built_material):
    """Parameters at the node's edge -> config -> the session's model: G_c and A at the IOP."""
    values = {n: p.default for n, p in I.PARAMETERS.items()}
    values.update({"iop_mmhg": 18.0, "material.cutting_toughness_j_m2": 200.0,
                   "material.failure_stress_pa": 0.6e6, "material.iop_reference_pa": P15,
                   "material.iop_exponent_toughness": 2.0,
                   "material.iop_exponent_strength": 0.5})
    cfg = build_config(overrides=I.config_overrides(values))
    assert cfg.material.iop_exponent_toughness == 2.0  # the config keeps the law ...
    m = built_material(cfg)  # ... the model gets the strengths at the IOP
    ratio = mmhg_to_pa(18.0) / P15
    assert m.cutting_toughness_j_m2 == pytest.approx(200.0 * ratio ** 2.0, rel=1e-14)
    assert m.failure_stress_pa == pytest.approx(0.6e6 * ratio ** 0.5, rel=1e-14)
    # unset parameters (the sentinel) leave the config files' law in place
    for name in ("material.iop_exponent_toughness", "material.iop_exponent_strength"):
        values[name] = I.PARAMETERS[name].default
    cfg = build_config(overrides=I.config_overrides(values))
    fitted = calibrated_strengths()
    assert cfg.material.iop_exponent_toughness == fitted.get("iop_exponent_toughness", 0.0)


def test_bundled_law_and_physical_only(built_material):
    """The bundled calibration sets the law; PHYSICAL_ONLY leaves the physics: at 18 mmHg
    the model then gets the 15 mmHg strengths."""
    fitted = calibrated_strengths()
    assert fitted["iop_reference_pa"] == pytest.approx(P15, rel=1e-12)
    assert fitted["iop_exponent_toughness"] > 0
    cfg = build_config(overrides={"iop_pa": P18})
    on = built_material(cfg)
    assert on.cutting_toughness_j_m2 == pytest.approx(
        fitted["cutting_toughness_j_m2"] * 1.2 ** fitted["iop_exponent_toughness"], rel=1e-12)
    off = built_material(build_config(overrides={"iop_pa": P18, **PHYSICAL_ONLY}))
    assert off.cutting_toughness_j_m2 == fitted["cutting_toughness_j_m2"]
    assert off.failure_stress_pa == fitted["failure_stress_pa"]


def test_validate_physical_only_switches_the_law_off(monkeypatch, tmp_path):
    """validate --physical-only hands the grid a config without the law (grid captured)."""
    from corneal_cut_sim import validation
    from corneal_cut_sim.cli import main
    got = []

    def capture(cfg, *a, **kw):
        got.append(cfg)
        raise RuntimeError("captured")  # the CLI reports it (exit 1); the config is kept

    monkeypatch.setattr(validation, "run_grid", capture)
    for flag, law in (([], True), (["--physical-only"], False)):
        main(["validate", "--out", str(tmp_path / f"v{len(flag)}"), *flag])
        assert has_iop_law(got.pop().material) is law
