"""Cutting at the blade's edges through material points embedded in the elements (Eq. 4 on the
edge traction, cohesive release, progressive deletion)."""
import numpy as np
import pytest

from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, RigidBody, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.scenario.keratome import Keratome

# blade frame: insertion -z, width along x, blade normal -y (right-handed)
ROT = np.column_stack([(0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, -1.0, 0.0)])
V = 2e-3  # m/s


def _block(failure_stress=1e6, points=3, t_end=0.3, every=0.005, release=0.13e-3, rise=0.0):
    mesh = box_mesh(10, 3, 4, (5e-3, 1.5e-3, 1e-3), origin=(-2.5e-3, -0.75e-3, -1e-3))
    mesh.elem_sets = {"band": np.arange(mesh.n_elems)}
    mesh.node_sets["none"] = np.zeros(0, np.int64)
    tip0 = np.array([0.0, 0.0, 0.1e-3])
    k = Keratome()
    pts, nrm = k.world_planes(tip0, ROT)
    loads = Loads(fixed=[("z0", "xyz")], contact_set="none", contact_elem_set="band",
                  contact_points_per_edge=points,
                  bodies=[RigidBody(list(zip(pts, nrm)), (0.0, 0.0, -V), tip0,
                                    cutting_planes=k.cutting_planes)])
    mat = CorneaMaterial(failure_stress_pa=failure_stress, cutting_stress_pa=failure_stress,
                         cutting_release_m=release, cutting_rise_m=rise)
    model = build_model(mesh, mat, loads, mass_scale_factor=1e4)
    s = ExplicitSolver(model, damping=1e3)
    forces = []
    for t in np.arange(every, t_end + 1e-9, every):
        s.advance_to(t)
        forces.append(s.body_wrench[0].copy())
    return s, model, np.array(forces)


def test_points_are_reproducible_and_inside_their_elements():
    _, m1, _ = _block(t_end=0.005)
    _, m2, _ = _block(t_end=0.005)
    assert m1.cpt_elem.size == 27 * m1.mesh.n_elems
    np.testing.assert_array_equal(m1.cpt_n, m2.cpt_n)
    np.testing.assert_allclose(m1.cpt_n.sum(axis=1), 1.0, atol=1e-12)
    assert np.all(m1.cpt_n > 0)  # strictly inside: every shape function positive
    # the stiffness bound of each node covers the points around it
    assert np.all(m1.cpt_node_k > 0)


def test_blade_cuts_points_in_its_path_with_a_continuous_force():
    s, m, w = _block()
    fz = w[:, 2]
    assert np.all(np.isfinite(w)) and np.all(fz >= -1e-12)
    first = np.flatnonzero(fz > 1e-3)[0]
    assert s.clock[5] == 1.0  # breached
    cut = s.cpt_cut.astype(bool)
    assert cut.any()
    # where the cut points were: on the blade plane y = 0, within the blade's width
    xp = np.einsum("pa,pai->pi", m.cpt_n, s.X[m.mesh.elems[m.cpt_elem]])
    assert np.all(np.abs(xp[cut, 1]) < 0.5 * Keratome().thickness_m + 0.2e-3)
    assert np.all(np.abs(xp[cut, 0]) <= 0.5 * Keratome().full_width_m + 1e-9)
    # the blade stays in contact: no sample without force once it has touched
    assert np.all(fz[first:] > 1e-4)
    # element damage is the fraction of its points that were cut
    per = np.bincount(m.cpt_elem[cut], minlength=m.mesh.n_elems) / 27.0
    np.testing.assert_allclose(s.dmg, np.where(s.alive == 1, per, 1.0), atol=1e-12)


def _drive_one_point(points, rise, nx=10, sigma_c=1e6, release=0.13e-3, samples=20001):
    """Drive a blade edge through one embedded point of a box held still, calling the contact
    kernel directly: blade frame = world frame, the blade moving along +x at V_DRIVE past the
    point, which sits 0.01 mm off the axis (so edge plane 2 meets it first) at mid-thickness.
    Returns (work done by the blade on the point J, largest force magnitude N, blade travel
    past first touch when the point is cut m, the point's spacing s m from the box's
    dimensions, the damage of its element)."""
    from corneal_cut_sim.fe.kernels import CK_BREACHED, N_CK, add_embedded_contact
    size = (5e-3, 1.5e-3, 1e-3)
    mesh = box_mesh(nx, 3, 4, size, origin=(-2.5e-3, -0.75e-3, -1e-3))
    mesh.elem_sets = {"band": np.arange(mesh.n_elems)}
    mesh.node_sets["none"] = np.zeros(0, np.int64)
    k = Keratome()
    pts, nrm = k.world_planes(np.zeros(3), np.eye(3))
    loads = Loads(contact_set="none", contact_elem_set="band", contact_points_per_edge=points,
                  bodies=[RigidBody(list(zip(pts, nrm)), (0.0, 0.0, 0.0), np.zeros(3),
                                    cutting_planes=k.cutting_planes)])
    mat = CorneaMaterial(failure_stress_pa=sigma_c, cutting_stress_pa=sigma_c,
                         cutting_rise_m=rise, cutting_release_m=release)
    m = build_model(mesh, mat, loads)
    x = np.ascontiguousarray(mesh.nodes, float)
    p = m.cpt_elem.size // 2
    e = m.cpt_elem[p]
    xp = m.cpt_n[p] @ x[mesh.elems[e]]
    y_off, behind = 0.01e-3, 1e-6
    tip0 = xp - np.array([behind, y_off, 0.0])
    wp, wn = (np.ascontiguousarray(a) for a in k.world_planes(tip0, np.eye(3)))
    one = slice(p, p + 1)
    cpt = [np.ascontiguousarray(a[one]) for a in (m.cpt_elem, m.cpt_n, m.cpt_cap, m.cpt_law)]
    cut, gmax = np.zeros(1, np.uint8), np.zeros(1)
    ncut, dmg = np.zeros(mesh.n_elems, np.int64), np.zeros(mesh.n_elems)
    alive, mass = np.ones(mesh.n_elems, np.uint8), np.ones(mesh.n_nodes)
    clock = np.zeros(N_CK)
    clock[CK_BREACHED] = 1.0
    vel = np.array([[V_DRIVE, 0.0, 0.0]])
    ts = np.linspace(0.0, 1e-3 / V_DRIVE, samples)
    force = []
    for t in ts:
        f_ext, wrench = np.zeros_like(x), np.zeros((1, 6))
        add_embedded_contact(mesh.elems, *cpt, m.cpt_k, m.cpt_node_k, m.cpt_per_elem,
                             m.body_ptr, m.plane_cuts, 0.0, 1e-6,
                             x, np.zeros_like(x), mass, t, alive, wp, wn, vel, tip0[None].copy(),
                             clock, dmg, cut, gmax, ncut, f_ext, wrench)
        force.append(wrench[0, :3].copy())
        if cut[0]:
            break
    assert cut[0] == 1, "the point was never cut"
    force, ts = np.array(force), ts[:len(force)]
    work = np.trapezoid(-force @ vel[0], ts)  # the blade's power on the point, integrated
    # the point touches edge plane 2 (normal (w/2, L, 0) / |.|) once the tip has passed it by
    # y_off L / (w/2): travel from then on
    touch = behind + y_off * k.full_width_at_m / (0.5 * k.full_width_m)
    s = np.cbrt(np.prod(np.array(size) / (nx, 3, 4))) / points
    return work, np.linalg.norm(force, axis=1).max(), V_DRIVE * ts[-1] - touch, s, dmg[e]


V_DRIVE = 1.0  # m/s; the kernel is driven at fixed positions, so only travel matters


def test_cohesive_law_work_on_one_point_is_the_work_per_volume_times_its_volume():
    """One point driven through by an edge (the contact kernel, nothing else): the work the
    blade does on it, integrated from the force it feels, is sigma_c s^3 with s^3 the point's
    share of the element volume (from the box's dimensions), on 3 and 6 points per edge and on
    a mesh twice as fine along x; the force peaks at 2 sigma_c s^3 / (rise + release); the
    point is cut when the edge's penetration (travel x (w/2) / |(w/2, L)|) reaches
    rise + release; its element then has lost 1 / points^3 of its stiffness. Without a rise
    the work exceeds sigma_c s^3 only by the elastic part at the contact stiffness."""
    sigma_c, release, rise = 1e6, 0.13e-3, 0.05e-3
    k = Keratome()
    sin_edge = 0.5 * k.full_width_m / np.hypot(0.5 * k.full_width_m, k.full_width_at_m)
    step = 1e-3 / 20000  # one sample of travel, m
    for points, nx in ((3, 10), (6, 10), (3, 20)):
        work, peak, travel, s, dmg = _drive_one_point(points, rise, nx, sigma_c, release)
        np.testing.assert_allclose(work, sigma_c * s ** 3, rtol=1e-4)
        np.testing.assert_allclose(peak, 2 * sigma_c * s ** 3 / (rise + release), rtol=1e-3)
        assert abs(travel * sin_edge - (rise + release)) <= 2 * step
        assert dmg == pytest.approx(1.0 / points ** 3)
    work, peak, travel, s, _ = _drive_one_point(3, 0.0, 10, sigma_c, release)
    assert 1.0 < work / (sigma_c * s ** 3) < 1.01
    assert release < travel * sin_edge < 1.01 * release + 2 * step


def test_longer_release_cuts_fewer_points_over_the_same_travel():
    """A 0.52 mm release instead of 0.13 mm (same work per volume): fewer points cut over the
    same 0.3 s, and the points are engaged past their peak (the law's falling branch)."""
    s1, _, _ = _block(t_end=0.3)
    s4, m4, _ = _block(t_end=0.3, release=0.52e-3)
    assert s4.cpt_cut.sum() < s1.cpt_cut.sum()
    assert s4.cpt_gmax.max() > m4.cpt_law[:, 0].max()


def test_gradual_rise_spreads_a_point_engagement():
    """With a rise the edge force after the puncture grows more gradually: the largest change
    between 5 ms samples, from the sample after the puncture's drop on, is less than half of
    that without one (measured 0.040 N without, 0.008 N with a 0.05 mm rise)."""
    jumps = []
    for rise in (0.0, 0.05e-3):
        _, _, w = _block(t_end=0.3, rise=rise)
        fz = w[:, 2]
        after = int(np.argmax(fz)) + 2  # past the peak and the drop that follows it
        assert fz[after:].min() > 0.0  # still cutting
        jumps.append(np.abs(np.diff(fz[after:])).max())
    assert jumps[1] < 0.5 * jumps[0], jumps


def test_without_failure_stress_nothing_is_cut():
    s, _, w = _block(failure_stress=np.inf, t_end=0.25)
    assert not s.cpt_cut.any() and s.clock[5] == 0.0
    assert w[-1, 2] > w[len(w) // 2, 2] > 0.0  # the blade only indents: force keeps rising


def test_nonlocal_puncture_stress():
    """The breach is checked on the von Mises stress averaged over puncture_length_m around
    the most stressed centre element: a uniform field at A breaches, one element at twice A
    among unstressed neighbours does not (but does with radius 0), and the average equals the
    explicit weighted sum."""
    from corneal_cut_sim.fe.kernels import CK_BREACHED, N_CK, check_breach
    mesh = box_mesh(6, 6, 6, (3e-3, 3e-3, 3e-3))
    centroid = np.ascontiguousarray(mesh.nodes[mesh.elems].mean(axis=1))
    vol = np.full(mesh.n_elems, (0.5e-3) ** 3)
    centres = np.arange(mesh.n_elems)

    def breached(sig, radius, a=1e6, which=centres):
        clock = np.zeros(N_CK)
        check_breach(sig, which, centroid, vol, radius, a, clock)
        return bool(clock[CK_BREACHED] == 1.0)

    assert breached(np.full(mesh.n_elems, 1e6), 0.8e-3)
    spike = np.zeros(mesh.n_elems)
    spike[40] = 2e6
    assert breached(spike, 0.0) and not breached(spike, 0.8e-3)
    # the weighted mean around element 40, by hand
    d2 = ((centroid - centroid[40]) ** 2).sum(axis=1) / (0.8e-3) ** 2
    w = np.where(d2 < 1, vol * (1 - d2) ** 2, 0.0)
    rng = np.random.default_rng(1)
    sig = rng.uniform(0, 1e6, mesh.n_elems)
    sig[40] = 3e6
    mean = (w * sig).sum() / w.sum()
    assert breached(sig, 0.8e-3, a=mean * (1 - 1e-9)) and not breached(sig, 0.8e-3, a=mean * 1.001)
    assert not breached(spike, 0.0, which=np.array([0, 1]))  # only the centres count


def test_body_impulse_is_the_time_integral_of_the_wrench():
    """body_impulse accumulates body_wrench * dt step by step (what the session divides by the
    interval to report the mean wrench of a sample)."""
    s, _, _ = _block(t_end=0.2)  # in contact by now
    i0 = s.body_impulse[0].copy()
    acc = np.zeros(6)
    for _ in range(200):
        s.step(1)
        acc += s.body_wrench[0] * s.dt
    assert np.linalg.norm(acc) > 0
    np.testing.assert_allclose(s.body_impulse[0] - i0, acc, rtol=1e-12, atol=1e-18)
