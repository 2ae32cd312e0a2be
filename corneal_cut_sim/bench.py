"""`corneal-cut-sim bench`: element-steps per second of the whole explicit step, of its element
kernel alone, and of a bare hex8 neo-Hookean force kernel timed in the same run, for meshes of
~2k, 10k and 80k elements on 1 and 2 threads."""
import json
import math
import os
import platform
import time

import numba
import numpy as np
from numba import njit, prange

from corneal_cut_sim.fe.kernels import element_forces
from corneal_cut_sim.fe.material import CorneaMaterial
from corneal_cut_sim.fe.mesh import box_mesh
from corneal_cut_sim.fe.model import Loads, build_model
from corneal_cut_sim.fe.solver import ExplicitSolver

SIZES = {2000: (13, 13, 12), 10000: (22, 22, 21), 80000: (43, 43, 43)}


@njit(parallel=True, cache=True, fastmath=True)
def bare_neo_hookean_forces(x, conn, dndx, vol, mu, lam, fe):
    """Yardstick: one-point hex8 compressible neo-Hookean internal force, no hourglass.

    x (nn, 3), conn (ne, 8), dndx (ne, 8, 3), vol (ne,), fe (ne, 8, 3) out. P = mu (F - F^-T)
    + lam ln J F^-T.
    """
    for e in prange(conn.shape[0]):
        f00 = f01 = f02 = f10 = f11 = f12 = f20 = f21 = f22 = 0.0
        for a in range(8):
            n = conn[e, a]
            g0, g1, g2 = dndx[e, a, 0], dndx[e, a, 1], dndx[e, a, 2]
            f00 += x[n, 0] * g0
            f01 += x[n, 0] * g1
            f02 += x[n, 0] * g2
            f10 += x[n, 1] * g0
            f11 += x[n, 1] * g1
            f12 += x[n, 1] * g2
            f20 += x[n, 2] * g0
            f21 += x[n, 2] * g1
            f22 += x[n, 2] * g2
        c00 = f11 * f22 - f12 * f21
        c01 = f12 * f20 - f10 * f22
        c02 = f10 * f21 - f11 * f20
        c10 = f02 * f21 - f01 * f22
        c11 = f00 * f22 - f02 * f20
        c12 = f01 * f20 - f00 * f21
        c20 = f01 * f12 - f02 * f11
        c21 = f02 * f10 - f00 * f12
        c22 = f00 * f11 - f01 * f10
        det = f00 * c00 + f01 * c01 + f02 * c02
        idet = 1.0 / det
        k = (lam * math.log(det) - mu) * idet  # coefficient of cof(F) = J F^-T
        v = vol[e]
        p00, p01, p02 = (mu * f00 + k * c00) * v, (mu * f01 + k * c01) * v, (mu * f02 + k * c02) * v
        p10, p11, p12 = (mu * f10 + k * c10) * v, (mu * f11 + k * c11) * v, (mu * f12 + k * c12) * v
        p20, p21, p22 = (mu * f20 + k * c20) * v, (mu * f21 + k * c21) * v, (mu * f22 + k * c22) * v
        for a in range(8):
            g0, g1, g2 = dndx[e, a, 0], dndx[e, a, 1], dndx[e, a, 2]
            fe[e, a, 0] = p00 * g0 + p01 * g1 + p02 * g2
            fe[e, a, 1] = p10 * g0 + p11 * g1 + p12 * g2
            fe[e, a, 2] = p20 * g0 + p21 * g1 + p22 * g2


@njit(cache=True)
def _element_kernel_calls(n, m, xa, xb, v, dt_prev, alive, fe, frames, e_int, e_strain, sig_vm,
                          dt_e, dmg, eps0):
    """n calls of the element kernel as the step makes them (m the ModelArrays), alternately
    at the positions xa and xb (nn, 3) one step apart, so that every call warm-starts the
    eigen-solver from the frames of a state one step away, as in a run."""
    dt = 0.0
    for k in range(n):
        dt += element_forces(m.X, m.conn, m.dndx, m.wdet, m.gamma, m.hg_scale, m.char_len,
                             m.rho_e, m.params, m.eps_f, m.elem_blocks, not m.has_cut,
                             xa if k % 2 == 0 else xb, v, dt_prev, alive, fe, frames, e_int,
                             e_strain, sig_vm, dt_e, dmg, eps0)[0]
    return dt


def _solver(n_elems):
    nx, ny, nz = SIZES[n_elems]
    mesh = box_mesh(nx, ny, nz, (nx * 0.25e-3, ny * 0.25e-3, nz * 0.25e-3))
    loads = Loads(fixed=[("z0", "xyz")], pressures=[("z1", 2.0e3)])
    return ExplicitSolver(build_model(mesh, CorneaMaterial(), loads), damping=10.0)


def _time(fn, min_time=0.5):
    """Seconds per call of fn: the fastest of the calls made over min_time (s), after a warm-up
    call; the fastest is the one the other processes on a shared machine disturbed least."""
    fn()  # warm up / compile
    best = math.inf
    t_end = time.perf_counter() + min_time
    while True:
        t0 = time.perf_counter()
        fn()
        t1 = time.perf_counter()
        best = min(best, t1 - t0)
        if t1 >= t_end:
            return best


def run(sizes=(2000, 10000, 80000), threads=(1, 2), min_time=0.5, progress=None):
    """Measure; returns {'results': [{elements, threads, element_steps_per_s,
    element_kernel_steps_per_s, bare_kernel_...}]}. Each rate is from the fastest call (of
    s.step(steps), of the element kernel alone on copies of the state, of the bare kernel) over
    min_time."""
    results = []
    for ne_nominal in sizes:
        s = _solver(ne_nominal)
        m = s.model
        ne = m.mesh.n_elems
        steps = max(2, int(2e5 / ne))  # a call of about 2e5 element-steps
        fe = np.zeros((ne, 8, 3))
        dndx = np.ascontiguousarray(m.dndx[:, 0])
        vol = m.volume.copy()
        mu, lam = m.material.shear_modulus0, m.material.bulk_modulus - 2.0 / 3.0 * m.material.shear_modulus0
        x = s.x + 1e-6 * np.sin(s.x * 1e3)
        for nt in threads:
            if nt > numba.config.NUMBA_NUM_THREADS:
                continue
            numba.set_num_threads(nt)
            t_step = _time(lambda: s.step(steps), min_time) / steps
            # the element kernel alone, on copies of the state the steps reached, alternating
            # between its positions and those one step later
            xa = s.x.copy()
            s.step(1)
            d = s.state
            kernel_args = (xa, s.x.copy(), d.v.copy(), float(d.clock[1]), d.alive.copy(),
                           d.fe.copy(), d.frames.copy(), d.e_int.copy(), d.e_strain.copy(),
                           d.sig_vm.copy(), d.dt_e.copy(), d.dmg.copy(), d.eps0.copy())
            t_kernel = _time(lambda: _element_kernel_calls(steps, m.arrays, *kernel_args),
                             min_time) / steps
            t_bare = _time(lambda: bare_neo_hookean_forces(x, m.mesh.elems, dndx, vol, mu, lam, fe),
                           min_time)
            row = {"elements": int(ne), "threads": nt, "element_steps_per_s": ne / t_step,
                   "element_kernel_steps_per_s": ne / t_kernel,
                   "bare_kernel_element_steps_per_s": ne / t_bare, "ratio_to_bare": t_bare / t_step,
                   "step_time_s": t_step, "element_kernel_time_s": t_kernel}
            results.append(row)
            if progress:
                progress(row)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
    return {"results": results, "machine_threads": numba.config.NUMBA_NUM_THREADS,
            "host": host()}


def host():
    """What the figures depend on besides the code: {'cpu' (model name), 'cpu_family' (int or
    None), 'cpus' (usable by this process), 'threading_layer' (numba's, once a parallel kernel
    has run, else None), 'omp_wait_policy'}. The cost of a parallel region, which decides the
    step on small models, follows the threading layer and the wait policy."""
    cpu, family = platform.processor() or platform.machine(), None
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip() == "model name":
                    cpu = value.strip()
                elif key.strip() == "cpu family":
                    family = int(value)
                if line.strip() == "":  # the first processor's block ends
                    break
    except OSError:
        pass
    try:
        layer = numba.threading_layer()
    except ValueError:  # no parallel kernel has run in this process
        layer = None
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"cpu": cpu, "cpu_family": family, "cpus": cpus, "threading_layer": layer,
            "omp_wait_policy": os.environ.get("OMP_WAIT_POLICY")}


def format_host(h):
    """One line naming the host of a bench report."""
    family = f" (family {h['cpu_family']})" if h["cpu_family"] is not None else ""
    return (f"host: {h['cpu']}{family}, {h['cpus']} CPUs; numba's {h['threading_layer']} "
            f"threading layer, OMP_WAIT_POLICY={h['omp_wait_policy']}")


def format_table(report):
    lines = [format_host(report["host"]),
             f"{'elements':>9} {'threads':>7} {'M elem-steps/s':>15} {'bare kernel M/s':>16} "
             f"{'ratio':>6} {'step ms':>8} {'element kernel M/s':>19} {'kernel ms':>9}"]
    for r in report["results"]:
        lines.append(f"{r['elements']:>9} {r['threads']:>7} {r['element_steps_per_s'] / 1e6:>15.2f} "
                     f"{r['bare_kernel_element_steps_per_s'] / 1e6:>16.2f} {r['ratio_to_bare']:>6.2f} "
                     f"{r['step_time_s'] * 1e3:>8.3f} "
                     f"{r['element_kernel_steps_per_s'] / 1e6:>19.2f} "
                     f"{r['element_kernel_time_s'] * 1e3:>9.3f}")
    return "\n".join(lines)


def main_json(report):
    return json.dumps(report, indent=2)


# -- rerun recording cost (`bench --rerun`) -------------------------------------------------
#: a 2 mm/s run of the default scenario: (approach + travel) / 2 mm/s + the hold (s)
def _full_run_s():
    from corneal_cut_sim.scenario.insertion import InsertionConfig
    c = InsertionConfig()
    return (c.approach_m + c.travel_m) / c.velocity_m_s + c.hold_s


FULL_RUN_S = _full_run_s()


def recording_cost(mesh_rate_hz=None, travel_m=0.5e-3, hold_s=0.05, half=False, **overrides):
    """Record a short 2 mm/s insertion (realtime mesh) and measure the recording.

    Returns {'simulated_s', 'samples', 'mesh_frames', 'mesh_rate_hz', 'file_mb',
    'mb_per_simulated_s', 'projected_full_run_mb' (a FULL_RUN_S run at this rate), 'run_wall_s',
    'recorder_wall_s' (time spent inside the recorder), 'overhead_percent' (recorder / the
    run without it), 'surface_vertices'}. Needs rerun-sdk."""
    import os
    import tempfile

    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.recording import DEFAULT_MESH_RATE_HZ, Recorder
    from corneal_cut_sim.scenario.insertion import Insertion
    rate = DEFAULT_MESH_RATE_HZ if mesh_rate_hz is None else mesh_rate_hz
    cfg = load_insertion_config(None, velocity_m_s=2e-3, travel_m=travel_m, hold_s=hold_s,
                                half=half, **overrides)
    run = Insertion(cfg)
    spent = [0.0]
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bench.rrd")
        rec = Recorder(path, mesh_rate_hz=rate)

        def hook(sample, session):
            t0 = time.perf_counter()
            rec.on_sample(sample, session)
            spent[0] += time.perf_counter() - t0
        t0 = time.perf_counter()
        trace = run.run(on_sample=hook)
        t_close = time.perf_counter()
        error = rec.close()
        spent[0] += time.perf_counter() - t_close
        wall = t_close - t0
        if error:
            raise RuntimeError(error)
        size = os.path.getsize(path) / 1e6
    sim_s = float(trace.time_s[-1])
    return {"simulated_s": sim_s, "samples": rec.samples, "mesh_frames": rec.mesh_frames,
            "mesh_rate_hz": rate, "file_mb": size, "mb_per_simulated_s": size / sim_s,
            "projected_full_run_mb": size / sim_s * FULL_RUN_S, "run_wall_s": wall,
            "recorder_wall_s": spent[0],
            "overhead_percent": 100.0 * spent[0] / max(wall - spent[0], 1e-12),
            "surface_vertices": len(rec.surface_nodes) if rec.surface_nodes is not None else 0}


def format_recording(r):
    return (f"rerun recording, {r['simulated_s']:.3f} s simulated ({r['samples']} samples, "
            f"{r['mesh_frames']} mesh frames at {r['mesh_rate_hz']:g} Hz, "
            f"{r['surface_vertices']} surface vertices)\n"
            f"  size      {r['file_mb']:.3f} MB = {r['mb_per_simulated_s']:.3f} MB per simulated s; "
            f"a {FULL_RUN_S:.2f} s run (the default 2 mm/s insertion and hold): ~{r['projected_full_run_mb']:.1f} MB\n"
            f"  overhead  {r['recorder_wall_s']:.3f} s in the recorder over a {r['run_wall_s']:.1f} s "
            f"run: {r['overhead_percent']:.2f} %")


# -- the node over DDS (`bench --node`) -----------------------------------------------------
def node_replay(bag=None, rate=1.0, fast=False, in_process=False):
    """Replay a bag (default: the 2 mm/s fixture) through the node at real time and measure
    pose->wrench latency and the real-time factor; see :mod:`corneal_cut_sim.bags.bench_node`."""
    from corneal_cut_sim.bags import bench_node
    return bench_node.run(bag, rate=rate, fast=fast, in_process=in_process)


def format_node(report):
    from corneal_cut_sim.bags import bench_node
    return bench_node.format_report(report)


def scenario_config(mesh="realtime", half=True, travel_m=0.6e-3):
    """The InsertionConfig `bench --scenario` times: the scenario `simulate` builds from the
    same config files (2 mm/s, 15 mmHg), stopped after travel_m (m) of cutting (None: the
    config's whole insertion), no hold."""
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.units import mm_s_to_m_s, mmhg_to_pa
    over = {} if travel_m is None else {"travel_m": travel_m}
    return load_insertion_config(None, velocity_m_s=mm_s_to_m_s(2.0), iop_pa=mmhg_to_pa(15.0),
                                 mesh=mesh, half=half, hold_s=0.0, **over)


#: the models `bench --scenario` times: (half model, travel m or None for the whole insertion):
#: the half model over its first 0.6 mm, and the node's model (the whole eye, poses may leave
#: the symmetry plane) through the whole 2 mm/s insertion
SCENARIO_MODELS = ((True, 0.6e-3), (False, None))


def scenario_rtf(mesh="realtime", models=SCENARIO_MODELS, threads=(1, 2)):
    """Real-time factor of the `simulate` insertion (2 mm/s, 15 mmHg): simulated seconds per
    wall second over the approach and the travel of each model (see SCENARIO_MODELS), on each
    thread count (those above numba's are skipped). The first run is a warm-up (JIT, caches).
    Returns a list of dicts (mesh, half, threads, elements, travel_m, sim_s, wall_s, rtf, steps,
    mean_dt_s)."""
    from corneal_cut_sim.fe.kernels import CK_STEPS
    from corneal_cut_sim.scenario.insertion import Insertion
    out = []
    warm = False
    for half, travel in models:
        ins = Insertion(scenario_config(mesh, half, travel))
        if not warm:
            ins.run()  # warm-up: JIT compilation, caches
            warm = True
        steps0 = ins.session.initial_steps  # run() starts from the pressurised state
        for nt in threads:
            if nt > numba.config.NUMBA_NUM_THREADS:
                continue
            numba.set_num_threads(nt)
            try:
                t0 = time.perf_counter()
                trace = ins.run()
                wall = time.perf_counter() - t0
            finally:
                numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
            steps = int(ins.solver.clock[CK_STEPS] - steps0)
            sim = float(trace.time_s[-1])
            out.append({"mesh": mesh, "half": half, "threads": nt, "elements": ins.mesh.n_elems,
                        "travel_m": ins.cfg.travel_m, "sim_s": sim, "wall_s": wall,
                        "rtf": sim / wall, "steps": steps, "mean_dt_s": sim / max(steps, 1)})
    return out


def format_scenario(rows):
    lines = ["mesh      model  threads  elements  travel mm  simulated s  wall s   "
             "real-time factor  steps   mean dt",
             "--------  -----  -------  --------  ---------  -----------  -------  "
             "----------------  ------  --------"]
    for r in rows:
        lines.append(f"{r['mesh']:8s}  {'half' if r['half'] else 'whole':5s}  {r['threads']:7d}  "
                     f"{r['elements']:8d}  {r['travel_m'] * 1e3:9.2f}  {r['sim_s']:11.3f}  "
                     f"{r['wall_s']:7.1f}  {r['rtf']:16.4f}  {r['steps']:6d}  {r['mean_dt_s']:.2e}")
    return "\n".join(lines)
