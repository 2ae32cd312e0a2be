"""Verification problems of the FE core, shared by the tests and `corneal-cut-sim demo`."""
import math
from dataclasses import dataclass

import numpy as np

from corneal_cut_sim.fe.material import KAPPA, CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver


@dataclass
class UniaxialPoint:
    """One quasi-static uniaxial state: Hencky strains (-), Eq. 3 strain, stresses (Pa)."""

    axial_strain: float
    lateral_strain: float
    equivalent_strain: float
    kirchhoff_axial_pa: float
    eq1_pa: float

    @property
    def relative_error(self):
        return self.kirchhoff_axial_pa / self.eq1_pa - 1.0


def uniaxial_tension(n=1, form="paper", poisson=0.49, strains=(0.02, 0.05, 0.1), size=1e-3,
                     progress=None, material=None):
    """Quasi-static uniaxial tension of an n^3 cube (edge ``size`` m) by dynamic relaxation.

    Symmetry planes x0, y0, z0; x1 pulled to each axial Hencky strain in ``strains``. The axial
    Kirchhoff stress comes from the reaction force on x1 and the deformed cross-section.
    ``material`` (a CorneaMaterial) overrides form and poisson. Returns a list of
    UniaxialPoint, and the material used.
    """
    mesh = box_mesh(n, n, n, (size, size, size))
    mat = material or CorneaMaterial(equivalent_strain=form, poisson=poisson)
    form = mat.equivalent_strain
    smax = strains[-1]
    loads = Loads(fixed=[("x0", "x"), ("y0", "y"), ("z0", "z")],
                  prescribed=[("x1", "x", size * math.expm1(smax))],
                  bc_amplitude=(np.array([0.0, 1.0]), np.array([0.0, 1.0])))
    s = ExplicitSolver(build_model(mesh, mat, loads, mass_scale_factor=1e4), adaptive_dr=True)
    dofs = 3 * mesh.node_sets["x1"]
    points = []
    for eps in strains:
        s.solve_static(math.expm1(eps) / math.expm1(smax), tol=1e-8)
        d = s.displacement
        lam = 1.0 + d[mesh.node_sets["x1"], 0].mean() / size
        ly = 1.0 + d[mesh.node_sets["y1"], 1].mean() / size
        lz = 1.0 + d[mesh.node_sets["z1"], 2].mean() / size
        h = np.log([lam, ly, lz])
        eps_eq = KAPPA[form] * math.sqrt((h[0] - h[1]) ** 2 + (h[1] - h[2]) ** 2 + (h[2] - h[0]) ** 2)
        cauchy = s.reaction(dofs) / (size * ly * size * lz)
        points.append(UniaxialPoint(float(h[0]), float(0.5 * (h[1] + h[2])), eps_eq,
                                    float(cauchy * lam * ly * lz), float(mat.equivalent_stress(eps_eq))))
        if progress:
            progress()
    return points, mat


def demo_report(material, progress=None):
    """Text report of the verification problem run by `make demo` until the scenario lands."""
    lines = [f"Uniaxial tension of a 3x3x3 hex8 cube (Eq. 3 form '{material.equivalent_strain}', "
             f"nu = {material.poisson}), quasi-static by adaptive dynamic relaxation:",
             f"{'eps_axial':>10} {'eps_lateral':>12} {'eps_eq(Eq.3)':>13} {'tau_FE [MPa]':>13} "
             f"{'Eq.1 [MPa]':>11} {'error':>8}"]
    pts, _ = uniaxial_tension(3, strains=(0.01, 0.02, 0.04, 0.06, 0.08, 0.1), progress=progress,
                              material=material)
    for p in pts:
        lines.append(f"{p.axial_strain:>10.4f} {p.lateral_strain:>12.4f} {p.equivalent_strain:>13.4f} "
                     f"{p.kirchhoff_axial_pa / 1e6:>13.4f} {p.eq1_pa / 1e6:>11.4f} "
                     f"{100 * p.relative_error:>7.3f}%")
    worst = max(abs(p.relative_error) for p in pts)
    lines.append(f"largest deviation from Eq. 1: {100 * worst:.3f} % (goal: below 1 %)")
    return "\n".join(lines), worst
