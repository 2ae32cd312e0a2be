"""The bundled material config loads; bad configs name the offending key."""
import math

import pytest

from corneal_cut_sim.config import load_material
from corneal_cut_sim.fe.errors import FEInputError


def test_bundled_material_is_the_papers():
    m = load_material()
    assert m.a_pa == 0.22e6 and m.b == 32.88 and m.equivalent_strain == "paper"
    assert m.poisson == 0.49 and math.isinf(m.failure_stress_pa)


@pytest.mark.parametrize("text,match", [("a_pa: 0.22e6\nstiffness: 3\n", "unknown key.*stiffness"),
                                        ("b: '32 MPa'\n", "b .* must be a number"),
                                        ("a_pa: -1\n", "a_pa must be positive"),
                                        ("equivalent_strain: 3\n", "equivalent_strain .* string"),
                                        ("- 1\n- 2\n", "must be a mapping")])
def test_bad_material_config(tmp_path, text, match):
    p = tmp_path / "m.yaml"
    p.write_text(text)
    with pytest.raises(FEInputError, match=match):
        load_material(p)


def test_missing_file(tmp_path):
    with pytest.raises(FEInputError, match="cannot read material config"):
        load_material(tmp_path / "nope.yaml")


def test_demo_cli_reads_the_material_and_rejects_a_bad_one(tmp_path, capsys):
    from corneal_cut_sim.cli import main
    bad = tmp_path / "bad.yaml"
    bad.write_text("poisson: 0.7\n")
    assert main(["demo", "--material", str(bad)]) == 2
    assert "poisson" in capsys.readouterr().err


def test_scenario_config_gets_a_finite_failure_stress():
    """The scenario's strengths: A and the edge strength fitted by calibrate when
    config/calibration.yaml holds them (else the provisional A, and A for the edge)."""
    from corneal_cut_sim.calibration import calibrated_strengths
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.scenario.insertion import PROVISIONAL_FAILURE_STRESS_PA
    cfg = load_insertion_config()
    fitted = calibrated_strengths()
    a = fitted.get("failure_stress_pa", PROVISIONAL_FAILURE_STRESS_PA)
    assert cfg.material.failure_stress_pa == a
    assert cfg.material.edge_resistance_pa == fitted.get("cutting_stress_pa", a)
    assert cfg.material.a_pa == 0.22e6
