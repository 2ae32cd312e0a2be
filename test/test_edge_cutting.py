"""The cut as fracture: cut points on the blade's mid-plane, each taking the work G_c s^2 (a
cohesive law per unit area), checked on one point and on a flat plate cut perpendicularly
(the energy balance F = G_c t dw/dx of the Q-R plateau)."""
import numpy as np
import pytest

from corneal_cut_sim.fe.cut_points import seed_cut_points
from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.kernels import (CK_BREACHED, EN_CUT, N_CK, N_EN, add_embedded_contact,
                                        check_breach)
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, RigidBody, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.scenario.keratome import Keratome

# blade frame: insertion -z, width along x, blade normal -y (right-handed)
ROT = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])
V = 2e-3  # m/s
GC = 150.0  # J/m^2
T = 0.5e-3  # plate thickness, m
SAMPLE = 0.005  # s, the experiment's 200 Hz
ABOVE = 0.02e-3  # the tip starts this far above the plate, m
SLOT = 0.6e-3  # the plate is clamped where |y| >= SLOT
K = Keratome()


def _plate(h, spacing=3e-5, gc=GC, layer=0.0, fail=np.inf):
    """A plate of thickness T (5 mm along the blade's width x, about 3 mm along its normal y),
    elements of size h, the blade plane y = 0 through element middles, clamped where
    |y| >= SLOT; the blade above it, points seeded. Returns (solver, tip0)."""
    nx, ny, nz = int(round(5e-3 / h)), 2 * int(round(1.5e-3 / h)) + 1, max(2, int(round(T / h)))
    mesh = box_mesh(nx, ny, nz, (5e-3, ny * h, T), origin=(-2.5e-3, -0.5 * ny * h, -T))
    mesh.elem_sets = {"all": np.arange(mesh.n_elems)}
    mesh.node_sets["none"] = np.zeros(0, np.int64)
    mesh.node_sets["clamp"] = np.flatnonzero(np.abs(mesh.nodes[:, 1]) >= SLOT - 1e-9)
    tip0 = np.array([0.0, 0.0, ABOVE])
    pts, nrm = K.world_planes(tip0, ROT)
    loads = Loads(fixed=[("clamp", "xyz")], contact_set="none", cut_elem_set="all",
                  cut_layer_set="z0" if layer > 0 else None,
                  bodies=[RigidBody(list(zip(pts, nrm)), (0.0, 0.0, -V), tip0,
                                    cutting_planes=K.cutting_planes)])
    mat = CorneaMaterial(cutting_toughness_j_m2=gc, cut_spacing_m=spacing,
                         puncture_layer_m=layer, failure_stress_pa=fail)
    s = ExplicitSolver(build_model(mesh, mat, loads, mass_scale_factor=1e4), damping=100.0)
    s.seed_cut_plane(tip0, ROT[:, 0], ROT[:, 1])
    return s, tip0


def _insert_steps(s, travel, velocity=V, sample=SAMPLE):
    """Move the blade at `velocity` (m/s, along the insertion -z) over `travel` m, yielding the
    mean axial force (N) of each sample (default 5 ms) as it is reached."""
    t0 = s.time
    lo, hi = s.model.body_ptr[0], s.model.body_ptr[1]
    shift = s.body_v[0] * t0  # where the blade is now
    s.set_body_motion(0, s.plane_p[lo:hi] + shift, s.plane_n[lo:hi],
                      s.body_ref[0] + shift, (0.0, 0.0, -velocity))
    imp = s.body_impulse[0, 2]
    for k in range(1, int(round(abs(travel / velocity) / sample)) + 1):
        s.advance_to(t0 + k * sample)
        yield (s.body_impulse[0, 2] - imp) / sample * np.sign(velocity)
        imp = s.body_impulse[0, 2]


def _insert(s, travel, velocity=V):
    """:func:`_insert_steps` to the end: the mean axial force (N) of each 5 ms sample."""
    return np.array(list(_insert_steps(s, travel, velocity)))


PASS_M = ABOVE + K.full_width_at_m + T + 0.4e-3  # through the plate and past full width


def _cut_plate(h, spacing=3e-5, gc=GC):
    s, _ = _plate(h, spacing, gc)
    f = _insert(s, PASS_M)
    x = V * SAMPLE * np.arange(1, f.size + 1) - ABOVE  # insertion past the top surface, m
    return s, x, f


@pytest.fixture(scope="module")
def plates():
    """The plate cut on two element sizes (0.5, 0.25 mm) and two point spacings (0.03,
    0.015 mm)."""
    return {(h, sp): _cut_plate(h, sp) for h in (0.5e-3, 0.25e-3) for sp in (3e-5, 1.5e-5)}


def _plateau(x, f):
    """Samples of the plateau: the edges span the thickness (past T plus the process zone)
    until the top surface's cut reaches full width."""
    return (x > T + 0.25e-3) & (x < K.full_width_at_m - 0.05e-3)


def test_points_lie_on_the_plane_mirror_symmetric_and_fill_it():
    """Every point lies on the plane (in the current configuration) inside its element; none on
    b = 0; the points of the whole plate are mirror images in pairs (b -> -b); the half plate
    (x >= 0) holds exactly the b > 0 ones; the section area over s^2 gives their number
    within 2 %."""
    mesh = box_mesh(10, 5, 2, (5e-3, 2.5e-3, T), origin=(-2.5e-3, -1.25e-3, -T))
    x, conn = mesh.nodes, mesh.elems
    origin, e_a, e_b, s = np.array([0.0, 0.0, ABOVE]), ROT[:, 0], ROT[:, 1], 3e-5
    alive = np.ones(mesh.n_elems, np.uint8)
    pts = seed_cut_points(x, conn, np.arange(mesh.n_elems), alive, origin, e_a, e_b, s)
    pos = np.einsum("pa,pai->pi", pts.n, x[conn[pts.elem]])
    np.testing.assert_allclose(pos[:, 1], 0.0, atol=1e-15)  # on the plane y = 0
    assert np.all(pts.n >= -1e-12) and np.allclose(pts.n.sum(1), 1.0)
    b = (pos - origin) @ e_b
    assert np.abs(b).min() > 0.05 * s
    mirror = np.lexsort((np.round(pos[:, 2] / 1e-12), np.round(b / 1e-12)))
    back = np.lexsort((np.round(pos[:, 2] / 1e-12), np.round(-b / 1e-12)))
    np.testing.assert_allclose(b[mirror], -b[back], atol=1e-15)
    np.testing.assert_allclose(pos[mirror, 2], pos[back, 2], atol=1e-15)
    assert abs(pts.elem.size * s * s / (5e-3 * T) - 1.0) < 0.02
    assert pts.npts.sum() == pts.elem.size
    # the points of an element are consecutive: one run each
    assert np.array_equal(pts.elem[pts.run[:-1]], np.unique(pts.elem))
    assert pts.run[-1] == pts.elem.size
    half = mesh.elems[mesh.nodes[mesh.elems].mean(axis=1)[:, 0] > 0]
    hp = seed_cut_points(x, half, np.arange(half.shape[0]), alive, origin, e_a, e_b, s)
    hpos = np.einsum("pa,pai->pi", hp.n, x[half[hp.elem]])
    keep = b > 0
    np.testing.assert_allclose(np.sort(hpos[:, 0]), np.sort(pos[keep, 0]), atol=1e-15)


def _one_point_box(rise=3e-5, release=1e-4, spacing=3e-5):
    """A box held still with the blade as its one body (blade frame = world frame) and cut
    points seeded on the plane z = -0.5 mm: (mesh, model, x, seeded points, the middle point
    p, its element, its position (3,) m)."""
    mesh = box_mesh(10, 3, 4, (5e-3, 1.5e-3, 1e-3), origin=(-2.5e-3, -0.75e-3, -1e-3))
    mesh.elem_sets = {"band": np.arange(mesh.n_elems)}
    mesh.node_sets["none"] = np.zeros(0, np.int64)
    pts, nrm = K.world_planes(np.zeros(3), np.eye(3))
    loads = Loads(contact_set="none", cut_elem_set="band",
                  bodies=[RigidBody(list(zip(pts, nrm)), (0.0, 0.0, 0.0), np.zeros(3),
                                    cutting_planes=K.cutting_planes)])
    mat = CorneaMaterial(cutting_toughness_j_m2=GC, cut_rise_m=rise, cut_release_m=release,
                         cut_spacing_m=spacing)
    m = build_model(mesh, mat, loads)
    x = np.ascontiguousarray(mesh.nodes, float)
    seeded = seed_cut_points(x, m.conn, m.cut_elems, np.ones(mesh.n_elems, np.uint8),
                             np.array([0.0, 0.0, -0.5e-3]), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0),
                             spacing)
    p = seeded.elem.size // 2
    e = seeded.elem[p]
    return mesh, m, x, seeded, p, e, seeded.n[p] @ x[mesh.elems[e]]


def _contact_of_one_point(m, mesh, x, seeded, p, tip):
    """One call of the contact kernel on point p alone, the blade at tip (3,) m at rest, unit
    nodal masses: (the springs' critical step s, the wrench on the blade (6,), the springs'
    active stiffness on each node, node_k (nn,) N/m, after the call)."""
    wp, wn = (np.ascontiguousarray(a) for a in K.world_planes(tip, np.eye(3)))
    one = [np.ascontiguousarray(a[p:p + 1]) for a in (seeded.elem, seeded.n, seeded.gated)]
    npts = np.bincount(seeded.elem, minlength=mesh.n_elems)
    node_k, wrench = np.zeros(mesh.n_nodes), np.zeros((1, 6))
    dt_c, _, _ = add_embedded_contact(
        m.conn, m.cut_law, m.cut_k, m.body_ptr, m.plane_cuts, 0.0, 1e-6,
        one[0], np.array([0, 1]), one[1], one[2], npts,
        x, np.zeros_like(x), np.ones(mesh.n_nodes), 0.0, np.ones(mesh.n_elems, np.uint8), wp, wn,
        np.zeros((1, 3)), tip[None].copy(), np.zeros(N_CK), np.zeros(mesh.n_elems),
        np.zeros(1, np.uint8), np.zeros(1), np.zeros(mesh.n_elems, np.int64), node_k,
        np.zeros(1, np.int64), np.zeros_like(x), wrench, np.zeros(N_EN))
    return dt_c, wrench[0], node_k


def test_contact_step_and_force_of_a_point_on_a_face_and_on_an_edge():
    """One cut point, unit nodal masses: a blade face (not a cutting plane) pushes it out with
    the penalty k_pt g; an edge holds it on its cohesive law (half the rise: half the peak);
    on both the springs' critical step is 2 / sqrt(k max_a N_a), k = max(k_pt,
    cap / (d_u - d_c)), the bound of every branch of the law."""
    mesh, m, x, seeded, p, e, xp = _one_point_box()
    n_max = seeded.n[p].max()
    # inside the blade, 1 um below its upper face, 0.5 mm behind the tip on the axis: the face
    # is the least penetrated plane
    g = 1e-6
    tip = xp + np.array([0.5e-3, 0.0, g - 0.5 * K.thickness_m])
    cap, d_c, d_u = m.cut_law
    dt_one = 2.0 / np.sqrt(max(m.cut_k, cap / (d_u - d_c)) * n_max)
    dt_c, w, node_k = _contact_of_one_point(m, mesh, x, seeded, p, tip)
    assert w[2] == pytest.approx(-m.cut_k * g, rel=1e-6)  # pushed out through the face (+z)
    assert dt_c == pytest.approx(dt_one, rel=1e-12)
    k_a = np.zeros(mesh.n_nodes)
    k_a[mesh.elems[e]] = max(m.cut_k, cap / (d_u - d_c)) * seeded.n[p]
    np.testing.assert_allclose(node_k, k_a, rtol=1e-12, atol=0.0)  # k N_a on its nodes
    # on the mid-plane, half the rise behind both edges: on the law of edge plane 2
    half_w, length = 0.5 * K.full_width_m, K.full_width_at_m
    tip = xp + np.array([0.5 * d_c * np.hypot(half_w, length) / half_w, 0.0, 0.0])
    dt_law, w_law, _ = _contact_of_one_point(m, mesh, x, seeded, p, tip)
    assert np.linalg.norm(w_law[:3]) == pytest.approx(0.5 * cap, rel=1e-6)
    assert dt_law == pytest.approx(dt_one, rel=1e-12)


def _drive_one_point(rise, release, spacing, samples=20001):
    """Drive a blade edge through one cut point of a box held still, calling the contact
    kernel directly (blade frame = world frame, the blade along +x past the point, 0.01 mm off
    the axis so edge plane 2 meets it first). Returns (work of the blade on the point J, largest
    force N, edge penetration when it is cut m, its element's damage, the kernel's cut
    energy J)."""
    mesh, m, x, seeded, p, e, xp = _one_point_box(rise, release, spacing)
    y_off, behind = 0.01e-3, 1e-6
    tip0 = xp - np.array([behind, y_off, 0.0])
    wp, wn = (np.ascontiguousarray(a) for a in K.world_planes(tip0, np.eye(3)))
    one = [np.ascontiguousarray(a[p:p + 1]) for a in (seeded.elem, seeded.n, seeded.gated)]
    npts = np.bincount(seeded.elem, minlength=mesh.n_elems)
    cut, gmax = np.zeros(1, np.uint8), np.zeros(1)
    ncut, dmg = np.zeros(mesh.n_elems, np.int64), np.zeros(mesh.n_elems)
    alive, mass = np.ones(mesh.n_elems, np.uint8), np.ones(mesh.n_nodes)
    clock, en = np.zeros(N_CK), np.zeros(N_EN)
    vel = np.array([[1.0, 0.0, 0.0]])
    ts = np.linspace(0.0, 1e-3, samples)
    force = []
    node_k, run_hit = np.zeros(mesh.n_nodes), np.zeros(1, np.int64)
    cap, d_c, d_u = m.cut_law
    # the active stiffness of the one point: k N_a on each node (unit masses), k the law's
    # steepest slope
    dt_one = 2.0 / np.sqrt(max(m.cut_k, cap / (d_u - d_c)) * seeded.n[p].max())
    k_a = np.zeros(mesh.n_nodes)
    k_a[mesh.elems[e]] = max(m.cut_k, cap / (d_u - d_c)) * seeded.n[p]
    for t in ts:
        f_ext, wrench = np.zeros_like(x), np.zeros((1, 6))
        node_k[:] = 0.0  # the caller zeroes it
        dt_c, _, n_hit = add_embedded_contact(
            m.conn, m.cut_law, m.cut_k, m.body_ptr, m.plane_cuts, 0.0, 1e-6,
            one[0], np.array([0, 1]), one[1], one[2], npts,
            x, np.zeros_like(x), mass, t, alive, wp, wn, vel, tip0[None].copy(), clock,
            dmg, cut, gmax, ncut, node_k, run_hit, f_ext, wrench, en)
        assert n_hit == (1 if np.any(wrench) else 0)  # the one run, listed when it acts
        if np.any(wrench) and not cut[0]:  # in contact: the step of its springs
            assert dt_c == pytest.approx(dt_one, rel=1e-12)
            np.testing.assert_allclose(node_k, k_a, rtol=1e-12, atol=0.0)
        elif not np.any(wrench):
            assert dt_c == np.inf
            assert not node_k.any()
        force.append(wrench[0, :3].copy())
        if cut[0]:
            break
    assert cut[0] == 1, "the point was never cut"
    force, ts = np.array(force), ts[:len(force)]
    work = np.trapezoid(-force @ vel[0], ts)
    touch = behind + y_off * K.full_width_at_m / (0.5 * K.full_width_m)
    sin_edge = 0.5 * K.full_width_m / np.hypot(0.5 * K.full_width_m, K.full_width_at_m)
    return (work, np.linalg.norm(force, axis=1).max(), (ts[-1] - touch) * sin_edge,
            dmg[e] * npts[e], en[EN_CUT])


def test_one_point_takes_the_work_gc_s2():
    """One point driven through by an edge (the contact kernel only): the work the blade does
    on it, integrated from the force it feels, is G_c s^2 for two spacings and two laws; the
    force peaks at 2 G_c s^2 / (rise + release); the point is cut when the edge's penetration
    reaches rise + release; its element's damage is then one point of its section; the kernel
    books G_c s^2 as cut energy."""
    step = 1e-3 / 20000
    for rise, release, s in ((3e-5, 1e-4, 3e-5), (3e-5, 1e-4, 1.5e-5), (5e-5, 2e-4, 3e-5)):
        work, peak, pen, dmg_pts, en_cut = _drive_one_point(rise, release, s)
        np.testing.assert_allclose(work, GC * s * s, rtol=2e-3)
        np.testing.assert_allclose(peak, 2 * GC * s * s / (rise + release), rtol=1e-3)
        assert abs(pen - (rise + release)) <= 2 * step
        assert dmg_pts == pytest.approx(1.0)
        assert en_cut == pytest.approx(GC * s * s, rel=1e-12)


def test_plateau_is_gc_t_dw_dx_on_two_meshes_and_two_spacings(plates):
    """The plate cut perpendicularly: once the edges span the thickness, the force is
    G_c t dw/dx (dw/dx = 2, the triangular tip) within 2 % on element sizes 0.5 and 0.25 mm
    and point spacings 0.03 and 0.015 mm; its slope is below 5 % per mm; the largest change
    between two 200 Hz samples is at most 0.02 N."""
    expected = GC * T * 2.0
    for key, (_, x, f) in plates.items():
        pl = _plateau(x, f)
        mean = f[pl].mean()
        slope = np.polyfit(x[pl] * 1e3, f[pl], 1)[0] / mean
        jump = np.abs(np.diff(f[pl])).max()
        print(f"h, s = {key}: plateau {mean:.4f} N ({mean / expected - 1:+.2%}), slope "
              f"{slope:+.3f} /mm, largest jump {jump:.4f} N")
        assert abs(mean / expected - 1.0) < 0.02, key
        assert abs(slope) < 0.05, key
        assert jump <= 0.02, key


def test_dissipated_cut_energy_is_gc_times_the_area(plates):
    """After the whole pass the energy the cut dissipated, the work of the blade (the area under
    the force curve, nothing being stored at the end), equals G_c x the cut area (t x full
    width) within 1 %; the points' own cut energy is G_c s^2 per point cut, and their area
    n s^2 is the cut area within 1.5 % (a jittered grid's count over a 0.5 x 3.2 mm area at
    0.03 mm, and the last points at the blade's shoulders, not cut); the fall
    from the end of the plateau to zero takes one thickness (+- 0.1 mm) of travel, and the force
    is back to zero."""
    area = T * K.full_width_m
    for key, (s, x, f) in plates.items():
        work = f.sum() * V * SAMPLE
        cut = s.energies()["cut"]
        print(f"h, s = {key}: work / G_c A = {work / (GC * area):.4f}, cut energy / G_c A = "
              f"{cut / (GC * area):.4f}")
        assert abs(work / (GC * area) - 1.0) < 0.01, key
        assert cut == pytest.approx(GC * key[1] ** 2 * s.cpt_cut.sum(), rel=1e-9)
        assert abs(cut / (GC * area) - 1.0) < 0.015, key
        pl = _plateau(x, f)
        level = f[pl].mean()
        r = x[np.flatnonzero(f >= 0.95 * level)[-1]]  # the last sample at the plateau
        zero = x[np.flatnonzero((x > r) & (f < 0.01 * level))[0]]
        print(f"  fall R-T {(zero - r) * 1e3:.3f} mm")
        assert abs((zero - r) - T) <= 0.1e-3, key
        assert abs(f[-1]) < 1e-4


def test_second_insertion_through_the_same_cut_needs_no_cutting_force():
    """Azar and Hayward: insert, retract, insert again through the same cut. The difference
    of the first and second force curves is the cutting force: G_c t dw/dx on the plateau
    within 2 % (the second pass meets almost nothing: no friction, the cut is made)."""
    s, _ = _plate(0.5e-3)
    first = _insert(s, PASS_M)
    back = _insert(s, -PASS_M, velocity=-V)
    second = _insert(s, PASS_M)
    x = V * SAMPLE * np.arange(1, first.size + 1) - ABOVE
    pl = _plateau(x, first)
    assert np.abs(back).max() < 1e-4
    diff = (first - second)[pl].mean()
    assert abs(diff / (GC * T * 2.0) - 1.0) < 0.02, diff
    assert np.abs(second).max() < 0.05 * first.max()  # the few uncut points at the shoulders


def test_without_toughness_nothing_is_cut():
    """G_c = inf: the edges never cut; the points are plain contact and the force keeps
    rising as the blade indents."""
    s, _ = _plate(0.5e-3, gc=np.inf)
    f = _insert(s, 0.3e-3)
    assert not s.cpt_cut.any() and s.dmg.max() == 0.0
    assert f[-1] > f[len(f) // 2] > 0.0


def test_posterior_layer_is_cut_only_after_its_puncture():
    """The points within puncture_layer_m of the posterior surface (z0) are gated: with A =
    inf none of them is cut and the force rises past the plateau as the blade tents the layer;
    with a finite A the layer's stress reaches it (the puncture), its points are cut and the
    force comes back to the plateau."""
    layer = 0.05e-3
    s, _ = _plate(0.5e-3, layer=layer)
    assert s.cpt_gated.any() and not s.cpt_gated.all()
    f_gated = _insert(s, T + 0.6e-3)
    assert not s.cpt_cut[s.cpt_gated == 1].any() and s.clock[CK_BREACHED] == 0.0
    assert s.cpt_cut[s.cpt_gated == 0].any()
    s2, _ = _plate(0.5e-3, layer=layer, fail=0.3e6)
    f = _insert(s2, T + 0.6e-3)
    assert s2.clock[CK_BREACHED] == 1.0 and s2.cpt_cut[s2.cpt_gated == 1].any()
    assert f_gated[-1] > 1.2 * f[-1]


def test_breach_is_the_layer_load_at_A_t_squared():
    """check_breach flags the puncture once the layer's load reaches the model's breach force,
    and keeps it; the model's breach force is A t_L^2, half of it on a half model."""
    clock = np.zeros(N_CK)
    check_breach(0.0299, 0.03, clock)
    assert clock[CK_BREACHED] == 0.0
    check_breach(0.03, 0.03, clock)
    assert clock[CK_BREACHED] == 1.0
    check_breach(0.0, 0.03, clock)
    assert clock[CK_BREACHED] == 1.0
    for half, share in ((False, 1.0), (True, 0.5)):
        mesh = box_mesh(2, 2, 2, (1e-3, 1e-3, 1e-3))
        mesh.elem_sets = {"all": np.arange(mesh.n_elems)}
        mesh.node_sets["none"] = np.zeros(0, np.int64)
        mat = CorneaMaterial(failure_stress_pa=2e7, cutting_toughness_j_m2=GC,
                             puncture_layer_m=4e-5)
        m = build_model(mesh, mat, Loads(contact_set="none", cut_elem_set="all",
                                         cut_layer_set="z0", cut_mirror_half=half))
        assert m.breach_force == pytest.approx(share * 2e7 * 4e-5 ** 2, rel=1e-12)


def _layer_load(s):
    """The blade's load (N) on the intact posterior layer now: the sum of the normal penalty
    forces on its points inside the blade (what add_embedded_contact sums for the breach)."""
    lo, hi = s.model.body_ptr[0], s.model.body_ptr[1]
    shift = s.body_v[0] * s.time
    g_pts = (s.cpt_gated == 1) & (s.cpt_cut == 0)
    pos = np.einsum("pa,pai->pi", s.cpt_n[g_pts], s.x[s.model.conn[s.cpt_elem[g_pts]]])
    g = pos @ s.plane_n[lo:hi].T - np.einsum("kj,kj->k", s.plane_n[lo:hi],
                                             s.plane_p[lo:hi] + shift)
    inside = np.all(g < 0.0, axis=1)
    return float(s.model.cut_k * (-g.max(axis=1)[inside]).sum())


def test_puncture_is_at_the_layer_load_a_t2_on_any_mesh():
    """The posterior layer of the plate (0.05 mm, A t_L^2 = 0.05 N) is punctured when the
    blade's load on it reaches A t_L^2, on element sizes 0.5 and 0.25 mm and point spacings
    0.03 and 0.015 mm (the load, summed from the points' penetrations, sampled every 0.1 ms
    as the blade reaches the layer, within 10 % of it just before the puncture), while the
    largest von Mises stress of the posterior elements at that moment differs by more than
    30 % between the two element sizes: the reason A is not read on it."""
    layer, load = 0.05e-3, 0.05
    sig = {}
    for h, sp in ((0.5e-3, 3e-5), (0.25e-3, 3e-5), (0.5e-3, 1.5e-5)):
        s, _ = _plate(h, spacing=sp, layer=layer, fail=load / layer ** 2)
        post = np.intersect1d(s.model.mesh.facet_sets["z0"][:, 0], s.model.cut_elems)
        _insert(s, ABOVE + T - layer - 0.1e-3)  # up to 0.1 mm above the layer, untouched
        assert s.clock[CK_BREACHED] == 0.0 and _layer_load(s) == 0.0
        before = 0.0
        for _ in _insert_steps(s, 0.3e-3, sample=1e-4):
            if s.clock[CK_BREACHED] == 1.0:
                break
            before, sig[(h, sp)] = _layer_load(s), s.sig_vm[post].max()
        print(f"h, s = {(h, sp)}: layer load before the puncture {before:.4f} N, posterior "
              f"element stress {sig[(h, sp)] / 1e6:.3f} MPa")
        assert s.clock[CK_BREACHED] == 1.0, (h, sp)
        assert 0.9 * load <= before < 1.01 * load, (h, sp)  # read a step after the kernel
    assert sig[(0.25e-3, 3e-5)] / sig[(0.5e-3, 3e-5)] > 1.3


def test_seeding_again_once_the_cut_has_begun_is_refused():
    s, tip0 = _plate(0.5e-3)
    _insert(s, 0.1e-3)
    assert s.cpt_gmax.max() > 0
    with pytest.raises(FEInputError, match="cut has begun"):
        s.seed_cut_plane(tip0, ROT[:, 0], ROT[:, 1])


def test_body_impulse_is_the_time_integral_of_the_wrench():
    """body_impulse accumulates body_wrench * dt step by step (what the session divides by the
    interval to report the mean wrench of a sample)."""
    s, _ = _plate(0.5e-3)
    _insert(s, 0.2e-3)  # in contact by now
    i0 = s.body_impulse[0].copy()
    acc = np.zeros(6)
    for _ in range(200):
        s.step(1)
        acc += s.body_wrench[0] * s.dt
    assert np.linalg.norm(acc) > 0
    np.testing.assert_allclose(s.body_impulse[0] - i0, acc, rtol=1e-12, atol=1e-18)


def test_natural_coordinates_invert_the_trilinear_map():
    """cut_points.natural_coordinates recovers the natural coordinates of points placed by
    the trilinear map in a distorted hex8, within 1e-12, the centre and the corners included."""
    from corneal_cut_sim.fe.cut_points import natural_coordinates, shape_values
    from corneal_cut_sim.fe.hex8 import XI
    rng = np.random.default_rng(3)
    xe = 0.5e-4 * XI + 1.5e-5 * rng.standard_normal((8, 3))
    xi = np.vstack([rng.uniform(-1.0, 1.0, (40, 3)), np.zeros((1, 3)), XI])
    got = natural_coordinates(xe, shape_values(xi) @ xe)
    assert np.abs(got - xi).max() < 1e-12
