"""The ROS-free interface table: the generated docs are current, msg_docs agree with it, the
unset sentinel maps to None in one place, parameters <-> config fields round-trip with their
unit edges, and no module spells a topic name of the table itself."""
import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

from corneal_cut_sim import interface as I
from corneal_cut_sim.config import build_config, load_insertion_config
from corneal_cut_sim.errors import InputError
from corneal_cut_sim.units import PA_PER_MMHG

ROOT = Path(__file__).resolve().parents[1]


def test_generated_docs_and_parameter_file_are_current():
    for path, text in I.generated_files(ROOT).items():
        assert path.read_text() == text, (f"{path.name} is stale: run "
                                          "`python -m corneal_cut_sim.interface`")


def test_msg_docs_rows_match_the_table():
    for t in I.NODE_TOPICS:
        text = (ROOT / "msg_docs" / t.doc).read_text()
        assert text.startswith(f"# `{t.name}`\n"), t.doc
        rows = dict(re.findall(r"^\| (\w+) \| (.+?) \|$", text, re.M))
        assert rows["kind"] == t.kind and rows["type"] == f"`{t.type}`", t.doc
        if t.qos is not None:
            assert rows["QoS"].startswith(t.qos.words()), t.doc


def test_interface_imports_no_ros():
    code = "import sys, corneal_cut_sim.interface; print('rclpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    assert out.strip() == "False"


def test_unset_is_none_and_set_values_cross_the_unit_edge():
    defaults = {n: p.default for n, p in I.PARAMETERS.items()}
    over = I.config_overrides(defaults)
    # every config-sourced parameter at its sentinel is unset; iop and mesh carry the
    # library's default (the node has no scenario file)
    assert set(over) == {"iop_pa", "mesh"}
    assert over["iop_pa"] == pytest.approx(15.0 * PA_PER_MMHG, rel=1e-15)
    assert build_config(overrides=over) == load_insertion_config()
    set_ = dict(defaults, **{"iop_mmhg": 20.0, "material.puncture_layer_m": 0.0,
                             "material.equivalent_strain": "von_mises",
                             "material.cut_spacing_m": 2e-5})
    over = I.config_overrides(set_)
    assert over["iop_pa"] == pytest.approx(2666.44774830, rel=1e-10)  # 20 x 133.3224 Pa
    # 0 is a value, not "unset": no posterior layer
    assert over["material.puncture_layer_m"] == 0.0
    assert over["material.equivalent_strain"] == "von_mises"
    assert over["material.cut_spacing_m"] == 2e-5
    assert I.PARAMETERS["max_blade_speed_mm_s"].to_si(10.0) == pytest.approx(0.01)
    for name, bad in (("material.a_pa", -0.5), ("material.poisson", 0.6), ("iop_mmhg", -1.0),
                      ("material.equivalent_strain", "tresca"), ("material.cut_spacing_m", 0.0)):
        with pytest.raises(InputError, match=re.escape(name)):
            I.config_overrides(dict(defaults, **{name: bad}))


def test_parameters_round_trip_a_scenario():
    """parameter_values(cfg) through the node's edge gives back cfg's physics (whole eye)."""
    cfg = load_insertion_config(None, iop_pa=17.5 * PA_PER_MMHG, mesh="refined",
                                damping_1_s=123.0, friction=0.1)
    values = I.parameter_values(cfg)
    assert set(values) == set(I.PHYSICS)
    assert values["iop_mmhg"] == pytest.approx(17.5, rel=1e-15)
    for name, value in values.items():
        assert type(value) is type(I.PARAMETERS[name].default), name
    back = build_config(overrides=I.config_overrides(values))
    for name, p in I.PHYSICS.items():
        a, b = back, cfg
        for part in p.field.split("."):
            a, b = getattr(a, part), getattr(b, part)
        assert a == pytest.approx(b, rel=1e-15) if isinstance(b, float) else a == b, name
    args = I.node_arguments(values)
    assert args[:4] == ["-p", f"iop_mmhg:={values['iop_mmhg']!r}", "-p", "mesh:=refined"]
    assert "friction:=0.1" in args


def _string_constants(tree):
    """String constants of a module, docstrings left out."""
    docs = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)):
            body = getattr(node, "body", [])
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docs.add(id(body[0].value))
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.value


def test_no_topic_name_spelled_outside_the_table():
    names = {t.name for t in (*I.NODE_TOPICS, I.CLOCK, I.MEASURED_CF)}
    for path in sorted((ROOT / "corneal_cut_sim").rglob("*.py")):
        if path.name == "interface.py":
            continue
        tree = ast.parse(path.read_text())
        spelled = names.intersection(_string_constants(tree))
        assert not spelled, f"{path.relative_to(ROOT)} spells {sorted(spelled)}"
