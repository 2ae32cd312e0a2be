"""A keratome insertion into the pressurised corneal dome, sampled like the experiment (200 Hz).

The blade enters the anterior surface at `entry_x_m` on the meridian y = 0, at `angle_deg`
below the local tangent (90 = along the inward normal, the default; less tilts it towards the
apex); its width lies across the meridian, so the problem is symmetric about y = 0. The
default is a perpendicular "indentation" as the paper describes its PQRST curve: the edges
cross the whole thickness soon after the puncture, so the engaged edge, and the force, stays
about constant until the blade's full width reaches the tissue (R at 1.6 mm), then falls as
the shoulders pass through (S, T). A shallow tunnel (e.g. 25 deg, as in surgery) keeps the
tip inside the stroma past 1.6 mm, and the force rises until the tip leaves it. Phases: IOP applied and brought to equilibrium (dynamic
relaxation), approach (`approach_m` to the surface), constant-speed insertion over `travel_m`,
then the blade holds still for `hold_s`.
"""
import math
import time
from dataclasses import dataclass, field

import numpy as np

from corneal_cut_sim.fe.errors import FEInputError
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.scenario.eye_mesh import EyeGeometry
from corneal_cut_sim.scenario.keratome import Keratome
from corneal_cut_sim.scenario.sensor import sensed
from corneal_cut_sim.scenario.session import CuttingSession
from corneal_cut_sim.scenario.trace import Sample, Trace
from corneal_cut_sim.units import PA_PER_MMHG, mmhg_to_pa, pa_to_mmhg

#: library defaults of the Eq. 4 failure stress A (puncture) and the cutting toughness G_c:
#: provisional (the paper states neither); the config files hold the scenario's values
PROVISIONAL_STRENGTH_PA = 1.0e6
PROVISIONAL_TOUGHNESS_J_M2 = 150.0


@dataclass
class InsertionConfig:
    """Everything a run needs, SI units. The defaults are the library's, the lowest layer of
    the scenario a run uses (:func:`corneal_cut_sim.config.build_config`)."""

    velocity_m_s: float = 2e-3
    iop_pa: float = mmhg_to_pa(15.0)
    mesh: str = "realtime"
    half: bool = True
    geometry: EyeGeometry = field(default_factory=EyeGeometry)
    keratome: Keratome = field(default_factory=Keratome)
    material: CorneaMaterial = field(
        default_factory=lambda: CorneaMaterial(failure_stress_pa=PROVISIONAL_STRENGTH_PA,
                                               cutting_toughness_j_m2=PROVISIONAL_TOUGHNESS_J_M2))
    entry_x_m: float = -3e-3
    angle_deg: float = 90.0
    approach_m: float = 0.2e-3
    travel_m: float = 4.0e-3
    hold_s: float = 0.2
    sample_rate_hz: float = 200.0
    mass_scale_factor: float = 2e5
    damping_1_s: float = 60.0
    friction: float = 0.0
    load_cell_tau_s: float = 0.0

    def check(self):
        if not (math.isfinite(self.velocity_m_s) and self.velocity_m_s > 0):
            raise FEInputError(f"velocity must be positive, got {self.velocity_m_s!r} m/s")
        if not (0.0 <= self.iop_pa <= 60 * PA_PER_MMHG):
            raise FEInputError(f"IOP must lie in 0-60 mmHg, got {pa_to_mmhg(self.iop_pa):.4g} mmHg")
        if self.approach_m <= 0:
            raise FEInputError("the blade must start outside the tissue: approach_m must be > 0 "
                               f"(got {self.approach_m!r} m)")
        for name in ("travel_m", "sample_rate_hz", "mass_scale_factor"):
            if not getattr(self, name) > 0:
                raise FEInputError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not (math.isfinite(self.load_cell_tau_s) and self.load_cell_tau_s >= 0):
            raise FEInputError(f"load_cell_tau_s must be >= 0 s, got {self.load_cell_tau_s!r}")
        if not (0.0 < self.angle_deg <= 90.0):
            raise FEInputError(f"angle_deg must lie in (0, 90], got {self.angle_deg!r}")

    @property
    def move_s(self):
        """Duration (s) of the blade's motion: approach and insertion."""
        return (self.approach_m + self.travel_m) / self.velocity_m_s

    def sample_counts(self):
        """(samples while the blade moves, samples of the hold); a run records one more at
        t = 0."""
        return (int(round(self.move_s * self.sample_rate_hz)),
                int(round(self.hold_s * self.sample_rate_hz)))


def insertion_start_pose(cfg):
    """(tip0 (3,) m, axis (3,), rotation (3, 3)): the blade's start pose for cfg and its
    insertion direction, without building a model. The blade enters the anterior surface at
    entry_x_m on the meridian y = 0, angle_deg below the local tangent, heading to the apex,
    width across the meridian; it starts approach_m before the entry point."""
    cfg.check()
    g = cfg.geometry
    R, t = g.radius_m, g.thickness_m
    xe = cfg.entry_x_m
    if abs(xe) >= 0.5 * g.diameter_m:
        raise FEInputError("the entry point must lie on the cornea (|entry_x_m| < diameter / 2)")
    centre = np.array([0.0, 0.0, -(R - t)])
    entry = np.array([xe, 0.0, math.sqrt(R * R - xe * xe) - (R - t)])
    n_s = (entry - centre) / R
    t_s = np.array([n_s[2], 0.0, -n_s[0]])
    a = math.radians(cfg.angle_deg)
    axis = math.cos(a) * t_s - math.sin(a) * n_s
    lateral = np.array([0.0, 1.0, 0.0])
    rotation = np.column_stack([axis, lateral, np.cross(axis, lateral)])
    return entry - cfg.approach_m * axis, axis, rotation


def straight_poses(cfg, seconds, rate_hz, speed_m_s=None):
    """(tips (n, 3) m, rotation (3, 3)): cfg's straight insertion from its start pose
    (insertion_start_pose) at speed_m_s (m/s; None: cfg's), sampled at rate_hz (Hz) from 0 to
    seconds (s), n = round(seconds rate_hz) + 1."""
    tip0, axis, rotation = insertion_start_pose(cfg)
    v = cfg.velocity_m_s if speed_m_s is None else speed_m_s
    s = v * np.arange(int(round(seconds * rate_hz)) + 1) / rate_hz
    return tip0 + s[:, None] * axis, rotation


def warm_up(session, cfg, beyond_s=0.05):
    """Step session through the start of cfg's insertion, from its start pose to beyond_s (s)
    after the blade reaches the tissue (the cut points are seeded on the way), at the
    sample rate, then reset it: on a cold cache the JIT compiles what a cut calls here (about
    a second), not at the first cut of a live run. Returns the wall time (s)."""
    t0 = time.perf_counter()
    rate = cfg.sample_rate_hz
    n = int(math.ceil((cfg.approach_m / cfg.velocity_m_s + beyond_s) * rate))
    tips, rotation = straight_poses(cfg, n / rate, rate)
    session.place_blade(tips[0], rotation)
    for k in range(1, n + 1):
        session.advance_to_pose(k / rate, tips[k], rotation)
    session.reset()
    return time.perf_counter() - t0


class Insertion:
    """The model of one run: a :class:`CuttingSession` and a straight constant-speed insertion."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.tip0, self.axis, self.rotation = insertion_start_pose(cfg)
        self.session = CuttingSession(cfg)
        if self.session.blade_inside(self.tip0, self.rotation):
            raise FEInputError("the start pose has the blade already inside the tissue")
        self.mesh, self.model, self.solver = (self.session.mesh, self.session.model,
                                              self.session.solver)

    def sample_counts(self):
        """See InsertionConfig.sample_counts."""
        return self.cfg.sample_counts()

    def tip_at(self, t):
        """Commanded tip position (3,) m at time t (s) after the start of the approach."""
        cfg = self.cfg
        return self.tip0 + cfg.velocity_m_s * min(max(t, 0.0), cfg.move_s) * self.axis

    def sample(self, t, wrench):
        """The :class:`~corneal_cut_sim.scenario.trace.Sample` at time t (s) for the session's
        current state; wrench (6,) N, N m about the tip."""
        cfg = self.cfg
        travel = float((self.tip_at(t) - self.tip0) @ self.axis)
        e = self.session.energies()
        w = np.asarray(wrench, dtype=float)
        return Sample(float(t), travel - cfg.approach_m, w[:3].copy(), w[3:6].copy(),
                      -float(w[:3] @ self.axis), int(self.session.deleted_elements),
                      float(e["kinetic"]), float(e["internal"]))

    def run(self, progress=None, on_sample=None):
        """Approach, insert and hold, from the pressurised state. Returns the
        :class:`~corneal_cut_sim.scenario.trace.Trace`. on_sample(sample, session) is called
        after every sample (rerun logging). Sets breach_time_s: the first sample (s) at which the
        posterior layer had been punctured (Eq. 4), NaN if it never was. The wrench columns
        are the load cell's (scenario.sensor, cfg.load_cell_tau_s; on_sample sees the
        tissue's)."""
        s = self.session
        s.reset()
        s.place_blade(self.tip0, self.rotation)
        n_move, n_hold = self.sample_counts()
        dt = 1.0 / self.cfg.sample_rate_hz
        samples = []
        self.breach_time_s = float("nan")
        for k in range(n_move + n_hold + 1):
            t = k * dt
            w = s.advance_to_pose(t, self.tip_at(t), self.rotation) if k else s.wrench()
            samples.append(self.sample(t, w))
            if s.breached and not math.isfinite(self.breach_time_s):
                self.breach_time_s = t
            if on_sample:
                on_sample(samples[-1], s)
            if progress:
                progress()
        return sensed(Trace.from_samples(samples), self.cfg.load_cell_tau_s)
