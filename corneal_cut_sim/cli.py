"""`corneal-cut-sim` command line. Units at this edge are SI unless an option says otherwise."""
import argparse
import sys


def _progress(total, desc):
    """A tqdm bar on a terminal, silent otherwise."""
    from tqdm import tqdm
    bar = tqdm(total=total, desc=desc, disable=not sys.stderr.isatty(), leave=False)
    return bar


def cmd_demo(args):
    from corneal_cut_sim.config import load_material
    from corneal_cut_sim.errors import ConfigError
    from corneal_cut_sim.verification import demo_report
    try:
        material = load_material(args.material)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    bar = _progress(6, "uniaxial tension")
    text, worst = demo_report(material, progress=bar.update)
    bar.close()
    print(text)
    return 0 if worst < 0.01 else 1


def cmd_bench(args):
    from corneal_cut_sim import bench
    if args.node:  # the node over DDS instead of the element table
        import json
        from corneal_cut_sim.bags.errors import BagError, ReplayError
        try:
            r = bench.node_replay(args.bag, rate=args.rate, fast=args.fast,
                                  in_process=args.in_process)
        except (BagError, ReplayError) as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps({"node": r}, indent=2) if args.json else bench.format_node(r))
        return 0
    if args.scenario:  # real-time factor of the simulate insertion instead of the element table
        import json
        r = bench.scenario_rtf(mesh=args.mesh)
        print(json.dumps({"scenario": r}, indent=2) if args.json else bench.format_scenario(r))
        return 0
    if args.rerun:  # the recording's size and overhead instead of the element table
        import json
        from corneal_cut_sim.recording import RecordingError
        try:
            r = bench.recording_cost(mesh_rate_hz=args.rerun_mesh_hz)
        except RecordingError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(json.dumps({"recording": r}, indent=2) if args.json else bench.format_recording(r))
        return 0
    sizes = tuple(int(s) for s in args.sizes.split(","))
    threads = tuple(int(t) for t in args.threads.split(","))
    bad = [s for s in sizes if s not in bench.SIZES]
    if bad:
        print(f"error: --sizes must be among {sorted(bench.SIZES)}, got {bad}", file=sys.stderr)
        return 2
    bar = _progress(len(sizes) * len(threads), "bench")
    report = bench.run(sizes, threads, min_time=args.min_time, progress=lambda row: bar.update())
    bar.close()
    print(bench.main_json(report) if args.json else bench.format_table(report))
    return 0


def cmd_simulate(args):
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.errors import ConfigError
    from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
    from corneal_cut_sim.recording import RecordingError, finish_recording, recorder_from_args
    from corneal_cut_sim.scenario.insertion import Insertion
    from corneal_cut_sim.scenario.trace import write_csv
    from corneal_cut_sim.units import mm_s_to_m_s, mmhg_to_pa
    recorder = None
    try:
        if not args.velocity_mm_s > 0:
            raise FEInputError(f"--velocity-mm-s must be positive, got {args.velocity_mm_s}")
        if not 0.0 <= args.iop_mmhg <= 60.0:
            raise FEInputError(f"--iop-mmhg must lie in 0-60 mmHg, got {args.iop_mmhg}")
        cfg = load_insertion_config(args.config, velocity_m_s=mm_s_to_m_s(args.velocity_mm_s),
                                    iop_pa=mmhg_to_pa(args.iop_mmhg), mesh=args.mesh)
        recorder = recorder_from_args(args, title=f"keratome insertion at {args.velocity_mm_s:g} "
                                      f"mm/s, IOP {args.iop_mmhg:g} mmHg ({args.mesh} mesh)")
        run = Insertion(cfg)
        bar = _progress(sum(run.sample_counts()) + 1, "insertion")
        trace = run.run(progress=bar.update, on_sample=recorder.on_sample if recorder else None)
        bar.close()
    except (ConfigError, FEInputError, InstabilityError, RecordingError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        finish_recording(recorder)  # what was recorded up to the failure is worth keeping
        return 2
    write_csv(args.out, trace)
    print(f"wrote {args.out}: {len(trace)} samples, peak axial force "
          f"{trace.axial_force_n.max():.4f} N, {trace.deleted_elements[-1]} elements deleted")
    status = finish_recording(recorder)  # after the CSV: a failed recording loses nothing else
    if args.plot:
        from corneal_cut_sim.figures import plot_run
        from corneal_cut_sim.paper import paper_reference
        try:
            plot_run(trace, args.plot, title=f"keratome insertion at {args.velocity_mm_s:g} mm/s, "
                                            f"IOP {args.iop_mmhg:g} mmHg ({args.mesh} mesh)",
                     reference=paper_reference(cfg.velocity_m_s, cfg.iop_pa))
        except (OSError, ValueError) as exc:  # the CSV is already written
            print(f"error: cannot write the plot {args.plot}: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {args.plot}")
    return status


def cmd_node(args):
    from corneal_cut_sim.node import main as node_main
    return node_main(["corneal-cut-sim node", "--ros-args", *args.ros_args])


def _scenario_config(args, **overrides):
    from corneal_cut_sim.config import load_insertion_config
    return load_insertion_config(args.config, mesh=args.mesh, **overrides)


def cmd_validate(args):
    import os
    from corneal_cut_sim import validation as V
    from corneal_cut_sim.errors import ConfigError
    from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
    from corneal_cut_sim.figures import plot_validation
    from corneal_cut_sim.scenario.trace import write_csv
    from corneal_cut_sim.units import condition_label, mmhg_to_pa, pa_to_mmhg
    recordings = None
    try:
        vel = tuple(float(v) for v in args.velocities_mm_s.split(","))
        iops = tuple(float(p) for p in args.iops_mmhg.split(","))
        cfg = _scenario_config(args)
        conditions = V.grid(vel, iops)
        for v, p in conditions:
            if not (v > 0 and 0 <= p <= mmhg_to_pa(60.0)):
                raise FEInputError(f"bad grid point {v * 1e3:g} mm/s, {pa_to_mmhg(p):g} mmHg")
        os.makedirs(args.out, exist_ok=True)
        if args.rerun or args.spawn:  # one recording per run; rerun missing: stop here
            from corneal_cut_sim.recording import RecordingError, RunRecordings
            try:
                recordings = RunRecordings(args.rerun, spawn=args.spawn,
                                           mesh_rate_hz=args.rerun_mesh_hz)
            except RecordingError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 2
        per_run = sum(cfg.sample_counts()) + 1
        bar = _progress(len(conditions) * per_run, "validate")
        breach = {}
        results = V.run_grid(cfg, conditions, progress=bar.update, breach_times=breach,
                             on_sample_factory=recordings and recordings.factory)
        bar.close()
        checks, check_runs = [], {}
        if args.checks:
            bar = _progress(3 * per_run, "checks")
            checks, check_runs = V.sensitivity_checks(cfg, progress=bar.update)
            bar.close()
    except OSError as exc:
        print(f"error: cannot write to {args.out}: {exc}", file=sys.stderr)
        return 2
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"error: --velocities-mm-s / --iops-mmhg must be comma-separated numbers ({exc})",
              file=sys.stderr)
        return 2
    except (FEInputError, InstabilityError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        if recordings is not None:
            recordings.finish()  # what was recorded up to the failure
        return 2
    for (v, p), trace in results.items():
        write_csv(os.path.join(args.out, f"run_{condition_label(v, p)}.csv"), trace)
    for name, trace in check_runs.items():
        write_csv(os.path.join(args.out, f"check_{name}.csv"), trace)
    table, feats = V.compare(results, breach_times=breach)
    table += checks
    header = (f"Mesh `{cfg.mesh}`{' (half model)' if cfg.half else ''}, failure stress A = "
              f"{cfg.material.failure_stress_pa / 1e6:.4g} MPa, edge resistance sigma_c = "
              f"{cfg.material.edge_resistance_pa / 1e6:.4g} MPa, mass scaling "
              f"{cfg.mass_scale_factor:g}, {len(results)} runs.")
    V.write_outputs(args.out, table, feats, header)
    for absc in ("insertion", "time"):
        plot_validation(results, os.path.join(args.out, f"validation_{absc}.png"),
                        title=f"keratome insertion, {cfg.mesh} mesh", abscissa=absc)
    print(header)
    print(V.format_table(table))
    print(f"wrote {args.out}/validation.md, validation.json, validation_insertion.png, "
          f"validation_time.png and the run CSVs")
    met = [r["met"] for r in table if r["met"] is not None]
    print(f"goals met: {sum(met)} of {len(met)}")
    # last: a failed recording loses no other output (exit code 2)
    return recordings.finish() if recordings is not None else 0


def cmd_calibrate(args):
    from corneal_cut_sim.calibration import calibrate, write_calibration
    from corneal_cut_sim.errors import ConfigError
    from corneal_cut_sim.fe.errors import FEInputError, InstabilityError
    recordings = None
    if args.rerun or args.spawn:  # one recording per run; rerun missing: stop here
        from corneal_cut_sim.recording import RecordingError, RunRecordings
        try:
            recordings = RunRecordings(args.rerun, spawn=args.spawn, mesh_rate_hz=args.rerun_mesh_hz)
        except RecordingError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    try:
        cfg = _scenario_config(args)
        result = calibrate(cfg, max_evaluations=args.max_evaluations,
                           log=lambda m: print(m, flush=True), recordings=recordings)
    except (ConfigError, FEInputError, InstabilityError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        if recordings is not None:
            recordings.finish()
        return 2
    path = write_calibration(result, cfg.mesh, args.out)
    print(f"A = {result['failure_stress_pa'] / 1e6:.4f} MPa (rms peak error "
          f"{result['rms_peak_error_n']:.4f} N), sigma_c = {result['cutting_stress_pa'] / 1e6:.4f} "
          f"MPa (rms cutting-force error {result['rms_error_n']:.4f} N); wrote {path}")
    return recordings.finish() if recordings is not None else 0  # last: nothing else is lost


def build_parser():
    p = argparse.ArgumentParser(prog="corneal-cut-sim", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="run the bundled default problem and print its result")
    d.add_argument("--material", default=None,
                   help="material YAML (default: the bundled config/cornea_material.yaml)")
    d.set_defaults(func=cmd_demo)
    b = sub.add_parser("bench", help="element-steps per second of the explicit step")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--sizes", default="2000,10000,80000", help="nominal element counts")
    b.add_argument("--threads", default="1,2", help="numba thread counts")
    b.add_argument("--min-time", type=float, default=0.5, help="seconds per timing (s)")
    b.add_argument("--rerun", action="store_true",
                   help="instead: size and overhead of a rerun recording of a short 2 mm/s run")
    b.add_argument("--rerun-mesh-hz", type=float, default=None,
                   help="mesh frames per simulated second for --rerun (default: the recorder's)")
    b.add_argument("--scenario", action="store_true",
                   help="instead: real-time factor of the simulate insertion (half and whole eye)")
    b.add_argument("--mesh", default="realtime", help="mesh preset for --scenario")
    b.add_argument("--node", action="store_true",
                   help="instead: replay the 2 mm/s fixture through the node over DDS at real "
                        "time; pose->wrench latency and real-time factor")
    b.add_argument("--bag", default=None, help="bag for --node (default: the 2 mm/s fixture)")
    b.add_argument("--rate", type=float, default=1.0, help="replay speed for --node")
    b.add_argument("--fast", action="store_true",
                   help="for --node: each pose after the last wrench (throughput, not latency)")
    b.add_argument("--in-process", action="store_true", help="for --node: node in this process")
    b.set_defaults(func=cmd_bench)
    sm = sub.add_parser("simulate", help="one keratome insertion into the pressurised cornea -> CSV")
    sm.add_argument("--velocity-mm-s", type=float, required=True, help="blade speed (mm/s)")
    sm.add_argument("--iop-mmhg", type=float, required=True, help="intraocular pressure (mmHg)")
    sm.add_argument("--mesh", default="realtime", help="mesh preset: realtime or paper")
    sm.add_argument("--config", default=None, help="scenario YAML (SI units)")
    sm.add_argument("--out", required=True, help="CSV path")
    sm.add_argument("--plot", default=None, help="PNG path: force against insertion and time")
    from corneal_cut_sim.recording import add_cli_args as add_rerun_args
    add_rerun_args(sm)
    sm.set_defaults(func=cmd_simulate)
    from corneal_cut_sim.bags.commands import add_subcommands as add_bag_commands
    add_bag_commands(sub)  # make-bags, replay
    va = sub.add_parser("validate", help="the paper's grid (1, 2 mm/s x 15-18 mmHg) against the paper")
    va.add_argument("--mesh", default="realtime", help="mesh preset: realtime or paper")
    va.add_argument("--config", default=None, help="scenario YAML (SI units)")
    va.add_argument("--out", required=True, help="output folder")
    va.add_argument("--velocities-mm-s", default="1,2", help="comma-separated blade speeds (mm/s)")
    va.add_argument("--iops-mmhg", default="15,16,17,18", help="comma-separated IOPs (mmHg)")
    va.add_argument("--checks", action="store_true",
                    help="also: mass scaling halved and the refined mesh at 2 mm/s, 15 mmHg")
    add_rerun_args(va)  # --rerun FOLDER or FILE.rrd: one recording per run
    va.set_defaults(func=cmd_validate)
    ca = sub.add_parser("calibrate",
                        help="fit A and the edge resistance on the paper's 2 mm/s values")
    ca.add_argument("--mesh", default="realtime", help="mesh preset: realtime or paper")
    ca.add_argument("--config", default=None, help="scenario YAML (SI units)")
    ca.add_argument("--out", default=None, help="calibration YAML (default config/calibration.yaml)")
    ca.add_argument("--max-evaluations", type=int, default=8, help="model evaluations per strength (2 runs each)")
    add_rerun_args(ca)  # --rerun FOLDER or FILE.rrd: one recording per run
    ca.set_defaults(func=cmd_calibrate)
    n = sub.add_parser("node", help="run the rclpy cutting node (same as the cutting_node script)")
    n.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   help="ROS arguments: -p name:=value, -r from:=to, --params-file FILE")
    n.set_defaults(func=cmd_node)
    return p


def main(argv=None):
    args = build_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    raise SystemExit(main())
