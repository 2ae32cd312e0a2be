"""Bad input to the FE core gets a clear error naming the problem; unstable runs stop, no NaN."""
import math

import numpy as np
import pytest

from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver


def _mesh():
    return box_mesh(2, 2, 2, (1e-3, 1e-3, 1e-3))


def test_inverted_element():
    mesh = _mesh()
    mesh.elems[3] = mesh.elems[3][[4, 5, 6, 7, 0, 1, 2, 3]]  # mirrored: negative Jacobian
    with pytest.raises(FEInputError, match=r"inverted element.*\b3\b"):
        build_model(mesh, CorneaMaterial())


def test_degenerate_elements():
    mesh = _mesh()
    mesh.elems[1, 6] = mesh.elems[1, 0]
    with pytest.raises(FEInputError, match="degenerate elements \\(repeated nodes\\): \\[1\\]"):
        build_model(mesh, CorneaMaterial())
    flat = _mesh()
    top = flat.elems[5, 4:]
    flat.nodes[top, 2] = flat.nodes[flat.elems[5, 0], 2] + 1e-9  # squashed to a sheet
    with pytest.raises(FEInputError, match="degenerate|inverted"):
        build_model(flat, CorneaMaterial())


@pytest.mark.parametrize("where", ["nodes", "pressure", "prescribed", "amplitude", "nodal"])
def test_nan_inputs(where):
    mesh = _mesh()
    loads = Loads(fixed=[("x0", "xyz")])
    if where == "nodes":
        mesh.nodes[4, 1] = np.nan
    elif where == "pressure":
        loads.pressures = [("x1", float("nan"))]
    elif where == "prescribed":
        loads.prescribed = [("x1", "x", float("inf"))]
    elif where == "amplitude":
        loads.load_amplitude = (np.array([0.0, 1.0]), np.array([0.0, np.nan]))
    else:
        loads.nodal_forces = np.full((mesh.n_nodes, 3), np.nan)
    with pytest.raises(FEInputError, match="NaN"):
        build_model(mesh, CorneaMaterial(), loads)


@pytest.mark.parametrize("field,value", [("a_pa", 0.0), ("b", -1.0), ("density_kg_m3", 0.0),
                                         ("failure_stress_pa", -5.0), ("a_pa", float("nan"))])
def test_non_positive_material_constants(field, value):
    with pytest.raises(FEInputError, match=field):
        CorneaMaterial(**{field: value})


def test_poisson_and_form_checked():
    with pytest.raises(FEInputError, match="poisson"):
        CorneaMaterial(poisson=0.5)
    with pytest.raises(FEInputError, match="equivalent_strain"):
        CorneaMaterial(equivalent_strain="tresca")


def test_time_step_above_stable_limit():
    model = build_model(_mesh(), CorneaMaterial(), Loads(fixed=[("x0", "xyz")]))
    crit = ExplicitSolver(model).critical_dt()
    with pytest.raises(FEInputError, match="above the stable limit"):
        ExplicitSolver(model, dt_fixed=2.0 * crit)
    ExplicitSolver(model, dt_fixed=0.5 * crit).advance_to(20 * crit)  # below the limit: runs


def test_unknown_sets_named():
    with pytest.raises(FEInputError, match="unknown facet set 'top'"):
        build_model(_mesh(), CorneaMaterial(), Loads(pressures=[("top", 1.0)]))
    with pytest.raises(FEInputError, match="unknown node set 'clamp'"):
        build_model(_mesh(), CorneaMaterial(), Loads(fixed=[("clamp", "xyz")]))


def test_unstable_run_stops_with_error_and_no_nan():
    """A crushing pressure inverts elements: the run raises, the state stays finite."""
    loads = Loads(pressures=[("x1", 5e8)], fixed=[("x0", "xyz")],
                  load_amplitude=(np.array([0.0, 1e-6]), np.array([0.0, 1.0])))
    s = ExplicitSolver(build_model(_mesh(), CorneaMaterial(), loads))
    with pytest.raises(InstabilityError, match="inverted|non-finite"):
        s.advance_to(1e-3)
    assert np.all(np.isfinite(s.x)) and all(math.isfinite(v) for v in s.energies().values())
