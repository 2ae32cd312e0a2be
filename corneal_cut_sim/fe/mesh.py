"""HexMesh: hex8 nodes, connectivity, node, facet and element sets; generators and checks."""
from dataclasses import dataclass, field

import numpy as np

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import CORNER_NEIGHBOURS, FACES


@dataclass
class HexMesh:
    """A hex8 mesh.

    nodes: (nn, 3) reference coordinates in m.
    elems: (ne, 8) node indices in the hex8 numbering of :mod:`hex8`.
    node_sets: name -> (k,) node indices.
    facet_sets: name -> (nf, 2) rows of (element, local face 0..5); outward normals.
    elem_sets: name -> (k,) element indices.
    """

    nodes: np.ndarray
    elems: np.ndarray
    node_sets: dict = field(default_factory=dict)
    facet_sets: dict = field(default_factory=dict)
    elem_sets: dict = field(default_factory=dict)

    @property
    def n_nodes(self):
        return self.nodes.shape[0]

    @property
    def n_elems(self):
        return self.elems.shape[0]

    def facet_nodes(self, name):
        """Node quadruples (nf, 4) of facet set ``name``, outward ordering."""
        f = self.facet_sets[name]
        return self.elems[f[:, 0][:, None], FACES[f[:, 1]]]


def box_mesh(nx, ny, nz, size=(1.0, 1.0, 1.0), origin=(0.0, 0.0, 0.0)):
    """Structured box of nx*ny*nz hex8 elements, edge lengths ``size`` (m).

    Node sets: x0, x1, y0, y1, z0, z1 (the six faces) and all.
    Facet sets: the same six faces.
    """
    lx, ly, lz = size
    xs = origin[0] + np.linspace(0.0, lx, nx + 1)
    ys = origin[1] + np.linspace(0.0, ly, ny + 1)
    zs = origin[2] + np.linspace(0.0, lz, nz + 1)
    return structured_mesh(xs, ys, zs)


def structured_mesh(xs, ys, zs):
    """Hex8 mesh of the tensor grid xs x ys x zs (increasing node coordinates, m): element
    (i, j, k) between xs[i..i+1], ys[j..j+1], zs[k..k+1], numbered with k fastest. Node and
    facet sets as in :func:`box_mesh`."""
    nx, ny, nz = len(xs) - 1, len(ys) - 1, len(zs) - 1
    gx, gy, gz = np.meshgrid(xs, ys, zs, indexing="ij")
    nodes = np.stack([gx.ravel(), gy.ravel(), gz.ravel()], axis=1)
    nid = np.arange(nodes.shape[0]).reshape(nx + 1, ny + 1, nz + 1)
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    elems = np.stack([nid[i, j, k], nid[i + 1, j, k], nid[i + 1, j + 1, k], nid[i, j + 1, k],
                      nid[i, j, k + 1], nid[i + 1, j, k + 1], nid[i + 1, j + 1, k + 1],
                      nid[i, j + 1, k + 1]], axis=1).astype(np.int64)
    node_sets = {"x0": nid[0].ravel(), "x1": nid[-1].ravel(), "y0": nid[:, 0].ravel(),
                 "y1": nid[:, -1].ravel(), "z0": nid[:, :, 0].ravel(), "z1": nid[:, :, -1].ravel(),
                 "all": np.arange(nodes.shape[0])}
    eid = np.arange(elems.shape[0])
    facet_sets = {"x0": (i == 0, 5), "x1": (i == nx - 1, 3), "y0": (j == 0, 2),
                  "y1": (j == ny - 1, 4), "z0": (k == 0, 0), "z1": (k == nz - 1, 1)}
    facet_sets = {n: np.stack([eid[m], np.full(m.sum(), f)], axis=1).astype(np.int64)
                  for n, (m, f) in facet_sets.items()}
    return HexMesh(nodes, elems, {n: s.astype(np.int64) for n, s in node_sets.items()}, facet_sets)


def cylinder_sector_mesh(r_in, r_out, n_r, n_theta, n_z, height, angle=np.pi / 2):
    """Thick cylindrical shell sector r_in..r_out (m), angle (rad), height (m), axis z.

    Node sets: inner, outer, theta0, theta1, z0, z1. Facet sets: inner, outer.
    """
    grid = structured_mesh(np.linspace(r_in, r_out, n_r + 1), np.linspace(0.0, angle, n_theta + 1),
                       np.linspace(0.0, height, n_z + 1))
    r, th, z = grid.nodes.T
    grid.nodes = np.stack([r * np.cos(th), r * np.sin(th), z], axis=1)
    rename = {"x0": "inner", "x1": "outer", "y0": "theta0", "y1": "theta1"}
    grid.node_sets = {rename.get(n, n): s for n, s in grid.node_sets.items()}
    grid.facet_sets = {rename[n]: s for n, s in grid.facet_sets.items() if n in rename}
    return grid


def boundary_facets(elems):
    """All exterior facets as (nf, 2) rows (element, local face): faces owned by one element."""
    quads = elems[:, FACES].reshape(-1, 4)
    key = np.sort(quads, axis=1)
    _, inv, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    ext = np.flatnonzero(counts[inv.ravel()] == 1)
    return np.stack([ext // 6, ext % 6], axis=1).astype(np.int64)


def scaled_jacobian(nodes, elems):
    """Minimum corner scaled Jacobian per element, (ne,): 1 for a cube, <= 0 if inverted."""
    x = nodes[elems]  # (ne, 8, 3)
    nb = x[:, CORNER_NEIGHBOURS] - x[:, :, None, :]  # (ne, 8, 3, 3): three edges per corner
    nrm = np.linalg.norm(nb, axis=3)
    with np.errstate(divide="ignore", invalid="ignore"):
        unit = nb / nrm[..., None]
        det = np.linalg.det(unit)
    det = np.where(np.all(nrm > 0, axis=2), det, 0.0)
    return np.nan_to_num(det, nan=0.0).min(axis=1)


def check_mesh(mesh, min_scaled_jacobian=1e-3):
    """Raise FEInputError naming the problem for NaN, bad indices, inverted or degenerate elements."""
    nodes, elems = np.asarray(mesh.nodes), np.asarray(mesh.elems)
    if nodes.ndim != 2 or nodes.shape[1] != 3:
        raise FEInputError(f"mesh nodes must have shape (n, 3), got {nodes.shape}")
    if elems.ndim != 2 or elems.shape[1] != 8:
        raise FEInputError(f"mesh elements must have shape (n, 8) for hex8, got {elems.shape}")
    bad = ~np.isfinite(nodes).all(axis=1)
    if bad.any():
        raise FEInputError(f"mesh has NaN/Inf node coordinates at nodes {np.flatnonzero(bad)[:10].tolist()}")
    if elems.size and (elems.min() < 0 or elems.max() >= nodes.shape[0]):
        raise FEInputError("mesh connectivity references node indices outside 0..n_nodes-1")
    if np.any(np.sort(elems, axis=1)[:, 1:] == np.sort(elems, axis=1)[:, :-1]):
        e = np.flatnonzero(np.any(np.diff(np.sort(elems, axis=1), axis=1) == 0, axis=1))
        raise FEInputError(f"degenerate elements (repeated nodes): {e[:10].tolist()}")
    sj = scaled_jacobian(nodes, elems)
    inv = np.flatnonzero(sj <= 0.0)
    if inv.size:
        raise FEInputError(f"{inv.size} inverted element(s) (scaled Jacobian <= 0): {inv[:10].tolist()}")
    x = nodes[elems]
    longest = np.linalg.norm(x[:, CORNER_NEIGHBOURS] - x[:, :, None, :], axis=3).max(axis=(1, 2))
    e1, e2, e3 = x[:, 1] - x[:, 0], x[:, 3] - x[:, 0], x[:, 4] - x[:, 0]
    rel_vol = np.abs(np.einsum("ei,ei->e", e1, np.cross(e2, e3))) / longest ** 3  # corner-0 estimate
    deg = np.flatnonzero((sj < min_scaled_jacobian) | (rel_vol < 1e-6))
    if deg.size:
        raise FEInputError(f"{deg.size} degenerate element(s) (scaled Jacobian < {min_scaled_jacobian} "
                           f"or volume < 1e-6 of the longest edge cubed): "
                           f"{deg[:10].tolist()}")
    return sj
