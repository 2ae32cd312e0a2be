"""The bag's whole scenario reaches the node: make-bags with every physics field of the
interface table at a non-default value, then `replay --bag-scenario`; the node process the
replay starts reports (its start-up "scenario:" log line) each of those values. The check
stops the node once it has reported, before it builds the eye."""
import json
import threading
import time

import pytest

pytest.importorskip("rclpy")

from corneal_cut_sim import interface as I  # noqa: E402
from corneal_cut_sim.bags import replay as R  # noqa: E402
from corneal_cut_sim.bags.errors import ReplayError  # noqa: E402
from corneal_cut_sim.bags.reading import read_pose_bag  # noqa: E402
from corneal_cut_sim.cli import main  # noqa: E402
from corneal_cut_sim.config import load_insertion_config  # noqa: E402

#: a scenario file with every physics field off the library default and the config files
SCENARIO = """\
iop_pa: 2333.14178
mesh: refined
mass_scale_factor: 2.0e+4
damping_1_s: 250.0
friction: 0.05
geometry: {radius_m: 12.0e-3, diameter_m: 22.0e-3, thickness_m: 0.7e-3}
keratome: {full_width_m: 3.0e-3, full_width_at_m: 1.5e-3, thickness_m: 0.12e-3,
           length_m: 3.5e-3, bevel_deg: 20.0}
material: {a_pa: 2.3e+5, b: 30.5, poisson: 0.48, density_kg_m3: 1050.0,
           equivalent_strain: von_mises, failure_stress_pa: 2.5e+5, cutting_toughness_j_m2: 170.0,
           cut_spacing_m: 4.0e-5, cut_rise_m: 0.5e-4, cut_release_m: 0.9e-4,
           puncture_layer_m: 2.5e-5, fracture_energy_j_m2: 10.0, iop_reference_pa: 2100.0,
           iop_exponent_toughness: 1.2, iop_exponent_strength: -0.5}
"""


def _reported(log_path, timeout_s):
    """The JSON of the node's 'scenario:' log line, once it is written."""
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        try:
            for line in open(log_path, errors="replace"):
                if "scenario: {" in line:
                    return json.loads(line.split("scenario: ", 1)[1])
        except FileNotFoundError:
            pass
        time.sleep(0.1)
    raise AssertionError(f"the node reported no scenario within {timeout_s} s")


def test_every_physics_field_of_the_bag_reaches_the_node(tmp_path, monkeypatch):
    scen = tmp_path / "scenario.yaml"
    scen.write_text(SCENARIO)
    assert main(["make-bags", "--config", str(scen), "--out", str(tmp_path / "bags"),
                 "--velocities-mm-s", "2", "--rate-hz", "50", "--travel-mm", "0.05",
                 "--hold-s", "0"]) == 0
    bag = tmp_path / "bags" / "insertion_2mm_s"
    stored = I.parameter_values(read_pose_bag(bag).scenario())
    assert set(stored) == set(I.PHYSICS)
    # each field differs from what the node would take without the bag
    files = I.parameter_values(load_insertion_config())
    assert [n for n in I.PHYSICS if stored[n] == files[n]] == []

    started = []

    class Node(R._NodeProcess):
        def __init__(self, command):
            super().__init__(command)
            started.append(self)

    monkeypatch.setattr(R, "_NodeProcess", Node)
    errors = []

    def run():
        try:
            R.replay(bag, tmp_path / "out", fast=True, bag_scenario=True, start_timeout_s=120,
                     log=lambda text: None)
        except ReplayError as exc:  # the node is stopped below, on purpose
            errors.append(exc)

    th = threading.Thread(target=run, daemon=True)
    th.start()
    try:
        t_end = time.monotonic() + 30
        while not started and time.monotonic() < t_end:
            time.sleep(0.05)
        assert started, "replay started no node"
        report = _reported(started[0].log_path, 120)
    finally:
        if started:
            started[0].proc.kill()
        th.join(timeout=60)
        if started:
            started[0].stop()
    assert errors and "node" in str(errors[0])
    # the node's parameters are the bag's values ...
    for name, value in stored.items():
        want = pytest.approx(value, rel=1e-15) if isinstance(value, float) else value
        assert report["parameters"][name] == want, name
    # ... and so is the model it builds from them (SI), whole eye
    cfg = read_pose_bag(bag).scenario()
    for name, p in I.PHYSICS.items():
        a, b = report["config"], cfg
        for part in p.field.split("."):
            a, b = a[part], b[part]
        assert a == (pytest.approx(b, rel=1e-15) if isinstance(b, float) else b), name
    assert report["config"]["half"] is False


def test_node_refuses_a_set_physics_parameter_out_of_range():
    """-1 is unset; any other value outside the table's range stops the node (exit 2)."""
    import subprocess
    r = subprocess.run(R.default_node_command(["-p", "material.a_pa:=-0.5",
                                               "-r", "__node:=cutting_node_bad_a"]),
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr[-2000:]
    assert "material.a_pa must lie in [1000, 1e+08] Pa, got -0.5" in r.stderr
