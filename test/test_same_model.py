"""Every entry point builds its model from the same config files: `bench --scenario`,
`simulate`, `validate`, `calibrate`, `make-bags` and the node get the same material constants
and strengths (the InsertionConfig each hands to the model is captured; no FE runs)."""
import dataclasses

import pytest

from corneal_cut_sim.config import CALIBRATED_KEYS, calibrated_strengths, load_material
from corneal_cut_sim.units import mm_s_to_m_s, mmhg_to_pa


class Captured(Exception):
    """Raised by the stand-ins below once they have the config (the CLI reports it as a bug,
    exit 1; a direct call raises it)."""


def _captured(run, got):
    """Run an entry point up to its model build; the InsertionConfig it built."""
    try:
        run()
    except Captured:
        pass
    assert got, "the entry point built no model"
    return got.pop()


@pytest.fixture
def capture(monkeypatch):
    """Replace the model builders (Insertion, CuttingSession, validation.run_grid, calibrate,
    make_bags) by stand-ins that record the InsertionConfig and stop."""
    import corneal_cut_sim.bags.writer as writer
    import corneal_cut_sim.calibration as calibration
    import corneal_cut_sim.scenario.insertion as insertion
    import corneal_cut_sim.scenario.session as session
    import corneal_cut_sim.validation as validation
    got = []

    def stop(cfg, *args, **kwargs):
        got.append(cfg)
        raise Captured

    monkeypatch.setattr(insertion, "Insertion", stop)
    monkeypatch.setattr(session, "CuttingSession", stop)
    monkeypatch.setattr(validation, "run_grid", stop)
    monkeypatch.setattr(calibration, "calibrate", stop)
    monkeypatch.setattr(writer, "make_bags", lambda out, cfg, *a, **kw: stop(cfg))
    return got


def _strengths():
    """A and G_c of the bundled scenario: the calibration file's, else the material file's."""
    return {**{k: getattr(load_material(), k) for k in CALIBRATED_KEYS}, **calibrated_strengths()}


def _node_config():
    pytest.importorskip("rclpy")
    import rclpy
    from rclpy.context import Context
    from corneal_cut_sim.node import CuttingNode
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        CuttingNode("same_model_node", context=ctx)
    finally:
        rclpy.shutdown(context=ctx)


def test_every_entry_point_builds_the_same_model(capture, tmp_path):
    from corneal_cut_sim import bench
    from corneal_cut_sim.cli import main
    runs = {
        "bench --scenario": lambda: bench.scenario_rtf(models=((True, 0.6e-3),), threads=(1,)),
        "simulate": lambda: main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15",
                                  "--out", str(tmp_path / "x.csv")]),
        "validate": lambda: main(["validate", "--out", str(tmp_path / "v")]),
        "calibrate": lambda: main(["calibrate", "--out", str(tmp_path / "c.yaml")]),
        "make-bags": lambda: main(["make-bags", "--out", str(tmp_path / "b")]),
        "node": _node_config,
    }
    cfgs = {}
    for name, run in runs.items():
        cfgs[name] = _captured(run, capture)
    fitted = _strengths()
    ref = cfgs["simulate"]
    assert ref.material.failure_stress_pa == fitted["failure_stress_pa"]
    assert ref.material.cutting_toughness_j_m2 == fitted["cutting_toughness_j_m2"]
    assert ref.velocity_m_s == mm_s_to_m_s(2.0) and ref.iop_pa == mmhg_to_pa(15.0)
    for name, cfg in cfgs.items():
        assert cfg.material == ref.material, name
        assert cfg.geometry == ref.geometry and cfg.keratome == ref.keratome, name
        assert cfg.iop_pa == pytest.approx(ref.iop_pa, rel=1e-15), name
        for f in ("mesh", "mass_scale_factor", "damping_1_s", "friction",
                  "approach_m", "entry_x_m", "angle_deg", "sample_rate_hz"):
            assert getattr(cfg, f) == getattr(ref, f), (name, f)
    # what each entry point sets on purpose over the shared scenario
    assert cfgs["node"].half is False and ref.half is True
    assert cfgs["bench --scenario"].travel_m == 0.6e-3 and cfgs["bench --scenario"].hold_s == 0
    # make-bags' travel is the one simulate uses (from the config, not a separate default)
    assert cfgs["make-bags"].travel_m == ref.travel_m and cfgs["make-bags"].hold_s == ref.hold_s


def test_a_scenario_file_reaches_bench_and_simulate_alike(capture, tmp_path):
    """The same --config file changes simulate's model; bench's model is simulate's
    (the bench builds from the files through the same function)."""
    from corneal_cut_sim import bench
    from corneal_cut_sim.cli import main
    from corneal_cut_sim.config import load_insertion_config
    scen = tmp_path / "s.yaml"
    scen.write_text("material:\n  a_pa: 2.5e+5\n  failure_stress_pa: 3.0e+5\n")
    sim = _captured(lambda: main(["simulate", "--velocity-mm-s", "2", "--iop-mmhg", "15",
                                  "--config", str(scen), "--out", str(tmp_path / "x.csv")]),
                    capture)
    assert sim.material.a_pa == 2.5e5 and sim.material.failure_stress_pa == 3.0e5
    assert sim.material.cutting_toughness_j_m2 == _strengths()["cutting_toughness_j_m2"]
    cfg = bench.scenario_config("realtime", True, 0.6e-3)
    assert dataclasses.replace(cfg, travel_m=load_insertion_config().travel_m,
                               hold_s=load_insertion_config().hold_s) == load_insertion_config(
        None, velocity_m_s=mm_s_to_m_s(2.0), iop_pa=mmhg_to_pa(15.0))
