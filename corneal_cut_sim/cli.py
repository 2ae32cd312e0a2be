"""`corneal-cut-sim` command line. Units at this edge are SI unless an option says otherwise.

The boundary: a :class:`~corneal_cut_sim.errors.CornealCutSimError` (bad input, config or
output path, a bag, a node, a recording, an unstable run) is printed as one line
``error: <message>`` on stderr, exit 2; any other exception is a bug and keeps its traceback,
exit 1. Commands raise, they print no errors themselves. Output paths follow
:mod:`corneal_cut_sim.outputs`: checked before any work, never overwritten."""
import argparse
import os
import sys
import traceback

from corneal_cut_sim.errors import CornealCutSimError, InputError


def number_list(kind=float):
    """argparse type: comma-separated numbers of `kind` -> list (bad text: a usage error)."""
    def parse(text):
        try:
            return [kind(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be comma-separated {'integers' if kind is int else 'numbers'}, "
                f"got {text!r}") from None
    parse.__name__ = f"{kind.__name__} list"
    return parse


def cmd_demo(args):
    from corneal_cut_sim import progress
    from corneal_cut_sim.config import load_material
    from corneal_cut_sim.verification import demo_report
    material = load_material(args.material)
    bar = progress.bar(6, "uniaxial tension")
    try:
        text, worst = demo_report(material, progress=bar.update)
    finally:
        bar.close()
    print(text)
    return 0 if worst < 0.01 else 1


def cmd_bench(args):
    import json
    from corneal_cut_sim import bench, progress
    if args.haptic:  # the teleop path: latency, FE rate, fidelity, CPU per core
        from corneal_cut_sim.haptic import bench as haptic_bench
        r = haptic_bench.run(seconds=args.haptic_s, dds_seconds=args.haptic_s, png=args.png)
        print(json.dumps({"haptic": r}, indent=2) if args.json else haptic_bench.format_report(r))
        return 0
    if args.discrepancy:  # the workflow's confusion matrix over seeded twin trials
        from corneal_cut_sim.discrepancy import bench as dbench
        with _executor(args) as executor:
            r = dbench.run(_scenario_config(args), trials=args.trials, log=progress.write,
                           executor=executor)
        print(json.dumps({"discrepancy": r}, indent=2, default=str) if args.json
              else dbench.format_report(r))
        return 0
    if args.sweep:  # the sweep executor's speed-up and overhead per task
        from corneal_cut_sim.bench import scenario_config
        from corneal_cut_sim.sweep import bench as sweep_bench
        from corneal_cut_sim.units import mm_to_m
        r = sweep_bench.run(scenario_config(args.mesh, half=True,
                                            travel_m=mm_to_m(args.sweep_travel_mm)))
        print(json.dumps({"sweep": r}, indent=2) if args.json else sweep_bench.format_report(r))
        return 0
    if args.node:  # the node over DDS instead of the element table
        r = bench.node_replay(args.bag, rate=args.rate, fast=args.fast,
                              in_process=args.in_process)
        print(json.dumps({"node": r}, indent=2) if args.json else bench.format_node(r))
        return 0
    if args.scenario:  # real-time factor of the simulate insertion instead of the element table
        with progress.stage(f"bench: the simulate insertion, half and whole eye ({args.mesh})"):
            r = bench.scenario_rtf(mesh=args.mesh, threads=tuple(args.threads))
        print(json.dumps({"scenario": r}, indent=2) if args.json else bench.format_scenario(r))
        return 0
    if args.rerun:  # the recording's size and overhead instead of the element table
        with progress.stage("bench: a short run with and without its rerun recording"):
            r = bench.recording_cost(mesh_rate_hz=args.rerun_mesh_hz)
        print(json.dumps({"recording": r}, indent=2) if args.json else bench.format_recording(r))
        return 0
    sizes, threads = tuple(args.sizes), tuple(args.threads)
    bad = [s for s in sizes if s not in bench.SIZES]
    if bad:
        raise InputError(f"--sizes must be among {sorted(bench.SIZES)}, got {bad}")
    bar = progress.bar(len(sizes) * len(threads), "bench")
    try:
        report = bench.run(sizes, threads, min_time=args.min_time,
                           progress=lambda row: bar.update())
    finally:
        bar.close()
    print(bench.main_json(report) if args.json else bench.format_table(report))
    return 0


def cmd_simulate(args):
    from corneal_cut_sim import outputs, progress
    from corneal_cut_sim.config import load_insertion_config
    from corneal_cut_sim.recording import claim_cli_output, finish_recording, recorder_from_args
    from corneal_cut_sim.units import mm_s_to_m_s, mmhg_to_pa
    if not args.velocity_mm_s > 0:
        raise InputError(f"--velocity-mm-s must be positive, got {args.velocity_mm_s}")
    if not 0.0 <= args.iop_mmhg <= 60.0:
        raise InputError(f"--iop-mmhg must lie in 0-60 mmHg, got {args.iop_mmhg}")
    cfg = load_insertion_config(args.config, velocity_m_s=mm_s_to_m_s(args.velocity_mm_s),
                                iop_pa=mmhg_to_pa(args.iop_mmhg), mesh=args.mesh)
    outputs.claim_file(args.out, "--out")  # before any work: the run is never lost at the end
    if args.plot:
        outputs.claim_file(args.plot, "--plot")
    claim_cli_output(args)
    title = (f"keratome insertion at {args.velocity_mm_s:g} mm/s, IOP {args.iop_mmhg:g} mmHg "
             f"({args.mesh} mesh)")
    recorder = recorder_from_args(args, title=title)
    try:
        with progress.stage(f"building the pressurised eye, {args.mesh} mesh (a first run "
                            "compiles)"):
            from corneal_cut_sim.scenario.insertion import Insertion
            from corneal_cut_sim.scenario.trace import write_csv
            run = Insertion(cfg)
        bar = progress.bar(sum(run.sample_counts()) + 1, "insertion", unit="sample")
        try:
            trace = run.run(progress=bar.update,
                            on_sample=recorder.on_sample if recorder else None)
        finally:
            bar.close()
        with outputs.writing(args.out):
            write_csv(args.out, trace)
        print(f"wrote {args.out}: {len(trace)} samples, peak axial force "
              f"{trace.axial_force_n.max():.4f} N, {trace.deleted_elements[-1]} elements deleted")
        if args.plot:
            from corneal_cut_sim.figures import plot_run
            from corneal_cut_sim.paper import paper_reference
            with outputs.writing(args.plot):
                plot_run(trace, args.plot, title=title,
                         reference=paper_reference(cfg.velocity_m_s, cfg.iop_pa))
            print(f"wrote {args.plot}")
    finally:
        if recorder is not None:
            recorder.close()  # what was recorded up to a failure is kept
    finish_recording(recorder)  # last: a failed recording loses no other output
    return 0


def cmd_node(args):
    from corneal_cut_sim.node import main as node_main
    return node_main(["corneal-cut-sim node", "--ros-args", *args.ros_args])


def _scenario_config(args, overrides=None):
    """The scenario of --config and --mesh; overrides: {dotted InsertionConfig field: SI}."""
    from corneal_cut_sim.config import build_config
    return build_config(args.config, {"mesh": args.mesh, **(overrides or {})})


def cmd_validate(args):
    import os
    from corneal_cut_sim import outputs
    from corneal_cut_sim import validation as V
    from corneal_cut_sim.figures import plot_validation
    from corneal_cut_sim.recording import claim_cli_output
    from corneal_cut_sim.scenario.trace import write_csv
    from corneal_cut_sim.scenario.iop_law import PHYSICAL_ONLY, iop_law_words
    from corneal_cut_sim.units import mmhg_to_pa, pa_to_mmhg
    cfg = _scenario_config(args, PHYSICAL_ONLY if args.physical_only else None)
    conditions = V.grid(tuple(args.velocities_mm_s), tuple(args.iops_mmhg))
    for v, p in conditions:
        if not (v > 0 and 0 <= p <= mmhg_to_pa(60.0)):
            raise InputError(f"bad grid point {v * 1e3:g} mm/s, {pa_to_mmhg(p):g} mmHg")
    recordings = _run_recordings(args)  # rerun missing: stop here
    outputs.claim_folder(args.out, "--out")
    claim_cli_output(args, per_run=True)

    def write_run(name):  # each run's CSV as soon as it is done: an interrupt keeps them
        def write(_key, trace):
            with outputs.writing(args.out):
                write_csv(os.path.join(args.out, f"{name(_key)}.csv"), trace)
        return write
    breach = {}
    with _executor(args) as executor:
        results = V.run_grid(cfg, conditions, breach_times=breach, executor=executor,
                             recordings=recordings,
                             on_run=write_run(lambda c: V.run_name(*c)))
        checks = []
        if args.checks:
            checks, _runs = V.sensitivity_checks(cfg, executor=executor,
                                                 on_run=write_run(lambda k: f"check_{k}"))
    with outputs.writing(args.out):
        table, feats = V.compare(results, breach_times=breach)
        table += checks
        header = (f"Mesh `{cfg.mesh}`{' (half model)' if cfg.half else ''}, failure stress "
                  f"A = {cfg.material.failure_stress_pa / 1e6:.4g} MPa, cutting toughness "
                  f"G_c = {cfg.material.cutting_toughness_j_m2:.4g} J/m^2, "
                  f"{iop_law_words(cfg.material)}, mass scaling "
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
    if recordings is not None:
        recordings.finish()  # last: a failed recording loses no other output
    return 0


def _executor(args):
    """The sweep executor of --workers / --scheduler (sweep.executor.make_executor)."""
    from corneal_cut_sim.sweep.executor import make_executor
    if getattr(args, "spawn", False) and args.scheduler:
        raise InputError("--spawn streams to a viewer on this machine: not with --scheduler")
    return make_executor(args.workers, args.scheduler)


def add_sweep_args(parser, what="runs"):
    """--workers and --scheduler: where a command's independent runs go."""
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                        help=f"local worker processes for the {what} (1: in this process, "
                             "with a progress bar per run); numba threads per worker: the "
                             "cores over the workers")
    parser.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                        help=f"run the {what} on this existing dask.distributed cluster "
                             "instead (its workers need this package installed)")


def _run_recordings(args):
    """A recording.RunRecordings for --rerun / --spawn (one recording per run), else None.
    Raises RecordingError before any run if rerun-sdk is missing."""
    if not (args.rerun or args.spawn):
        return None
    from corneal_cut_sim.recording import RunRecordings
    return RunRecordings(args.rerun, spawn=args.spawn, mesh_rate_hz=args.rerun_mesh_hz)


def cmd_calibrate(args):
    import os
    from corneal_cut_sim import outputs, progress
    from corneal_cut_sim.calibration import calibrate, write_calibration
    from corneal_cut_sim.config import CALIBRATION_FILE, config_dir
    from corneal_cut_sim.recording import claim_cli_output
    from corneal_cut_sim.units import pa_to_mmhg
    cfg = _scenario_config(args)
    recordings = _run_recordings(args)  # rerun missing: stop here
    if args.out:
        out = outputs.claim_file(args.out, "--out")
    else:  # the bundled calibration, refitted in place (the one output that is replaced)
        out = outputs.claim_file(os.path.join(config_dir(), CALIBRATION_FILE), replace=True)
    claim_cli_output(args, per_run=True)
    with _executor(args) as executor:  # a bar per evaluation: one insertion per IOP
        result = calibrate(cfg, max_evaluations=args.max_evaluations, log=progress.write,
                           recordings=recordings, executor=executor)
    with outputs.writing(out):
        path = write_calibration(result, cfg.mesh, os.fspath(out))
    print(f"G_c = {result['cutting_toughness_j_m2']:.4g} J/m^2 (rms cutting-force error "
          f"{result['rms_error_n']:.4f} N), A = {result['failure_stress_pa'] / 1e6:.4f} MPa "
          f"(rms peak error {result['rms_peak_error_n']:.4f} N) at "
          f"{pa_to_mmhg(result['iop_reference_pa']):g} mmHg; IOP law exponents k_G = "
          f"{result['iop_exponent_toughness']:.4g}, k_A = {result['iop_exponent_strength']:.4g}; "
          f"wrote {path}")
    if recordings is not None:
        recordings.finish()  # last: a failed recording loses no other output
    return 0


def cmd_discrepancy(args):
    from corneal_cut_sim import outputs, progress
    from corneal_cut_sim.discrepancy import inputs
    from corneal_cut_sim.discrepancy import workflow
    cfg = _scenario_config(args)
    runs, features = [], []
    for spec in args.run:
        path, v, p = inputs.parse_run_spec(spec)
        runs.append(inputs.read_run(path, v, p, approach_m=cfg.approach_m))
    for path in args.features:
        features += inputs.read_feature_table(path)
    if args.paper:
        features += inputs.paper_features()
    workflow.check_one_kind(runs, features)
    if runs:
        inputs.check_runs(runs)
    else:
        inputs.check_features(features)
    outputs.claim_folder(args.out, "--out")
    with _executor(args) as executor, outputs.writing(args.out):
        if runs:
            rep = workflow.run_to_folder(runs, cfg, args.out, log=progress.write,
                                         executor=executor)
        else:
            rep = workflow.features_to_folder(features, cfg, args.out, log=progress.write,
                                              executor=executor)
    b = rep["best_candidate"]
    best = "" if b is None else f" (best candidate {b['name']} = {b['value']:.4g} {b['unit']})"
    rms = "" if rep["rms_before_n"]["overall"] is None else (
        f"; rms {rep['rms_before_n']['overall']:.4g} N (base refit) -> "
        f"{rep['rms_after_n']['overall']:.4g} N")
    print(f"effect: {rep['effect']}{best}{rms}; {rep['fe_runs']} FE runs in "
          f"{rep['wall_time_s']:.1f} s; wrote {args.out}/report.md, report.json, "
          "residuals_before.png, residuals_after.png, model.yaml")
    return 0


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose usage errors are InputErrors: one line, exit 2, as every other
    bad input."""

    def error(self, message):
        raise InputError(f"{self.prog}: {message} (see {self.prog} --help)")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """--help with each option's default, where it has one."""

    def _get_help_string(self, action):
        if action.default in (None, False, []) or action.default is argparse.SUPPRESS:
            return action.help
        return super()._get_help_string(action)


def mesh_option(parser, help="mesh preset"):
    """--mesh, with the presets of the mesh registry (scenario.eye_mesh.PRESETS) as choices."""
    from corneal_cut_sim.scenario.eye_mesh import PRESETS
    parser.add_argument("--mesh", default="realtime", choices=tuple(PRESETS), help=help)


SCENARIO_CONFIG_HELP = "scenario YAML (SI units); unset keys keep the library defaults"


def build_parser():
    p = _Parser(prog="corneal-cut-sim", formatter_class=HelpFormatter,
                description="Real-time explicit FE simulation of keratome cutting of a "
                "pressurised ovine cornea: the model (simulate, validate, calibrate), the ROS 2 "
                "node (node) and its bag replay (make-bags, replay). `corneal-cut-sim COMMAND "
                "--help` gives each command's options and defaults. Bad input: one line on "
                "stderr, exit 2.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    d = sub.add_parser("demo", help="run the bundled default problem and print its result",
                       description="The FE core's verification problem: uniaxial tension of "
                       "the cornea material against the closed form of Eq. 1. Exit 1 if the "
                       "worst relative error reaches 1 %.")
    d.add_argument("--material", default=None,
                   help="material YAML (default: the bundled config/cornea_material.yaml)")
    d.set_defaults(func=cmd_demo)
    b = sub.add_parser("bench", help="element-steps per second of the explicit step",
                       description="Speed, reported and never asserted: element-steps per "
                       "second of the whole explicit step next to a bare hex8 force kernel, on "
                       "each size and thread count. --scenario, --rerun and --node time other "
                       "things instead (see each).")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.add_argument("--sizes", type=number_list(int), default="2000,10000,80000",
                   help="nominal element counts, comma-separated")
    b.add_argument("--threads", type=number_list(int), default="1,2",
                   help="numba thread counts, comma-separated")
    b.add_argument("--min-time", type=float, default=0.5, help="seconds per timing (s)")
    b.add_argument("--rerun", action="store_true",
                   help="instead: size and overhead of a rerun recording of a short 2 mm/s run")
    b.add_argument("--rerun-mesh-hz", type=float, default=None,
                   help="mesh frames per simulated second for --rerun (default: the recorder's)")
    b.add_argument("--scenario", action="store_true",
                   help="instead: real-time factor of the simulate insertion (half and whole eye)")
    mesh_option(b, "mesh preset for --scenario")
    b.add_argument("--discrepancy", action="store_true",
                   help="instead: the discrepancy workflow's confusion matrix and parameter "
                        "recovery over seeded twin trials (each catalog effect the twin can "
                        "hide, and none; --mesh, --config), the wall time of one workflow run "
                        "and the total")
    b.add_argument("--trials", type=int, default=20,
                   help="for --discrepancy: seeded trials per hidden effect")
    add_sweep_args(b, "--discrepancy trials")
    b.add_argument("--sweep", action="store_true",
                   help="instead: the sweep executor on this machine: four short insertions "
                        "(1, 2 mm/s x 15, 18 mmHg, half model, --mesh) in this process, in 1 "
                        "and in 2 worker processes (the speed-up), and the overhead per task "
                        "(local processes, a dask LocalCluster)")
    b.add_argument("--sweep-travel-mm", type=float, default=4.0,
                   help="for --sweep: the cut of each insertion (mm; 4: the whole travel)")
    b.add_argument("--config", default=None, help="for --discrepancy: " + SCENARIO_CONFIG_HELP)
    b.add_argument("--node", action="store_true",
                   help="instead: replay the 2 mm/s fixture through the node over DDS at real "
                        "time; pose->wrench latency and real-time factor")
    b.add_argument("--bag", default=None, help="bag for --node (default: the 2 mm/s fixture)")
    b.add_argument("--rate", type=float, default=1.0, help="replay speed for --node")
    b.add_argument("--fast", action="store_true",
                   help="for --node: each pose after the last wrench (throughput, not latency)")
    b.add_argument("--in-process", action="store_true", help="for --node: node in this process")
    b.add_argument("--haptic", action="store_true",
                   help="instead: the teleop path at 1 kHz: latency in process and over DDS, "
                        "the FE's rate, fidelity against the exact replay, CPU per core")
    b.add_argument("--haptic-s", type=float, default=1.0,
                   help="for --haptic: seconds of 2 mm/s insertion per phase (s)")
    b.add_argument("--png", default="bench_haptic.png",
                   help="for --haptic: latency histogram PNG ('' = none)")
    b.set_defaults(func=cmd_bench)
    sm = sub.add_parser("simulate",
                        help="one keratome insertion into the pressurised cornea -> CSV",
                        description="One keratome insertion at constant speed into the "
                        "pressurised cornea: approach, insertion, hold. Writes the force "
                        "history as CSV (200 Hz samples), optionally a PNG and a rerun "
                        "recording. Outputs are checked before the run and never overwritten.")
    sm.add_argument("--velocity-mm-s", type=float, required=True, help="blade speed (mm/s)")
    sm.add_argument("--iop-mmhg", type=float, required=True, help="intraocular pressure (mmHg)")
    mesh_option(sm)
    sm.add_argument("--config", default=None, help=SCENARIO_CONFIG_HELP)
    sm.add_argument("--out", required=True, help="CSV path (must not exist; folders are created)")
    sm.add_argument("--plot", default=None,
                    help="PNG path: force against insertion and time (must not exist)")
    from corneal_cut_sim.recording import add_cli_args as add_rerun_args
    add_rerun_args(sm)
    sm.set_defaults(func=cmd_simulate)
    from corneal_cut_sim.bags.commands import add_subcommands as add_bag_commands
    add_bag_commands(sub)  # make-bags, replay
    va = sub.add_parser("validate",
                        help="the paper's grid (1, 2 mm/s x 15-18 mmHg) against the paper",
                        description="Runs the insertion on a grid of blade speeds and IOPs, "
                        "extracts the PQRST features of each force curve and compares them "
                        "with the paper's values. Writes validation.md, validation.json, two "
                        "PNGs and one CSV per run into a new or empty folder.")
    mesh_option(va)
    va.add_argument("--config", default=None, help=SCENARIO_CONFIG_HELP)
    va.add_argument("--out", required=True, help="output folder (new or empty)")
    va.add_argument("--velocities-mm-s", type=number_list(), default="1,2",
                    help="comma-separated blade speeds (mm/s)")
    va.add_argument("--iops-mmhg", type=number_list(), default="15,16,17,18",
                    help="comma-separated IOPs (mmHg)")
    va.add_argument("--physical-only", action="store_true",
                    help="switch the fitted IOP law off (its exponents 0): the model's own IOP "
                         "effect only")
    va.add_argument("--checks", action="store_true",
                    help="also: mass scaling halved, damping halved and the refined mesh at 2 "
                         "mm/s, 15 mmHg")
    add_rerun_args(va, per_run=True)
    add_sweep_args(va, "grid's runs (and the checks')")
    va.set_defaults(func=cmd_validate)
    ca = sub.add_parser("calibrate",
                        help="fit the cutting toughness, A and the IOP law on the paper's "
                        "2 mm/s values",
                        description="Fits the cutting toughness G_c on the paper's 2 mm/s "
                        "cutting forces at 15 and 18 mmHg, then the failure stress A on its drop "
                        "(read as the mean over the two) and peak ratio; the two values of each "
                        "give the fitted IOP law's exponent (one insertion per IOP per "
                        "evaluation). Without --out it "
                        "replaces the bundled config/calibration.yaml, which simulate, validate "
                        "and the node read.")
    mesh_option(ca)
    ca.add_argument("--config", default=None, help=SCENARIO_CONFIG_HELP)
    ca.add_argument("--out", default=None,
                    help="calibration YAML, must not exist (default: replace the bundled "
                         "config/calibration.yaml)")
    ca.add_argument("--max-evaluations", type=int, default=8,
                    help="model evaluations per stage (G_c, A; 2 runs each)")
    add_rerun_args(ca, per_run=True)
    add_sweep_args(ca, "runs of each evaluation (one per IOP)")
    ca.set_defaults(func=cmd_calibrate)
    di = sub.add_parser("discrepancy",
                        help="name the effect missing from the model on measured insertions",
                        description="Refits the base parameters (G_c, A, a force offset per "
                        "run) to measured insertions, screens a catalog of candidate effects "
                        "(load_cell_lag, toughness_rate, friction, iop_sensitivity) against the "
                        "residual, refits with the best (and the next if it scores at least half "
                        "as much), keeps the larger dBIC and accepts it only on dBIC > 10, a "
                        "held-out improvement (with two runs or more) and a white residual "
                        "left; else the answer is none or unexplained. On reported features "
                        "(--features, --paper) every fit is a nonlinear refit on FE runs and "
                        "the white residual is a chi^2 goodness of fit. Writes report.md, "
                        "report.json, residual PNGs and model.yaml (a --config for simulate) "
                        "into a new or empty folder.")
    di.add_argument("--run", action="append", default=[], metavar="FILE:V_MM_S:IOP_MMHG",
                    help="a measured run: a CSV (time_s, insertion_m, axial_force_n) or a bag "
                         "(/keratome/measured_cp, /keratome/measured_cf), its speed (mm/s) and "
                         "IOP (mmHg); repeat per run")
    di.add_argument("--features", action="append", default=[], metavar="TABLE",
                    help="a table of reported features (CSV or YAML): per row velocity_mm_s, "
                         "iop_mmhg and any of plateau_n, drop, peak_n, each with its "
                         "uncertainty (plateau_sd_n, drop_sd, peak_sd_n); repeatable")
    di.add_argument("--paper", action="store_true",
                    help="the paper's own numbers (config/paper_targets.yaml: cutting forces, "
                         "drops, peak ratio) with its repeatability as the noise")
    mesh_option(di)
    di.add_argument("--config", default=None, help=SCENARIO_CONFIG_HELP)
    di.add_argument("--out", required=True, help="output folder (new or empty)")
    add_sweep_args(di, "FE runs that are independent (finite differences, checks)")
    di.set_defaults(func=cmd_discrepancy)
    n = sub.add_parser("node", help="run the rclpy cutting node (same as the cutting_node script)",
                       description="The rclpy cutting node: keratome poses in, tissue wrenches, "
                       "markers and diagnostics out (see msg_docs/). Runs until Ctrl-C.")
    n.add_argument("--ros-args", dest="ros_args", nargs=argparse.REMAINDER, default=[],
                   help="ROS arguments: -p name:=value, -r from:=to, --params-file FILE")
    n.set_defaults(func=cmd_node)
    for parser in sub.choices.values():  # one help layout for every subcommand
        parser.formatter_class = HelpFormatter
    return p


def _one_line(exc):
    """The error's message on one line."""
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip()) \
        or type(exc).__name__


def main(argv=None):
    """Run one command; returns the exit status: 0 done, 2 a CornealCutSimError (one line on
    stderr), 1 an unexpected exception (its traceback on stderr) or a failed demo check."""
    try:
        args = build_parser().parse_args(argv)
        return args.func(args)
    except CornealCutSimError as exc:
        print(f"error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except Exception:  # noqa: BLE001 - a bug: keep its traceback
        traceback.print_exc()
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
