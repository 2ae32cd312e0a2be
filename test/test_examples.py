"""examples/drive_insertion.py against the real node (two processes over DDS): a straight
2 mm/s insertion through the puncture and into the cutting phase, one wrench per pose."""
import csv
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corneal_cut_sim.scenario.insertion import InsertionConfig

ROOT = Path(__file__).resolve().parents[1]
TRAVEL_MM, SPEED_MM_S, RATE_HZ = 1.5, 2.0, 200.0
APPROACH_MM = InsertionConfig().approach_m * 1e3  # the example's approach


@pytest.fixture(scope="module")
def driven(tmp_path_factory):
    """Run the node and the example (this process's ROS_DOMAIN_ID, from conftest); returns
    (insertion mm, axial force N, stamps ns, png path, example stdout)."""
    out = tmp_path_factory.mktemp("example")
    node = subprocess.Popen([sys.executable, "-m", "corneal_cut_sim", "node", "--ros-args",
                             "-r", "__node:=cutting_node_example", "-p", "marker_rate_hz:=0.0",
                             "-p", "mode:=exact"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    png, table = out / "force.png", out / "force.csv"
    try:
        run = subprocess.run([sys.executable, str(ROOT / "examples" / "drive_insertion.py"),
                              "--travel-mm", str(TRAVEL_MM), "--speed-mm-s", str(SPEED_MM_S),
                              "--rate-hz", str(RATE_HZ), "--out", str(png), "--csv", str(table)],
                             capture_output=True, text=True, timeout=600)
        node_alive = node.poll() is None
    finally:
        if node.poll() is None:
            node.send_signal(signal.SIGINT)
            try:
                node.wait(timeout=30)
            except subprocess.TimeoutExpired:
                node.kill()
                node.wait()
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:] + node.stdout.read()
    assert node_alive
    with open(table) as fh:
        rows = list(csv.DictReader(fh))
    x, force = (np.array([float(r[k]) for r in rows]) for k in ("insertion_m", "axial_force_n"))
    stamps = np.array([int(r["stamp_ns"]) for r in rows])
    return x * 1e3, force, stamps, png, run.stdout


def test_one_wrench_per_pose_at_the_fixed_rate(driven):
    x, _, stamps, _, stdout = driven
    n = round((APPROACH_MM + TRAVEL_MM) / SPEED_MM_S * RATE_HZ) + 1
    assert len(x) == n  # the example waits for the wrench with each pose's stamp
    assert np.all(np.diff(stamps) == round(1e9 / RATE_HZ))
    assert x[0] == pytest.approx(-APPROACH_MM) and x[-1] == pytest.approx(TRAVEL_MM)
    assert f"{n} poses, {n} wrenches" in stdout


def test_no_force_before_contact(driven):
    x, force, *_ = driven
    assert np.max(np.abs(force[x < -0.01])) < 1e-4


def test_puncture_peak_then_drop_then_cutting_force(driven):
    """The edges cut from first contact (the force rises as they cross the thickness), the
    posterior layer's puncture makes the peak P near one thickness of travel, the force drops
    (measured 15 % on the half model) and then stays on the Q-R plateau."""
    x, force, *_ = driven
    early = x < 1.3
    i_p = int(np.argmax(np.where(early, force, -np.inf)))
    peak = force[i_p]
    assert 0.1 < peak < 0.5 and 0.6 < x[i_p] < 1.3  # cutting, then the posterior layer
    assert np.all(np.diff(force[(x > 0.05) & (x < 0.5)]) > -0.005)  # rising while it cuts in
    after = (x > x[i_p]) & (x < x[i_p] + 0.3)
    q = float(np.min(force[after]))
    assert 0.6 * peak < q < 0.97 * peak  # the puncture drop
    i_q = int(np.flatnonzero(after)[np.argmin(force[after])])
    plateau = force[i_q:]
    assert np.all(np.abs(plateau - plateau.mean()) < 0.15 * plateau.mean())  # flat Q-R


def test_png_written(driven):
    png = driven[3]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
