"""Intraocular pressure on the corneal dome, limbus clamped, brought to equilibrium by DR:
the apex stress matches the pressurised spherical shell."""
import numpy as np
import pytest

from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.scenario.eye_mesh import EyeGeometry, eye_mesh
from corneal_cut_sim.units import mmhg_to_pa

GEO = EyeGeometry()


def _inflate(iop_mmhg):
    mesh = eye_mesh(GEO, "realtime")
    loads = Loads(pressures=[("posterior", mmhg_to_pa(iop_mmhg))], fixed=[("limbus", "xyz")],
                  load_amplitude=(np.array([0.0, 1e-3]), np.array([0.0, 1.0])))
    s = ExplicitSolver(build_model(mesh, CorneaMaterial(), loads, mass_scale_factor=100.0))
    s.solve_static(1e-3, tol=1e-4)
    c = mesh.nodes[mesh.elems].mean(axis=1)
    apex = np.hypot(c[:, 0], c[:, 1]) < 2e-3
    return s, apex


@pytest.mark.parametrize("iop", [15.0, 18.0])
def test_apex_stress_matches_pressurised_shell(iop):
    """Away from the clamped limbus the dome is a thick spherical shell: mean hoop stress
    p r_i^2 / (r_o^2 - r_i^2), radial stress from -p to 0, so von Mises ~ that + p/2 (3 %)."""
    s, apex = _inflate(iop)
    p = mmhg_to_pa(iop)
    ri, ro = GEO.radius_m - GEO.thickness_m, GEO.radius_m
    expected = p * ri ** 2 / (ro ** 2 - ri ** 2) + 0.5 * p
    assert abs(s.sig_vm[apex].mean() / expected - 1.0) < 0.03
    e = s.energies()
    assert e["kinetic"] < 1e-4 * e["strain"]  # at rest
    assert s.displacement[:, 2].max() > 0  # the apex moves outwards
