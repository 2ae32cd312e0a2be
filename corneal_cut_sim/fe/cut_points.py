"""Cut points: material points seeded on the blade's mid-plane inside the tissue, where the
blade's edges cut (the cohesive law per unit area of kernels.add_embedded_contact).

The plane is the blade's at the moment it meets the tissue: through ``origin`` (m), spanned by
the unit vectors e_a (the insertion direction) and e_b (the width). The points lie on a
jittered square grid of spacing s (the cut law's, not the element size): point (i, j, +-) at
a = (i + 1/2 + u_ij) s, b = +-(j + 1/2 + w_ij) s, u, w in [-0.4, 0.4] a reproducible hash of
(i, j), so that an edge never meets a whole row at once. The grid is mirror-symmetric about
b = 0 and no point lies on it: a half model (y >= 0) keeps exactly the y > 0 points of the
whole eye. Each point stands for the area s^2 of the cut surface. A point belongs to the
element (of the cut element set, live) that contains it in the current configuration; it then
moves with that element (its shape-function values are fixed).
"""
from typing import NamedTuple

import numpy as np
from numba import njit

from corneal_cut_sim.fe.hex8 import XI
from corneal_cut_sim.fe.mat3 import adjugate3


class CutPoints(NamedTuple):
    """elem (np,) element of each point, the points of an element consecutive; run (nr+1,) the
    runs of points sharing an element, points run[r] .. run[r+1]-1 (the contact's broad phase
    tests an element once for them all); n (np, 8) their shape-function values; gated (np,)
    uint8, 1 for a point of the posterior layer (cut only after the puncture); npts (ne,) the
    points on each element's section (its damage is the cut fraction of them)."""

    elem: np.ndarray
    run: np.ndarray
    n: np.ndarray
    gated: np.ndarray
    npts: np.ndarray


def empty_cut_points(n_elems):
    """No points (before the blade meets the tissue)."""
    return CutPoints(np.zeros(0, np.int64), np.zeros(1, np.int64), np.zeros((0, 8)),
                     np.zeros(0, np.uint8), np.zeros(n_elems, np.int64))


#: consecutive points of a run bounded together by the contact's broad phase (point_chunks)
CHUNK = 8


def point_chunks(run, n):
    """The runs' chunks of up to CHUNK consecutive points, for the contact's broad phase: (chunk
    (nr+1,): run r's chunks are chunk[r] .. chunk[r+1]-1, chunk k of it its points
    run[r] + CHUNK (k - chunk[r]) on; nlo, nhi (nch, 8): the least and largest shape-function
    value of each node over the chunk's points) from run (nr+1,) and n (np, 8)."""
    sizes = np.diff(run)
    chunk = np.concatenate([[0], np.cumsum(-(-sizes // CHUNK))]).astype(np.int64)
    first = np.concatenate([np.arange(run[r], run[r + 1], CHUNK) for r in range(sizes.size)]
                           + [np.zeros(0, np.int64)]).astype(np.int64)
    if first.size == 0:
        return chunk, np.zeros((0, 8)), np.zeros((0, 8))
    return chunk, np.minimum.reduceat(n, first, axis=0), np.maximum.reduceat(n, first, axis=0)


def element_runs(elem):
    """(nr+1,) starts of the runs of equal consecutive entries of elem (np,), and np."""
    starts = np.flatnonzero(np.diff(elem)) + 1
    return np.concatenate([[0], starts, [elem.size]]).astype(np.int64)


def _jitter(i, j, salt):
    """Reproducible uniform values in [-0.4, 0.4] from integer grid indices (splitmix64)."""
    z = (i.astype(np.uint64) * np.uint64(0x9E3779B97F4A7C15)
         ^ (j.astype(np.uint64) + np.uint64(salt)) * np.uint64(0xBF58476D1CE4E5B9))
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return 0.8 * (z >> np.uint64(11)).astype(np.float64) / float(1 << 53) - 0.4


def shape_values(xi):
    """Trilinear shape functions (k, 8) at natural coordinates xi (k, 3)."""
    t = 1.0 + XI[None, :, :] * xi[:, None, :]
    return 0.125 * t[..., 0] * t[..., 1] * t[..., 2]


@njit(cache=True)
def natural_coordinates(xe, p, iters=25):
    """Natural coordinates (k, 3) of points p (k, 3) m in the hex8 of nodes xe (8, 3) m
    (Newton on the trilinear map from the centre, point by point, until the step is below
    1e-12; the 3x3 Jacobian solved by its adjugate)."""
    k = p.shape[0]
    out = np.zeros((k, 3))
    for q in range(k):
        x0 = x1 = x2 = 0.0
        for _ in range(iters):
            r0, r1, r2 = -p[q, 0], -p[q, 1], -p[q, 2]
            j00 = j01 = j02 = j10 = j11 = j12 = j20 = j21 = j22 = 0.0  # j_ji = dx_j / dxi_i
            for a in range(8):
                t0, t1, t2 = 1.0 + XI[a, 0] * x0, 1.0 + XI[a, 1] * x1, 1.0 + XI[a, 2] * x2
                n = 0.125 * t0 * t1 * t2
                d0 = 0.125 * XI[a, 0] * t1 * t2
                d1 = 0.125 * XI[a, 1] * t0 * t2
                d2 = 0.125 * XI[a, 2] * t0 * t1
                y0, y1, y2 = xe[a, 0], xe[a, 1], xe[a, 2]
                r0 += n * y0
                r1 += n * y1
                r2 += n * y2
                j00 += d0 * y0
                j01 += d1 * y0
                j02 += d2 * y0
                j10 += d0 * y1
                j11 += d1 * y1
                j12 += d2 * y1
                j20 += d0 * y2
                j21 += d1 * y2
                j22 += d2 * y2
            c00, c01, c02, c10, c11, c12, c20, c21, c22, det = adjugate3(
                j00, j01, j02, j10, j11, j12, j20, j21, j22)
            idet = 1.0 / det
            s0 = (c00 * r0 + c01 * r1 + c02 * r2) * idet
            s1 = (c10 * r0 + c11 * r1 + c12 * r2) * idet
            s2 = (c20 * r0 + c21 * r1 + c22 * r2) * idet
            x0 -= s0
            x1 -= s1
            x2 -= s2
            if max(abs(s0), max(abs(s1), abs(s2))) < 1e-12:
                break
        out[q, 0], out[q, 1], out[q, 2] = x0, x1, x2
    return out


def seed_cut_points(x, conn, elems, alive, origin, e_a, e_b, spacing,
                    layer_depth=None, layer_m=0.0):
    """The cut points of a plane (:class:`CutPoints`).

    x (nn, 3) m current node positions; conn (ne, 8); elems: the elements that can be cut;
    alive (ne,); origin (3,) m, e_a, e_b (3,) orthonormal: the plane; spacing s (m);
    layer_depth: a function of points (k, 3) m (current configuration) -> their depth (k,) m
    above the posterior surface, with layer_m (m) the posterior layer's thickness (its points
    are gated), or None.
    """
    origin, e_a, e_b = (np.asarray(a, float) for a in (origin, e_a, e_b))
    normal = np.cross(e_a, e_b)
    ne = conn.shape[0]
    out_e, out_n, out_key = [], [], []
    for e in np.asarray(elems, np.int64):
        if alive[e] == 0:
            continue
        xe = x[conn[e]]
        side = (xe - origin) @ normal
        if side.min() > 0.0 or side.max() < 0.0:
            continue  # the plane misses this element
        a, b = (xe - origin) @ e_a, (xe - origin) @ e_b
        i = np.arange(int(np.floor(a.min() / spacing)) - 1, int(np.ceil(a.max() / spacing)) + 1)
        jb = np.arange(0, int(np.ceil(np.abs(b).max() / spacing)) + 1)
        ii, jj = (g.ravel() for g in np.meshgrid(i, jb, indexing="ij"))
        ca = (ii + 0.5 + _jitter(ii, jj, 1)) * spacing
        cb = (jj + 0.5 + _jitter(ii, jj, 2)) * spacing
        ii, jj = np.concatenate([ii, ii]), np.concatenate([jj, -1 - jj])
        ca, cb = np.concatenate([ca, ca]), np.concatenate([cb, -cb])
        inb = ((ca >= a.min()) & (ca <= a.max()) & (cb >= b.min()) & (cb <= b.max()))
        if not inb.any():
            continue
        ii, jj, ca, cb = ii[inb], jj[inb], ca[inb], cb[inb]
        p = origin + ca[:, None] * e_a + cb[:, None] * e_b
        xi = natural_coordinates(np.ascontiguousarray(xe), np.ascontiguousarray(p))
        inside = np.all(np.abs(xi) <= 1.0 + 1e-10, axis=1)
        out_e.append(np.full(inside.sum(), e))
        out_n.append(shape_values(np.clip(xi[inside], -1.0, 1.0)))
        out_key.append(np.column_stack([ii[inside], jj[inside]]))
    if not out_e:
        return empty_cut_points(ne)
    elem, n, key = np.concatenate(out_e), np.concatenate(out_n), np.concatenate(out_key)
    _, first = np.unique(key, axis=0, return_index=True)  # a point on a shared face: once
    first = np.sort(first)
    elem, n = elem[first], np.ascontiguousarray(n[first])
    gated = np.zeros(elem.size, np.uint8)
    if layer_depth is not None and layer_m > 0.0:
        pos = np.einsum("pa,pai->pi", n, x[conn[elem]])
        gated[layer_depth(pos) < layer_m] = 1
    return CutPoints(elem, element_runs(elem), n, gated,
                     np.bincount(elem, minlength=ne).astype(np.int64))


def depth_above(x, quads):
    """A function of points p (k, 3) m -> their distance (k,) m to the surface of quad facets
    quads (nf, 4) node ids at node positions x (nn, 3): to the plane of the nearest facet."""
    c = x[quads].mean(axis=1)
    nrm = np.cross(x[quads[:, 2]] - x[quads[:, 0]], x[quads[:, 3]] - x[quads[:, 1]])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)

    def depth(p):
        near = _nearest(np.ascontiguousarray(p, dtype=np.float64), c)
        return np.abs(((p - c[near]) * nrm[near]).sum(-1))
    return depth


@njit(cache=True)
def _nearest(p, c):
    """Index (k,) of the nearest of the points c (nf, 3) to each point p (k, 3) (squared
    distances summed x, y, z; the first of equals): numpy's argmin over the distance matrix,
    without its (k, nf, 3) temporary."""
    out = np.zeros(p.shape[0], np.int64)
    for i in range(p.shape[0]):
        best = np.inf
        for f in range(c.shape[0]):
            d0, d1, d2 = p[i, 0] - c[f, 0], p[i, 1] - c[f, 1], p[i, 2] - c[f, 2]
            d = d0 * d0 + d1 * d1 + d2 * d2
            if d < best:
                best = d
                out[i] = f
    return out
