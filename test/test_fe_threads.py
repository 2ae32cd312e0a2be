"""The parallel element kernel is race-free and the nodal passes are serial (small models) or
run over fixed blocks of nodes whose sums add in block order (large ones): 1 and 2 numba
threads give bit-identical trajectories, under fixed damping and under dynamic relaxation (its
Rayleigh quotient is such a sum); mass scaling reaches its target step."""
import json
import os
import subprocess
import sys

import numpy as np

from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

_SCRIPT = """
import json, numba, numpy as np, hashlib
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.fe.stepper import NODAL_PARALLEL_MIN, uses_team
mesh = box_mesh(*DIMS, (4e-3, 2e-3, 2e-3))
loads = Loads(pressures=[("z1", 3e3)], fixed=[("z0", "xyz")])
s = ExplicitSolver(build_model(mesh, CorneaMaterial(**MAT), loads), damping=50.0)
s.step(STEPS)
dr = ExplicitSolver(build_model(mesh, CorneaMaterial(**MAT), loads), adaptive_dr=True)
dr.step(STEPS)
print(json.dumps({"threads": numba.get_num_threads(),
                  "blocks": bool(mesh.n_nodes >= NODAL_PARALLEL_MIN),
                  "team": bool(uses_team(s.model.arrays, s.state, numba.get_num_threads())),
                  "x": hashlib.sha256(s.x.tobytes()).hexdigest(), "t": s.time,
                  "u_dr": (dr.x - dr.X).ravel().tolist(), "t_dr": dr.time}))
"""


def _run(threads, dims=(8, 4, 4), steps=300, material=None):
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads))
    script = f"DIMS, STEPS, MAT = {tuple(dims)}, {int(steps)}, {dict(material or {})!r}\n" + _SCRIPT
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                         timeout=600, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _assert_same_bits(one, two):
    """The two runs' fixed-damping positions and times, and their dynamic relaxation's
    displacements (not all zero) and times, are bit-identical."""
    assert one["x"] == two["x"] and one["t"] == two["t"]
    u1, u2 = np.array(one["u_dr"]), np.array(two["u_dr"])
    assert np.abs(u1).max() > 0
    np.testing.assert_array_equal(u1, u2)
    assert one["t_dr"] == two["t_dr"]


def test_one_and_two_threads_bit_identical():
    """Fixed damping and dynamic relaxation: bit-identical positions and times."""
    one, two = _run(1), _run(2)
    assert one["threads"] == 1 and two["threads"] == 2 and not one["blocks"]
    _assert_same_bits(one, two)


def test_blocked_nodal_passes_bit_identical_on_one_and_two_threads():
    """A model of 68,921 nodes (above stepper.NODAL_PARALLEL_MIN): its nodal passes run over
    blocks, in a region each on 1 thread and as the team's jobs on 2, and the two give the same
    bits."""
    one, two = _run(1, (40, 40, 40), 20), _run(2, (40, 40, 40), 20)
    assert one["blocks"] and two["threads"] == 2
    assert two["team"] and not one["team"]
    _assert_same_bits(one, two)


def test_prony_model_bit_identical_on_one_and_two_threads():
    """A material with a Prony series: its overstress is a job of the team on 2 threads, a
    region of its own on 1; the same bits."""
    mat = {"prony_g": (0.4, 0.2), "prony_tau_s": (1e-3, 1e-2)}
    one, two = _run(1, material=mat), _run(2, material=mat)
    assert two["team"] and not one["team"]
    _assert_same_bits(one, two)


def test_mass_scaling_reaches_target_step():
    mesh = box_mesh(4, 4, 4, (1e-3, 1e-3, 1e-3))
    mat = CorneaMaterial()
    crit0 = ExplicitSolver(build_model(mesh, mat, Loads())).critical_dt()
    target = 10.0 * crit0
    model = build_model(mesh, mat, Loads(), mass_scale_target_dt=target)
    crit = ExplicitSolver(model).critical_dt()
    assert abs(crit / target - 1.0) < 1e-9
    assert abs(model.mass_scaling - 100.0) < 1e-6  # dt ~ sqrt(rho): 10x step = 100x mass
    # halving the factor halves the density
    half = build_model(mesh, mat, Loads(), mass_scale_factor=50.0)
    assert np.allclose(half.rho_e, 50.0 * mat.density_kg_m3)
