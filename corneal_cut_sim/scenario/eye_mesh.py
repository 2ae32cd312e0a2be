"""Hex8 mesh of the corneal dome of an ovine eye: a spherical shell cap with a refined band
where the keratome passes.

Construction: an O-grid on the disc of the corneal diameter: a graded inner square (uniform
fine spacing in the incision band, geometric growth to the coarse size outside) and four outer
blocks out to the limbus circle, times n_through layers, projected onto the shell between the
posterior (R - t) and anterior (R) spheres. Axis +z points out of
the eye through the apex; layer 0 is posterior.

Defaults (SI):
* diameter 22.75e-3 m: middle of the horizontal corneal diameter range 19.0-26.5 mm of 736
  slaughterhouse ovine eyes (Doughty et al., see shared/reference/paper_targets.yaml);
* thickness 0.69e-3 m: their mean central corneal thickness (0.543-0.836 mm);
* anterior radius of curvature 12.3e-3 m: an ESTIMATE by interspecies scaling, no ovine
  keratometry having been found. Radius over horizontal corneal diameter is 0.51-0.57 across
  species that bracket the sheep: dog 8.5 mm at 13.7-19.7 mm (Umekawa et al., Animal Eye
  Research 17, 1998), horse 15.96 +/- 1.28 mm at 28-34 mm (Am. J. Vet. Res. 71(6) 677, 2010,
  PMID 20513184). At 22.75 mm that gives 11.6-13.0 mm; 12.3 mm is the middle.
"""
from dataclasses import dataclass

import numpy as np

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import FACES
from corneal_cut_sim.fe.mesh import HexMesh, boundary_facets, structured_mesh


@dataclass(frozen=True)
class EyeGeometry:
    """Corneal dome geometry, m."""

    radius_m: float = 12.3e-3
    diameter_m: float = 22.75e-3
    thickness_m: float = 0.69e-3

    def __post_init__(self):
        for name in ("radius_m", "diameter_m", "thickness_m"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise FEInputError(f"eye geometry {name} must be a positive number, got {v!r}")
        if self.diameter_m >= 2.0 * self.radius_m:
            raise FEInputError("eye geometry: the corneal diameter must be below twice the radius "
                               "of curvature")
        if self.thickness_m >= 0.5 * self.radius_m:
            raise FEInputError("eye geometry: the thickness must be well below the radius")


@dataclass(frozen=True)
class MeshSpec:
    """Element sizes (m) and the refined band, in disc coordinates x, y (m) from the apex.

    The band spans x in [band_x0, band_x1] and |y| <= band_half_width.
    """

    fine_m: float
    coarse_m: float
    n_through: int
    band_x0: float = -6e-3
    band_x1: float = 2e-3
    band_half_width: float = 2.4e-3
    growth: float = 1.3


PRESETS = {
    # a few thousand elements: the node's real-time model
    "realtime": MeshSpec(fine_m=0.5e-3, coarse_m=2.0e-3, n_through=2),
    # one refinement of realtime (half the in-plane size, 3 layers): the convergence check
    "refined": MeshSpec(fine_m=0.25e-3, coarse_m=1.0e-3, n_through=3),
    # order of the paper's 81,771 elements (region B ~0.52 mm there; finer here)
    "paper": MeshSpec(fine_m=0.085e-3, coarse_m=0.5e-3, n_through=7),
}


def graded_axis(lo, hi, band_lo, band_hi, fine, coarse, growth):
    """Sorted 1-D coordinates from lo to hi: spacing `fine` inside [band_lo, band_hi], growing by
    `growth` per element up to `coarse` outside. Returns (k,) float64."""
    band_lo, band_hi = max(lo, band_lo), min(hi, band_hi)
    n_band = max(1, int(np.ceil((band_hi - band_lo) / fine - 1e-9)))
    pts = list(np.linspace(band_lo, band_hi, n_band + 1))

    def grow(start, end, direction):
        out, x, h = [], start, fine
        while direction * (end - x) > 1e-12:
            h = min(h * growth, coarse)
            x_next = x + direction * h
            if direction * (end - x_next) < 0.5 * h:  # last element: stretch to the end
                x_next = end
            out.append(x_next)
            x = x_next
        return out

    left = grow(band_lo, lo, -1.0)[::-1]
    right = grow(band_hi, hi, 1.0)
    return np.array(left + pts + right)


def _block(inner, outer, n_s, growth_to, n_w):
    """Structured block between an inner polyline (k, 2) and an outer one (k, 2): nodes (k*(n_s+1)*(n_w+1), 3)
    in (x, y, w) and hex connectivity in the local numbering of fe.mesh.structured_mesh."""
    k = inner.shape[0]
    s = np.linspace(0.0, 1.0, n_s + 1) ** growth_to  # finer next to the inner square
    grid = structured_mesh(np.arange(k, dtype=float), s, np.linspace(0.0, 1.0, n_w + 1))
    i = grid.nodes[:, 0].astype(int)
    ss, w = grid.nodes[:, 1], grid.nodes[:, 2]
    xy = (1.0 - ss)[:, None] * inner[i] + ss[:, None] * outer[i]
    return np.column_stack([xy, w]), grid.elems


def eye_mesh(geometry=EyeGeometry(), spec="realtime", half=False, inner_fraction=0.62):
    """Build the corneal dome mesh (an O-grid: graded inner square plus four outer blocks).

    spec: a preset name or a MeshSpec. half: keep y >= 0 only (symmetry plane y = 0, paper
    Fig. 7). inner_fraction: half-side of the inner square over the disc radius; the refined
    band must lie inside it. Node sets: limbus (the rim, all layers), symmetry (half model),
    anterior, posterior, all. Facet sets: anterior, posterior (IOP acts here). Element set
    ``mesh.elem_sets['incision']``: elements whose centroid lies in the band.
    """
    if isinstance(spec, str):
        if spec not in PRESETS:
            raise FEInputError(f"unknown mesh preset {spec!r}; known: {sorted(PRESETS)}")
        spec = PRESETS[spec]
    if not (0 < spec.fine_m <= spec.coarse_m) or spec.n_through < 1:
        raise FEInputError("mesh spec needs 0 < fine_m <= coarse_m and n_through >= 1")
    rd = 0.5 * geometry.diameter_m
    a = inner_fraction * rd
    if not (-a < spec.band_x0 < spec.band_x1 < a and spec.band_half_width < a):
        raise FEInputError(f"the refined band must lie inside the inner square |x|, |y| < {a:.4g} m")
    gx = graded_axis(-a, a, spec.band_x0, spec.band_x1, spec.fine_m, spec.coarse_m, spec.growth)
    gy = graded_axis(0.0 if half else -a, a, -spec.band_half_width, spec.band_half_width,
                     spec.fine_m, spec.coarse_m, spec.growth)
    nw = spec.n_through
    n_s = max(2, int(np.ceil((rd - a) / spec.coarse_m)))
    parts = []
    core = structured_mesh(gx, gy, np.linspace(0.0, 1.0, nw + 1))
    parts.append((core.nodes, core.elems))

    def arc(angles):
        return rd * np.column_stack([np.cos(angles), np.sin(angles)])

    q = np.pi / 4.0
    right = np.column_stack([np.full_like(gy, a), gy])
    parts.append(_block(right, arc(q * gy / a), n_s, 1.3, nw))
    top = np.column_stack([gx, np.full_like(gx, a)])
    parts.append(_block(top, arc(np.pi / 2 - q * gx / a), n_s, 1.3, nw))
    left = np.column_stack([np.full_like(gy, -a), gy])
    parts.append(_block(left, arc(np.pi - q * gy / a), n_s, 1.3, nw))
    if not half:
        bottom = np.column_stack([gx, np.full_like(gx, -a)])
        parts.append(_block(bottom, arc(-np.pi / 2 + q * gx / a), n_s, 1.3, nw))
    # merge the blocks: coincident nodes on the interfaces become one
    nodes_p, elems_p, offset = [], [], 0
    for nd, el in parts:
        nodes_p.append(nd)
        elems_p.append(el + offset)
        offset += nd.shape[0]
    allp = np.concatenate(nodes_p)
    key = np.round(allp / (1e-9 * rd), 0)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    pnodes = allp[first]
    elems = inverse.ravel()[np.concatenate(elems_p)]
    # onto the spherical shell: layer w = 0 posterior (R - t), w = 1 anterior (R)
    xd, yd, w = pnodes.T
    R, t = geometry.radius_m, geometry.thickness_m
    rho = np.hypot(xd, yd)
    theta = np.arcsin(np.clip(rho / R, 0.0, 1.0))
    phi = np.arctan2(yd, xd)
    r = (R - t) + t * w
    nodes = np.column_stack([r * np.sin(theta) * np.cos(phi), r * np.sin(theta) * np.sin(phi),
                             r * np.cos(theta) - (R - t)])
    # right-handed element orientation (blocks are mirrored images of each other)
    x = nodes[elems]
    vol = np.einsum("ei,ei->e", x[:, 1] - x[:, 0], np.cross(x[:, 3] - x[:, 0], x[:, 4] - x[:, 0]))
    flip = vol < 0
    elems[flip] = elems[flip][:, [1, 0, 3, 2, 5, 4, 7, 6]]
    node_sets = {"limbus": np.flatnonzero(rho >= rd * (1.0 - 1e-9)),
                 "anterior": np.flatnonzero(w >= 1.0 - 1e-12),
                 "posterior": np.flatnonzero(w <= 1e-12), "all": np.arange(len(nodes))}
    if half:
        node_sets["symmetry"] = np.flatnonzero(np.abs(yd) <= 1e-9 * rd)
    facets = boundary_facets(elems)
    fw = w[elems[facets[:, 0][:, None], FACES[facets[:, 1]]]]
    facet_sets = {"anterior": facets[np.all(fw >= 1.0 - 1e-12, axis=1)],
                  "posterior": facets[np.all(fw <= 1e-12, axis=1)]}
    c = pnodes[elems].mean(axis=1)  # centroids in disc coordinates
    band = ((c[:, 0] >= spec.band_x0) & (c[:, 0] <= spec.band_x1)
            & (np.abs(c[:, 1]) <= spec.band_half_width))
    return HexMesh(nodes, elems.astype(np.int64), node_sets, facet_sets,
                   {"incision": np.flatnonzero(band)})
