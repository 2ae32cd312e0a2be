"""CuttingSession: the pressurised eye and a pose-driven keratome, stepped pose by pose.

This is the library API that the node, `simulate`, the bag replay and the rerun logger share:
no ROS here. A pose is the blade-tip position (3,) m and the rotation matrix (3, 3) of the blade
frame (see :mod:`keratome`) in the eye frame; between two poses the blade translates at constant
velocity (the rotation is applied at the start of the interval).
"""
import math
from dataclasses import dataclass

import numpy as np

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.hex8 import FACES
from corneal_cut_sim.fe.model import Loads, RigidBody, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver
from corneal_cut_sim.scenario.eye_mesh import eye_mesh
from corneal_cut_sim.scenario.iop_law import material_at_iop
from corneal_cut_sim.scenario.rate_law import material_at_speed

#: where the blade waits before the first pose: this far above the apex (m), tip down
PARK_HEIGHT_M = 5e-3
#: selective mass scaling (fe.model.build_model): the elements whose initial stable step is
#: below this quantile of all get the mass that brings them to it. On the eye meshes a few
#: small elements near the limbus, far from the cut, would otherwise set the step (the
#: whole eye's four smallest are at 0.84 of the next); 1 % of the elements gain mass.
MASS_SCALE_QUANTILE = 0.01
#: a half model's wrench to the whole eye's (CuttingSession._whole_eye)
_HALF_TO_WHOLE = np.array([2.0, 0.0, 2.0, 0.0, 2.0, 0.0])


@dataclass
class Surface:
    """The deformed anterior corneal surface as triangles.

    vertices: (nn, 3) m, every mesh node (unused ones included, so the count is the model's);
    triangles: (nt, 3) vertex indices, facets of live elements only; von_mises_pa: (nn,) nodal
    average of the live elements' von Mises stress, Pa.
    """

    vertices: np.ndarray
    triangles: np.ndarray
    von_mises_pa: np.ndarray


def turned_less(r0, r1, trace_min):
    """Whether rotation r1 (3, 3) is within an angle a of r0: trace(r0^T r1) = 1 + 2 cos(angle)
    >= trace_min = 1 + 2 cos(a)."""
    return float(np.vdot(r0, r1)) >= trace_min


def quads_to_triangles(quads):
    """(nq, 4) quads -> (2 nq, 3) triangles with the same orientation."""
    quads = np.asarray(quads)
    return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])


class CuttingSession:
    """Build the model of ``cfg`` (an :class:`InsertionConfig`), pressurise it, and keep that
    state for :meth:`reset`. Times are seconds since the pressurised state."""

    def __init__(self, cfg):
        cfg.check()
        self.cfg = cfg
        self.keratome = cfg.keratome
        self.mesh = eye_mesh(cfg.geometry, cfg.mesh, half=cfg.half)
        self.tip = np.array([0.0, 0.0, cfg.geometry.thickness_m + PARK_HEIGHT_M])
        self.rotation = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])  # +x down
        pts, nrm = self.keratome.world_planes(self.tip, self.rotation)
        fixed = [("limbus", "xyz")] + ([("symmetry", "y")] if cfg.half else [])
        # the blade cuts the incision band through cut points on its mid-plane (seeded when it
        # reaches the tissue), and meets the rest through the nodes
        band = self.mesh.elem_sets["incision"]
        band_nodes = np.unique(self.mesh.elems[band])
        self.mesh.node_sets["outside_incision"] = np.setdiff1d(np.arange(self.mesh.n_nodes),
                                                               band_nodes)
        loads = Loads(pressures=[("posterior", cfg.iop_pa)], fixed=fixed,
                      contact_set="outside_incision", cut_elem_set="incision",
                      cut_layer_set="posterior", cut_mirror_half=cfg.half,
                      friction=cfg.friction,
                      bodies=[RigidBody(list(zip(pts, nrm)), (0.0, 0.0, 0.0), self.tip,
                                        cutting_planes=self.keratome.cutting_planes)],
                      load_amplitude=(np.array([0.0, 1e-3]), np.array([0.0, 1.0])))
        # the one place the fitted IOP law and the cutting-speed law act: the model gets the
        # strengths at this IOP and (constant) blade speed
        material = material_at_speed(material_at_iop(cfg.material, cfg.iop_pa), cfg.velocity_m_s)
        self.model = build_model(self.mesh, material, loads,
                                 mass_scale_factor=cfg.mass_scale_factor,
                                 mass_scale_quantile=MASS_SCALE_QUANTILE)
        self.solver = ExplicitSolver(self.model, damping=cfg.damping_1_s)
        self.solver.solve_static(1e-3, tol=1e-4)
        self._t0 = self.solver.time
        self._initial = self.solver.snapshot()
        self._initial_pose = (self.tip.copy(), self.rotation.copy())
        #: time (s since the pressurised state) of the last pose the blade was moved to
        self.pose_time = 0.0
        self._band_nodes = band_nodes
        xb = self.mesh.nodes[self.mesh.elems[band]]
        #: the blade grown by this much (m) contains a node of any band element it has entered
        self._seed_margin = float(np.linalg.norm(xb.max(axis=1) - xb.min(axis=1), axis=1).max())
        # a turn of the blade below this angle moves the seeded plane by less than 5 % of the
        # blade's half-thickness anywhere in the band: the points stay seeded (a hand's jitter
        # must not seed them at every pose, 20 ms each on the whole eye)
        xb = xb.reshape(-1, 3)
        extent = float(np.linalg.norm(xb.max(axis=0) - xb.min(axis=0)))
        self._reseed_angle = 0.05 * 0.5 * self.keratome.thickness_m / extent
        self._reseed_trace = 1.0 + 2.0 * math.cos(self._reseed_angle)
        self._seeded_rotation = None
        self._cut_begun = False          # the cut points have been engaged (until a reset)
        #: the blade's planes in its own frame (points, normals (k, 3)), placed at each pose
        self._blade_planes = self.keratome.local_planes()
        self._anterior = self.mesh.facet_sets["anterior"]
        self._anterior_tris = quads_to_triangles(self.mesh.facet_nodes("anterior"))

    # -- driving --------------------------------------------------------------------------
    @property
    def time(self):
        """Model time: seconds since the pressurised state (at most a stable step before
        :attr:`pose_time` after :meth:`advance_to_pose`)."""
        return self.solver.time - self._t0

    def reset(self):
        """Back to the pressurised initial state, blade parked, t = 0."""
        self.solver.restore(self._initial)
        self.tip, self.rotation = (a.copy() for a in self._initial_pose)
        self.pose_time = 0.0
        self._seeded_rotation = None
        self._cut_begun = False

    def blade_inside(self, tip, rotation):
        """True if the blade at this pose contains a live tissue node (a jump into the tissue)."""
        inside = self.keratome.contains(self.solver.x, tip, rotation)
        return bool(np.any(inside & (self.solver.mass > 0)))

    def place_blade(self, tip, rotation):
        """Put the blade at a pose now, without time passing. Raises FEInputError if the pose
        would put it inside the tissue."""
        tip, rotation = np.asarray(tip, float), np.asarray(rotation, float)
        if self.blade_inside(tip, rotation):
            raise FEInputError("the blade pose is inside the tissue: it must enter from outside")
        pts, nrm = self.keratome.world_planes(tip, rotation)
        self.solver.set_body_motion(0, pts, nrm, tip, np.zeros(3))
        self.tip, self.rotation, self.pose_time = tip.copy(), rotation.copy(), self.time

    def advance_to_pose(self, t, tip, rotation):
        """Move the blade to pose (tip (3,) m, rotation (3, 3)) reached at time t (s), stepping
        the model towards it. Returns the mean wrench (6,) of the tissue on the blade over the
        steps taken (N, N m about the tip; whole-eye values): the impulse over them divided by
        their length, what a load cell read at the pose rate reports (a box-car anti-alias
        filter), so vibrations faster than the pose rate average out instead of aliasing; the
        wrench now if no step fitted.

        The steps are full stable steps, not cut to meet the poses' times: the model stops
        less than one step before t (:attr:`time`) and carries the rest into the next call,
        where the blade goes on along the new segment (:attr:`pose_time` is t). Cutting every
        interval to land on it would take ceil(interval / step) steps, a fifth more at 1 kHz on
        the whole eye. Raises FEInputError for t not after the last pose's time or a
        non-finite pose; the state is untouched then. One compiled call places the blade
        (ExplicitSolver.advance_on_segment); the pose's checks are scalar where the cut needs
        no seeding, so that a pose at 1 kHz costs little besides its steps."""
        tip = np.asarray(tip, float)
        rotation = np.asarray(rotation, float)
        if tip.shape != (3,) or rotation.shape != (3, 3):
            raise FEInputError("pose must be a tip (3,) and a rotation (3, 3)")
        if not (t > self.pose_time and math.isfinite(t)):
            if not math.isfinite(t):
                raise FEInputError("pose or time contains NaN or Inf")
            raise FEInputError(f"time {t:.9g} s is not after the last pose's time "
                               f"{self.pose_time:.9g} s")
        if self._needs_seed_check(rotation):
            if not (np.isfinite(tip).all() and np.isfinite(rotation).all()):
                raise FEInputError("pose or time contains NaN or Inf")
            self._seed_cut(tip, rotation)
        w = self.solver.advance_on_segment(0, *self._blade_planes, rotation, self.tip,
                                           self.pose_time, tip, float(t), self._t0)
        self.tip, self.rotation, self.pose_time = tip, rotation, float(t)
        return self._whole_eye(w)

    def _needs_seed_check(self, rotation):
        """Whether the cut points may need seeding at this pose (:meth:`_seed_cut`): not once
        the cut has begun in its plane, nor while the blade stays within ``_reseed_angle`` of
        the rotation it was seeded at."""
        if self._cut_begun or not self.model.has_cut:
            return False
        if self._seeded_rotation is not None and turned_less(self._seeded_rotation, rotation,
                                                             self._reseed_trace):
            return False
        s = self.solver
        self._cut_begun = bool(np.any(s.cpt_gmax > 0.0) or np.any(s.cpt_cut))
        return not self._cut_begun

    def _seed_cut(self, tip, rotation):
        """Seed the cut points on the blade's mid-plane (through the tip, spanned by the blade
        frame's x and y) once the blade at this pose, grown by an element's size, reaches a
        node of the incision band: the pose then gives the plane. Seeded again if the blade
        turns by more than ``_reseed_angle`` before its edges have engaged a point (called where
        :meth:`_needs_seed_check`)."""
        s = self.solver
        near = self.keratome.contains(s.x[self._band_nodes], tip, rotation, self._seed_margin)
        if near.any():
            s.seed_cut_plane(tip, rotation[:, 0], rotation[:, 1])
            self._seeded_rotation = rotation.copy()

    @property
    def cut_points(self):
        """Positions (np, 3) m of the cut points now, and whether each is cut (np,) bool."""
        s = self.solver
        pos = np.einsum("pa,pai->pi", s.cpt_n, s.x[self.mesh.elems[s.cpt_elem]])
        return pos, s.cpt_cut.astype(bool)

    # -- state ----------------------------------------------------------------------------
    def wrench(self):
        """Wrench (6,) of the tissue on the blade now: force N, moment N m about the tip."""
        return self._whole_eye(self.solver.body_wrench[0])

    def _whole_eye(self, w):
        """Whole-eye wrench (6,) from the model's: a half model (symmetric about y = 0)
        carries half of F_x, F_z and M_y and none of the rest."""
        w = np.array(w, dtype=float)
        if self.cfg.half:
            w *= _HALF_TO_WHOLE
        return w

    @property
    def initial_steps(self):
        """Solver steps taken to reach the pressurised state (a reset goes back to it)."""
        from corneal_cut_sim.fe.kernels import CK_STEPS
        return int(self._initial["clock"][CK_STEPS])

    @property
    def breached(self):
        """True once the posterior layer has been punctured (Eq. 4 on its load;
        kernels.check_breach)."""
        from corneal_cut_sim.fe.kernels import CK_BREACHED
        return bool(self.solver.clock[CK_BREACHED] > 0.0)

    @property
    def deleted_elements(self):
        return int((self.solver.alive == 0).sum())

    def energies(self):
        """The solver's energy bookkeeping (J), see ExplicitSolver.energies."""
        return self.solver.energies()

    def nodal_von_mises(self):
        """(nn,) Pa: mean von Mises stress of the live elements around each node."""
        s = self.solver
        live = s.alive.astype(float)
        acc = np.zeros(self.mesh.n_nodes)
        cnt = np.zeros(self.mesh.n_nodes)
        np.add.at(acc, self.mesh.elems, (s.sig_vm * live)[:, None])
        np.add.at(cnt, self.mesh.elems, live[:, None])
        return np.divide(acc, cnt, out=np.zeros_like(acc), where=cnt > 0)

    def surface(self):
        """The deformed anterior surface (:class:`Surface`)."""
        live = self.solver.alive[self._anterior[:, 0]].astype(bool)
        tris = self._anterior_tris[np.concatenate([live, live])]
        return Surface(self.solver.x.copy(), tris, self.nodal_von_mises())

    def cut_triangles(self):
        """The faces of the cut elements as triangles over the current node positions, (nt, 3):
        the deleted ones and those with some of their cut points cut (damage > 0)."""
        dead = np.flatnonzero((self.solver.alive == 0) | (self.solver.dmg > 0.0))
        quads = self.mesh.elems[dead][:, FACES].reshape(-1, 4)
        return quads_to_triangles(quads)

    def blade_triangles(self):
        """(vertices (10, 3) m, triangles (16, 3)) of the blade at its current pose."""
        k = self.keratome
        hw, L, ht = 0.5 * k.full_width_m, k.full_width_at_m, 0.5 * k.thickness_m
        back = -(k.full_width_at_m + k.length_m)
        outline = np.array([[0, 0], [-L, hw], [back, hw], [back, -hw], [-L, -hw]], float)
        # a pentagon on each face: 5 + 5 vertices, fans on both faces and the rim
        top = np.column_stack([outline, np.full(5, ht)])
        bot = np.column_stack([outline, np.full(5, -ht)])
        local = np.vstack([top, bot])
        verts = self.tip + local @ self.rotation.T
        tris = [[0, i, i + 1] for i in range(1, 4)] + [[5, 5 + i + 1, 5 + i] for i in range(1, 4)]
        for i in range(5):
            j = (i + 1) % 5
            tris += [[i, 5 + i, 5 + j], [i, 5 + j, j]]
        return verts, np.array(tris, dtype=np.int64)
