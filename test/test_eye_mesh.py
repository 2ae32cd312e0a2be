"""Corneal dome mesh: quality, size of the presets, geometry against the analytic shell cap."""
import numpy as np
import pytest

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import reference_gradients
from corneal_cut_sim.fe.mesh import check_mesh
from corneal_cut_sim.scenario.eye_mesh import EyeGeometry, MeshSpec, eye_mesh

GEO = EyeGeometry()


def _cap_volume(R, t, rd):
    """Volume of the shell between spheres R - t and R inside the cone of half-angle asin(rd/R)."""
    c = np.sqrt(1.0 - (rd / R) ** 2)
    return 2.0 * np.pi / 3.0 * (R ** 3 - (R - t) ** 3) * (1.0 - c)


@pytest.mark.parametrize("half", [False, True])
def test_realtime_preset_quality_and_geometry(half):
    m = eye_mesh(GEO, "realtime", half=half)
    sj = check_mesh(m)
    assert sj.min() > 0.5  # minimum scaled Jacobian
    assert 1000 <= m.n_elems * (2 if half else 1) <= 5000
    _, wdet, _ = reference_gradients(m.nodes[m.elems], "full")
    vol = wdet.sum() * (2 if half else 1)
    assert abs(vol / _cap_volume(GEO.radius_m, GEO.thickness_m, 0.5 * GEO.diameter_m) - 1) < 0.01
    centre = np.array([0.0, 0.0, -(GEO.radius_m - GEO.thickness_m)])
    r_ant = np.linalg.norm(m.nodes[m.node_sets["anterior"]] - centre, axis=1)
    r_post = np.linalg.norm(m.nodes[m.node_sets["posterior"]] - centre, axis=1)
    np.testing.assert_allclose(r_ant, GEO.radius_m, rtol=1e-12)
    np.testing.assert_allclose(r_post, GEO.radius_m - GEO.thickness_m, rtol=1e-12)
    assert abs(m.nodes[:, 2].max() - GEO.thickness_m) < 1e-12  # anterior apex
    if half:
        assert np.all(m.nodes[:, 1] >= -1e-15) and np.all(np.abs(m.nodes[m.node_sets["symmetry"], 1]) < 1e-12)


def test_posterior_facets_face_into_the_eye():
    """Outward facet normals of the posterior surface point to the eye centre, so a positive IOP
    on that facet set pushes the cornea outwards."""
    m = eye_mesh(GEO, "realtime")
    q = m.nodes[m.facet_nodes("posterior")]
    normal = np.cross(q[:, 2] - q[:, 0], q[:, 3] - q[:, 1])
    radial = q.mean(axis=1) - np.array([0.0, 0.0, -(GEO.radius_m - GEO.thickness_m)])
    assert np.all(np.einsum("ei,ei->e", normal, radial) < 0)
    assert len(m.facet_sets["posterior"]) == len(m.facet_sets["anterior"]) > 0


def test_incision_band_is_refined():
    spec = MeshSpec(fine_m=0.25e-3, coarse_m=1.5e-3, n_through=2)
    m = eye_mesh(GEO, spec)
    band = m.elem_sets["incision"]
    x = m.nodes[m.elems]
    edge = np.linalg.norm(x[:, 1] - x[:, 0], axis=1)
    _, wdet, _ = reference_gradients(x, "full")
    vol = wdet.sum(axis=1)
    assert band.size > 0
    assert edge[band].max() < 1.2 * spec.fine_m
    # tensor-product grading keeps fine strips through the band's rows and columns, so compare
    # element volumes rather than one edge
    assert np.median(np.delete(vol, band)) > 4.0 * np.median(vol[band])


def test_paper_preset_is_of_the_papers_size():
    m = eye_mesh(GEO, "paper", half=False)
    assert 40_000 <= m.n_elems <= 120_000  # the paper: 81,771 hex8
    assert check_mesh(m).min() > 0.5


def test_bad_mesh_input():
    with pytest.raises(FEInputError, match="unknown mesh preset 'huge'"):
        eye_mesh(GEO, "huge")
    with pytest.raises(FEInputError, match="refined band"):
        eye_mesh(GEO, MeshSpec(fine_m=0.5e-3, coarse_m=1e-3, n_through=1, band_x0=-11e-3))
    with pytest.raises(FEInputError, match="thickness_m"):
        EyeGeometry(thickness_m=-1.0)
    with pytest.raises(FEInputError, match="diameter"):
        EyeGeometry(radius_m=5e-3, diameter_m=12e-3)
