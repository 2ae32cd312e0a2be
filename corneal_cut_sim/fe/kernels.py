"""Numba kernels of the explicit step. Pure functions of flat arrays: no I/O, no allocation.

Array shapes (nn nodes, ne elements, nq quadrature points, nf facets, nb prescribed dofs):
    x, v, X (nn, 3) m, m/s; conn (ne, 8); dndx (ne, nq, 8, 3) 1/m; wdet (ne, nq) m^3;
    gamma (ne, 4, 8) hourglass vectors (unused when nq == 8); fe (ne, 8, 3) N per element;
    node_ptr (nn+1,), node_slot (8 ne,): CSR map node -> its element nodes 8 e + a.
Sign convention: m a = f_ext - f_int. Arguments come grouped: model (read-only), data in, data
out (updated in place).
"""
import math

import numpy as np
from numba import carray, njit

from corneal_cut_sim.fe.cut_points import CHUNK
from corneal_cut_sim.fe.element_kernel import element_forces  # noqa: F401 (re-exported)
from corneal_cut_sim.fe.lanes import stack_f64

# status codes returned by advance() (RAISED: a kernel raised inside the team's region)
OK, INVERTED, DT_ABOVE_STABLE, NONFINITE, MAX_STEPS, RAISED = 0, 1, 2, 3, 4, 5
# layout of the energy vector (J)
EN_KIN, EN_INT, EN_EXT, EN_DAMP, EN_DEL, EN_STRAIN, EN_HG, EN_CUT = 0, 1, 2, 3, 4, 5, 6, 7
N_EN = 8
# layout of the scalar clock vector
CK_T, CK_DT, CK_STEPS, CK_ALPHA, CK_DTCRIT, CK_BREACHED = 0, 1, 2, 3, 4, 5
# the global stable-step estimate (fe.global_step): its ratio to the element bound's
# (2 / dt_e)^2 (0 = none yet)
CK_GS_RATIO = 6
# the frequency^2 (1/s^2) the stable step took from the global estimate on the last step (0:
# the series bound), from which the next update falls (fe.global_step.global_estimate)
CK_GS_LAM = 7
# nodes whose contact springs the stable step holds (stepper.hold_contact)
CK_HELD = 8
N_CK = 9


@njit(cache=True)
def add_follower_pressure(x, facets, facet_elem, facet_p, scale, alive, f_ext):
    """Add follower pressure forces of quad facets (nf, 4) to f_ext (nn, 3).

    facet_p (nf,) nominal pressure in Pa, times ``scale``; positive pressure pushes against the
    facet's outward normal. One-point rule: each node gets p * A / 4, A = (x2-x0) x (x3-x1) / 2.
    """
    for f in range(facets.shape[0]):
        if alive[facet_elem[f]] == 0:
            continue
        i0, i1, i2, i3 = facets[f, 0], facets[f, 1], facets[f, 2], facets[f, 3]
        d0 = x[i2, 0] - x[i0, 0]
        d1 = x[i2, 1] - x[i0, 1]
        d2 = x[i2, 2] - x[i0, 2]
        e0 = x[i3, 0] - x[i1, 0]
        e1 = x[i3, 1] - x[i1, 1]
        e2 = x[i3, 2] - x[i1, 2]
        c = -0.125 * facet_p[f] * scale  # -p * (1/2 cross) / 4
        a0, a1, a2 = c * (d1 * e2 - d2 * e1), c * (d2 * e0 - d0 * e2), c * (d0 * e1 - d1 * e0)
        for i in (i0, i1, i2, i3):
            f_ext[i, 0] += a0
            f_ext[i, 1] += a1
            f_ext[i, 2] += a2


@njit(cache=True)
def interp(t, ts, vs):
    """Piecewise-linear amplitude vs(t) from a table ts (k,) increasing, vs (k,); held at ends."""
    if t <= ts[0]:
        return vs[0]
    k = ts.shape[0]
    if t >= ts[k - 1]:
        return vs[k - 1]
    i = np.searchsorted(ts, t) - 1
    w = (t - ts[i]) / (ts[i + 1] - ts[i])
    return vs[i] * (1.0 - w) + vs[i + 1] * w


@njit(cache=True)
def delete_failed(conn, elem_mass,
                  dmg, e_int,
                  v, alive, node_nalive, mass, fe, probe_fe, en):
    """Delete live elements whose damage reached 1 (paper Eq. 4; see element_forces).

    Removes their force (in fe and in the global estimate's probe of it, probe_fe, both
    (ne, 8, 3): the kernel skips a deleted element, so neither is written again) and lumped
    mass; a node left with no live element becomes free (mass 0, velocity 0). Their internal
    energy and the kinetic energy of the removed mass go to en[EN_DEL]. Returns the number
    deleted.
    """
    due = 0
    for e in range(conn.shape[0]):  # a count that vectorises: on most steps none is due
        due += int(alive[e] != 0) * int(not dmg[e] < 1.0)
    if due == 0:
        return 0
    nd = 0
    for e in range(conn.shape[0]):
        if alive[e] == 0 or dmg[e] < 1.0:
            continue
        alive[e] = 0
        nd += 1
        en[EN_DEL] += e_int[e]
        for a in range(8):
            n = conn[e, a]
            me = elem_mass[e, a]
            en[EN_DEL] += 0.5 * me * (v[n, 0] ** 2 + v[n, 1] ** 2 + v[n, 2] ** 2)
            mass[n] -= me
            node_nalive[n] -= 1
            if node_nalive[n] == 0:
                mass[n] = 0.0
                v[n, 0] = 0.0
                v[n, 1] = 0.0
                v[n, 2] = 0.0
            for i in range(3):
                fe[e, a, i] = 0.0
                probe_fe[e, a, i] = 0.0
    return nd


@njit(cache=True, inline="always")
def _least_penetrated(px, py, pz, lo, hi, plane_p, plane_n, s0, s1, s2, plane_cuts):
    """(g, j, gc, jc): the largest signed distance g < 0 of point p to the planes lo..hi-1
    shifted by (s0, s1, s2) m, and its plane j; j = -1 if p is outside one of them (not in the
    body; the planes after it are not visited). gc, jc: the same over the cutting planes only
    (plane_cuts[j] != 0; -inf, -1 without one), meaningful where j >= 0."""
    g_best = gc_best = -np.inf
    j_best = jc_best = -1
    for j in range(lo, hi):
        g = ((px - plane_p[j, 0] - s0) * plane_n[j, 0] + (py - plane_p[j, 1] - s1) * plane_n[j, 1]
             + (pz - plane_p[j, 2] - s2) * plane_n[j, 2])
        if g >= 0.0:
            return g, -1, gc_best, jc_best
        if g > g_best:
            g_best = g
            j_best = j
        if plane_cuts[j] != 0 and g > gc_best:
            gc_best = g
            jc_best = j
    return g_best, j_best, gc_best, jc_best


@njit(cache=True, inline="always")
def _with_friction(fn, n0, n1, n2, r0, r1, r2, mu, v_eps):
    """Normal force fn n plus regularised Coulomb friction against the relative velocity r."""
    f0, f1, f2 = fn * n0, fn * n1, fn * n2
    if mu > 0.0:
        vn = r0 * n0 + r1 * n1 + r2 * n2
        t0, t1, t2 = r0 - vn * n0, r1 - vn * n1, r2 - vn * n2
        c = -mu * fn / math.sqrt(t0 * t0 + t1 * t1 + t2 * t2 + v_eps * v_eps)
        f0 += c * t0
        f1 += c * t1
        f2 += c * t2
    return f0, f1, f2


@njit(cache=True, inline="always")
def _react(body_wrench, b, f0, f1, f2, a0, a1, a2):
    """Add the reaction -f of a contact force f (N) at arm a (m) to body b's wrench (6,)."""
    body_wrench[b, 0] -= f0
    body_wrench[b, 1] -= f1
    body_wrench[b, 2] -= f2
    body_wrench[b, 3] -= a1 * f2 - a2 * f1
    body_wrench[b, 4] -= a2 * f0 - a0 * f2
    body_wrench[b, 5] -= a0 * f1 - a1 * f0


@njit(cache=True)
def add_rigid_contact(nodes, body_ptr, plane_cuts, k_pen, mu, v_eps,
                      x, v, mass, t, plane_p, plane_n, body_v, body_ref,
                      f_ext, body_wrench, node_k):
    """Penalty contact of ``nodes`` with translating rigid convex bodies; regularised Coulomb
    friction.

    Body b is the intersection of the half-spaces body_ptr[b] .. body_ptr[b+1]-1, each through
    plane_p[j] + body_v[b] t (m) with unit outward normal plane_n[j]; a single plane is a rigid
    wall. A node inside a body (all signed distances g_j < 0) is pushed out through the least
    penetrated face j: normal force -k_pen g_j n_j (k_pen N/m) and, if mu > 0, friction
    -mu |f_n| v_t / sqrt(|v_t|^2 + v_eps^2) against its tangential velocity relative to the body.
    body_wrench (nb, 6) receives the force on each body (N) and its moment (N m) about
    body_ref[b] + body_v[b] t. plane_cuts (npl,): the planes' cutting flags (a node is pushed
    through the least penetrated of all). node_k (nn,) N/m: k_pen is added at each node in
    contact (the active stiffness, see :func:`add_embedded_contact_chunked`). Returns the
    smallest contact step 2 sqrt(m / k_pen) (s).
    """
    for b in range(body_wrench.shape[0]):
        for c in range(6):
            body_wrench[b, c] = 0.0
    dt_c = np.inf
    for k in range(nodes.shape[0]):
        i = nodes[k]
        if mass[i] <= 0.0:
            continue
        for b in range(body_ptr.shape[0] - 1):
            s0, s1, s2 = body_v[b, 0] * t, body_v[b, 1] * t, body_v[b, 2] * t
            g_best, j_best, _, _ = _least_penetrated(x[i, 0], x[i, 1], x[i, 2], body_ptr[b],
                                                     body_ptr[b + 1], plane_p, plane_n, s0, s1,
                                                     s2, plane_cuts)  # nodes are not cut
            if j_best < 0:
                continue
            f0, f1, f2 = _with_friction(-k_pen * g_best, plane_n[j_best, 0], plane_n[j_best, 1],
                                        plane_n[j_best, 2], v[i, 0] - body_v[b, 0],
                                        v[i, 1] - body_v[b, 1], v[i, 2] - body_v[b, 2], mu, v_eps)
            f_ext[i, 0] += f0
            f_ext[i, 1] += f1
            f_ext[i, 2] += f2
            # reaction on the body and its moment about the moving reference point
            _react(body_wrench, b, f0, f1, f2, x[i, 0] - body_ref[b, 0] - s0,
                   x[i, 1] - body_ref[b, 1] - s1, x[i, 2] - body_ref[b, 2] - s2)
            node_k[i] += k_pen
            dt_c = min(dt_c, 2.0 * math.sqrt(mass[i] / k_pen))
    return dt_c


@njit(cache=True)
def check_breach(layer_load, breach_force, clock):
    """Set clock[CK_BREACHED] = 1 once the load of the blade on the intact posterior layer,
    layer_load (N, the model's share; :func:`add_embedded_contact`), reaches breach_force (N):
    the puncture of the posterior layer, Eq. 4 on the layer's stress load / t_L^2, at the load
    A t_L^2 (fe.model.Loads, docs/model.md)."""
    if clock[CK_BREACHED] == 0.0 and layer_load >= breach_force:
        clock[CK_BREACHED] = 1.0


#: an element is outside a body when all its nodes are this far (m) outside one of its planes:
#: far above the rounding of a point's position sum_a N_a x_a (~1e-17 m), so the points it
#: skips are exactly those the narrow phase would find outside
BROAD_MARGIN_M = 1e-12


@njit(cache=True, inline="always")
def _element_outside(xe, lo, hi, plane_p, plane_n, s0, s1, s2):
    """True if all 8 nodes xe (8, 3) m of an element lie more than BROAD_MARGIN_M outside one
    of the planes lo..hi-1 (shifted by (s0, s1, s2) m) of a convex body: then so does every
    point of the element (its positions are convex combinations of the nodes'), and none is
    in the body."""
    for j in range(lo, hi):
        out = True
        for a in range(8):
            g = ((xe[a, 0] - plane_p[j, 0] - s0) * plane_n[j, 0]
                 + (xe[a, 1] - plane_p[j, 1] - s1) * plane_n[j, 1]
                 + (xe[a, 2] - plane_p[j, 2] - s2) * plane_n[j, 2])
            if g <= BROAD_MARGIN_M:
                out = False
                break
        if out:
            return True
    return False


@njit(cache=True, inline="always")
def _at_point_local(cpt_n, p, xe):
    """The position sum_a N_a xe_a at cut point p of an element of nodes xe (8, 3), from its
    shape-function values cpt_n[p] (8,)."""
    s0 = s1 = s2 = 0.0
    for a in range(8):
        na = cpt_n[p, a]
        s0 += na * xe[a, 0]
        s1 += na * xe[a, 1]
        s2 += na * xe[a, 2]
    return s0, s1, s2


@njit(cache=True, inline="always")
def _at_point(cpt_n, p, conn, e, field, s0, s1, s2):
    """(s0, s1, s2) plus the nodal field (nn, 3) interpolated at cut point p of element e by
    its shape-function values cpt_n[p] (8,)."""
    for a in range(8):
        na = cpt_n[p, a]
        n = conn[e, a]
        s0 += na * field[n, 0]
        s1 += na * field[n, 1]
        s2 += na * field[n, 2]
    return s0, s1, s2


@njit(cache=True)
def add_embedded_contact(conn, cut_law, k_pt, body_ptr, plane_cuts, mu, v_eps,
                         cpt_elem, cpt_run, cpt_n, cpt_gated, elem_npts,
                         x, v, mass, t, alive, plane_p, plane_n, body_v, body_ref, clock,
                         dmg, cpt_cut, cpt_gmax, elem_ncut, node_k, run_hit, f_ext, body_wrench,
                         en):
    """:func:`add_embedded_contact_chunked` without the chunks' broad phase (the same
    results)."""
    return add_embedded_contact_chunked(
        conn, cut_law, k_pt, body_ptr, plane_cuts, mu, v_eps,
        cpt_elem, cpt_run, cpt_n, cpt_gated, elem_npts, cpt_run, cpt_n, cpt_n, False,
        x, v, mass, t, alive, plane_p, plane_n, body_v, body_ref, clock,
        dmg, cpt_cut, cpt_gmax, elem_ncut, node_k, run_hit, f_ext, body_wrench, en)


#: the chunks' broad phase runs for bodies of at most this many planes in all
_CHUNK_PLANES = 32
_GN_SIZE = 256  # _CHUNK_PLANES * 8, a literal for stack_f64


@njit(cache=True)
def add_embedded_contact_chunked(conn, cut_law, k_pt, body_ptr, plane_cuts, mu, v_eps,
                                 cpt_elem, cpt_run, cpt_n, cpt_gated, elem_npts,
                                 cpt_chunk, cpt_nlo, cpt_nhi, use_chunks,
                                 x, v, mass, t, alive, plane_p, plane_n, body_v, body_ref, clock,
                                 dmg, cpt_cut, cpt_gmax, elem_ncut, node_k, run_hit, f_ext,
                                 body_wrench, en):
    """Penalty contact of the cut points (fe.cut_points) with the rigid convex bodies, and
    their cutting at the blade's edges: fracture, a cohesive law per unit area.

    Point p sits in element cpt_elem[p] at shape-function values cpt_n[p] (8,); the points of
    an element come in runs, cpt_run (nr+1,) (fe.cut_points.element_runs), and a broad phase
    skips a run for each body its element lies outside (:func:`_element_outside`): exact, the
    points skipped are those found outside point by point; with use_chunks, so does a second
    one for each chunk of up to cut_points.CHUNK points of a run (cpt_chunk (nr+1,) the runs'
    chunks, cpt_nlo, cpt_nhi (nch, 8) the least and largest shape-function values over each,
    cut_points.point_chunks), which skips a body for the chunk where its points lie more than
    BROAD_MARGIN_M outside one of the body's planes, by a bound from the element's node
    distances to the plane (exact likewise). Its position is
    sum_a N_a x_a, and its contact force (the law of :func:`add_rigid_contact`, stiffness k_pt
    N/m) is spread to the element's nodes by the same N_a. A point pushed by a cutting plane
    (plane_cuts[j] = 1) follows a triangular cohesive law in its penetration g from first
    contact (points of the posterior layer, cpt_gated[p] = 1, only once clock[CK_BREACHED] = 1,
    the puncture; before it they are plain contact): up to cut_law[0] N at g = cut_law[1] m
    (the rise), then down to zero at g = cut_law[2] m (the release), unloading along the secant
    (cpt_gmax (np,) holds the largest g); once engaged a point stays on its cutting plane (the
    blade's faces cannot push it aside). At zero it is cut: it carries nothing more, the work
    of its law, cut_law[0] cut_law[2] / 2 = G_c s^2, goes to en[EN_CUT], and its element's
    damage becomes elem_ncut / elem_npts (the cut fraction of its section; deleted at 1).
    Adds to f_ext and body_wrench (not reset here).

    The stable step of the springs comes from the points in contact now (the active
    stiffness). A point's spring, stiffness k along the plane normal n, acts on the nodal
    displacements through sum_a N_a u_a: its stiffness block between nodes a and b is
    k N_a N_b n n^T, of 2-norm k N_a N_b. Block Gershgorin on M^-1 K (lumped mass) bounds its
    largest eigenvalue by max_a (1/m_a) sum_b ||K_ab|| = max_a (1/m_a) sum_p k N_a(p) sum_b
    N_b(p) = max_a k_a / m_a, k_a = sum over the points in contact of k N_a (the N_b >= 0 sum
    to 1). So omega^2 <= k_a / m_a and the springs' critical step is min_a 2 sqrt(m_a / k_a).
    k bounds the law's slope on every branch: k_pt for the penalty and the rise (whose slope
    cap / d_c <= k_pt) and the secant unloading, cap / (d_u - d_c) for the softening, the larger
    of the two. A point coming into contact during the step starts at g = 0 with no force; the
    bound counts it from the next step, as for the nodes of :func:`add_rigid_contact`. k_a is
    added to node_k (nn,) N/m (the caller zeroes it; the stepper's stable step holds it and
    the global estimate counts it, fe.global_step), which the step above reads: it includes
    what :func:`add_rigid_contact` added before. run_hit (nr,) lists the runs with a point in
    contact. Returns (the springs' critical step s, inf without contact; the
    layer's load N: the sum of the normal contact forces on the points of the posterior layer
    before the puncture, for :func:`check_breach`; n_hit, the runs listed in run_hit[:n_hit],
    whose elements' nodes are the only ones given forces).
    """
    dt_c = np.inf
    layer_load = 0.0
    nbody = body_ptr.shape[0] - 1
    breached = clock[CK_BREACHED] > 0.0
    cap = cut_law[0]
    d_c = cut_law[1]
    d_u = cut_law[2]
    k_bound = max(k_pt, cap / (d_u - d_c)) if d_u > d_c else k_pt
    n_hit = 0
    xe = carray(stack_f64(24), (8, 3))  # the element's nodes, read once for all its points
    gn = carray(stack_f64(_GN_SIZE), (_CHUNK_PLANES, 8))  # their distances to the planes
    use_chunks = use_chunks and plane_p.shape[0] <= _CHUNK_PLANES
    for r in range(cpt_run.shape[0] - 1):
        e = cpt_elem[cpt_run[r]]
        if alive[e] == 0:
            continue
        for a in range(8):
            n = conn[e, a]
            xe[a, 0], xe[a, 1], xe[a, 2] = x[n, 0], x[n, 1], x[n, 2]
        # broad phase: bit b of near for a body the element may reach (all of them past 62)
        near = 0
        for b in range(nbody):
            if b >= 62 or not _element_outside(xe, body_ptr[b], body_ptr[b + 1],
                                               plane_p, plane_n, body_v[b, 0] * t,
                                               body_v[b, 1] * t, body_v[b, 2] * t):
                near |= 1 << min(b, 62)
        if near == 0:
            continue
        if use_chunks:
            for b in range(min(nbody, 62)):
                if (near >> b) & 1 != 0:
                    s0, s1, s2 = body_v[b, 0] * t, body_v[b, 1] * t, body_v[b, 2] * t
                    for j in range(body_ptr[b], body_ptr[b + 1]):
                        for a in range(8):
                            gn[j, a] = ((xe[a, 0] - plane_p[j, 0] - s0) * plane_n[j, 0]
                                        + (xe[a, 1] - plane_p[j, 1] - s1) * plane_n[j, 1]
                                        + (xe[a, 2] - plane_p[j, 2] - s2) * plane_n[j, 2])
        hit = False
        near_p = near
        for p in range(cpt_run[r], cpt_run[r + 1]):
            if use_chunks and (p - cpt_run[r]) % CHUNK == 0:
                # a chunk's broad phase: its points' distance to plane j, sum_a N_a g_ja (the
                # N_a >= 0 summing to 1), is at least sum_a of g_ja times the chunk's least N_a
                # where g_ja >= 0, its largest where g_ja < 0
                c = cpt_chunk[r] + (p - cpt_run[r]) // CHUNK
                near_p = near
                for b in range(min(nbody, 62)):
                    if (near >> b) & 1 == 0:
                        continue
                    for j in range(body_ptr[b], body_ptr[b + 1]):
                        low = 0.0
                        for a in range(8):
                            g = gn[j, a]
                            low += (cpt_nlo[c, a] if g >= 0.0 else cpt_nhi[c, a]) * g
                        if low > BROAD_MARGIN_M:
                            near_p &= ~(1 << b)
                            break
            if near_p == 0 or cpt_cut[p] != 0:
                continue
            px, py, pz = _at_point_local(cpt_n, p, xe)
            for b in range(nbody):
                if (near_p >> min(b, 62)) & 1 == 0:
                    continue
                s0, s1, s2 = body_v[b, 0] * t, body_v[b, 1] * t, body_v[b, 2] * t
                g_best, j_best, gc, jc = _least_penetrated(px, py, pz, body_ptr[b],
                                                           body_ptr[b + 1], plane_p, plane_n,
                                                           s0, s1, s2, plane_cuts)
                if j_best < 0:
                    continue
                if cpt_gmax[p] > 0.0:
                    # engaged by an edge: it stays on the least penetrated cutting plane
                    g_best, j_best = gc, jc
                    if j_best < 0:  # a body without cutting planes
                        continue
                fn = -k_pt * g_best
                if cpt_gated[p] != 0 and not breached:
                    layer_load += fn  # the blade pushes the intact layer
                elif plane_cuts[j_best] != 0:
                    # triangular cohesive law: up to the cap at d_c, then down to zero at d_u;
                    # unloading along the secant; cut at d_u
                    pen = -g_best
                    gm = max(cpt_gmax[p], pen)
                    cpt_gmax[p] = gm
                    if gm >= d_u:
                        cpt_cut[p] = 1
                        elem_ncut[e] += 1
                        dmg[e] = max(dmg[e], min(1.0, elem_ncut[e] / elem_npts[e]))
                        en[EN_CUT] += 0.5 * cap * d_u
                        break
                    env = cap * gm / d_c if gm <= d_c else cap * (d_u - gm) / (d_u - d_c)
                    fn = env * pen / gm
                r0, r1, r2 = -body_v[b, 0], -body_v[b, 1], -body_v[b, 2]
                if mu > 0.0:
                    r0, r1, r2 = _at_point(cpt_n, p, conn, e, v, r0, r1, r2)
                f0, f1, f2 = _with_friction(fn, plane_n[j_best, 0], plane_n[j_best, 1],
                                            plane_n[j_best, 2], r0, r1, r2, mu, v_eps)
                for a in range(8):
                    na = cpt_n[p, a]
                    n = conn[e, a]
                    f_ext[n, 0] += na * f0
                    f_ext[n, 1] += na * f1
                    f_ext[n, 2] += na * f2
                    node_k[n] += k_bound * na
                hit = True
                _react(body_wrench, b, f0, f1, f2, px - body_ref[b, 0] - s0,
                       py - body_ref[b, 1] - s1, pz - body_ref[b, 2] - s2)
        if hit:
            run_hit[n_hit] = r
            n_hit += 1
    for h in range(n_hit):
        e = cpt_elem[cpt_run[run_hit[h]]]
        for a in range(8):
            n = conn[e, a]
            if mass[n] > 0.0 and node_k[n] > 0.0:
                dt_c = min(dt_c, 2.0 * math.sqrt(mass[n] / node_k[n]))
    return dt_c, layer_load, n_hit
