"""ExplicitSolver: owns the state arrays and drives the numba stepper."""
import math

import numba
import numpy as np
from numba import njit

from corneal_cut_sim.fe import kernels as K
from corneal_cut_sim.fe.bundles import Controls, State
from corneal_cut_sim.fe.cut_points import depth_above, point_chunks, seed_cut_points
from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
from corneal_cut_sim.fe.global_step import GLOBAL_EVERY, initial_iterate
from corneal_cut_sim.fe.stepper import advance
from corneal_cut_sim.fe.viscoelastic import relax, stable_step_factor, state_arrays

_STATE_FIELDS = frozenset(State._fields)


class ExplicitSolver:
    """Central-difference explicit dynamics of a :class:`Model`.

    damping: mass-proportional damping alpha (1/s). adaptive_dr: replace it by Underwood's
    adaptive dynamic-relaxation damping (quasi-static solves). dt_max: upper bound of the
    adaptive step (s). dt_fixed: a fixed step (s), which must stay below the stable limit.
    safety: fraction of the critical step used. global_every: steps between two updates of
    the global stable-step estimate (:mod:`global_step`); 0 uses the element bound alone. The
    state (:class:`bundles.State`, allocated by :meth:`reset`) is ``self.state``; its arrays are
    also attributes: ``solver.x``.
    """

    def __init__(self, model, damping=0.0, adaptive_dr=False, dt_max=math.inf, dt_fixed=0.0,
                 safety=0.9, global_every=GLOBAL_EVERY):
        for name, val in (("damping", damping), ("dt_fixed", dt_fixed)):
            if not (val >= 0 and math.isfinite(val)):
                raise FEInputError(f"{name} must be finite and >= 0, got {val!r}")
        if not (dt_max > 0):
            raise FEInputError(f"dt_max must be positive, got {dt_max!r}")
        if not (0 < safety <= 1):
            raise FEInputError(f"safety must lie in (0, 1], got {safety!r}")
        if not (isinstance(global_every, (int, np.integer)) and global_every >= 0):
            raise FEInputError(f"global_every must be a whole number >= 0, got {global_every!r}")
        self.global_every = int(global_every)
        self.model = model
        self.damping, self.adaptive_dr = float(damping), bool(adaptive_dr)
        self.dt_max, self.dt_fixed, self.safety = float(dt_max), float(dt_fixed), float(safety)
        self._impulse0 = np.zeros(6)     # advance_on_segment's scratch: the impulse before
        self._entry = (None, None)       # (State bundle, the compiled advance's entry point)
        self._model_type = numba.typeof(model.arrays)
        self._controls_type = numba.typeof(Controls(0.0, False, 1.0, 0.0, 0.9, 0.0, 1, 0.0, 1,
                                                    True))
        self.reset()
        if self.dt_fixed > 0:
            crit = self.critical_dt()
            if self.dt_fixed > crit:
                raise FEInputError(f"time step dt_fixed={self.dt_fixed:.3e} s is above the stable "
                                   f"limit {crit:.3e} s of this mesh and material")

    def reset(self):
        """Back to the reference configuration at rest, all elements alive, t = 0."""
        m = self.model
        nn, ne, nb = m.mesh.n_nodes, m.mesh.n_elems, m.body_v.shape[0]
        mass = np.zeros(nn)
        np.add.at(mass, m.conn.ravel(), m.elem_mass.ravel())
        v0 = initial_iterate(nn)
        v0.ravel()[m.bc_dofs] = 0.0
        self.state = State(
            x=m.X.copy(), v=np.zeros((nn, 3)), v_old=np.zeros((nn, 3)),
            dx_prev=np.zeros((nn, 3)), mass=mass,
            alive=np.ones(ne, dtype=np.uint8), node_nalive=np.diff(m.node_ptr).astype(np.int64),
            fe=np.zeros((ne, 8, 3)), frames=np.tile(np.eye(3).ravel(), (ne, m.dndx.shape[1], 1)),
            e_int=np.zeros(ne), e_strain=np.zeros(ne), sig_vm=np.zeros(ne),
            dt_e=np.full(ne, np.inf), dmg=np.zeros(ne), eps0=np.full(ne, -1.0),
            **state_arrays(m.prony_g, ne),
            f_int=np.zeros((nn, 3)), f_ext=np.zeros((nn, 3)), f_contact=np.zeros((nn, 3)),
            react=np.zeros(m.bc_dofs.size),
            cpt_elem=np.zeros(0, np.int64), cpt_run=np.zeros(1, np.int64), cpt_n=np.zeros((0, 8)),
            cpt_gated=np.zeros(0, np.uint8), cpt_chunk=np.zeros(1, np.int64),
            cpt_nlo=np.zeros((0, 8)), cpt_nhi=np.zeros((0, 8)), cpt_hit=np.zeros(0, np.int64),
            node_k_contact=np.zeros(nn), contact_k_hold=np.zeros(nn),
            elem_npts=np.zeros(ne, np.int64), cpt_cut=np.zeros(0, dtype=np.uint8),
            cpt_gmax=np.zeros(0), elem_ncut=np.zeros(ne, dtype=np.int64),
            plane_p=m.plane_p.copy(), plane_n=m.plane_n.copy(), body_v=m.body_v.copy(),
            body_ref=m.body_ref.copy(), body_wrench=np.zeros((nb, 6)),
            body_impulse=np.zeros((nb, 6)),
            gs_v=v0.copy(), gs_v0=v0, gs_k=np.zeros(nn), gs_w=np.zeros((nn, 3)),
            gs_x=np.zeros((nn, 3)),
            gs_fe=np.zeros((ne, 8, 3)), gs_frames=np.zeros((ne, m.dndx.shape[1], 9)),
            gs_elem=np.zeros((7, ne)),
            en=np.zeros(K.N_EN), clock=np.zeros(K.N_CK))

    def __getattr__(self, name):
        state = self.__dict__.get("state")
        if state is not None and name in _STATE_FIELDS:
            return getattr(state, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __setattr__(self, name, value):
        if name in _STATE_FIELDS:
            raise AttributeError(f"{name} is a state array: update it in place ({name}[...] = ...)")
        super().__setattr__(name, value)

    @property
    def X(self):
        """Reference coordinates (nn, 3) m."""
        return self.model.X

    def snapshot(self):
        """A copy of the whole state (dict of arrays), for :meth:`restore`."""
        return {k: a.copy() for k, a in self.state._asdict().items()}

    def restore(self, snap):
        """Put back a state taken by :meth:`snapshot` (copied, so it can be restored again).
        Arrays are refilled in place; only the cut points' (seeded since) are replaced."""
        new = {}
        for k, a in self.state._asdict().items():
            if a.shape == snap[k].shape:
                a[...] = snap[k]
            else:
                new[k] = snap[k].copy()
        if new:
            self.state = self.state._replace(**new)

    @property
    def cut_seeded(self):
        """True once cut points have been seeded (:meth:`seed_cut_plane`)."""
        return self.cpt_elem.shape[0] > 0

    def seed_cut_plane(self, origin, e_a, e_b):
        """Seed the cut points (fe.cut_points) on the plane through origin (3,) m spanned by
        the unit vectors e_a (insertion direction) and e_b (width) in the current
        configuration, replacing any not yet engaged. Returns the number of points. Raises
        FEInputError once a point has been engaged by an edge (the cut has begun)."""
        m = self.model
        if not m.has_cut:
            raise FEInputError("the model has no cut element set (Loads.cut_elem_set)")
        if np.any(self.cpt_gmax > 0.0) or np.any(self.cpt_cut):
            raise FEInputError("the cut has begun: its plane cannot be seeded again")
        e_a, e_b = (np.asarray(a, float) for a in (e_a, e_b))
        if not (np.all(np.isfinite(origin)) and np.all(np.isfinite(e_a))
                and np.all(np.isfinite(e_b))):
            raise FEInputError("cut plane contains NaN or Inf")
        e_a = e_a / np.linalg.norm(e_a)
        e_b = e_b - (e_b @ e_a) * e_a
        e_b = e_b / np.linalg.norm(e_b)
        depth = None
        if m.cut_layer_set is not None:
            depth = depth_above(self.x, m.mesh.facet_nodes(m.cut_layer_set).astype(np.int64))
        pts = seed_cut_points(self.x, m.conn, m.cut_elems, self.alive, origin, e_a, e_b,
                              m.material.cut_spacing_m, depth,
                              m.material.puncture_layer_m)
        self._set_cut_points(pts)
        return int(pts.elem.size)

    def _set_cut_points(self, pts):
        npt = pts.elem.size
        chunk, nlo, nhi = point_chunks(pts.run, pts.n)
        self.state = self.state._replace(
            cpt_elem=pts.elem, cpt_run=pts.run, cpt_n=pts.n, cpt_gated=pts.gated,
            cpt_chunk=chunk, cpt_nlo=nlo, cpt_nhi=nhi,
            cpt_hit=np.zeros(pts.run.size - 1, np.int64),
            elem_npts=pts.npts, cpt_cut=np.zeros(npt, np.uint8), cpt_gmax=np.zeros(npt))

    # -- stepping -------------------------------------------------------------------------
    def advance_to(self, t_end, max_steps=10**9, hold_time=math.inf, land=True):
        """Advance to time t_end (s); loads held at their value at hold_time (s) if given.
        land=False: full stable steps while one fits, ending less than a step before t_end
        (what a pose-driven caller wants: the steps need not meet the poses' times).

        Raises InstabilityError / FEInputError on failure."""
        if math.isnan(t_end) or (math.isinf(t_end) and max_steps >= 10**9):
            raise FEInputError(f"t_end must be finite unless max_steps bounds the run, got {t_end!r}")
        controls = Controls(self.damping, self.adaptive_dr, self.dt_max, self.dt_fixed,
                            self.safety, float(t_end), int(max_steps), float(hold_time),
                            self.global_every, bool(land))
        status, info = self._advance_call()(self.model.arrays, self.state, controls,
                                            numba.get_num_threads())
        if status == K.INVERTED:
            raise InstabilityError(f"element {info} inverted (det F <= 0) at t={self.time:.6g} s")
        if status == K.DT_ABOVE_STABLE:
            raise FEInputError(f"time step dt_fixed={self.dt_fixed:.3e} s is above the stable limit "
                               f"{self.clock[K.CK_DTCRIT]:.3e} s reached at t={self.time:.6g} s")
        if status == K.NONFINITE:
            raise InstabilityError(f"non-finite energy at t={self.time:.6g} s: the run blew up")
        if status == K.RAISED:
            raise InstabilityError(f"a kernel raised inside the solver's threads at "
                                   f"t={self.time:.6g} s; the state is not reliable")
        return status

    def _advance_call(self):
        """The compiled :func:`stepper.advance` for the bundles' types: its entry point, looked
        up once per State bundle (numba's dispatcher works out the types of the 90-odd arrays
        at every call: 12 of the 17 us a call took before it stepped, at 1,000 calls a second
        in teleoperation), else the dispatcher (before the first compilation)."""
        if self._entry[0] is self.state:
            return self._entry[1]
        if not advance.overloads:
            return advance  # compiles at this call; looked up at the next
        key = (self._model_type, numba.typeof(self.state), self._controls_type, numba.int64)
        cres = advance.overloads.get(key)
        if cres is None:
            return advance  # a new type: the dispatcher compiles it
        self._entry = (self.state, cres.entry_point)
        return cres.entry_point

    def step(self, n=1):
        """Advance exactly n steps."""
        self.advance_to(math.inf if n > 0 else self.time, max_steps=n)

    def solve_static(self, t_load, tol=1e-5, max_steps=2_000_000, chunk=200):
        """Quasi-static solution at load time t_load by adaptive dynamic relaxation.

        Runs to t_load, then on in pseudo-time with the loads held at their t_load value, until
        the out-of-balance force at free dofs is below tol times the largest of the external and
        reaction forces. The clock is set back to t_load afterwards. Returns the steps taken.
        The solution is the long-term equilibrium: the Prony branches are relaxed before each
        chunk and at the end (:meth:`relax_viscous`).
        """
        dr, self.adaptive_dr = self.adaptive_dr, True
        try:
            self.advance_to(t_load, max_steps=max_steps)
            steps = 0
            free = np.ones(self.x.size, bool)
            free[self.model.bc_dofs] = False
            while steps < max_steps:
                self.relax_viscous()
                self.advance_to(math.inf, max_steps=chunk, hold_time=t_load)
                steps += chunk
                res = (self.f_ext - self.f_int).ravel()[free]
                ref = max(np.abs(self.f_ext).max(), np.abs(self.react).max() if self.react.size else 0.0)
                if ref > 0 and np.abs(res).max() < tol * ref:
                    self.relax_viscous()
                    return steps
            raise InstabilityError(f"dynamic relaxation did not converge in {max_steps} steps")
        finally:
            self.adaptive_dr = dr
            self.clock[K.CK_T] = t_load

    def relax_viscous(self):
        """Put the Prony branches at rest in the current configuration (fe.viscoelastic.relax);
        nothing without a Prony series."""
        m, d = self.model, self.state
        if m.prony_g.size:
            relax(m.conn, m.g_mean, d.x, d.visc_h, d.visc_e)

    # -- state queries --------------------------------------------------------------------
    @property
    def time(self):
        return float(self.clock[K.CK_T])

    @property
    def dt(self):
        return float(self.clock[K.CK_DT])

    def critical_dt(self):
        """Critical step (s) of the current state (evaluates the element kernel without moving)."""
        m, d = self.model, self.state
        dt, *_ = K.element_forces(
            # Model
            m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len, m.rho_e, m.params,
            m.eps_f, m.elem_blocks, False,
            # Data in
            d.x, d.v, 0.0, d.alive,
            # Data out (copies: the state is not touched)
            d.fe.copy(), d.frames.copy(), d.e_int.copy(), d.e_strain.copy(), d.sig_vm.copy(),
            d.dt_e, d.dmg.copy(), d.eps0.copy())
        return float(dt) * stable_step_factor(m.prony_g)  # 1 without a Prony series

    def energies(self):
        """Energy bookkeeping (J): kinetic, internal (work of element forces, live elements),
        strain (stored W V + hourglass + the Prony branches'), external work, damping
        dissipation, deleted, balance error, cut: the work dissipated by the cut points (outside
        the nodes' balance, as the points carry no mass), and viscous: the Prony branches'
        dissipation in the live elements (part of internal)."""
        d = self.state
        live = d.alive.astype(bool)
        en = d.en
        e = {"kinetic": float(en[K.EN_KIN]), "internal": float(d.e_int[live].sum()),
             "strain": float(d.e_strain[live].sum()), "hourglass": float(en[K.EN_HG]),
             "external_work": float(en[K.EN_EXT]), "damping": float(en[K.EN_DAMP]),
             "deleted": float(en[K.EN_DEL])}
        cut = float(en[K.EN_CUT])
        e["balance_error"] = e["external_work"] - (e["kinetic"] + e["internal"] + e["damping"]
                                                   + e["deleted"])
        e["cut"] = cut  # the work of the cut points' laws (G_c per unit cut area)
        e["viscous"] = float(d.visc_diss[live].sum()) if d.visc_diss.size else 0.0
        return e

    def _body_planes(self, b, points, normals):
        """Body b's first plane index; raises FEInputError unless points and normals are one
        row (3,) per plane of the body."""
        lo, hi = int(self.model.body_ptr[b]), int(self.model.body_ptr[b + 1])
        if points.shape != (hi - lo, 3) or normals.shape != (hi - lo, 3):
            raise FEInputError(f"body {b} has {hi - lo} planes: points and normals must be "
                               f"({hi - lo}, 3)")
        return lo

    def set_body_motion(self, b, points, normals, reference, velocity):
        """Place rigid body b now: its planes through ``points`` (k, 3) m with outward ``normals``
        (k, 3), moment reference point (3,) m, moving on at ``velocity`` (3,) m/s."""
        points, normals = np.asarray(points, float), np.asarray(normals, float)
        lo = self._body_planes(b, points, normals)
        d = self.state
        if not place_body(d.plane_p, d.plane_n, d.body_ref, d.body_v, b, lo, points, normals,
                          np.asarray(reference, float), np.asarray(velocity, float),
                          d.clock[K.CK_T]):
            raise FEInputError("body motion contains NaN or Inf")

    def advance_on_segment(self, b, local_points, local_normals, rotation, ref0, t0, ref1, t1,
                           t_origin=0.0):
        """Move rigid body b along a straight segment and step towards its end; returns the
        mean wrench (6,) of the body over the steps taken (N, N m: the impulse over them
        divided by their length), its wrench now if no step fitted.

        The body's planes are ``local_points``, ``local_normals`` (k, 3) in its own frame,
        turned by ``rotation`` (3, 3) and carried by its reference point, which is at ref0 (3,)
        m at time t0 and at ref1 at t1 (s since t_origin on the solver's clock): it moves at
        (ref1 - ref0) / (t1 - t0), placed now where that line is at the current time. The
        model then takes full stable steps towards t_origin + t1 (``advance_to(land=False)``).
        One compiled call places the body (:func:`place_on_segment`). Raises FEInputError for
        t1 not after t0 or a non-finite input (the state untouched), else as advance_to."""
        lo = self._body_planes(b, local_points, local_normals)
        if not t1 > t0:
            raise FEInputError(f"segment end time {t1:.9g} s is not after its start {t0:.9g} s")
        d = self.state
        impulse0 = self._impulse0
        if not place_on_segment(d.plane_p, d.plane_n, d.body_ref, d.body_v, d.body_impulse,
                                d.clock, b, lo, local_points, local_normals, rotation, ref0,
                                float(t0), ref1, float(t1), float(t_origin), impulse0):
            raise FEInputError("pose or time contains NaN or Inf: the body's segment must be "
                               "finite")
        t_start = self.time
        self.advance_to(t_origin + t1, land=False)
        elapsed = self.time - t_start
        if elapsed > 0:
            return (d.body_impulse[b] - impulse0) / elapsed
        return d.body_wrench[b].copy()

    @property
    def plane_force(self):
        """Force (N) on each rigid body, (nb, 3): a view of body_wrench."""
        return self.body_wrench[:, :3]

    @property
    def displacement(self):
        return self.x - self.X

    def reaction(self, dofs):
        """Sum of reaction forces (N) at the given flat dof indices (must be prescribed)."""
        order = np.argsort(self.model.bc_dofs)
        pos = np.searchsorted(self.model.bc_dofs[order], dofs)
        sel = order[np.minimum(pos, order.size - 1)]
        if not np.array_equal(self.model.bc_dofs[sel], np.asarray(dofs)):
            raise FEInputError("reaction() asked for dofs that are not prescribed")
        return float(self.react[sel].sum())


@njit(cache=True, nogil=True)
def place_body(plane_p, plane_n, body_ref, body_v, b, lo, points, normals, reference, velocity,
               t):
    """Body b's planes lo.. (plane_p, plane_n (np, 3)) through points (k, 3) m with the unit
    normals of normals (k, 3), its reference point body_ref[b] (3,) m and velocity body_v[b]
    (3,) m/s, all as at time 0 of a motion that reaches them at time t (s). Returns False, and
    writes nothing, if an input is not finite."""
    ok = math.isfinite(t)
    for c in range(3):
        ok = ok and math.isfinite(reference[c]) and math.isfinite(velocity[c])
    for k in range(points.shape[0]):
        for c in range(3):
            ok = ok and math.isfinite(points[k, c]) and math.isfinite(normals[k, c])
    if not ok:
        return False
    for k in range(points.shape[0]):
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        norm = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
        for c in range(3):
            plane_p[lo + k, c] = points[k, c] - velocity[c] * t
            plane_n[lo + k, c] = normals[k, c] / norm
    for c in range(3):
        body_ref[b, c] = reference[c] - velocity[c] * t
        body_v[b, c] = velocity[c]
    return True


@njit(cache=True, nogil=True)
def planes_to_world(pts, nrm, ref, r):
    """(ref + pts R^T, nrm R^T): planes' points and normals (k, 3) of a body's own frame in the
    world, its frame turned by R (3, 3) and its origin at ref (3,) m."""
    p, n = np.empty_like(pts), np.empty_like(nrm)
    for k in range(pts.shape[0]):
        for i in range(3):
            p[k, i] = ref[i] + (pts[k, 0] * r[i, 0] + pts[k, 1] * r[i, 1] + pts[k, 2] * r[i, 2])
            n[k, i] = nrm[k, 0] * r[i, 0] + nrm[k, 1] * r[i, 1] + nrm[k, 2] * r[i, 2]
    return p, n


@njit(cache=True, nogil=True)
def place_on_segment(plane_p, plane_n, body_ref, body_v, body_impulse, clock, b, lo,
                     local_p, local_n, r, ref0, t0, ref1, t1, t_origin, impulse0):
    """Body b (planes lo.., local_p, local_n (k, 3) in its frame, turned by r (3, 3)) placed
    on the segment from ref0 (3,) m at t0 to ref1 at t1 (s since t_origin on the clock): the
    velocity v = (ref1 - ref0) / (t1 - t0), the reference point now ref0 + v ((t - t_origin)
    - t0) at the clock's time t, the planes there (:func:`planes_to_world`), then
    :func:`place_body`; impulse0 (6,) <- body_impulse[b]. Returns False, and writes nothing,
    if an input is not finite."""
    ok = math.isfinite(t0) and math.isfinite(t1) and math.isfinite(t_origin)
    for c in range(3):
        ok = ok and math.isfinite(ref0[c]) and math.isfinite(ref1[c])
        for j in range(3):
            ok = ok and math.isfinite(r[c, j])
    if not ok:
        return False
    t = clock[K.CK_T]
    dt = t1 - t0
    v = np.empty(3)
    now = np.empty(3)
    for c in range(3):
        v[c] = (ref1[c] - ref0[c]) / dt
    for c in range(3):
        now[c] = ref0[c] + v[c] * ((t - t_origin) - t0)
    p, n = planes_to_world(local_p, local_n, now, r)
    if not place_body(plane_p, plane_n, body_ref, body_v, b, lo, p, n, now, v, t):
        return False
    for k in range(6):
        impulse0[k] = body_impulse[b, k]
    return True
