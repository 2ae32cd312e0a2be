"""The layered config: library defaults < material file < calibration file < scenario file <
overrides; None is unset in every layer; a malformed file names the file and the key."""

import pytest

from corneal_cut_sim.config import (build_config, calibrated_strengths, load_insertion_config,
                                    load_material)
from corneal_cut_sim.errors import ConfigError
from corneal_cut_sim.scenario.insertion import PROVISIONAL_TOUGHNESS_J_M2, InsertionConfig


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_bundled_material_is_the_papers():
    m = load_material()
    assert m.a_pa == 0.22e6 and m.b == 32.88 and m.equivalent_strain == "paper"
    # the provisional strengths (until calibrate refits them) and the cut law's lengths
    assert m.poisson == 0.49 and m.failure_stress_pa == 6.7e7
    assert m.cutting_toughness_j_m2 == 150.0 and m.cut_spacing_m == 3.0e-5
    assert m.cut_rise_m == 3.0e-5 and m.cut_release_m == 1.0e-4 and m.puncture_layer_m == 3.0e-5


@pytest.mark.parametrize("text,match", [
    ("a_pa: 0.22e6\nstiffness: 3\n", r"m\.yaml: unknown key.*stiffness"),
    ("b: '32 MPa'\n", r"m\.yaml: (material\.)?b must be a number"),
    ("a_pa: -1\n", r"m\.yaml.*a_pa must be positive"),
    ("equivalent_strain: 3\n", r"m\.yaml: (material\.)?equivalent_strain must be a string"),
    ("a_pa: .nan\n", r"m\.yaml: (material\.)?a_pa is NaN"),
    ("- 1\n- 2\n", r"m\.yaml must be a mapping.*list"),
    ("a_pa: [1\n", r"cannot read material file .*m\.yaml")])
def test_bad_material_file(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_material(_write(tmp_path, "m.yaml", text))
    with pytest.raises(ConfigError, match=match):
        build_config(material_path=tmp_path / "m.yaml")


@pytest.mark.parametrize("text,match", [
    ("- velocity_m_s: 1\n", r"s\.yaml must be a mapping.*list"),
    ("material: 5\n", r"s\.yaml: material must be a mapping.*5"),
    ("geometry: [1, 2]\n", r"s\.yaml: geometry must be a mapping"),
    ("speed: 3\n", r"s\.yaml: unknown key.*'speed'"),
    ("material:\n  stiffness: 3\n", r"s\.yaml: unknown key.*'material\.stiffness'"),
    ("travel_m: 4 mm\n", r"s\.yaml: travel_m must be a number"),
    ("half: 1\n", r"s\.yaml: half must be true or false"),
    ("mesh: 3\n", r"s\.yaml: mesh must be a string"),
    ("half: 2.5\n", r"s\.yaml: half must be true or false"),
    ("material:\n  cut_spacing_m: 0\n", r"s\.yaml: material: .*cut_spacing_m must be a length > 0"),
    ("material:\n  b: -2\n", r"scenario file .*s\.yaml: material: .*b must be positive"),
    ("geometry:\n  thickness_m: -1\n", r"s\.yaml: geometry: .*thickness_m")])
def test_bad_scenario_file_names_the_file_and_the_key(tmp_path, text, match):
    with pytest.raises(ConfigError, match=match):
        load_insertion_config(_write(tmp_path, "s.yaml", text))


def test_bad_calibration_file(tmp_path):
    with pytest.raises(ConfigError, match=r"c\.yaml: unknown key.*a_pa"):
        calibrated_strengths(_write(tmp_path, "c.yaml", "a_pa: 3\n"))
    with pytest.raises(ConfigError, match=r"c\.yaml must be a mapping"):
        build_config(calibration_path=_write(tmp_path, "c.yaml", "3\n"))
    assert calibrated_strengths(tmp_path / "missing.yaml") == {}


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read material file"):
        load_material(tmp_path / "nope.yaml")
    with pytest.raises(ConfigError, match="cannot read scenario file"):
        load_insertion_config(tmp_path / "nope.yaml")


def test_demo_cli_reads_the_material_and_rejects_a_bad_one(tmp_path, capsys):
    from corneal_cut_sim.cli import main
    assert main(["demo", "--material", str(_write(tmp_path, "bad.yaml", "poisson: 0.7\n"))]) == 2
    err = capsys.readouterr().err
    assert "poisson" in err and "bad.yaml" in err


def test_layers_in_order(tmp_path):
    """Each layer over the one below; a null value or a None override is unset (the layer
    below stands)."""
    mat = _write(tmp_path, "m.yaml", "a_pa: 3.0e+5\nb: 20.0\npoisson: 0.45\n"
                 "failure_stress_pa: 5.0e+5\ncutting_toughness_j_m2: null\n")
    cal = _write(tmp_path, "c.yaml", "failure_stress_pa: 2.0e+5\ncutting_toughness_j_m2: 180.0\n")
    scen = _write(tmp_path, "s.yaml", "material:\n  b: 25.0\n  poisson: null\n"
                  "travel_m: 1.0e-3\nhold_s: null\n")
    cfg = build_config(scen, {"material.a_pa": 0.4e6, "material.b": None, "iop_pa": 2000.0},
                       material_path=mat, calibration_path=cal)
    m = cfg.material
    assert m.a_pa == 0.4e6              # override over the material file
    assert m.b == 25.0                  # scenario over the material file (override unset)
    assert m.poisson == 0.45            # material file (scenario unset)
    assert m.failure_stress_pa == 2.0e5  # calibration over the material file
    assert m.cutting_toughness_j_m2 == 180.0  # calibration (material file unset)
    assert m.density_kg_m3 == InsertionConfig().material.density_kg_m3  # library default
    assert cfg.travel_m == 1.0e-3 and cfg.hold_s == InsertionConfig().hold_s
    assert cfg.iop_pa == 2000.0
    # no calibration file: the library's provisional strengths, unless the material file sets one
    empty = tmp_path / "none.yaml"
    cfg = build_config(material_path=mat, calibration_path=empty)
    assert cfg.material.failure_stress_pa == 5.0e5
    assert cfg.material.cutting_toughness_j_m2 == PROVISIONAL_TOUGHNESS_J_M2


def test_bundled_scenario_takes_the_calibrated_strengths():
    cfg = load_insertion_config()
    fitted = calibrated_strengths()
    assert set(fitted) <= {"failure_stress_pa", "cutting_toughness_j_m2", "iop_reference_pa",
                           "iop_exponent_toughness", "iop_exponent_strength"}
    strengths = {"failure_stress_pa": load_material().failure_stress_pa,
                 "cutting_toughness_j_m2": load_material().cutting_toughness_j_m2, **fitted}
    assert cfg.material.failure_stress_pa == strengths["failure_stress_pa"]
    assert cfg.material.cutting_toughness_j_m2 == strengths["cutting_toughness_j_m2"]
    for key in ("iop_reference_pa", "iop_exponent_toughness", "iop_exponent_strength"):
        assert getattr(cfg.material, key) == fitted.get(key, 0.0), key  # the fitted IOP law
    assert cfg.material.a_pa == 0.22e6 and cfg.material.cut_spacing_m == 3.0e-5
    # a whole section as a dataclass override replaces the layers below for that section
    lib = InsertionConfig().material
    assert load_insertion_config(None, material=lib).material == lib


def test_config_imports_no_module_above_it():
    """config is imported by calibration, paper and validation, never the other way round."""
    import subprocess
    import sys
    code = ("import sys, corneal_cut_sim.config; "
            "print(sorted(m for m in sys.modules if m.startswith('corneal_cut_sim.')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    for above in ("calibration", "paper", "validation", "node", "bags", "interface"):
        assert f"corneal_cut_sim.{above}'" not in out, above
