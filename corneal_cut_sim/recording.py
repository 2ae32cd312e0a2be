"""rerun recordings of a cutting run (rerun-sdk >= 0.41, optional: imported only when a
:class:`Recorder` is made, so the package works without it). No ROS here.

Fed from the library API: anything session-like (a :class:`CuttingSession`, or an object with
its ``surface()``, ``cut_triangles()``, ``blade_triangles()``, ``tip`` (3,) m, ``rotation``
(3, 3), ``deleted_elements``, ``energies()`` and ``cfg.iop_pa``). ``simulate`` hooks
:meth:`Recorder.on_sample` into ``Insertion.run``; a replay or the node calls
:meth:`Recorder.log_state` with (t, wrench, session) and :meth:`Recorder.log_measured`.

Entities (time-varying data on the one ``sim_time`` timeline: seconds since the pressurised
state; positions in metres, eye frame, z up):

=============================  =============================================================
``eye/surface``                Mesh3D, deformed anterior surface; vertex colours: von Mises
                               stress on the fixed scale of :mod:`colour_scale`
``eye/cut``                    Mesh3D, faces of the cut elements, deleted or partly cut
                               (empty while none)
``eye/blade``                  Mesh3D in the blade frame (static) and its pose (Transform3D)
``eye/iop``                    static label at the apex: the applied IOP
``legend/stress_scale``        static TextDocument: the colour scale and the IOP
``legend/colour_bar``          static Image of the colour scale (low stress left)
``force/simulated``            axial force on the blade, N (positive resisting insertion)
``force/measured``             measured axial force, N (:meth:`Recorder.log_measured`)
``force/residual``             measured - simulated, N (simulated interpolated in time)
``wrench/force``               Fx, Fy, Fz of the tissue on the blade, N
``wrench/torque``              Mx, My, Mz about the blade tip, N m
``energy/kinetic_over_internal``  kinetic / internal energy
``cut/deleted_elements``       count of deleted elements
=============================  =============================================================

Cost: the scalars and the blade pose are logged at every sample; the two meshes at most
``mesh_rate_hz`` times per simulated second (and at the first and the last sample), the
surface's triangles only when they change. Write failures (unwritable folder, full disk) do
not raise: the recording stops, :attr:`Recorder.error` says why, the run goes on.
"""
import logging
import math
import os
import shutil
import sys
import tempfile

import numpy as np

from corneal_cut_sim import colour_scale
from corneal_cut_sim.errors import CornealCutSimError
from corneal_cut_sim.units import pa_to_mmhg

log = logging.getLogger(__name__)

#: default rate of mesh frames per simulated second (a 2 mm/s realtime run: a few MB)
DEFAULT_MESH_RATE_HZ = 20.0
APPLICATION_ID = "corneal_cut_sim"
#: wall-clock seconds between chunk flushes to a file / to a spawned viewer (its latency)
BATCH_FLUSH_S = 10.0
LIVE_FLUSH_S = 0.5

ENTITIES = ("eye/surface", "eye/cut", "eye/blade", "eye/iop", "legend/stress_scale",
            "legend/colour_bar", "force/simulated", "force/measured", "force/residual",
            "wrench/force", "wrench/torque", "energy/kinetic_over_internal",
            "cut/deleted_elements")


class RecordingError(CornealCutSimError, RuntimeError):
    """A rerun recording cannot be made or was not written (rerun missing, bad argument, a
    write failure reported when the recording is finished)."""


class RerunUnavailable(RecordingError):
    """rerun-sdk is not installed (as in a minimal ROS install)."""


def import_rerun():
    """The rerun module; RerunUnavailable with the install hint if it is missing or too old."""
    try:
        import rerun as rr
        import rerun.blueprint  # noqa: F401
    except ImportError as exc:
        raise RerunUnavailable(
            "rerun recording needs rerun-sdk >= 0.41, which is not installed "
            f"({exc}); install it with: python3 -m pip install 'rerun-sdk>=0.41'") from exc
    if not hasattr(rr, "Scalars") or not hasattr(rr.RecordingStream, "set_sinks"):
        raise RerunUnavailable(f"rerun-sdk {getattr(rr, '__version__', '?')} is too old: "
                               "rerun recording needs >= 0.41")
    return rr


def rerun_available():
    """True if :func:`import_rerun` would succeed."""
    try:
        import_rerun()
        return True
    except RerunUnavailable:
        return False


def default_blueprint(rrb):
    """3-D view of the eye (with the stress legend under it) next to the force plot."""
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial3DView(origin="/eye", name="cornea: von Mises stress, cut, blade"),
                rrb.Horizontal(
                    rrb.TextDocumentView(origin="/legend/stress_scale", name="stress scale"),
                    rrb.Spatial2DView(origin="/legend/colour_bar", name="1 kPa ... 1 MPa (log)"),
                    column_shares=[3, 2]),
                row_shares=[4, 1]),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/force", name="axial force [N]"),
                rrb.Horizontal(rrb.TimeSeriesView(origin="/wrench/force", name="wrench force [N]"),
                               rrb.TimeSeriesView(origin="/wrench/torque",
                                                  name="wrench torque [N m]")),
                rrb.Horizontal(rrb.TimeSeriesView(origin="/energy", name="kinetic / internal energy"),
                               rrb.TimeSeriesView(origin="/cut", name="deleted elements")),
                row_shares=[3, 2, 2]),
            column_shares=[3, 2]),
        collapse_panels=False)


def _temp_path(path):
    """A new empty file next to ``path`` (same file system, for an atomic rename): (tmp, True)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".rrd", dir=folder)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # the permissions of an ordinary new file, not mkstemp's 0600
    return tmp, True


def _viewer_problem():
    """Why a viewer cannot be spawned here, or None."""
    venv_bin = os.path.dirname(sys.executable)
    if shutil.which("rerun") is None and shutil.which("rerun", path=venv_bin) is None:
        return "no rerun viewer executable found (rerun-sdk installs `rerun`)"
    display = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    if sys.platform.startswith("linux") and not display:
        return "no display (DISPLAY / WAYLAND_DISPLAY unset)"
    return None


class Recorder:
    """One rerun recording of a run.

    path: .rrd file to write (written to a temporary file beside it, renamed on :meth:`close`),
    or None; spawn: also stream to a viewer started now (skipped with :attr:`warnings` noted if
    none can be started); mesh_rate_hz: mesh frames per simulated second (> 0; ``math.inf``:
    every sample); iop_pa: the IOP to annotate (default: ``session.cfg.iop_pa``); title: text
    for the legend. Raises RerunUnavailable if rerun-sdk is missing, RecordingError for bad
    arguments. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, path=None, spawn=False, mesh_rate_hz=DEFAULT_MESH_RATE_HZ, iop_pa=None,
                 title="", recording_id=None):
        if path is None and not spawn:
            raise RecordingError("a recording needs a file path or spawn=True")
        if not (isinstance(mesh_rate_hz, (int, float)) and mesh_rate_hz > 0):
            raise RecordingError(f"mesh_rate_hz must be positive, got {mesh_rate_hz!r}")
        self.rr = rr = import_rerun()
        self.path = None if path is None else os.fspath(path)
        self.mesh_period_s = 0.0 if math.isinf(mesh_rate_hz) else 1.0 / mesh_rate_hz
        self.iop_pa, self.title = iop_pa, title
        self.error = None          #: why the recording failed (str), None while it is fine
        self.warnings = []         #: non-fatal problems (no viewer)
        self.samples = 0           #: force samples logged
        self.mesh_frames = 0
        self._tmp, self._tmp_owned = None, False
        self._closed = False
        self._setup_done = False
        self._last_mesh_t = -math.inf
        self._last_t = None
        self._last_session = None
        self._mesh_pending = False
        #: (m,) int64 ids of the mesh nodes on the logged surface (None before the first mesh
        #: frame); grows as the cut exposes new faces
        self.surface_nodes = None
        self._surf_map = self._surf_tris = None
        self._cut_shown = False
        self._sim_t, self._sim_f = [], []
        self._pending_measured = []
        # big chunks: samples arrive every ~0.1 s of wall time, and a chunk per entity per 0.2 s
        # (the default) costs more in chunk headers than the data
        batcher = rr.ChunkBatcherConfig(flush_tick=LIVE_FLUSH_S if spawn else BATCH_FLUSH_S,
                                        flush_num_bytes=8 << 20)
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id,
                                      batcher_config=batcher)
        self.rec.set_log_time_enabled(False)  # one timeline: sim_time
        sinks = []
        if self.path is not None:
            try:
                self._tmp, self._tmp_owned = _temp_path(self.path)
                sinks.append(rr.FileSink(self._tmp))
            except (OSError, RuntimeError) as exc:
                self._fail(exc)
        if spawn:
            problem = _viewer_problem()
            if problem is None:
                try:
                    self.rec.spawn(connect=False)
                    sinks.append(rr.GrpcSink())
                except (OSError, RuntimeError) as exc:
                    problem = str(exc)
            if problem:
                self.warnings.append(f"not spawning a rerun viewer: {problem}")
        if sinks and self.error is None:
            try:
                self.rec.set_sinks(*sinks, default_blueprint=default_blueprint(rr.blueprint))
            except (OSError, RuntimeError, ValueError) as exc:
                self._fail(exc)
        elif not sinks and self.error is None:
            self._closed = True  # nothing to write to: spawn only and no viewer

    # -- state --------------------------------------------------------------------------------
    @property
    def active(self):
        """True while the recording is being written."""
        return self.error is None and not self._closed

    def _fail(self, exc):
        where = self.path if self.path is not None else "the viewer stream"
        self.error = f"cannot write the rerun recording {where}: {exc}"
        log.warning("%s; the run goes on without it", self.error)
        try:
            self.rec.disconnect()
        except Exception:  # noqa: BLE001 - already failing; the first error is the one to report
            pass
        self._remove_tmp()

    def _remove_tmp(self):
        if self._tmp_owned and self._tmp and os.path.exists(self._tmp):
            os.unlink(self._tmp)
        self._tmp_owned = False

    # -- static content -----------------------------------------------------------------------
    def _setup(self, session):
        iop = self.iop_pa if self.iop_pa is not None else float(session.cfg.iop_pa)
        x = np.asarray(session.solver.x)
        verts, tris = session.blade_triangles()
        local = (np.asarray(verts) - np.asarray(session.tip)) @ np.asarray(session.rotation)
        self._setup_static(iop, float(x[:, 2].max()), (local, tris))

    def _setup_static(self, iop, apex_z=0.0, blade_local=None):
        """The static content: view coordinates, IOP label (iop None: "unknown"), legend, colour
        bar, series styles, and the blade mesh in its own frame if given ((verts, tris))."""
        rr, rec = self.rr, self.rec
        rec.log("eye", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        apex = np.array([0.0, 0.0, apex_z])
        iop_text = ("IOP unknown" if iop is None else
                    f"IOP {pa_to_mmhg(iop):.4g} mmHg ({iop:.4g} Pa) on the posterior surface")
        rec.log("eye/iop", rr.Points3D([apex], radii=[5e-5], colors=[[255, 255, 255]],
                                       labels=[iop_text], show_labels=True), static=True)
        head = f"### {self.title}\n\n" if self.title else ""
        rec.log("legend/stress_scale",
                rr.TextDocument(head + f"**{iop_text}** (static)\n\n"
                                + colour_scale.legend_markdown()
                                + "\nCut: faces of the cut elements (dark red). Blade: grey.\n",
                                media_type=rr.MediaType.MARKDOWN), static=True)
        rec.log("legend/colour_bar", rr.Image(colour_scale.colour_bar_image()), static=True)
        if blade_local is not None:
            local, tris = blade_local
            rec.log("eye/blade", rr.Mesh3D(vertex_positions=np.asarray(local, np.float32),
                                           triangle_indices=tris,
                                           albedo_factor=[170, 170, 180, 255]), static=True)
        styles = {"force/simulated": (["simulated"], [[31, 119, 180]]),
                  "force/measured": (["measured"], [[0, 0, 0]]),
                  "force/residual": (["residual (measured - simulated)"], [[214, 39, 40]]),
                  "wrench/force": (["Fx", "Fy", "Fz"], [[214, 39, 40], [44, 160, 44], [31, 119, 180]]),
                  "wrench/torque": (["Mx", "My", "Mz"], [[214, 39, 40], [44, 160, 44], [31, 119, 180]]),
                  "energy/kinetic_over_internal": (["KE / IE"], [[148, 103, 189]]),
                  "cut/deleted_elements": (["deleted elements"], [[140, 86, 75]])}
        for ent, (names, colors) in styles.items():
            rec.log(ent, rr.SeriesLines(names=names, colors=colors), static=True)
        self._setup_done = True

    # -- meshes ---------------------------------------------------------------------------
    def _log_meshes(self, session):
        rr, rec = self.rr, self.rec
        sf = session.surface()
        tris = np.asarray(sf.triangles)
        if self._surf_map is None or (tris.size and np.any(self._surf_map[tris] < 0)):
            old = self.surface_nodes
            nodes = np.unique(tris) if old is None else np.union1d(old, tris)
            self.surface_nodes = nodes.astype(np.int64)
            self._surf_map = np.full(len(sf.vertices), -1, np.int64)
            self._surf_map[self.surface_nodes] = np.arange(len(self.surface_nodes))
            self._surf_tris = None
        nodes = self.surface_nodes
        pos = np.asarray(sf.vertices)[nodes].astype(np.float32)
        col = colour_scale.stress_colours(np.asarray(sf.von_mises_pa)[nodes])
        local = self._surf_map[tris]
        if self._surf_tris is None or not np.array_equal(local, self._surf_tris):
            rec.log("eye/surface", rr.Mesh3D(vertex_positions=pos, triangle_indices=local,
                                             vertex_colors=col))
            self._surf_tris = local
        else:  # partial update: the triangles stay as last logged
            rec.log("eye/surface", rr.Mesh3D.from_fields(vertex_positions=pos, vertex_colors=col))
        ct = np.asarray(session.cut_triangles())
        if ct.size:
            used, inv = np.unique(ct, return_inverse=True)
            cpos = np.asarray(session.solver.x)[used].astype(np.float32)
            rec.log("eye/cut", rr.Mesh3D(vertex_positions=cpos, triangle_indices=inv.reshape(-1, 3),
                                         albedo_factor=[120, 0, 0, 255]))
            self._cut_shown = True
        elif self._cut_shown or self.mesh_frames == 0:  # empty: the entity exists from the start
            rec.log("eye/cut", rr.Mesh3D(vertex_positions=np.zeros((0, 3), np.float32),
                                         triangle_indices=np.zeros((0, 3), np.uint32)))
            self._cut_shown = False
        self.mesh_frames += 1

    # -- time-varying content -------------------------------------------------------------
    def log_state(self, t, wrench, session, axial_force_n=None):
        """Log one sample at time t (s): wrench (6,) of the tissue on the blade (N, N m about
        the tip), the session's blade pose, energies, deleted count and (throttled) meshes.
        axial_force_n: the axial force, N; default -F . (blade axis = session.rotation[:, 0])."""
        if not self.active:
            return
        try:
            rr, rec = self.rr, self.rec
            t = float(t)
            w = np.asarray(wrench, dtype=float).reshape(6)
            if axial_force_n is None:
                axial_force_n = -float(w[:3] @ np.asarray(session.rotation)[:, 0])
            if not self._setup_done:
                self._setup(session)
            e = session.energies()
            self._log_scalars(t, w, axial_force_n,
                              e["kinetic"] / e["internal"] if e["internal"] > 0 else None,
                              session.deleted_elements)
            rec.log("eye/blade", rr.Transform3D(translation=np.asarray(session.tip, float),
                                                mat3x3=np.asarray(session.rotation, float)))
            if self._last_t is not None and t < self._last_t:
                self._last_mesh_t = -math.inf  # time went back (reset): start throttling anew
            if t >= self._last_mesh_t + self.mesh_period_s - 1e-9:
                self._log_meshes(session)
                self._last_mesh_t = t
                self._mesh_pending = False
            else:
                self._mesh_pending = True
            self._last_t, self._last_session = t, session
            self._flush_measured()
        except (OSError, RuntimeError) as exc:
            self._fail(exc)

    def _log_scalars(self, t, w, axial_force_n, energy_ratio=None, deleted_elements=None):
        rr, rec = self.rr, self.rec
        rec.set_time("sim_time", duration=t)
        rec.log("force/simulated", rr.Scalars(float(axial_force_n)))
        rec.log("wrench/force", rr.Scalars(w[:3]))
        rec.log("wrench/torque", rr.Scalars(w[3:]))
        if energy_ratio is not None and math.isfinite(energy_ratio):
            rec.log("energy/kinetic_over_internal", rr.Scalars(float(energy_ratio)))
        if deleted_elements is not None and deleted_elements >= 0:
            rec.log("cut/deleted_elements", rr.Scalars(float(deleted_elements)))
        self.samples += 1
        self._sim_t.append(t)
        self._sim_f.append(float(axial_force_n))

    # -- without a session (what a replay harness receives over DDS) ------------------------
    def setup_static(self, iop_pa=None, apex_z=0.0):
        """Log the static content once, for a recording fed by :meth:`log_wrench` and
        :meth:`log_markers` (no session: the blade comes as a mesh in the eye frame). iop_pa
        None: the recorder's ``iop_pa`` (else "IOP unknown"). Done by the first log otherwise."""
        if not self.active or self._setup_done:
            return
        try:
            self._setup_static(iop_pa if iop_pa is not None else self.iop_pa, float(apex_z))
            self._setup_done = True
        except (OSError, RuntimeError) as exc:
            self._fail(exc)

    def log_wrench(self, t, wrench, axial_force_n, energy_ratio=None, deleted_elements=None,
                   blade_pose=None):
        """Log one sample without a session: t (s), wrench (6,) N, N m, the axial force N, and
        where known KE/IE (None / NaN: not logged), the deleted count (None / < 0: not logged)
        and the blade pose (tip (3,), rotation (3, 3)) as the Transform3D of ``eye/blade``."""
        if not self.active:
            return
        try:
            self.setup_static()
            w = np.asarray(wrench, dtype=float).reshape(6)
            self._log_scalars(float(t), w, axial_force_n, energy_ratio, deleted_elements)
            if blade_pose is not None:
                tip, rot = blade_pose
                self.rec.log("eye/blade", self.rr.Transform3D(
                    translation=np.asarray(tip, float), mat3x3=np.asarray(rot, float)))
            self._flush_measured()
        except (OSError, RuntimeError) as exc:
            self._fail(exc)

    def log_markers(self, t, marker_list):
        """Log the meshes of one /cornea/markers message at t (s), throttled to the mesh rate
        like :meth:`log_state`. marker_list: [(ns, corners (3 nt, 3) m, colors (3 nt, 4) in
        [0, 1] or None)] of TRIANGLE_LIST markers (:func:`corneal_cut_sim.markers.marker_specs`
        order: ns ``cornea_surface`` -> ``eye/surface`` with its per-vertex stress colours,
        ``cornea_cut`` -> ``eye/cut``, ``keratome`` -> ``eye/blade``, all in the eye frame);
        other namespaces are ignored. Corners shared by several triangles are merged."""
        if not self.active:
            return
        t = float(t)
        if self._last_t is not None and t < self._last_t:
            self._last_mesh_t = -math.inf
        self._last_t = t
        if t < self._last_mesh_t + self.mesh_period_s - 1e-9:
            return
        try:
            rr, rec = self.rr, self.rec
            by_ns = {ns: (np.asarray(c, float).reshape(-1, 3), col) for ns, c, col in marker_list}
            if not self._setup_done:
                surf = by_ns.get("cornea_surface")
                apex = float(surf[0][:, 2].max()) if surf is not None and len(surf[0]) else 0.0
                self.setup_static(apex_z=apex)
            rec.set_time("sim_time", duration=t)
            styles = {"cornea_surface": ("eye/surface", None),
                      "cornea_cut": ("eye/cut", [120, 0, 0, 255]),
                      "keratome": ("eye/blade", [170, 170, 180, 255])}
            for ns, (ent, albedo) in styles.items():
                if ns not in by_ns:
                    continue
                corners, col = by_ns[ns]
                pos, inv = np.unique(corners, axis=0, return_inverse=True)
                tris = inv.reshape(-1, 3).astype(np.uint32)
                kw = {}
                if albedo is not None:
                    kw["albedo_factor"] = albedo
                if col is not None and len(col) == len(corners) and len(corners):
                    rgb = np.rint(np.clip(np.asarray(col, float)[:, :3], 0, 1) * 255)
                    vc = np.zeros((len(pos), 3), np.uint8)
                    vc[inv.reshape(-1)] = rgb.astype(np.uint8)
                    kw["vertex_colors"] = vc
                rec.log(ent, rr.Mesh3D(vertex_positions=pos.astype(np.float32),
                                       triangle_indices=tris, **kw))
            self.mesh_frames += 1
            self._last_mesh_t = t
        except (OSError, RuntimeError) as exc:
            self._fail(exc)

    def on_sample(self, sample, session):
        """Hook for ``Insertion.run(on_sample=...)``: sample, a
        :class:`~corneal_cut_sim.scenario.trace.Sample`."""
        self.log_state(sample.time_s, sample.wrench, session, axial_force_n=sample.axial_force_n)

    def log_measured(self, t, axial_force_n):
        """Log a measured axial force (N, positive resisting insertion) at time t (s), e.g. from
        a bag's ``/keratome/measured_cf``, and the residual measured - simulated at t (once a
        simulated sample at or after t exists; the simulated force is interpolated in time)."""
        if not self.active:
            return
        try:
            self.rec.set_time("sim_time", duration=float(t))
            self.rec.log("force/measured", self.rr.Scalars(float(axial_force_n)))
            self._pending_measured.append((float(t), float(axial_force_n)))
            self._flush_measured()
        except (OSError, RuntimeError) as exc:
            self._fail(exc)

    def _flush_measured(self):
        if not self._pending_measured or not self._sim_t:
            return
        t_last = self._sim_t[-1]
        keep = []
        for t, f in self._pending_measured:
            if t <= t_last + 1e-12:
                if t >= self._sim_t[0] - 1e-12:
                    sim = float(np.interp(t, self._sim_t, self._sim_f))
                    self.rec.set_time("sim_time", duration=t)
                    self.rec.log("force/residual", self.rr.Scalars(f - sim))
            else:
                keep.append((t, f))
        self._pending_measured = keep

    def close(self):
        """Log the last state's meshes if throttling skipped them, flush, and move the file into
        place. Returns :attr:`error` (None on success). Idempotent."""
        if self._closed:
            return self.error
        self._closed = True
        if self.error is not None:
            return self.error
        try:
            if self._mesh_pending and self._last_session is not None:
                self.rec.set_time("sim_time", duration=self._last_t)
                self._log_meshes(self._last_session)
            self.rec.flush(timeout_sec=30.0)
            self.rec.disconnect()
            if self._tmp is not None:
                os.replace(self._tmp, self.path)
                self._tmp_owned = False
        except (OSError, RuntimeError) as exc:
            self._fail(exc)
        return self.error

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def read_rrd(path):
    """Read a recording back (tests, tools): {entity: {"static": {column: [values]},
    "sim_time_s": (n,) array, column: [n values]}}, the temporal rows in the order they were
    logged (by row id, whatever the chunking); a value is None where a row lacks it."""
    import pyarrow as pa
    from rerun.chunk import RrdReader
    out, ids = {}, {}
    for chunk in RrdReader(os.fspath(path)).stream().to_chunks():
        ent = str(chunk.entity_path).lstrip("/")
        batch = chunk.to_record_batch()
        names = [n for n in batch.schema.names if n != "rerun.controls.RowId"]
        d = out.setdefault(ent, {"static": {}, "sim_time_s": np.zeros(0)})
        if chunk.is_static or "sim_time" not in names:
            for n in names:
                d["static"].setdefault(n, []).extend(batch.column(n).to_pylist())
            continue
        ids.setdefault(ent, []).extend(batch.column("rerun.controls.RowId").to_pylist())
        ns = batch.column("sim_time").cast(pa.int64()).to_numpy(zero_copy_only=False)
        prev = len(d["sim_time_s"])
        d["sim_time_s"] = np.concatenate([d["sim_time_s"], ns * 1e-9])
        for n in names:
            if n != "sim_time":
                d.setdefault(n, [None] * prev).extend(batch.column(n).to_pylist())
        for n, col in d.items():  # components absent from this chunk
            if n not in ("static", "sim_time_s") and len(col) < len(d["sim_time_s"]):
                col.extend([None] * (len(d["sim_time_s"]) - len(col)))
    for ent, row_ids in ids.items():  # row ids (TUIDs) sort in logging order
        order = sorted(range(len(row_ids)), key=row_ids.__getitem__)
        d = out[ent]
        d["sim_time_s"] = d["sim_time_s"][order]
        for n in d:
            if n not in ("static", "sim_time_s"):
                d[n] = [d[n][k] for k in order]
    return out


# -- command-line edge (simulate, replay, validate, calibrate) --------------------------------
def add_cli_args(parser, per_run=False):
    """Add --rerun, --spawn and --rerun-mesh-hz to an argparse (sub)parser. per_run: the
    command makes one recording per model run (validate, calibrate), so --rerun takes a folder
    or a FILE.rrd prefix (see :class:`RunRecordings`)."""
    if per_run:
        parser.add_argument("--rerun", metavar="FOLDER|FILE.rrd", default=None,
                            help="write one rerun recording per run: FOLDER/<run>.rrd, or "
                                 "FILE_<run>.rrd beside FILE.rrd (needs rerun-sdk >= 0.41)")
    else:
        parser.add_argument("--rerun", metavar="FILE.rrd", default=None,
                            help="write a rerun recording of the run (needs rerun-sdk >= 0.41)")
    parser.add_argument("--spawn", action="store_true",
                        help="also stream the recording to a rerun viewer started now")
    parser.add_argument("--rerun-mesh-hz", type=float, default=DEFAULT_MESH_RATE_HZ,
                        help="mesh frames per simulated second in the recording; scalars are "
                             "logged every sample")


def claim_cli_output(args, per_run=False):
    """Check the output of --rerun before any work (see :mod:`corneal_cut_sim.outputs`): a
    FILE.rrd that must not exist; per_run: a folder holding no .rrd file, or no FILE_*.rrd
    beside FILE.rrd. Nothing to check without --rerun."""
    from corneal_cut_sim import outputs
    target = getattr(args, "rerun", None)
    if not target:
        return
    if not per_run:
        outputs.claim_file(target, "--rerun")
    elif os.fspath(target).endswith(".rrd"):
        stem = os.path.basename(os.fspath(target))[:-len(".rrd")]
        outputs.claim_folder(os.path.dirname(os.path.abspath(target)), "--rerun",
                             patterns=(f"{stem}_*.rrd",))
    else:
        outputs.claim_folder(target, "--rerun", patterns=("*.rrd",))


def recorder_from_args(args, title="", iop_pa=None, stream=None):
    """None without --rerun / --spawn, else an open :class:`Recorder` (non-fatal warnings
    printed to stream, default stderr). Raises RecordingError (rerun missing, bad rate) before
    any work is done."""
    if not (getattr(args, "rerun", None) or getattr(args, "spawn", False)):
        return None
    rec = Recorder(args.rerun, spawn=args.spawn, mesh_rate_hz=args.rerun_mesh_hz, title=title,
                   iop_pa=iop_pa)
    for w in rec.warnings:
        print(f"warning: {w}", file=stream or sys.stderr)
    return rec


def _wrote(rec):
    if rec.path is not None:
        size = os.path.getsize(rec.path) / 1e6
        print(f"wrote {rec.path}: {rec.samples} samples, {rec.mesh_frames} mesh frames, "
              f"{size:.2f} MB")


def finish_recording(rec):
    """Close rec (None: nothing to do; idempotent, so a caller may already have closed it in a
    ``finally`` that keeps a failed run's recording) and print what was written. Raises
    RecordingError if the recording failed: call it after the run's other outputs are written,
    which the failure then leaves in place."""
    if rec is None:
        return
    error = rec.close()
    if error:
        raise RecordingError(error)
    _wrote(rec)


class RunRecordings:
    """One recording per model run for a command that runs several (``validate``,
    ``calibrate``): target is a folder (made if missing; ``<folder>/<name>.rrd`` per run) or
    ``FILE.rrd`` (``FILE_<name>.rrd`` beside it), each with its own recording id, so ``rerun
    <folder>/*.rrd`` opens them side by side under the same blueprint (target None and spawn:
    the viewer only). :meth:`spec` describes a run's recording for its task
    (sweep.insertion_runs); :meth:`store` writes what the run sent back, in this process;
    :meth:`finish` raises RecordingError if any recording failed. Raises RecordingError (rerun
    missing, bad rate) when made, before any run."""

    def __init__(self, target, spawn=False, mesh_rate_hz=DEFAULT_MESH_RATE_HZ, stream=None):
        import_rerun()
        if not (isinstance(mesh_rate_hz, (int, float)) and mesh_rate_hz > 0):
            raise RecordingError(f"mesh_rate_hz must be positive, got {mesh_rate_hz!r}")
        if target is None and not spawn:
            raise RecordingError("recordings need a folder / FILE.rrd or spawn=True")
        self.target = None if target is None else os.fspath(target)
        self.spawn, self.mesh_rate_hz = spawn, mesh_rate_hz
        self.stream = stream
        self.errors = []       #: why each failed recording failed (str)

    def path_for(self, name):
        if self.target is None:  # spawn only
            return None
        if self.target.endswith(".rrd"):
            return self.target[:-len(".rrd")] + f"_{name}.rrd"
        return os.path.join(self.target, f"{name}.rrd")

    def spec(self, name, title="", iop_pa=None, direct=True):
        """The sweep.insertion_runs.RecordSpec of the run called name. direct: the run is made
        in this process and writes its file itself (a failed run keeps its samples so far);
        else the worker sends the recording back for :meth:`store`."""
        from corneal_cut_sim.sweep.insertion_runs import RecordSpec
        path = self.path_for(name)
        if path is not None and not self.target.endswith(".rrd"):
            try:
                os.makedirs(self.target, exist_ok=True)
            except OSError:
                pass  # the Recorder or store() reports the unwritable path
        return RecordSpec(name, title=title or name, iop_pa=iop_pa,
                          mesh_rate_hz=self.mesh_rate_hz, path=path if direct else None,
                          file=path is not None, spawn=self.spawn)

    def store(self, spec, result):
        """Write a finished run's recording (an InsertionResult of the task given `spec`):
        its bytes, atomically, unless the run wrote its file directly; keep any failure for
        :meth:`finish`."""
        for w in result.warnings:
            print(f"warning: {w}", file=self.stream or sys.stderr)
        if result.recording_error:
            self.errors.append(result.recording_error)
            return
        path = self.path_for(spec.name)
        if path is None:
            return
        if spec.path is None:
            tmp = None
            try:
                tmp, _ = _temp_path(path)
                with open(tmp, "wb") as fh:
                    fh.write(result.rrd)
                os.replace(tmp, path)
            except OSError as exc:
                if tmp is not None and os.path.exists(tmp):
                    os.unlink(tmp)
                self.errors.append(f"cannot write the rerun recording {path}: {exc}")
                return
        size = os.path.getsize(path) / 1e6
        print(f"wrote {path}: {result.samples} samples, {result.mesh_frames} mesh frames, "
              f"{size:.2f} MB")

    def finish(self):
        """Raise RecordingError naming the first failure (and how many more failed) if any
        recording failed."""
        if self.errors:
            more = f" (and {len(self.errors) - 1} more recording(s) failed)" \
                if len(self.errors) > 1 else ""
            raise RecordingError(self.errors[0] + more)
